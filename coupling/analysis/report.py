"""The building blocks of ``rainslide analyze``: a run directory read back (:class:`RunData`),
a report :class:`Section` and number formatting.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coupling.analysis.physics import Windows, dem_constants, triggering_windows
from coupling.io import readers as aio
from coupling.io.rundir import RunDirError

log = logging.getLogger(__name__)


@dataclass
class Section:
    """One report section: title, paper figures, markdown lines, PNGs, numbers."""

    key: str
    title: str
    paper: str
    lines: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    numbers: dict[str, Any] = field(default_factory=dict)
    skipped: str | None = None

    def skip(self, why: str) -> Section:
        """Mark the section skipped (reason goes into the report)."""
        self.skipped = why
        log.info("analysis section %s skipped: %s", self.key, why)
        return self


@dataclass
class RunData:
    """Everything read from a run directory."""

    run_dir: Path
    summary: dict[str, Any]
    ts: dict[str, np.ndarray] | None
    trig: dict[str, np.ndarray] | None
    snapshot_list: list[tuple[float, Path]]
    n_particles: int
    const: dict[str, Any]
    windows: Windows
    #: the archives (columns.npz, terrain.npz) that exist but cannot be read: name -> reason
    unreadable: dict[str, str] = field(default_factory=dict)
    _cache: dict[int, aio.Snapshot] = field(default_factory=dict)

    @property
    def frame(self) -> str:
        """The particles' frame: "terrain" (map coordinates, x east, y north, z the elevation)
        for a run on a terrain (its scene has [terrain], or the folder a terrain.npz), else
        "slope" (the plane frame, x down slope, z normal to it)."""
        scene = self.summary.get("scene")
        on = (isinstance(scene, dict) and isinstance(scene.get("terrain"), dict)) \
            or (self.run_dir / "terrain.npz").is_file()
        return "terrain" if on else "slope"

    def snapshot(self, i: int) -> aio.Snapshot:
        """The i-th snapshot (read once)."""
        i = i % len(self.snapshot_list)
        if i not in self._cache:
            self._cache[i] = aio.read_snapshot(*self.snapshot_list[i])
        return self._cache[i]


def load_run(run_dir: str | Path) -> RunData:
    """Read every file of a run directory that the analysis uses."""

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunDirError(f"run_dir={str(run_dir)!r} is invalid: "
                          + ("it is not a directory" if run_dir.exists() else "no such directory"))
    summary = aio.read_summary(run_dir)
    ts = aio.read_timeseries(run_dir)
    trig = aio.read_triggers(run_dir)
    snaps = aio.list_snapshots(run_dir)
    n = summary.get("n_particles")
    if not isinstance(n, int) or n <= 0:
        n = 0
        if snaps:
            try:
                n = len(aio.read_snapshot(*snaps[0]).points)
            except Exception as exc:  # noqa: BLE001 - corrupt snapshot: report, go on
                log.warning("cannot read %s: %s", snaps[0][1], exc)
        if n == 0 and trig is not None:
            n = int(trig["trigger_time"].size)
    tt = trig["trigger_time"] if trig is not None else None
    w = triggering_windows(ts, tt, n)
    unreadable = {}
    for name in NPZ_FILES:
        why = _npz_problem(run_dir / name)
        if why is not None:
            unreadable[name] = why
            log.warning("cannot read %s: %s; the sections that need it are skipped",
                        run_dir / name, why)
    return RunData(run_dir, summary, ts, trig, snaps, int(n), dem_constants(summary), w,
                   unreadable)


def _npz_problem(path: Path) -> str | None:
    """Why the .npz archive ``path`` cannot be read (not a zip, cut short, a member's CRC
    wrong), or ``None`` if it is readable or absent. Reads it in chunks: no array is loaded."""
    import zipfile

    if not path.is_file():
        return None
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
        if bad is not None:
            return f"its member {bad!r} is corrupt (CRC mismatch)"
    except (OSError, EOFError, ValueError, zipfile.BadZipFile, zipfile.LargeZipFile) as exc:
        return f"{type(exc).__name__}: {exc}"
    return None


def _fmt(x: Any, spec: str = ".4g") -> str:
    if x is None:
        return "n/a"
    try:
        xf = float(x)
    except (TypeError, ValueError):
        return str(x)
    return "nan" if math.isnan(xf) else format(xf, spec)


NPZ_FILES = ("columns.npz", "terrain.npz")
