"""The analysis of a sweep folder (``rainslide sweep``): Figs. 19-23 of the paper.

A sweep folder holds ``sweep.toml``, ``points.json`` and ``results.csv`` (one row per point, see
:mod:`coupling.sweep.spec`) and no ``summary.json`` of its own (that is a run folder). For every
numeric varied key ``x`` and every numeric result ``y`` (first triggering time, final mean
velocity along the slope ``final_mean_velocity_x`` and its magnitude ``final_mean_speed``,
triggered fraction, the ``collect`` columns), :func:`analyze_sweep` draws ``y`` against ``x``
(log-log when every value is positive), one curve per value of the other varied keys (one per
slope angle in Figs. 19-20; more than ``MAX_GROUPS`` combinations of a grid: every point in
one cloud, still one fit per combination in the table; other keys that vary with every point,
as in a random sweep: one curve through all), and fits each curve by least squares on log-log
axes, as the paper does: ``log10 y = log10 c + p log10 x``, ``y = c x^p``, with R^2 of that line
(:func:`coupling.analysis.fits.fit_power_law_xy`). The shaded band is the pointwise 95 % confidence
band
of the fitted line (of ``log10 y``, from the covariance of the regression's two coefficients,
Student t with n - 2 degrees of freedom); ``analysis.json`` also gives the 95 % prediction band
(where a new point would fall). Points whose status is not ``completed`` are listed as skipped
with their message. Everything goes into ``DIR/analysis``: the PNGs, ``report.md`` and
``analysis.json``.
"""

from __future__ import annotations

import json
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coupling.analysis import figures, fits
from coupling.analysis.fits import loglog_band
from coupling.io.output import _json_safe, atomic_write_bytes
from coupling.io.rundir import RunDirError
from coupling.sweep.spec import RESULT_COLUMNS, read_results

log = logging.getLogger(__name__)

__all__ = ["analyze_sweep", "is_sweep_dir", "Curve", "loglog_band"]

COMPLETED = "completed"
SPEED = "final_mean_speed"
QUANTITIES = ("first_trigger_time", "final_mean_velocity_x", SPEED, "triggered_fraction")
"""The results drawn for every sweep (then the ``collect`` columns)."""
LABELS = {
    "first_trigger_time": "first triggering time [model units]",
    "final_mean_velocity_x": "final mean velocity along the slope v_x [model units]",
    SPEED: "final mean speed |v| [model units]",
    "triggered_fraction": "triggered fraction of the particles",
}
NOT_DRAWN = ("point", "status", "message", "wall_time", "final_mean_velocity_y",
             "final_mean_velocity_z")
MAX_GROUPS = 8  # more combinations of the other varied keys: one ungrouped curve


def is_sweep_dir(path: str | Path) -> bool:
    """True for a sweep folder: ``results.csv`` and ``sweep.toml``, no ``summary.json``."""
    p = Path(path)
    return ((p / "results.csv").is_file() and (p / "sweep.toml").is_file()
            and not (p / "summary.json").exists())


def _num(s: str | None) -> float | None:
    """A cell as a float (``None`` for empty / non-numeric / boolean cells)."""
    if s is None or s == "" or s.lower() in ("true", "false"):
        return None
    try:
        return float(s)
    except ValueError:
        return None




@dataclass
class Curve:
    """The points of one group (one value of the other varied keys) and its fit."""

    label: str
    group: dict[str, Any]
    x: np.ndarray
    y: np.ndarray
    points: list[int]
    line: fits.LineFit | None = None
    note: str = ""
    band_x: np.ndarray = field(default_factory=lambda: np.empty(0))

    def summary(self, parameter: str, quantity: str) -> dict[str, Any]:
        """The fit as plain numbers (analysis.json)."""
        out: dict[str, Any] = {"parameter": parameter, "quantity": quantity,
                               "group": self.group, "n": int(self.x.size),
                               "points": self.points}
        if self.line is None:
            out["fitted"] = False
            out["note"] = self.note
            return out
        lo, hi = loglog_band(self.line, self.x)
        plo, phi = loglog_band(self.line, self.x, prediction=True)
        out.update(fitted=True, exponent=self.line.slope, exponent_err=self.line.slope_err,
                   prefactor=10.0 ** self.line.intercept, r2=self.line.r2,
                   band95={"x": self.x, "lower": lo, "upper": hi},
                   prediction95={"x": self.x, "lower": plo, "upper": phi})
        return out


def _fit(curve: Curve) -> None:
    if curve.x.size < 3:
        curve.note = f"{curve.x.size} points, a fit needs at least 3"
    elif np.any(curve.x <= 0) or np.any(curve.y <= 0):
        curve.note = "non-positive values: no power law y = c x^p through them"
    elif np.unique(curve.x).size < 2:
        curve.note = "a single x value"
    elif np.unique(curve.x).size < curve.x.size and np.unique(curve.x).size < 3:
        curve.note = "fewer than 3 distinct x values"
    else:
        try:
            curve.line = fits.fit_power_law_xy(curve.x, curve.y)
        except fits.FitError as err:
            curve.note = str(err)


def _safe_name(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "_", s).strip("_")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _read(sweep_dir: Path) -> tuple[list[str], list[str], list[dict[str, str]]]:
    """(varied keys, every column, rows) of a sweep folder."""
    path = sweep_dir / "results.csv"
    try:
        rows = read_results(path)
        with open(path, newline="") as f:
            header = f.readline().strip().split(",")
    except (OSError, UnicodeDecodeError) as err:
        raise RunDirError(f"run_dir={str(sweep_dir)!r} is invalid: {path} cannot be read "
                          f"({err})") from err
    if "point" not in header or "status" not in header:
        raise RunDirError(f"run_dir={str(sweep_dir)!r} is invalid: {path} is no sweep's "
                          "results.csv (no point / status columns)")
    varied: list[str] | None = None
    try:
        pts = json.loads((sweep_dir / "points.json").read_text())
        if isinstance(pts, dict) and isinstance(pts.get("varied"), list):
            varied = [k for k in pts["varied"] if k in header]
    except (OSError, ValueError):
        pass
    if varied is None:  # the columns between point and status
        varied = header[header.index("point") + 1:header.index("status")]
    return varied, header, rows


def _is_numeric(rows: list[dict[str, str]], key: str) -> bool:
    vals = [_num(r.get(key)) for r in rows]
    return bool(rows) and all(v is not None and math.isfinite(v) for v in vals)


def analyze_sweep(sweep_dir: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """Figures, ``report.md`` and ``analysis.json`` of a sweep folder; returns the paths.

    ``out_dir`` defaults to ``sweep_dir/analysis``. See the module docstring for what is drawn
    and fitted. Raises :class:`~coupling.io.rundir.RunDirError` for a folder that is no sweep.
    """

    sd = Path(sweep_dir)
    if not is_sweep_dir(sd):
        raise RunDirError(f"run_dir={str(sd)!r} is invalid: no sweep folder (results.csv and "
                          "sweep.toml, no summary.json)")
    out = Path(out_dir) if out_dir is not None else sd / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    varied, header, rows = _read(sd)
    done = [r for r in rows if r.get("status") == COMPLETED]
    skipped = [{"point": int(_num(r.get("point")) or 0), "status": r.get("status") or "pending",
                "message": r.get("message", ""), "values": {k: r.get(k) for k in varied}}
               for r in rows if r.get("status") != COMPLETED]
    for r in done:
        v = [_num(r.get(f"final_mean_velocity_{c}")) for c in "xyz"]
        r[SPEED] = "" if None in v else repr(math.sqrt(sum(c * c for c in v)))
    extra = [c for c in header if c not in RESULT_COLUMNS and c not in varied
             and c not in NOT_DRAWN]
    quantities = [q for q in (*QUANTITIES, *extra) if q not in varied]
    params = [k for k in varied if _is_numeric(done, k)]
    notes: list[str] = []
    for k in varied:
        if k not in params:
            notes.append(f"{k}: not numeric in every completed point, used only to group")

    paths: list[Path] = []
    fit_rows: list[dict[str, Any]] = []
    sections: list[tuple[str, list[str]]] = []
    for x_key in params:
        others = [k for k in varied if k != x_key]
        combos = sorted({tuple(r.get(k, "") for k in others) for r in done},
                        key=lambda c: [(_num(v) is None, _num(v) or 0.0, v) for v in c])
        grouped = bool(others) and len(combos) <= MAX_GROUPS and len(combos) * 2 <= len(done)
        # a grid of the other keys (3 points per combination or more): one fit per
        # combination even where too many to draw (a power law through points of different
        # curves would mix them); the other keys varying with every point (a random sweep):
        # one curve through all
        per_combo = grouped or (bool(others) and len(combos) * 3 <= len(done))
        lines: list[str] = []
        if per_combo and not grouped:
            lines.append(f"{len(combos)} combinations of {', '.join(others)} for "
                         f"{len(done)} points: the figures show every point, the table one "
                         "fit per combination.")
            lines.append("")
        elif others and not grouped:
            lines.append(f"Not grouped by {', '.join(others)}: {len(combos)} combinations of "
                         f"their values for {len(done)} points; one curve through all.")
            lines.append("")
        table = ["| quantity | curve | n | exponent p | c | R^2 |", "|---|---|---|---|---|---|"]
        not_drawn: list[str] = []
        for q in quantities:
            vals = [(_num(r.get(x_key)), _num(r.get(q)), r) for r in done]
            vals = [(x, y, r) for x, y, r in vals if y is not None and math.isfinite(y)]
            if not vals:
                not_drawn.append(f"- {q}: no finite values, not drawn.")
                continue
            ys = {y for _, y, _ in vals}
            if len(ys) == 1:
                not_drawn.append(f"- {q}: constant ({_fmt(ys.pop())}), not drawn.")
                continue
            curves: list[Curve] = []
            for c in (combos if per_combo else [None]):
                sel = [(x, y, r) for x, y, r in vals
                       if c is None or tuple(r.get(k, "") for k in others) == c]
                if not sel:
                    continue
                sel.sort(key=lambda t: t[0])
                group = ({k: (_num(v) if _num(v) is not None else v)
                          for k, v in zip(others, c, strict=True)} if c is not None else {})
                label = (", ".join(f"{k.split('.')[-1]} = {_fmt(v)}" for k, v in group.items())
                         or "all points")
                curve = Curve(label, group, np.array([t[0] for t in sel]),
                              np.array([t[1] for t in sel]),
                              [int(_num(t[2].get("point")) or 0) for t in sel])
                _fit(curve)
                curves.append(curve)
            name = f"{_safe_name(q)}_vs_{_safe_name(x_key)}.png"
            title = f"{q} vs {x_key}"
            drawn = curves
            if grouped:
                title += f" (one curve per {', '.join(k.split('.')[-1] for k in others)})"
            if per_combo and not grouped:
                sel = sorted(((x, y, r) for x, y, r in vals), key=lambda t: t[0])
                drawn = [Curve(f"all points ({len(curves)} curves, fits in report.md)", {},
                               np.array([t[0] for t in sel]), np.array([t[1] for t in sel]),
                               [int(_num(t[2].get("point")) or 0) for t in sel])]
            paths.append(figures.sweep_curves(drawn, out / name, x_key,
                                              LABELS.get(q, q), title))
            lines.append(f"![{Path(name).stem}]({name})")
            lines.append("")
            for cv in curves:
                s = cv.summary(x_key, q)
                fit_rows.append(s)
                if cv.line is None:
                    table.append(f"| {q} | {cv.label} | {cv.x.size} | not fitted: {cv.note} "
                                 "| | |")
                else:
                    table.append(f"| {q} | {cv.label} | {cv.x.size} | {s['exponent']:.4g} "
                                 f"± {s['exponent_err']:.2g} | {s['prefactor']:.4g} | "
                                 f"{s['r2']:.4f} |")
        if not_drawn:
            lines += [*not_drawn, ""]
        if len(table) > 2:
            lines += ["Least-squares power-law fits y = c x^p on log-log axes (exponent ± its "
                      "standard error; the shaded band: 95 % confidence band of the fit).", "",
                      *table]
        sections.append((x_key, lines))

    report = [f"# Sweep analysis: {sd}", "",
              f"{len(rows)} points, {len(done)} completed, {len(skipped)} skipped; varied: "
              f"{', '.join(varied) or 'nothing'}.", ""]
    report += [f"- {n}" for n in notes] + ([""] if notes else [])
    if not params:
        report += ["**Skipped:** no varied key is numeric in every completed point"
                   + (" (no completed points)" if not done else "") + ".", ""]
    for x_key, lines in sections:
        report += [f"## vs {x_key}", "", *lines, ""]
    report += ["## Skipped points", ""]
    if skipped:
        report += ["| point | values | status | message |", "|---|---|---|---|"]
        for s in skipped:
            vals = ", ".join(f"{k}={v}" for k, v in s["values"].items())
            msg = str(s["message"]).replace("|", "\\|").replace("\n", " ")
            report.append(f"| {s['point']} | {vals} | {s['status']} | {msg} |")
    else:
        report.append("None: every point completed.")
    rpath = out / "report.md"
    atomic_write_bytes(rpath, ("\n".join(report) + "\n").encode())
    doc = {"sweep": str(sd), "varied": varied, "parameters": params, "quantities": quantities,
           "points": len(rows), "completed": len(done), "skipped": skipped, "fits": fit_rows,
           "figures": [p.name for p in paths], "notes": notes}
    jpath = out / "analysis.json"
    atomic_write_bytes(jpath, (json.dumps(_json_safe(doc), indent=1) + "\n").encode())
    log.info("sweep analysis of %s: %d figures, %d fits, %d skipped points", sd, len(paths),
             sum(1 for f in fit_rows if f.get("fitted")), len(skipped))
    return [*paths, rpath, jpath]
