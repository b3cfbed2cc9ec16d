"""The water-balance section of ``rainslide analyze``: rain, infiltration, runoff, storage,
drainage and closure against time, and the storm with the landslide (figures).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from coupling.analysis import figures
from coupling.analysis.report import Section, _fmt
from coupling.run.balance import _CURVES

log = logging.getLogger(__name__)


def figure(t: np.ndarray, bal: dict[str, np.ndarray], title: str, path: Path) -> Path:
    """Left: the mean per column of each balance amount against time; right: the largest
    |closure| of any column against time (log scale)."""

    plt = figures.plt
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.6))
    for key, label in _CURVES:
        if key in bal and (key != "source" or np.any(bal[key] != 0)):
            a1.plot(t, bal[key].mean(axis=1), lw=1.4, label=label,
                    ls="--" if key == "infiltrated" else "-")
    a1.set_xlabel(figures.TIME_LABEL)
    a1.set_ylabel("volume per unit area (mean over columns)")
    a1.set_title(title)
    a1.legend(fontsize=8)
    worst = np.max(np.abs(bal["closure"]), axis=1)
    pos = worst > 0
    if np.any(pos):  # exact zeros (t = 0) have no place on the log axis
        a2.semilogy(t[pos], worst[pos], color="k", lw=1.2, marker=".", ms=3)
        lo, hi = float(np.min(worst[pos])), float(np.max(worst[pos]))
        a2.set_ylim(lo / 10, hi * 10)
    else:
        a2.text(0.5, 0.5, "closure exactly 0", ha="center", transform=a2.transAxes)
    a2.set_xlabel(figures.TIME_LABEL)
    a2.set_ylabel("largest |closure| of a column")
    a2.set_title("closure error")
    fig.tight_layout()
    return figures._save(fig, path)


def _intensity(scene: dict, t: np.ndarray) -> np.ndarray | None:
    """The rain intensity of the run's resolved [rain] at the times t (None if unknown)."""
    rain = scene.get("rain", {}) if isinstance(scene, dict) else {}
    periods = rain.get("periods")
    if periods is None and isinstance(rain.get("a"), (int, float)):
        dur = rain.get("duration")
        periods = [[0.0, rain["a"]]] + ([[dur, 0.0]] if isinstance(dur, (int, float)) else [])
    if not periods:
        return None
    starts = np.array([p[0] for p in periods], dtype=float)
    rates = np.array([p[1] for p in periods], dtype=float)
    return rates[np.clip(np.searchsorted(starts, t, side="right") - 1, 0, None)]


def storm_figure(t: np.ndarray, bal: dict[str, np.ndarray],
                 rain: tuple[np.ndarray, np.ndarray] | None, fs_t: np.ndarray | None,
                 ts: dict[str, np.ndarray] | None, n: int, path: Path) -> Path:
    """The storm and the landslide on one time axis: the rain intensity ``rain = (times,
    intensity)`` and the infiltration rate between frames (mean per column); stored water,
    runoff and drainage; the fraction of columns whose factor of safety has dropped below 1
    (``fs_t``: each column's first time) and the mobile fraction of the particles."""

    plt = figures.plt
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 8.4), sharex=True)
    if rain is not None:
        a1.plot(rain[0], rain[1], color="tab:blue", lw=1.2, label="rain intensity")
    rate = np.diff(bal["infiltrated"].mean(axis=1)) / np.diff(t)
    a1.stairs(rate, t, color="tab:orange", lw=1.4, label="infiltration rate (between frames)")
    a1.set_ylabel("per time unit")
    a1.legend(fontsize=8)
    a1.set_title("rain, infiltration, water balance, failure")
    for key, label in (("storage_change", "stored (change)"), ("runoff", "runoff"),
                       ("drained", "drained")):
        if key in bal:
            a2.plot(t, bal[key].mean(axis=1), label=label)
    a2.set_ylabel("per unit area (mean)")
    a2.legend(fontsize=8)
    if fs_t is not None:
        a3.plot(t, [float(np.mean(fs_t <= x)) for x in t], label="columns with FS < 1")
    if ts is not None and n > 0 and "n_mobile" in ts:
        a3.plot(ts["time"], ts["n_mobile"] / n, label="mobile particles")
    a3.set_ylim(-0.02, 1.02)
    a3.set_ylabel("fraction")
    a3.set_xlabel(figures.TIME_LABEL)
    if a3.lines:
        a3.legend(fontsize=8, loc="center right")
    fig.tight_layout()
    return figures._save(fig, path)


def section_water_balance(run, out: Path):
    """The water balance of the columns (hydro.balance): rain, infiltration, runoff, storage,
    drainage and closure against time, from columns.npz; totals from summary.json."""

    s = Section("water_balance", "Water balance of the columns",
                "issue 12 (not in the paper)")
    path = run.run_dir / "columns.npz"
    if not path.is_file():
        return s.skip("no columns.npz")
    with np.load(path) as f:
        names = [n[len("balance_"):] for n in f.files if n.startswith("balance_")]
        if "closure" not in names:
            return s.skip("columns.npz has no water balance (a backend without one, or a run "
                          "of an older version)")
        bal = {n: f[f"balance_{n}"] for n in names}
        t = f["t"]
        fs_t = f["t_fs_below_1"] if "t_fs_below_1" in f.files else None
    if t.size < 2:
        return s.skip("fewer than 2 column frames")
    wb = run.summary.get("water_balance") or {}
    var = wb.get("variables", "the backend's variables")
    surface = wb.get("surface", "n/a")
    s.figures.append(figure(t, bal, f"water balance ({surface} surface)",
                            out / "water_balance.png"))
    fine = np.linspace(float(t[0]), float(t[-1]), 2000)
    inten = _intensity(run.summary.get("scene", {}), fine)
    s.figures.append(storm_figure(t, bal, None if inten is None else (fine, inten), fs_t,
                                  run.ts, run.n_particles, out / "storm.png"))
    last = {k: float(v[-1].sum()) for k, v in bal.items()}
    worst = float(np.max(np.abs(bal["closure"])))
    scale = max((abs(last[k]) for k in ("offered", "infiltrated", "drained", "storage_change")
                 if k in last), default=0.0)
    s.lines.append(f"Balance in {var}, {surface} surface, {bal['closure'].shape[1]} columns, "
                   f"totals at t = {_fmt(float(t[-1]))}: rain offered {_fmt(last.get('offered'))}, "
                   f"infiltrated {_fmt(last.get('infiltrated'))}, runoff "
                   f"{_fmt(last.get('runoff'))}, drained {_fmt(last.get('drained'))}, stored "
                   f"{_fmt(last.get('storage_change'))}"
                   + (f", noise source {_fmt(last['source'])}" if last.get("source") else "")
                   + f"; largest |closure| of a column {_fmt(worst, '.2e')}"
                   + (f" ({_fmt(worst / scale * bal['closure'].shape[1], '.1e')} of the mean "
                      "column's largest term)" if scale > 0 else "") + ".")
    if surface == "value":
        s.lines.append("With the paper's value surface the rain is not a flux: offered = "
                       "infiltrated (the surface takes what its value draws), no runoff.")
    if "physical_departure" in last and math.isfinite(last["physical_departure"]):
        s.lines.append("The integral of theta dz in physical depth departs from the conserved "
                       f"integral of theta dz* by {_fmt(last['physical_departure'])} in total "
                       "(eq. 2's fractal measure, not an error; docs/model.md).")
    s.numbers.update({k: v for k, v in last.items()}, closure_abs_max=worst)
    return s
