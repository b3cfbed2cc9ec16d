"""Read a run directory (summary.json, timeseries.csv, triggers.csv, particles.pvd + VTU snapshots).

Every reader tolerates a missing or empty file: it returns ``None`` (or an empty table) and the
analysis reports what it skipped. Only the run-directory format written by ``coupling.run.driver``
is
read, so the analysis works on a copied run directory without the simulation code.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

TIMESERIES_COLUMNS = (
    "step",
    "time",
    "mean_ke",
    "mean_vx",
    "mean_vy",
    "mean_vz",
    "n_mobile",
    "mean_theta",
    "mean_mu_D",
)
TRIGGER_COLUMNS = ("particle", "trigger_time", "x0", "y0", "z0", "radius", "mass")


def read_summary(run_dir: Path) -> dict[str, Any]:
    """``summary.json`` as a dict (empty if missing or unreadable)."""
    path = Path(run_dir) / "summary.json"
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError) as exc:
        log.warning("cannot read %s: %s", path, exc)
        return {}


def read_table(path: Path, columns: tuple[str, ...] = ()) -> dict[str, np.ndarray] | None:
    """A CSV with a header row as ``{column: float array}``; ``None`` if the file is missing
    or unreadable (not UTF-8 text, not CSV: a warning naming the file).

    Cells that are not numbers (``nan``, ``inf``, empty) become NaN / inf as Python's ``float``
    reads them. Columns named in ``columns`` but absent from the file are filled with NaN.
    A row whose cell count differs from the header's, or a last row without its line end (a
    truncated file: a run killed while writing, a copy cut short), is left out with one
    warning naming the file and the line.
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
        text = raw.decode("utf-8")
        reader = csv.reader(io.StringIO(text, newline=""))
        rows = [(reader.line_num, r) for r in reader]
    except (UnicodeDecodeError, csv.Error) as exc:
        log.warning("cannot read %s: %s", path, exc)
        return None
    if not rows:
        return None
    if len(rows) == 1 and not text.endswith(("\n", "\r")):
        log.warning("%s line 1: the header has no line end (the file is cut short); "
                    "read as empty", path)
        return None
    header = [h.strip() for h in rows[0][1]]
    bad: list[tuple[int, str]] = []
    body = []
    for i, (line, r) in enumerate(rows[1:], start=1):
        if not (r and any(c.strip() for c in r)):
            continue
        if len(r) != len(header):
            bad.append((line, f"{len(r)} cells, the header has {len(header)}"))
        elif i == len(rows) - 1 and not text.endswith(("\n", "\r")):
            bad.append((line, "no line end (the file is cut short)"))
        else:
            body.append(r)
    if bad:
        line, why = bad[0]
        more = f" (and {len(bad) - 1} more rows)" if len(bad) > 1 else ""
        log.warning("%s line %d: %s; left out%s", path, line, why, more)

    def num(c: str) -> float:
        try:
            return float(c)
        except ValueError:
            return math.nan

    data = np.array([[num(c) for c in r] for r in body], dtype=float)
    data = data.reshape(len(body), len(header))
    table = {h: data[:, i] for i, h in enumerate(header)}
    for c in columns:
        table.setdefault(c, np.full(len(body), np.nan))
    return table


def read_timeseries(run_dir: Path) -> dict[str, np.ndarray] | None:
    """``timeseries.csv`` (sorted by time)."""
    t = read_table(Path(run_dir) / "timeseries.csv", TIMESERIES_COLUMNS)
    if t is None:
        return None
    order = np.argsort(t["time"], kind="stable")
    return {k: v[order] for k, v in t.items()}


def read_triggers(run_dir: Path) -> dict[str, np.ndarray] | None:
    """``triggers.csv``: one row per particle that ever became mobile."""
    return read_table(Path(run_dir) / "triggers.csv", TRIGGER_COLUMNS)


@dataclass
class Snapshot:
    """One VTU snapshot: time, positions (N, 3) and point data arrays."""

    time: float
    path: Path
    points: np.ndarray
    data: dict[str, np.ndarray]

    def get(self, name: str) -> np.ndarray | None:
        """A point-data array, or ``None``."""
        return self.data.get(name)


def list_snapshots(run_dir: Path) -> list[tuple[float, Path]]:
    """(time, path) of every snapshot listed in ``particles.pvd``, sorted by time.

    Without a readable .pvd, the files ``snapshots/particles_*.vtu`` are listed with NaN times.
    A ``file=`` entry that leads outside the run directory (``../``, an absolute path, a link
    out) is skipped with a warning: the analysis reads only the run directory.
    """
    run_dir = Path(run_dir)
    root_dir = run_dir.resolve()
    pvd = run_dir / "particles.pvd"
    out: list[tuple[float, Path]] = []
    if pvd.is_file():
        try:
            root = ET.parse(pvd).getroot()
            for ds in root.iter("DataSet"):
                f = ds.get("file")
                if not f:
                    continue
                try:
                    t = float(ds.get("timestep", "nan"))
                except ValueError:
                    t = math.nan
                if not (run_dir / f).resolve().is_relative_to(root_dir):
                    log.warning("%s: skipped file=%r, outside the run directory", pvd, f)
                    continue
                out.append((t, run_dir / f))
        except ET.ParseError as exc:
            log.warning("cannot parse %s: %s", pvd, exc)
    if not out:
        out = [(math.nan, p) for p in sorted((run_dir / "snapshots").glob("particles_*.vtu"))]
    out = [(t, p) for t, p in out if p.is_file() and p.resolve().is_relative_to(root_dir)]
    out.sort(key=lambda tp: (math.inf if math.isnan(tp[0]) else tp[0], str(tp[1])))
    return out


def read_snapshot(time: float, path: Path) -> Snapshot:
    """Read one VTU snapshot with meshio."""
    import meshio

    mesh = meshio.read(path)
    data = {k: np.asarray(v) for k, v in mesh.point_data.items()}
    return Snapshot(float(time), Path(path), np.asarray(mesh.points, dtype=float), data)
