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


def _skipped_points(rows: list[dict[str, str]], varied: list[str]) -> list[dict[str, Any]]:
    """The points whose status is not ``completed``: point, status, message, varied values."""
    return [{"point": int(_num(r.get("point")) or 0), "status": r.get("status") or "pending",
             "message": r.get("message", ""), "values": {k: r.get(k) for k in varied}}
            for r in rows if r.get("status") != COMPLETED]


def _add_speed(done: list[dict[str, str]]) -> None:
    """Add ``final_mean_speed`` |v| = sqrt(v_x^2 + v_y^2 + v_z^2) to every completed row."""
    for r in done:
        v = [_num(r.get(f"final_mean_velocity_{c}")) for c in "xyz"]
        r[SPEED] = "" if None in v else repr(math.sqrt(sum(c * c for c in v)))


def _quantities(header: list[str], varied: list[str]) -> list[str]:
    """The results drawn: :data:`QUANTITIES`, then the ``collect`` columns, less the varied."""
    extra = [c for c in header if c not in RESULT_COLUMNS and c not in varied
             and c not in NOT_DRAWN]
    return [q for q in (*QUANTITIES, *extra) if q not in varied]


def _numeric_params(varied: list[str],
                    done: list[dict[str, str]]) -> tuple[list[str], list[str]]:
    """(the varied keys numeric in every completed point, a note for each other one)."""
    params = [k for k in varied if _is_numeric(done, k)]
    notes = [f"{k}: not numeric in every completed point, used only to group"
             for k in varied if k not in params]
    return params, notes


@dataclass
class _Grouping:
    """How the points are split into curves against one varied key ``x_key``."""

    others: list[str]
    combos: list[tuple[str, ...]]
    grouped: bool
    per_combo: bool

    def key(self, row: dict[str, str]) -> tuple[str, ...]:
        """The values of the other varied keys in ``row``."""
        return tuple(row.get(k, "") for k in self.others)


def _grouping(x_key: str, varied: list[str], done: list[dict[str, str]]) -> _Grouping:
    """One curve per combination of the other varied keys, drawn (at most ``MAX_GROUPS``) or
    only fitted, or one curve through all."""
    others = [k for k in varied if k != x_key]
    combos = sorted({tuple(r.get(k, "") for k in others) for r in done},
                    key=lambda c: [(_num(v) is None, _num(v) or 0.0, v) for v in c])
    grouped = bool(others) and len(combos) <= MAX_GROUPS and len(combos) * 2 <= len(done)
    # a grid of the other keys (3 points per combination or more): one fit per
    # combination even where too many to draw (a power law through points of different
    # curves would mix them); the other keys varying with every point (a random sweep):
    # one curve through all
    per_combo = grouped or (bool(others) and len(combos) * 3 <= len(done))
    return _Grouping(others, combos, grouped, per_combo)


def _grouping_note(g: _Grouping, n_done: int) -> list[str]:
    """The report's lines on curves not drawn one by one (none when they are)."""
    if g.per_combo and not g.grouped:
        return [f"{len(g.combos)} combinations of {', '.join(g.others)} for "
                f"{n_done} points: the figures show every point, the table one "
                "fit per combination.", ""]
    if g.others and not g.grouped:
        return [f"Not grouped by {', '.join(g.others)}: {len(g.combos)} combinations of "
                f"their values for {n_done} points; one curve through all.", ""]
    return []


_Point = tuple[float | None, float, dict[str, str]]


def _points(done: list[dict[str, str]], x_key: str, q: str) -> list[_Point]:
    """(x, y, row) of the completed points with a finite ``q``."""
    vals = [(_num(r.get(x_key)), _num(r.get(q)), r) for r in done]
    return [(x, y, r) for x, y, r in vals if y is not None and math.isfinite(y)]


def _not_drawn(q: str, vals: list[_Point]) -> str | None:
    """Why ``q`` is not drawn (no finite values, a constant), or ``None``."""
    if not vals:
        return f"- {q}: no finite values, not drawn."
    ys = {y for _, y, _ in vals}
    if len(ys) == 1:
        return f"- {q}: constant ({_fmt(ys.pop())}), not drawn."
    return None


def _curve(label: str, group: dict[str, Any], sel: list[_Point]) -> Curve:
    """A curve through the points ``sel``, sorted by x."""
    sel = sorted(sel, key=lambda t: t[0])
    return Curve(label, group, np.array([t[0] for t in sel]), np.array([t[1] for t in sel]),
                 [int(_num(t[2].get("point")) or 0) for t in sel])


def _fitted_curves(vals: list[_Point], g: _Grouping) -> list[Curve]:
    """One fitted curve per combination of the other keys (or one through all)."""
    curves: list[Curve] = []
    for c in (g.combos if g.per_combo else [None]):
        sel = [(x, y, r) for x, y, r in vals if c is None or g.key(r) == c]
        if not sel:
            continue
        group = ({k: (_num(v) if _num(v) is not None else v)
                  for k, v in zip(g.others, c, strict=True)} if c is not None else {})
        label = (", ".join(f"{k.split('.')[-1]} = {_fmt(v)}" for k, v in group.items())
                 or "all points")
        curve = _curve(label, group, sel)
        _fit(curve)
        curves.append(curve)
    return curves


def _figure(q: str, x_key: str, vals: list[_Point], curves: list[Curve], g: _Grouping,
            out: Path) -> Path:
    """Draw ``q`` against ``x_key``: the curves, or every point where too many to draw."""
    name = f"{_safe_name(q)}_vs_{_safe_name(x_key)}.png"
    title = f"{q} vs {x_key}"
    drawn = curves
    if g.grouped:
        title += f" (one curve per {', '.join(k.split('.')[-1] for k in g.others)})"
    if g.per_combo and not g.grouped:
        drawn = [_curve(f"all points ({len(curves)} curves, fits in report.md)", {}, vals)]
    return figures.sweep_curves(drawn, out / name, x_key, LABELS.get(q, q), title)


def _fit_row(q: str, cv: Curve, s: dict[str, Any]) -> str:
    """The report's table row of one curve's fit (its summary ``s``)."""
    if cv.line is None:
        return f"| {q} | {cv.label} | {cv.x.size} | not fitted: {cv.note} | | |"
    return (f"| {q} | {cv.label} | {cv.x.size} | {s['exponent']:.4g} "
            f"± {s['exponent_err']:.2g} | {s['prefactor']:.4g} | {s['r2']:.4f} |")


@dataclass
class _Section:
    """What the analysis against one varied key gives: report lines, figures, fits."""

    lines: list[str] = field(default_factory=list)
    paths: list[Path] = field(default_factory=list)
    fits: list[dict[str, Any]] = field(default_factory=list)


def _section(x_key: str, varied: list[str], quantities: list[str],
             done: list[dict[str, str]], out: Path) -> _Section:
    """Every quantity against ``x_key``: figures, fits, the report's section."""
    g = _grouping(x_key, varied, done)
    sec = _Section(lines=_grouping_note(g, len(done)))
    table = ["| quantity | curve | n | exponent p | c | R^2 |", "|---|---|---|---|---|---|"]
    not_drawn: list[str] = []
    for q in quantities:
        vals = _points(done, x_key, q)
        why = _not_drawn(q, vals)
        if why is not None:
            not_drawn.append(why)
            continue
        curves = _fitted_curves(vals, g)
        path = _figure(q, x_key, vals, curves, g, out)
        sec.paths.append(path)
        sec.lines += [f"![{path.stem}]({path.name})", ""]
        for cv in curves:
            s = cv.summary(x_key, q)
            sec.fits.append(s)
            table.append(_fit_row(q, cv, s))
    if not_drawn:
        sec.lines += [*not_drawn, ""]
    if len(table) > 2:
        sec.lines += ["Least-squares power-law fits y = c x^p on log-log axes (exponent ± its "
                      "standard error; the shaded band: 95 % confidence band of the fit).", "",
                      *table]
    return sec


def _skipped_table(skipped: list[dict[str, Any]]) -> list[str]:
    """The report's table of the skipped points (or a line saying every point completed)."""
    if not skipped:
        return ["None: every point completed."]
    lines = ["| point | values | status | message |", "|---|---|---|---|"]
    for s in skipped:
        vals = ", ".join(f"{k}={v}" for k, v in s["values"].items())
        msg = str(s["message"]).replace("|", "\\|").replace("\n", " ")
        lines.append(f"| {s['point']} | {vals} | {s['status']} | {msg} |")
    return lines


def _report(sd: Path, rows: list[dict[str, str]], done: list[dict[str, str]],
            skipped: list[dict[str, Any]], varied: list[str], params: list[str],
            notes: list[str], sections: list[tuple[str, _Section]]) -> list[str]:
    """The lines of ``report.md``."""
    report = [f"# Sweep analysis: {sd}", "",
              f"{len(rows)} points, {len(done)} completed, {len(skipped)} skipped; varied: "
              f"{', '.join(varied) or 'nothing'}.", ""]
    report += [f"- {n}" for n in notes] + ([""] if notes else [])
    if not params:
        report += ["**Skipped:** no varied key is numeric in every completed point"
                   + (" (no completed points)" if not done else "") + ".", ""]
    for x_key, sec in sections:
        report += [f"## vs {x_key}", "", *sec.lines, ""]
    return [*report, "## Skipped points", "", *_skipped_table(skipped)]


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
    skipped = _skipped_points(rows, varied)
    _add_speed(done)
    quantities = _quantities(header, varied)
    params, notes = _numeric_params(varied, done)
    sections = [(x_key, _section(x_key, varied, quantities, done, out)) for x_key in params]
    paths = [p for _, sec in sections for p in sec.paths]
    fit_rows = [f for _, sec in sections for f in sec.fits]

    rpath = out / "report.md"
    report = _report(sd, rows, done, skipped, varied, params, notes, sections)
    atomic_write_bytes(rpath, ("\n".join(report) + "\n").encode())
    doc = {"sweep": str(sd), "varied": varied, "parameters": params, "quantities": quantities,
           "points": len(rows), "completed": len(done), "skipped": skipped, "fits": fit_rows,
           "figures": [p.name for p in paths], "notes": notes}
    jpath = out / "analysis.json"
    atomic_write_bytes(jpath, (json.dumps(_json_safe(doc), indent=1) + "\n").encode())
    log.info("sweep analysis of %s: %d figures, %d fits, %d skipped points", sd, len(paths),
             sum(1 for f in fit_rows if f.get("fitted")), len(skipped))
    return [*paths, rpath, jpath]
