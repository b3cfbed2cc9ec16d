"""Statistics and figures of a coupled run (Section 3 of the paper, Figs. 7-18).

:func:`analyze` reads a run directory (``summary.json``, ``timeseries.csv``, ``triggers.csv``,
``particles.pvd`` + VTU snapshots) and writes PNG figures, ``report.md`` (one section per figure:
what is shown, the numbers, both kinds of fit, an interpretation) and ``analysis.json`` (the
numbers). Each section is computed independently; a section whose data are missing or too few is
skipped with a note in the report, never an exception.

Definitions (see docs/model.md, "Analysis of a run" for the reasons):

* first trigger ``t_first``: earliest ``trigger_time`` in triggers.csv;
* early window (initial phase of triggering): ``t_first < t <= t_10``, ``t_10`` the first time
  10 % of the particles are mobile (at least the first 100 increments after ``t_first``);
* kinetic-energy increments, two readings: successive time-series rows, and successive
  trigger events (:func:`trigger_event_energies`);
* end of triggering ``t_end``: the earlier of the last trigger and the first time 95 % are mobile;
* failure instant ``t0`` of eq. 19: the first time 50 % are mobile, else ``t_first``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coupling.analysis import figures, fits
from coupling.analysis.balance import section_water_balance
from coupling.analysis.physics import (
    LARGE_RADIUS,
    MIN_EARLY_INCREMENTS,
    N_LAYERS,
    Windows,
    _exchange_interval,
    applied_coefficients,
    count_large_by_layer,
    effective_terminal_velocity,
    effective_velocity,
    integrate_eq18,
    segregation_test,
    trigger_event_energies,
    trigger_intervals,
)
from coupling.analysis.report import RunData, Section, _fmt, load_run
from coupling.io.grids import Grid
from coupling.io.output import atomic_write_bytes
from coupling.io.rundir import RunDirLock
from coupling.run.exchange import column_index
from coupling.terrain import runout
from coupling.terrain.outputs import mean_fall_line, read_terrain

log = logging.getLogger(__name__)

N_BOOT = 200

# Table 1 / Table 2 values used when summary.json lacks them (the report says so)


# ----------------------------------------------------------------------------- physics / windows






















# ----------------------------------------------------------------------------- constants






# ----------------------------------------------------------------------------- report sections












def _ml_lines(ml: fits.PowerLawML | None, err: str | None, unit: str = "") -> list[str]:
    if ml is None:
        return [f"- maximum likelihood: not fitted ({err})"]
    if math.isnan(ml.p_value):
        pv = "not computed"
    else:
        pv = f"{_fmt(ml.p_value, '.3f')} ({ml.n_boot} synthetic sets, xmin fixed)"
    verdict = (
        "a power law is not rejected (p >= 0.1)"
        if ml.p_value >= 0.1
        else "a power law is rejected (p < 0.1)"
        if not math.isnan(ml.p_value)
        else "no bootstrap verdict"
    )
    return [
        f"- maximum likelihood (powerlaw, Clauset et al.): alpha = {_fmt(ml.alpha, '.3f')} "
        f"+- {_fmt(ml.alpha_err, '.3f')}, xmin = {_fmt(ml.xmin)}{unit}, tail n = {ml.n_tail} "
        f"of {ml.n}",
        f"- KS distance D = {_fmt(ml.ks, '.4f')}; bootstrap goodness-of-fit p = {pv}: {verdict}",
        f"- log-likelihood ratio vs exponential R = {_fmt(ml.lr_exponential, '.3f')} "
        f"(p = {_fmt(ml.p_exponential, '.3g')}); vs lognormal R = {_fmt(ml.lr_lognormal, '.3f')} "
        f"(p = {_fmt(ml.p_lognormal, '.3g')}) — R > 0 favours the power law, p < 0.1 makes "
        "the sign significant",
    ]


def _lsq_lines(lsq: fits.PowerLawLSQ | None, ccdf: fits.PowerLawLSQ | None, err: str | None):
    if lsq is None and ccdf is None:
        return [f"- least squares: not fitted ({err})"]
    out = []
    if lsq is not None:
        out.append(
            f"- least squares on the log-binned histogram (the paper's method): alpha = "
            f"{_fmt(lsq.alpha, '.3f')} +- {_fmt(lsq.alpha_err, '.3f')}, R^2 = {_fmt(lsq.r2, '.4f')}"
        )
    if ccdf is not None:
        out.append(
            f"- least squares on the CCDF: alpha = {_fmt(ccdf.alpha, '.3f')} +- "
            f"{_fmt(ccdf.alpha_err, '.3f')}, R^2 = {_fmt(ccdf.r2, '.4f')}"
        )
    return out


def _interpret_pl(ml: fits.PowerLawML | None, lsq: fits.PowerLawLSQ | None, unit: str = "") -> str:
    if ml is None and lsq is None:
        return "no fit possible."
    if ml is None:
        return (
            f"only the least-squares line is available (R^2 = {_fmt(lsq.r2, '.3f')}); "
            "R^2 alone does not establish a power law."
        )
    sig = 0.1
    exp_better = ml.lr_exponential < 0 and ml.p_exponential < sig
    logn_better = ml.lr_lognormal < 0 and ml.p_lognormal < sig
    pl_better_exp = ml.lr_exponential > 0 and ml.p_exponential < sig
    logn_open = not (ml.lr_lognormal > 0 and ml.p_lognormal < sig)
    gof_ok = math.isnan(ml.p_value) or ml.p_value >= sig
    tail = f"alpha ~ {ml.alpha:.2f} above xmin = {ml.xmin:.3g}{unit}"
    if ml.alpha >= 0.95 * fits.ALPHA_MAX:
        return (
            f"the ML exponent runs to the edge of its range ({ml.alpha:.1f}): the tail above "
            f"xmin = {ml.xmin:.3g}{unit} is cut off, not a power law."
        )
    if exp_better:
        return (
            "an exponential describes the tail significantly better: no evidence for a power law."
        )
    if logn_better:
        return f"a lognormal describes the tail significantly better than a power law ({tail})."
    if not gof_ok:
        return (
            f"the power law ({tail}) is rejected by the KS bootstrap: the straight log-log line "
            "is only approximate."
        )
    if pl_better_exp:
        extra = " (a lognormal cannot be excluded)" if logn_open else ""
        return (
            f"consistent with a power-law tail ({tail}), significantly better than an "
            f"exponential{extra}."
        )
    return (
        f"a power law ({tail}) is not rejected, but the data cannot distinguish it from an "
        "exponential/lognormal tail."
    )


def _fit_distribution(x: np.ndarray, discrete_unit: float | None = None):
    """LSQ (pdf, ccdf) + ML fits of one positive sample; errors become messages."""
    lsq = ccdf = ml = None
    err_lsq = err_ml = None
    try:
        lsq = fits.fit_power_law_lsq(x)
    except ValueError as exc:
        err_lsq = str(exc)
    try:
        ccdf = fits.fit_power_law_ccdf(x)
    except ValueError as exc:
        err_lsq = err_lsq or str(exc)
    try:
        if discrete_unit:
            ml = fits.fit_power_law_ml(np.round(x / discrete_unit), discrete=True, n_boot=N_BOOT)
        else:
            ml = fits.fit_power_law_ml(x, n_boot=N_BOOT)
    except ValueError as exc:
        err_ml = str(exc)
    return lsq, ccdf, ml, err_lsq, err_ml


# --- Figs. 7, 13 -------------------------------------------------------------------------------
def _pick_snapshots(run: RunData, k: int) -> list[int]:
    """Up to ``k`` snapshot indices: first, last, the one nearest the failure instant (if it lies
    inside the triggering phase, so the figure shows particles at rest and mobile together), then
    evenly spaced ones."""
    n = len(run.snapshot_list)
    if n <= k:
        return list(range(n))
    chosen = {0, n - 1}
    times = np.array([t for t, _ in run.snapshot_list], dtype=float)
    w = run.windows
    if w.t_failure is not None and np.isfinite(times).all():
        during = np.nonzero(times > (w.t_first or 0.0))[0]
        if during.size:
            chosen.add(int(during[np.argmin(np.abs(times[during] - w.t_failure))]))
    for i in np.linspace(0, n - 1, k).round().astype(int):
        if len(chosen) >= k:
            break
        chosen.add(int(i))
    j = 1
    while len(chosen) < k and j < n:
        chosen.add(j)
        j += 1
    return sorted(chosen)


def section_configurations(run: RunData, out: Path) -> Section:
    """Configurations at rest / mobile at several times (Figs. 7, 13); final one in real frame."""

    s = Section("configurations", "Configurations at rest (red) / mobile (green)", "Figs. 7, 13")
    n = len(run.snapshot_list)
    if n == 0:
        return s.skip("no snapshots (particles.pvd / snapshots/*.vtu missing)")
    idx = _pick_snapshots(run, 4)
    snaps = []
    for i in idx:
        sn = run.snapshot(i)
        mob = sn.get("mobile")
        mob = np.zeros(len(sn.points), bool) if mob is None else np.asarray(mob).ravel() > 0
        snaps.append((sn.time, sn.points, mob))
    frame = run.frame
    s.figures.append(figures.configurations(snaps, out / "configurations.png", frame=frame))
    t, p, mob = snaps[-1]
    when = ", ".join(f"t = {_fmt(tt)} ({int(m.sum())} of {m.size} mobile)" for tt, _, m in snaps)
    if frame == "slope":
        s.figures.append(
            figures.world_frame(p, mob, run.const["phi"], out / "final_configuration.png", t)
        )
        s.lines.append(
            "Side view (x along the slope, z normal to it) and top view (x, y) of the snapshots "
            f"at {when}; the final configuration is also drawn in the real frame (slope rotated "
            f"by phi = {math.degrees(run.const['phi']):.1f} deg)."
        )
    else:
        s.lines.append(f"Side view (x east, z the elevation) and map view (x east, y north) of "
                       f"the snapshots at {when}.")
        terrain = None if "terrain.npz" in run.unreadable else read_terrain(run.run_dir)
        if terrain is not None:
            e, phi = mean_fall_line(terrain)
            s.figures.append(figures.world_frame(p, mob, phi, out / "final_configuration.png",
                                                 t, fall_line=e))
            s.lines[-1] = s.lines[-1][:-1] + (
                "; the final configuration is also drawn along the terrain's mean fall line "
                f"(mean slope {math.degrees(phi):.1f} deg).")
    s.numbers["snapshots"] = [
        {"time": tt, "n_mobile": int(m.sum()), "n": int(m.size)} for tt, _, m in snaps
    ]
    return s


# --- Figs. 8, 15 -------------------------------------------------------------------------------
def section_trigger_intervals(run: RunData, out: Path) -> Section:
    """Distribution of the intervals between successive trigger events (Figs. 8, 15)."""

    s = Section("trigger_intervals", "Intervals between successive trigger events", "Figs. 8, 15")
    if run.trig is None:
        return s.skip("triggers.csv missing")
    tt = run.trig["trigger_time"]
    ntrig = int(np.sum(np.isfinite(tt) & (tt >= 0)))
    d = trigger_intervals(tt)
    s.numbers.update(n_triggered=ntrig, n_intervals=int(d.size))
    if d.size < fits.MIN_SAMPLES:
        return s.skip(
            f"{ntrig} triggered particles give {d.size} positive intervals; need at least "
            f"{fits.MIN_SAMPLES} to fit a distribution"
        )
    unit = fits.lattice_unit(d, run.const.get("dt"))
    if unit:  # snap float noise (0.001 vs 0.0010000000000001) onto the lattice
        d = np.round(d / unit) * unit
    lsq, ccdf, ml, e1, e2 = _fit_distribution(d, unit)
    scale = unit or 1.0
    s.figures.append(
        figures.power_law_distribution(
            d,
            lsq,
            ml,
            out / "trigger_intervals.png",
            "interval between triggers [model units]",
            "intervals between successive triggers",
            ml_scale=scale,
        )
    )
    s.lines.append(
        f"{ntrig} particles triggered; the sorted trigger times give {d.size} positive intervals "
        f"(simultaneous triggers are one event), from {_fmt(d.min())} to {_fmt(d.max())}."
    )
    if unit:
        s.lines.append(
            f"The intervals are multiples of {_fmt(unit)} (the recording step), so the ML fit "
            "treats them as discrete (units of that step; xmin below in those units)."
        )
        k = np.round(d / unit).astype(np.int64)
        vals, cnt = np.unique(k, return_counts=True)
        top = int(np.argmax(cnt))
        share = cnt[top] / k.size
        s.numbers.update(mode_steps=int(vals[top]), mode_share=float(share))
        # a decreasing distribution has its mode at the smallest value; a spike elsewhere is not
        if share > 0.2 and top > 0:
            ex = _exchange_interval(run.summary)
            why = (
                f"; the coupling exchange interval is {ex} steps: water-driven triggers can only "
                "happen when theta is updated, so the intervals pile up at that value"
                if ex is not None and int(vals[top]) % ex == 0
                else ""
            )
            s.lines.append(
                f"**Note:** {100 * share:.0f} % of the intervals are exactly {int(vals[top])} "
                f"steps{why}. Such a spike is no power law; it distorts every fit below."
            )
    s.lines += _lsq_lines(lsq, ccdf, e1) + _ml_lines(ml, e2, " steps" if unit else "")
    s.lines.append(f"- interpretation: {_interpret_pl(ml, lsq, ' steps' if unit else '')}")
    s.numbers.update(
        lsq=lsq and lsq.summary(),
        ccdf=ccdf and ccdf.summary(),
        ml=ml and ml.summary(),
        lattice_unit=unit,
    )
    return s


# --- Figs. 9, 16 and 10, 17 --------------------------------------------------------------------
def _increments(run: RunData) -> tuple[np.ndarray, np.ndarray] | None:
    if run.ts is None or run.ts["time"].size < 3:
        return None
    t, e = run.ts["time"], run.ts["mean_ke"]
    ok = np.isfinite(t) & np.isfinite(e)
    t, e = t[ok], e[ok]
    if t.size < 3:
        return None
    return t[1:], np.diff(e)


def section_kinetic_energy(run: RunData, out: Path) -> Section:
    """Mean kinetic energy and its increments vs time (Figs. 9, 16)."""

    s = Section("kinetic_energy", "Mean kinetic energy and its increments", "Figs. 9, 16")
    inc = _increments(run)
    if inc is None:
        return s.skip("timeseries.csv missing or shorter than 3 rows")
    t, e = run.ts["time"], run.ts["mean_ke"]
    w = run.windows
    marks = {"first trigger": w.t_first, "10 % mobile": w.t_10, "end of triggering": w.t_end}
    s.figures.append(
        figures.kinetic_energy(t, e, inc[0], inc[1], out / "kinetic_energy.png", marks)
    )
    i_max = int(np.nanargmax(e))
    s.lines.append(
        f"{t.size} rows from t = {_fmt(t[0])} to {_fmt(t[-1])}; the mean kinetic energy peaks at "
        f"{_fmt(e[i_max])} at t = {_fmt(t[i_max])} and ends at {_fmt(e[-1])}. Increments are "
        "differences of successive rows (blue, rescaled for display as in the paper)."
    )
    s.lines.append(
        f"- first trigger t = {_fmt(w.t_first)}, 10 % mobile at t = {_fmt(w.t_10)}, end of "
        f"triggering t = {_fmt(w.t_end)} (last trigger {_fmt(w.t_last)}, 95 % mobile "
        f"{_fmt(w.t_95)})"
    )
    s.numbers.update(peak_ke=float(e[i_max]), t_peak=float(t[i_max]), final_ke=float(e[-1]))
    return s


def _gauss_interpretation(gauss: fits.GaussianFit | None) -> str:
    if gauss is None:
        return "no Gaussian fit"
    if gauss.r2 > 0.9 and not gauss.normal_p < 0.05:
        return f"early increments are compatible with a Gaussian (R^2 = {gauss.r2:.3f})"
    if gauss.r2 > 0.9:
        return (
            f"the Gaussian curve fits the early histogram (R^2 = {gauss.r2:.3f}) but the "
            "normality test rejects a Gaussian"
        )
    if gauss.normal_p >= 0.05:
        return (
            f"the histogram of {gauss.n} early increments is not bell-shaped (R^2 = "
            f"{gauss.r2:.3f}), though the normality test cannot reject a Gaussian "
            f"(p = {gauss.normal_p:.2g}): too few data to tell"
        )
    return f"early increments are not Gaussian (R^2 = {gauss.r2:.3f})"


def _increment_fits(
    ti: np.ndarray, de: np.ndarray, w: Windows, what: str, png: Path
) -> tuple[list[str], dict[str, Any], Path]:
    """Gaussian on the early window, power laws on |dE| up to the end of triggering, for one
    reading of the increments (``ti``: the time each increment ends at)."""

    after = ti > w.t_first
    t_early = w.t_10 if w.t_10 is not None else w.t_end
    early_mask = after & (ti <= (t_early if t_early is not None else -np.inf))
    rule = f"first trigger < t <= 10 % mobile (t = {_fmt(w.t_10)})"
    if early_mask.sum() < MIN_EARLY_INCREMENTS:
        idx = np.nonzero(after)[0][:MIN_EARLY_INCREMENTS]
        early_mask = np.zeros_like(after)
        early_mask[idx] = True
        t_last = _fmt(ti[idx[-1]]) if idx.size else "n/a"
        rule = (
            f"the first {idx.size} increments after the first trigger, to t = {t_last} (the "
            f"10 % window holds fewer than {MIN_EARLY_INCREMENTS})"
        )
    t_end = w.t_end if w.t_end is not None else ti[-1]
    if t_end <= w.t_first:  # everything triggered at once: use the whole run
        t_end = ti[-1]
    late_mask = after & (ti <= t_end)
    early = de[early_mask]
    late = np.abs(de[late_mask])
    gauss = g_err = None
    try:
        gauss = fits.fit_gaussian(early)
    except ValueError as exc:
        g_err = str(exc)
    lsq, ccdf, ml, e1, e2 = _fit_distribution(late)
    late_label = f"first trigger < t <= {_fmt(t_end)}"
    fig = figures.increments_transition(
        early if gauss else None, gauss, late, lsq, ml, png, f"early window, {what}", late_label
    )
    lines = [f"Early window (initial phase of triggering): {rule}; {early.size} increments."]
    if gauss is not None:
        lines.append(
            f"- Gaussian least squares on the histogram: mu = {_fmt(gauss.mu)}, sigma = "
            f"{_fmt(gauss.sigma)}, R^2 = {_fmt(gauss.r2, '.4f')} (sample mean {_fmt(gauss.mu_ml)}, "
            f"sd {_fmt(gauss.sigma_ml)}); D'Agostino-Pearson normality test p = "
            f"{_fmt(gauss.normal_p, '.3g')} (p < 0.05 rejects a Gaussian)"
        )
    else:
        lines.append(f"- Gaussian fit skipped: {g_err}")
    npos = int(np.sum(de[late_mask] > 0))
    lines.append(
        f"Up to the end of triggering ({late_label}): {int(late_mask.sum())} increments, "
        f"{npos} positive; the power law is fitted to the nonzero magnitudes |dE|."
    )
    lines += _lsq_lines(lsq, ccdf, e1) + _ml_lines(ml, e2)
    lines.append(
        f"- interpretation: {_gauss_interpretation(gauss)}; later magnitudes: "
        f"{_interpret_pl(ml, lsq)}"
    )
    numbers = dict(
        early_rule=rule,
        n_early=int(early.size),
        n_late=int(late_mask.sum()),
        t_end=t_end,
        gauss=gauss and gauss.summary(),
        lsq=lsq and lsq.summary(),
        ccdf=ccdf and ccdf.summary(),
        ml=ml and ml.summary(),
    )
    return lines, numbers, fig


def section_increments(run: RunData, out: Path) -> Section:
    """Gaussian -> power law of the kinetic-energy increments (Figs. 10, 17), two readings:
    differences of successive time-series rows, and differences between consecutive trigger
    events (:func:`trigger_event_energies`, the paper's "in correspondence of the time of
    subsequent particle triggering")."""
    s = Section("ke_increments", "Kinetic-energy increments: Gaussian -> power law", "Figs. 10, 17")
    inc = _increments(run)
    w = run.windows
    if inc is None:
        return s.skip("timeseries.csv missing or shorter than 3 rows")
    if w.t_first is None:
        return s.skip("no particle ever triggered: no triggering phase to analyse")
    every = np.diff(run.ts["step"])
    every = int(np.median(every)) if every.size and np.all(np.isfinite(every)) else None
    s.lines.append(
        f"**Reading 1, fixed rows:** increments are differences of successive time-series rows "
        f"(every {every if every else 'n/a'} steps)."
    )
    lines, numbers, fig = _increment_fits(inc[0], inc[1], w, "fixed rows",
                                          out / "ke_increments.png")
    s.lines += lines
    s.figures.append(fig)
    s.numbers.update(numbers)
    if run.trig is None:
        s.lines.append("**Reading 2, trigger events:** skipped, triggers.csv missing.")
        return s
    t, e = run.ts["time"], run.ts["mean_ke"]
    ok = np.isfinite(t) & np.isfinite(e)
    dt = run.const.get("dt") or 0.0
    te, ee, n_ev = trigger_event_energies(t[ok], e[ok], run.trig["trigger_time"],
                                          tol=0.5 * dt if dt else 1e-9)
    res = (
        "one row per step: every event sampled at its own step"
        if every == 1
        else f"rows every {every} steps: events between two rows share one sample; "
        "`--set output.timeseries_every=1` samples every event"
    )
    s.lines.append(
        f"**Reading 2, trigger events (the paper's):** the mean kinetic energy at successive "
        f"trigger events, {n_ev} distinct trigger times on {te.size} rows ({res}); increments "
        "are the differences between consecutive events."
    )
    s.numbers["events"] = {"n_events": n_ev, "n_rows": int(te.size), "every": every}
    if te.size < 3:
        s.lines.append(f"- skipped: {te.size} event rows, need at least 3")
        return s
    lines, numbers, fig = _increment_fits(te[1:], np.diff(ee), w, "trigger events",
                                          out / "ke_increments_events.png")
    s.lines += lines
    s.figures.append(fig)
    s.numbers["events"].update(numbers)
    return s


# --- Figs. 11, 18 ------------------------------------------------------------------------------
def _mean_mass(run: RunData) -> tuple[float | None, str]:
    if run.trig is not None:
        m = run.trig["mass"]
        m = m[np.isfinite(m) & (m > 0)]
        if m.size:
            return float(m.mean()), f"mean dry mass of the {m.size} triggered particles"
    if run.snapshot_list:
        m = run.snapshot(-1).get("mass")
        if m is not None and np.size(m):
            return float(np.mean(m)), "mean dry mass of all particles (last snapshot)"
    return None, "no masses in triggers.csv or snapshots"


def _col(ts: dict[str, np.ndarray], name: str) -> np.ndarray | None:
    """A time-series column, ``None`` when the run did not record it (older runs)."""
    v = ts.get(name)
    if v is None or not np.any(np.isfinite(v)):
        return None
    return np.asarray(v, dtype=float)


def _rms(sim: np.ndarray, model: np.ndarray) -> float:
    ok = np.isfinite(sim) & np.isfinite(model)
    return float(np.sqrt(np.mean((sim[ok] - model[ok]) ** 2))) if ok.any() else float("nan")


def _along_fall_line(run: RunData) -> tuple[np.ndarray, dict[str, Any], np.ndarray | None]:
    """(mean velocity along the slope, the constants, the fall line ``e`` or ``None``).

    On a terrain the slope is the terrain's mean fall line e: v = e . <v>, and phi its angle.
    """
    vx, c = run.ts["mean_vx"], run.const
    terrain = read_terrain(run.run_dir)
    if terrain is None:
        return vx, c, None
    e, phi = mean_fall_line(terrain)
    vx = e[0] * vx + e[1] * run.ts["mean_vy"] + e[2] * run.ts["mean_vz"]
    return vx, dict(c, phi=phi), e


@dataclass
class _Eq19:
    """Eq. 19 as printed from the failure instant t0 = t[i0]: its inputs and its curve."""

    i0: int
    m: float
    m_rule: str
    mu_m: float
    v0: float
    v_model: np.ndarray
    v_inf: float


def _eq19_printed(run: RunData, vx: np.ndarray, c: dict[str, Any], i0: int) -> _Eq19 | str:
    """Eq. 19 with the dry mass <m> of the triggered particles and <mu_D> of every mobile
    particle over t >= t0, or why it cannot be evaluated."""
    t, mu = run.ts["time"], run.ts["mean_mu_D"]
    m, m_rule = _mean_mass(run)
    mu_after = mu[i0:]
    mu_after = mu_after[np.isfinite(mu_after)]
    if m is None:
        return m_rule
    if mu_after.size == 0:
        return "mean_mu_D is NaN after the failure instant (no mobile particle data)"
    mu_m = float(mu_after.mean())
    v0 = float(vx[i0])
    tm = t[i0:] - t[i0]
    try:
        v_model = effective_velocity(tm, v0, m, mu_m, c["phi"], c["gamma"], c["g"])
        v_inf = effective_terminal_velocity(m, mu_m, c["phi"], c["gamma"], c["g"])
    except ValueError as exc:
        return f"eq. 19 not evaluable: {exc}"
    return _Eq19(i0, m, m_rule, mu_m, v0, v_model, v_inf)


def _percent_of_max(sim: np.ndarray) -> Callable[[float], str]:
    """``r`` as a percentage of max |v_x| of the simulation, formatted."""
    scale = float(np.nanmax(np.abs(sim))) if np.isfinite(sim).any() else float("nan")

    def pct(r: float) -> str:
        return _fmt(100 * r / scale if scale else float("nan"), ".1f")

    return pct


def _fall_line_lines(e: np.ndarray | None, c: dict[str, Any]) -> list[str]:
    """On a terrain: the line saying v_x is along its mean fall line."""
    if e is None:
        return []
    return [f"On a terrain: v_x is the mean velocity along the terrain's mean fall line "
            f"(least-squares plane, e = ({e[0]:.3f}, {e[1]:.3f}, {e[2]:.3f})) and phi its "
            f"slope angle, {math.degrees(c['phi']):.2f} deg."]


def _eq19_lines(run: RunData, q: _Eq19, c: dict[str, Any], sim: np.ndarray, rms: float,
                pct: Callable[[float], str]) -> list[str]:
    """The report's lines of comparison (1), eq. 19 as printed."""
    t0 = run.ts["time"][q.i0]
    return [
        f"Failure instant t0 = {_fmt(t0)} ({run.windows.failure_rule}); v0 = mean v_x there = "
        f"{_fmt(q.v0)}.",
        f"**(1) eq. 19 as printed** against the mean v_x over all particles: <m> = {_fmt(q.m)} "
        f"({q.m_rule}); <mu_D> = {_fmt(q.mu_m)} (time mean of mean_mu_D, every mobile "
        f"particle, over t >= t0); phi = {math.degrees(c['phi']):.2f} deg, gamma = "
        f"{_fmt(c['gamma'])}, g = {_fmt(c['g'])}"
        + (f" (Table 1 defaults for {c['defaults']})" if c["defaults"] else ""),
        f"- model time constant <m>/gamma = {_fmt(q.m / c['gamma'])}, terminal velocity "
        f"{_fmt(q.v_inf)}; simulation at the end {_fmt(sim[-1])}, model {_fmt(q.v_model[-1])}",
        f"- RMS difference simulation - model over t >= t0: {_fmt(rms)} ({pct(rms)} % of max "
        "|v_x|)",
    ]


def _eq19_numbers(run: RunData, q: _Eq19, c: dict[str, Any], sim: np.ndarray,
                  rms: float) -> dict[str, Any]:
    """The numbers of comparison (1) (analysis.json)."""
    return dict(
        t0=float(run.ts["time"][q.i0]),
        v0=q.v0,
        mean_mass=q.m,
        mean_mu_D=q.mu_m,
        v_inf=q.v_inf,
        rms=rms,
        final_sim=float(sim[-1]),
        final_model=float(q.v_model[-1]),
        constants={k: c[k] for k in ("phi", "gamma", "g")},
        defaults=c["defaults"],
    )


def _applied_skipped(run: RunData, on_terrain: bool) -> str | None:
    """Why comparisons (2) and (3) are skipped (a terrain, columns not recorded), or ``None``."""
    if on_terrain:
        return ("- eqs. 18-19 with the coefficients the particle model applies: skipped on a "
                "terrain (base_fraction and mean_vx_mobile are recorded in the plane frame only).")
    # mean_mu_D_base is NaN throughout when no mobile particle ever touches the base
    cols = [_col(run.ts, k) for k in ("mean_vx_mobile", "mobile_wet_mass", "base_fraction")]
    if any(v is None for v in cols) or "mean_mu_D_base" not in run.ts or run.n_particles <= 0:
        return ("- eqs. 18-19 with the coefficients the particle model applies: skipped, the "
                "run did not record the columns mean_vx_mobile, mobile_wet_mass, base_fraction, "
                "mean_mu_D_base (runs before they were added).")
    return None


_MEAN_VELOCITY_INTERPRETATION = (
    "- interpretation: the printed eq. 19 takes the dry mass and lets mu_D act on every "
    "mobile particle, while the particle model has the wet mass in its viscous term, "
    "friction only on the base and particles at rest; (2) and (3) put those back, and what "
    "is left is the internal forces (pair forces between mobile and resting particles, the "
    "walls)."
)


def section_mean_velocity(run: RunData, out: Path) -> Section:
    """Mean velocity along the slope vs the effective model of eqs. 18-19 (Figs. 11, 18).

    Three comparisons: (1) eq. 19 as before (dry mass of the triggered particles, mu_D of every
    mobile particle) against the mean over all particles; with the columns of
    ``dem.effective.applied_terms`` also (2) eq. 19 with the coefficients the particle model
    applies (time means over t >= t0 of the mobile particles' wet mass and of the friction they
    feel: base share times mu_D on the base) against the mean over the mobile particles, and
    (3) eq. 18 integrated with those coefficients row by row (:func:`applied_coefficients`,
    :func:`integrate_eq18`) against the mean over all particles, with the mean residual
    acceleration eq. 18 leaves out (internal forces, walls, the friction cap, <v/M> vs
    <v>/<M>).
    """

    s = Section("mean_velocity", "Mean velocity along the slope vs eq. 19", "Figs. 11, 18")
    if run.ts is None or run.ts["time"].size < 3:
        return s.skip("timeseries.csv missing or shorter than 3 rows")
    w = run.windows
    if w.t_failure is None:
        return s.skip("no particle ever triggered: no failure instant")
    t = run.ts["time"]
    vx, c, e = _along_fall_line(run)
    i0 = min(int(np.searchsorted(t, w.t_failure)), t.size - 1)
    if t.size - i0 < 3:
        return s.skip(
            f"fewer than 3 timeseries rows after the failure instant t0 = {_fmt(w.t_failure)}"
        )
    q = _eq19_printed(run, vx, c, i0)
    if isinstance(q, str):
        return s.skip(q)
    label = (
        f"(1) eq. 19 as printed: <m> = {q.m:.3g} dry, <mu_D> = {q.mu_m:.3g}, gamma = "
        f"{c['gamma']:.3g}, phi = {math.degrees(c['phi']):.0f} deg"
    )
    sim = vx[i0:]
    rms = _rms(sim, q.v_model)
    pct = _percent_of_max(sim)
    s.lines += _fall_line_lines(e, c)
    s.lines += _eq19_lines(run, q, c, sim, rms, pct)
    s.numbers.update(_eq19_numbers(run, q, c, sim, rms))
    extra: list[tuple[np.ndarray, np.ndarray, str, str]] = []
    why = _applied_skipped(run, e is not None)
    if why is not None:
        s.lines.append(why)
    else:
        extra = _applied_comparisons(run, s, i0, pct)
    s.lines.append(_MEAN_VELOCITY_INTERPRETATION)
    s.figures.append(
        figures.mean_velocity(
            t, vx, t[i0:], q.v_model, out / "mean_velocity.png", label, float(t[i0]), extra
        )
    )
    return s


def _applied_comparisons(run: RunData, s: Section, i0: int, pct) -> list:
    """Comparisons (2) and (3) of :func:`section_mean_velocity`; returns the extra curves."""
    ts, c = run.ts, run.const
    t, vx = ts["time"], ts["mean_vx"]
    phi, gamma, g = c["phi"], c["gamma"], c["g"]
    vmob = ts["mean_vx_mobile"][i0:]
    mw = ts["mobile_wet_mass"][i0:]
    fb = np.nan_to_num(ts["base_fraction"][i0:], nan=0.0)
    mub = np.where(fb > 0, np.nan_to_num(ts["mean_mu_D_base"][i0:], nan=0.0), 0.0)
    m_app = float(np.nanmean(mw))
    mu_app = float(np.mean(fb * mub))
    tm = t[i0:] - t[i0]
    v0m = float(vmob[0]) if np.isfinite(vmob[0]) else 0.0
    v2 = effective_velocity(tm, v0m, m_app, mu_app, phi, gamma, g)
    v2_inf = effective_terminal_velocity(m_app, mu_app, phi, gamma, g)
    rms2 = _rms(vmob, v2)
    a, b = applied_coefficients(ts, run.n_particles, phi, gamma, g)
    v3 = integrate_eq18(t[i0:], float(vx[i0]), a[i0:], b[i0:])
    rms3 = _rms(vx[i0:], v3)
    # the mean acceleration eq. 18 leaves out, row by row (midpoint rule)
    h = np.diff(t[i0:])
    resid = np.diff(vx[i0:]) / h - (0.5 * (a[i0 + 1:] + a[i0:-1])
                                    - 0.5 * (b[i0 + 1:] + b[i0:-1])
                                    * 0.5 * (vx[i0 + 1:] + vx[i0:-1]))
    r_mean = float(np.nanmean(resid)) if resid.size else float("nan")
    gs = g * math.sin(phi)
    mu_on = float(np.mean(mub[fb > 0])) if np.any(fb > 0) else float("nan")
    r_end = float(np.nanmean(resid[-max(1, resid.size // 10):])) if resid.size else math.nan
    shift = r_end / float(b[-1])
    s.lines += [
        f"**(2) eq. 19 with the applied coefficients** against the mean v_x over the mobile "
        f"particles: <M> = {_fmt(m_app)} (time mean over t >= t0 of the mobile particles' wet "
        f"mass m (1 + theta)), <mu_D> = {_fmt(mu_app)} (time mean of base share x mu_D on the "
        f"base; base share {_fmt(float(np.mean(fb)))}, mu_D there {_fmt(mu_on)}); "
        f"terminal velocity {_fmt(v2_inf)}",
        f"- simulation (mobile mean) at the end {_fmt(float(vmob[-1]))}, model "
        f"{_fmt(float(v2[-1]))}; RMS {_fmt(rms2)} ({pct(rms2)} % of max |v_x|)",
        f"**(3) eq. 18 with time-varying applied coefficients** against the mean v_x over all "
        f"particles: a(t) = f_mob g (sin phi - f_base mu_D,base cos phi), b(t) = gamma / "
        f"<M>_mob, integrated from v0 = {_fmt(float(vx[i0]))} at t0",
        f"- simulation at the end {_fmt(float(vx[-1]))}, model {_fmt(float(v3[-1]))}; RMS "
        f"{_fmt(rms3)} ({pct(rms3)} % of max |v_x|)",
        f"- what eq. 18 leaves out (internal forces, walls, the friction cap, <v/M> != "
        f"<v>/<M>): mean residual acceleration d<v_x>/dt - (a - b <v_x>) over t >= t0 = "
        f"{_fmt(r_mean)} ({_fmt(100 * r_mean / gs, '.2f')} % of g sin phi); over the last "
        f"10 % of the rows {_fmt(r_end)}, which shifts the quasi-steady velocity by "
        f"residual / b = {_fmt(shift)}",
    ]
    s.numbers["applied"] = {
        "mean_wet_mass": m_app,
        "mean_mu_D": mu_app,
        "base_fraction": float(np.mean(fb)),
        "v_inf": v2_inf,
        "final_sim_mobile": float(vmob[-1]),
        "final_model_eq19": float(v2[-1]),
        "rms_eq19": rms2,
        "final_model_eq18": float(v3[-1]),
        "rms_eq18": rms3,
        "mean_residual_acceleration": r_mean,
        "end_residual_acceleration": r_end,
        "end_velocity_shift": shift,
    }
    return [
        (t[i0:], vmob, "m-", "simulation: mean v_x over the mobile particles"),
        (t[i0:], v2, "m:", f"(2) eq. 19, applied: <M> = {m_app:.3g} wet, <mu_D> = {mu_app:.3g}"),
        (t[i0:], v3, "b-.", "(3) eq. 18, time-varying applied coefficients"),
    ]


# --- velocity components -----------------------------------------------------------------------
def _first_mobile_snapshot(run: RunData) -> int | None:
    """The first snapshot with ``fits.MIN_SAMPLES`` or more mobile particles, or ``None``."""
    for i in range(len(run.snapshot_list)):
        mob = run.snapshot(i).get("mobile")
        if mob is not None and np.sum(np.asarray(mob) > 0) >= fits.MIN_SAMPLES:
            return i
    return None


def _mobile_velocities(sn: Any) -> np.ndarray | None:
    """The velocities (n, 3) of a snapshot's mobile particles, ``None`` without velocities."""
    v = sn.get("velocity")
    mob = np.asarray(sn.get("mobile")).ravel() > 0
    if v is None:
        return None
    return np.asarray(v, dtype=float).reshape(len(sn.points), -1)[mob]


def _gaussian_or_none(x: np.ndarray) -> fits.GaussianFit | None:
    """The Gaussian fit of a sample's histogram, ``None`` for too few / degenerate values."""
    try:
        return fits.fit_gaussian(x)
    except ValueError:
        return None


def _power_law_or_error(x: np.ndarray) -> tuple[fits.PowerLawML | None, str | None]:
    """(the maximum-likelihood power law of ``x``, ``None``) or (``None``, why not)."""
    try:
        return fits.fit_power_law_ml(x, n_boot=N_BOOT), None
    except ValueError as exc:
        return None, str(exc)


def _gauss_table(rows: list[tuple[str, str, int, fits.GaussianFit | None]]) -> list[str]:
    """The report's table of the Gaussian fits, one row per snapshot and component."""
    lines = ["| snapshot | component | n | mu | sigma | R^2 | normality p |",
             "|---|---|---|---|---|---|---|"]
    for row, comp, n, g in rows:
        if g is None:
            lines.append(f"| {row} | {comp} | {n} | - | - | too few / degenerate | - |")
        else:
            lines.append(
                f"| {row} | {comp} | {n} | {_fmt(g.mu)} | {_fmt(g.sigma)} | "
                f"{_fmt(g.r2, '.4f')} | {_fmt(g.normal_p, '.3g')} |"
            )
    return lines


def section_velocity_components(run: RunData, out: Path) -> Section:
    """Distributions of v_x, v_y, v_z of mobile particles, early and late snapshot (Sec. 3.1)."""

    s = Section("velocity_components", "Velocity component distributions", "Sec. 3.1 (not shown)")
    if not run.snapshot_list:
        return s.skip("no snapshots")
    first = _first_mobile_snapshot(run)
    if first is None:
        return s.skip(f"no snapshot has {fits.MIN_SAMPLES} or more mobile particles")
    last = len(run.snapshot_list) - 1
    chosen = [first] if first == last else [first, last]
    panels = []
    rows = []
    for i in chosen:
        sn = run.snapshot(i)
        v = _mobile_velocities(sn)
        if v is None:
            return s.skip("snapshots carry no velocity")
        row = f"t = {sn.time:.4g}"
        for k, comp in enumerate(("v_x", "v_y", "v_z")):
            g = _gaussian_or_none(v[:, k])
            panels.append((row, comp, v[:, k], g))
            rows.append((row, comp, len(v), g))
        if i == last:
            late_vz = _power_law_or_error(np.abs(v[:, 2]))
            s.numbers["late_vz_ml"] = late_vz[0] and late_vz[0].summary()
    s.figures.append(figures.velocity_components(panels, out / "velocity_components.png"))
    s.lines += [
        "Velocities of the mobile particles only (resting particles have v = 0 exactly), "
        "Gaussian least-squares fits on the histogram:", "", *_gauss_table(rows), ""]
    if len(chosen) > 1:
        s.lines.append("Power law on |v_z| at the late snapshot (the paper's v_z transition):")
        s.lines += _ml_lines(*late_vz)
        s.lines.append(f"- interpretation: {_interpret_pl(late_vz[0], None)}")
    else:
        s.lines.append("Only one snapshot with mobile particles: no early/late comparison.")
    s.numbers["gauss"] = [
        {"snapshot": r, "component": c, "n": n, **(g.summary() if g else {})} for r, c, n, g in rows
    ]
    return s


# --- Fig. 14 -----------------------------------------------------------------------------------
def _varied_radii(sn: Any) -> np.ndarray | str:
    """The radii of a snapshot's particles, or why there is no segregation to measure."""
    r = sn.get("radius")
    if r is None:
        return "snapshots carry no radius"
    r = np.asarray(r, dtype=float).ravel()
    if np.ptp(r) <= 1e-9 * max(float(np.max(np.abs(r))), 1.0):
        return "all radii equal (Simulation 1 type run): no segregation statistic"
    return r


def _landslide(sn: Any, n: int) -> tuple[np.ndarray, str]:
    """(mask of the particles that ever moved, who they are); all ``n`` when too few moved or
    the snapshot has no trigger times."""
    tt = sn.get("trigger_time")
    if tt is None:
        return np.ones(n, bool), f"all {n} particles (no trigger_time in the snapshot)"
    moved = np.asarray(tt, dtype=float).ravel() >= 0
    if moved.sum() >= fits.MIN_SAMPLES:
        return moved, f"the landslide: the {int(moved.sum())} of {n} particles that ever moved"
    return np.ones(n, bool), f"all {n} particles (fewer than {fits.MIN_SAMPLES} ever moved)"


def _layer_table(edges: np.ndarray, n_large: np.ndarray, n_all: np.ndarray) -> list[str]:
    """The report's table of large particles per layer."""
    lines = ["| layer | z range | large | all | large fraction |", "|---|---|---|---|---|"]
    for k in range(N_LAYERS):
        frac = n_large[k] / n_all[k] if n_all[k] else float("nan")
        lines.append(
            f"| {k + 1} | {_fmt(edges[k], '.3g')} - {_fmt(edges[k + 1], '.3g')} | "
            f"{n_large[k]} | {n_all[k]} | {_fmt(frac, '.3f')} |"
        )
    return lines


def _layer_fit_lines(fit: fits.LineFit | None, err: str | None) -> list[str]:
    """The report's lines on the least-squares power law N_large(k) ~ k^b."""
    if fit is None:
        return [f"- power-law fit skipped: {err}"]
    trend = "decreases" if fit.slope < 0 else "increases"
    return [
        f"- least-squares power law N_large(k) ~ k^b: b = {fit.slope:.3f} +- "
        f"{fit.slope_err:.3f}, R^2 = {fit.r2:.4f} (from {fit.x.size} layers; with 3-4 points "
        "R^2 says little and no ML / goodness-of-fit test is meaningful)",
        f"- the number of large particles {trend} upwards",
    ]


def _front_test(s: Section, x: np.ndarray, rs: np.ndarray) -> None:
    """The same chi-square test along the slope: are the large particles "to the front"?"""
    xe, xl, xa = count_large_by_layer(x, rs)
    p_x, verdict_x = segregation_test(xl, xa, low="at the rear", high="at the front")
    s.lines.append(
        "- along the slope (4 equal-length slabs in x, rear to front): large "
        + ", ".join(f"{a}/{b}" for a, b in zip(xl.tolist(), xa.tolist(), strict=True))
        + f"; chi-square p = {_fmt(p_x, '.3g')}"
    )
    s.lines.append(f"- interpretation (front): {verdict_x}")
    s.numbers.update(x_edges=xe.tolist(), x_large=xl.tolist(), x_all=xa.tolist(), p_x=p_x)


def section_segregation(run: RunData, out: Path) -> Section:
    """Large particles per horizontal layer of the final configuration (Fig. 14, Simulation 2)."""

    s = Section("segregation", "Segregation of large particles", "Fig. 14")
    if not run.snapshot_list:
        return s.skip("no snapshots")
    sn = run.snapshot(-1)
    r = _varied_radii(sn)
    if isinstance(r, str):
        return s.skip(r)
    sel, who = _landslide(sn, r.size)
    pts, rs = sn.points[sel], r[sel]
    edges, n_large, n_all = count_large_by_layer(pts[:, 2], rs)
    large = (r >= LARGE_RADIUS[0]) & (r <= LARGE_RADIUS[1])
    fit = err = None
    try:
        fit = fits.fit_power_law_xy(np.arange(1, N_LAYERS + 1), n_large)
    except ValueError as exc:
        err = str(exc)
    s.figures.append(
        figures.segregation(
            sn.points, large, edges, n_large, fit, out / "segregation.png", sel, n_all,
            frame=run.frame,
        )
    )
    s.lines += [
        f"Final snapshot t = {_fmt(sn.time)}, {who}: {int(large[sel].sum())} large (radius in "
        f"[{LARGE_RADIUS[0]}, {LARGE_RADIUS[1]}]); {N_LAYERS} equal-thickness layers "
        f"in z from {_fmt(edges[0])} to {_fmt(edges[-1])}, layer 1 at the bottom.",
        "", *_layer_table(edges, n_large, n_all), "", *_layer_fit_lines(fit, err)]
    p_hom, verdict = segregation_test(n_large, n_all)
    s.lines.append(
        f"- chi-square test that the large fraction is the same in every layer: p = "
        f"{_fmt(p_hom, '.3g')}"
    )
    s.lines.append(f"- interpretation (height): {verdict}")
    s.numbers["p_homogeneous"] = p_hom
    # the paper also sees large particles "to the front": the same test along the slope
    _front_test(s, pts[:, 0], rs)
    s.numbers.update(edges=edges.tolist(), n_large=n_large.tolist(), n_all=n_all.tolist())
    if fit is not None:
        s.numbers.update(slope=fit.slope, slope_err=fit.slope_err, r2=fit.r2)
    else:
        s.numbers.update(slope=None, slope_err=None, r2=None)
    return s


def section_water_content(run: RunData, out: Path) -> Section:
    """theta(z, t) of one column (Figs. 6, 12): the column with the median k of eq. (8)."""

    s = Section("water_content", "Water content of a column", "Figs. 6, 12")
    path = run.run_dir / "columns.npz"
    if not path.is_file():
        return s.skip("no columns.npz")
    if "columns.npz" in run.unreadable:
        return s.skip(f"columns.npz is unreadable ({run.unreadable['columns.npz']})")
    with np.load(path) as f:
        theta, t, z, k = f["theta"], f["t"], f["z"], f["k"]
    if t.size < 2:
        return s.skip("fewer than 2 column frames")
    i_col = int(np.argsort(k)[k.size // 2])
    # the curves span the rain and as long again after it (where the profile changes)
    rain = run.summary.get("scene", {}).get("rain", {}).get("duration")
    horizon = 2.0 * float(rain) if isinstance(rain, (int, float)) and rain > 0 else t[-1]
    last = max(int(np.searchsorted(t, horizon, side="right")) - 1, 1)
    picks = sorted(set(np.linspace(0, last, 8).round().astype(int).tolist()))
    col = theta[:, i_col, :]
    s.figures.append(figures.water_content(z, t, col, picks, f"column {i_col} (k = "
                                           f"{k[i_col]:.3g})", out / "water_content.png"))
    t_peak = t[int(col[:, 0].argmax())]
    s.lines.append(f"Column {i_col} (median k = {_fmt(k[i_col])}): theta reaches "
                   f"{_fmt(float(col.max()))} (at the surface at t = {_fmt(t_peak)}); "
                   f"{t.size} frames, {z.size} nodes to depth {_fmt(float(z[-1]))}.")
    s.numbers.update(column=i_col, k=float(k[i_col]), theta_max=float(col.max()))
    return s


def section_factor_of_safety(run: RunData, out: Path) -> Section:
    """The factor of safety per column (coupling.run.safety, eqs. 7-9 at rest under gravity and
    water): when each column first drops below 1, against the particles' first triggers."""

    s = Section("factor_of_safety", "Factor of safety per column", "eqs. 7-9, TRIGRS-style map")
    path = run.run_dir / "columns.npz"
    if not path.is_file():
        return s.skip("no columns.npz")
    if "columns.npz" in run.unreadable:
        return s.skip(f"columns.npz is unreadable ({run.unreadable['columns.npz']})")
    with np.load(path) as f:
        if "fs" not in f.files:
            return s.skip("columns.npz has no factor of safety (a hydrology-only run)")
        fs, t, z, xy, t_fail = f["fs"], f["t"], f["z"], f["xy"], f["t_fs_below_1"]
    t_trig = None
    trig = run.trig
    if trig is not None and trig["trigger_time"].size and np.all(np.isfinite(xy)):
        nx = np.unique(np.round(xy[:, 0], 9)).size
        ny = np.unique(np.round(xy[:, 1], 9)).size
        x0y0 = np.stack([trig["x0"], trig["y0"]], axis=1)
        if nx * ny == xy.shape[0] and np.all(np.isfinite(x0y0)):
            # the run's own map: cells of the bounding box of the initial positions
            col, _ = column_index(x0y0, nx, ny)
            t_trig = np.full(xy.shape[0], np.inf)
            np.minimum.at(t_trig, col, trig["trigger_time"])
            t_trig[np.isinf(t_trig)] = np.nan
    fails = np.isfinite(t_fail)
    i_col = int(np.nanargmin(np.where(fails, t_fail, np.inf))) if fails.any() else 0
    picks = sorted(set(np.linspace(0, t.size - 1, 5).round().astype(int).tolist()))
    s.figures.append(figures.factor_of_safety(xy, t_fail, t_trig, z, t, fs[:, i_col, :],
                                              picks, f"column {i_col}",
                                              out / "factor_of_safety.png", frame=run.frame))
    s.lines.append(f"{int(fails.sum())} of {fails.size} columns drop below FS = 1"
                   + (f", the first at t = {_fmt(np.nanmin(t_fail))}, the median at t = "
                      f"{_fmt(np.nanmedian(t_fail))}" if fails.any() else "") + ".")
    s.numbers.update(n_columns=int(fails.size), n_fail=int(fails.sum()),
                     t_first=float(np.nanmin(t_fail)) if fails.any() else None)
    if t_trig is not None:
        ok = fails & np.isfinite(t_trig)
        if ok.any():
            d = t_trig[ok] - t_fail[ok]
            s.lines.append(f"Particles' first trigger minus first FS < 1, per column ({ok.sum()} "
                           f"columns): median {_fmt(np.median(d))}, 5-95 % "
                           f"[{_fmt(np.percentile(d, 5))}, {_fmt(np.percentile(d, 95))}] "
                           "(frame spacing of the columns record: "
                           f"{_fmt(float(t[1] - t[0]) if t.size > 1 else math.nan)}).")
            s.numbers.update(trigger_minus_fs_median=float(np.median(d)))
    return s


TIME_UNITS = "time [model units]"


def section_runout(run: RunData, out: Path) -> Section:
    """Runout maps of a run on a terrain (issue 14, coupling.terrain.runout): maximum and final
    deposit
    thickness, maximum particle speed and arrival time per cell of the terrain's grid, drawn
    over its hillshade and written as .asc (metres, on the terrain file's grid; + .prj with its
    CRS, + GeoTIFF with rasterio)."""

    s = Section("runout", "Runout maps on the terrain", "issue 14; r.avaflow-style maps")
    if "terrain.npz" in run.unreadable:
        return s.skip(f"terrain.npz is unreadable ({run.unreadable['terrain.npz']})")
    t = read_terrain(run.run_dir)
    if t is None:
        return s.skip("not a run on a terrain (no terrain.npz)")
    if not run.snapshot_list:
        return s.skip("no snapshots")
    v_d = (run.summary.get("dem_config") or {}).get("v_d")
    v_min = float(v_d) if isinstance(v_d, (int, float)) and v_d >= 0 else 1e-3
    maps = runout.runout_maps(runout.CellGrid.of(t), runout.snapshot_frames(run.run_dir), v_min)
    grid_m = Grid(np.zeros(t.z.shape), t.xll, t.yll, t.cellsize * t.scale)
    runout.write_maps(maps, out / "runout", grid_m, t.scale, crs=t.crs)
    units = {"max_thickness": "thickness [model units]", "final_thickness": "thickness "
             "[model units]", "max_speed": "speed [model units]", "arrival_time": TIME_UNITS}
    titles = {name: (getattr(maps, name), title, units[name])
              for name, (title, _unit) in runout.MAPS.items()}
    s.figures.append(figures.runout_maps(t.z, t.x0, t.y0, t.cellsize, titles,
                                         out / "runout_maps.png"))
    area = maps.grid.cell_area
    reached = np.isfinite(maps.arrival_time)
    deposit = maps.final_thickness > 0
    vol = float(maps.final_thickness.sum() * area)
    left = run.summary.get("left_domain")
    s.lines.append(f"{maps.times.size} snapshots (t = {_fmt(maps.times[0])} .. "
                   f"{_fmt(maps.times[-1])}); {int(reached.sum())} of {reached.size} cells "
                   f"reached by a moving particle (|v| > {_fmt(v_min)}), the last at t = "
                   f"{_fmt(float(np.nanmax(maps.arrival_time)) if reached.any() else None)}; "
                   f"final deposit on {int(deposit.sum())} cells, solid volume "
                   f"{_fmt(vol)} (model units^3), thickest "
                   f"{_fmt(float(maps.max_thickness.max()))}; maximum speed "
                   f"{_fmt(float(np.nanmax(maps.max_speed)))}"
                   + (f"; {left} particle(s) left the domain" if left is not None else "")
                   + ". The .asc maps are in runout/ (metres; scale "
                   f"{_fmt(t.scale)} m per model unit).")
    s.numbers.update(cells_reached=int(reached.sum()), deposit_cells=int(deposit.sum()),
                     deposit_volume=vol, max_thickness=float(maps.max_thickness.max()),
                     max_speed=float(np.nanmax(maps.max_speed)), frames=int(maps.times.size),
                     left_domain=left)
    return s


SECTIONS: tuple[Callable[[RunData, Path], Section], ...] = (
    section_configurations,
    section_trigger_intervals,
    section_kinetic_energy,
    section_increments,
    section_mean_velocity,
    section_velocity_components,
    section_segregation,
    section_water_content,
    section_factor_of_safety,
    section_water_balance,
    section_runout,
)


def _header(run: RunData) -> list[str]:
    sm = run.summary
    w = run.windows
    c = run.const
    lines = [
        f"# Analysis of run `{run.run_dir}`",
        "",
        f"- status: {sm.get('status', 'n/a')}"
        + (f" — {sm['message']}" if sm.get("message") else ""),
        f"- particles: {run.n_particles}; steps: {sm.get('steps', 'n/a')}; simulated time: "
        f"{_fmt(sm.get('time'))}; triggered fraction: {_fmt(sm.get('triggered_fraction'))}",
        f"- first trigger t = {_fmt(w.t_first)}; 10 % mobile t = {_fmt(w.t_10)}; failure instant "
        f"t0 = {_fmt(w.t_failure)} ({w.failure_rule or 'n/a'}); end of triggering t = "
        f"{_fmt(w.t_end)}",
        f"- constants: phi = {math.degrees(c['phi']):.2f} deg, gamma = {_fmt(c['gamma'])}, "
        f"g = {_fmt(c['g'])}, dt = {_fmt(c.get('dt'))}"
        + (
            f" — not in summary.json, Table 1 values used for: {', '.join(c['defaults'])}"
            if c["defaults"]
            else ""
        ),
        f"- files: timeseries.csv {'yes' if run.ts is not None else 'MISSING'}, triggers.csv "
        f"{'yes' if run.trig is not None else 'MISSING'}, snapshots: {len(run.snapshot_list)}",
        "",
        "Two kinds of power-law fit are reported: least squares on log-log axes with R^2 (what "
        "the paper does; R^2 near 1 is not evidence of a power law) and maximum likelihood "
        "(Clauset, Shalizi & Newman 2009, `powerlaw` package) with the KS distance, a bootstrap "
        "goodness-of-fit p-value and likelihood-ratio tests against exponential and lognormal.",
        "",
    ]
    return lines


def analyze(run_dir: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """Write the paper's statistics and figures (Figs. 7-18) of a run directory; return the paths.

    ``out_dir`` defaults to ``run_dir/analysis``. Writes one PNG per available figure,
    ``report.md`` and ``analysis.json``. A section whose data are missing, too few or degenerate is
    skipped with the reason in report.md; an unexpected error in one section is logged and
    reported without stopping the others.
    """
    run = load_run(run_dir)
    out = Path(out_dir) if out_dir is not None else run.run_dir / "analysis"
    # writing into the run directory: hold its lock (no run may write there meanwhile)
    inside = out.resolve().is_relative_to(run.run_dir.resolve())
    with RunDirLock(run.run_dir, "analyze") if inside else contextlib.nullcontext():
        return _analyze_into(run, out)


def _analyze_into(run: RunData, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    sections: list[Section] = []
    for fn in SECTIONS:
        try:
            sections.append(fn(run, out))
        except Exception as exc:  # noqa: BLE001 - one broken section must not lose the others
            # one line (the traceback only at DEBUG); where an unreadable archive was already
            # named by load_run, its other readers' failures are no news (INFO)
            why = f"failed with {type(exc).__name__}: {exc}"
            key = fn.__name__.removeprefix("section_")
            log.log(logging.INFO if run.unreadable else logging.WARNING,
                    "%s: analysis section %s skipped: %s", run.run_dir, key, why)
            log.debug("analysis section %s failed", key, exc_info=True)
            sec = Section(key, fn.__name__, "")
            sections.append(sec.skip(why if not run.unreadable else
                                     f"{why} ({', '.join(run.unreadable)} unreadable)"))
    lines = _header(run)
    for sec in sections:
        lines.append(f"## {sec.title} ({sec.paper})")
        lines.append("")
        if sec.skipped:
            lines.append(f"**Skipped:** {sec.skipped}.")
        for f in sec.figures:
            lines.append(f"![{f.stem}]({f.name})")
            lines.append("")
        lines += sec.lines
        lines.append("")
    report = out / "report.md"
    atomic_write_bytes(report, ("\n".join(lines) + "\n").encode())
    numbers = {
        "run_dir": str(run.run_dir),
        "windows": run.windows.as_dict(),
        "constants": run.const,
        "n_particles": run.n_particles,
        "sections": {s.key: {"skipped": s.skipped, **s.numbers} for s in sections},
    }
    js = out / "analysis.json"
    text = json.dumps(_finite(numbers), indent=2, default=_json_default, allow_nan=False)
    atomic_write_bytes(js, (text + "\n").encode())
    paths = [f for s in sections for f in s.figures] + [report, js]
    log.info("analysis of %s: %d files in %s", run.run_dir, len(paths), out)
    return paths


def _finite(o: Any) -> Any:
    """NaN / inf -> None recursively, so analysis.json is strict JSON."""
    if isinstance(o, dict):
        return {str(k): _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    if isinstance(o, np.ndarray):
        return _finite(o.tolist())
    if isinstance(o, float | np.floating):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    return str(o)
