"""Cross-backend verification study: the paper's Fig. 2 and Fig. 3 cases, or a user's problem.

``run_study(out_dir)`` (the CLI's ``rainslide verify``) solves the Fig. 2 cases (eq. (3)-(5):
beta = 2, constant D, no noise, alpha in {1, 3/4, 1/2, 1/3}) and the Fig. 3 cases (eq. (2) with
alpha = 1: beta = 2.5 with constant D, with noise, with D = D0 z^-gamma and noise; beta = 1.6)
with every applicable backend at several resolutions (dt proportional to dz*), and writes

* ``fig2.png`` -- analytic profiles theta(z) (solid lines) at several times, each numerical
  backend as markers, one panel per alpha, like the paper's Fig. 2;
* ``fig3.png`` -- the four Fig. 3 panels with all backends overlaid (analytic where it exists);
* ``convergence.png`` -- per case, max error against nz and against wall time (log-log), one
  line per backend (:func:`plot_convergence`);
* ``verify.md`` / ``verify.json`` -- each backend's own error at its finest resolution and
  observed order (least-squares slope of log error against log dz*) per case, every run, and
  the pairwise agreement, flagging pairs that agree to round-off (``ROUNDOFF``): those share
  their algebra (abm, lumped P1 ``skfem`` and ``fipy`` do for constant D) and are not
  independent checks of each other; ``skfem-p2`` (P2 elements, BDF2) is the independent one.

It also verifies method ``"richards"`` (the classical Richards equation, its own problem class)
against the exact Gardner infiltration of :mod:`hydro.richards_exact` (Srivastava & Yeh 1991):
its error and observed order in space (fixed sub-steps dt = T/(2 nz^2), so the time error stays
below the space error) and in time (nz = 200, dt halved), and the worst relative water-balance
closure of those runs (:func:`richards_rows`; the two "richards" cases of the table).

The reference of a case is the analytic solution where it applies (and is affordable at the
output times), else the run of the most accurate backend (the smallest difference between its
two finest runs) at twice the finest nz, the same reference for every backend.
``run_study(out_dir, problem=..., t_end=...)`` does the same for one user problem (``rainslide
verify --problem FILE.toml``: a hydro-only scene's [rain] and [hydro]) with every backend of
``hydro.methods`` for it.

The helpers (:func:`max_error`, :func:`fit_order`, :func:`available_methods`) are shared with
the verification tests and the trade-off benchmark. Library code: logging only, no print.
"""

from __future__ import annotations

import importlib
import json
import logging
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from .problems import FractalProblem, FractionalProblem, Noise, PowerLaw
from .registry import METHODS, backend, refuses
from .result import Solution
from .solve import solve

log = logging.getLogger(__name__)

# --- the study's constants (docs/model.md (verification)) ------------------------
#: column depth L, diffusivity D, rain rate a (theta(0, t) = a t), end time: theta(0, T) = 0.4,
#: a porosity-like value, and the diffusion length sqrt(D T^alpha) <= 0.35 L, so the profiles
#: rise from the surface and the sub-diffusive ones (T^alpha < T for T > 1) lag behind, as in
#: the paper's Fig. 2 ("theta is minor than the classical one").
L = 2.0
D = 0.05
A = 0.04
T_END = 10.0
#: the times at which profiles are drawn and errors measured (the first one avoids t = 0)
TIMES = (1.0, 2.5, 5.0, 10.0)
FIG2_ALPHAS = (1.0, 0.75, 0.5, 1.0 / 3.0)
#: stochastic forcing of Fig. 3 (the paper gives no form, hydro.problems.Noise) and D0 z^-gamma
NOISE = Noise(amplitude=0.02, seed=7, modes=8, frequency=0.5)
POWER_LAW = PowerLaw(D0=0.05, gamma=0.5)
#: resolutions: nz cells, and dt = DT_PER_CELL / nz (dt proportional to dz*, so a scheme of
#: order p in both space and time shows slope p)
NZ_LEVELS = (10, 20, 40, 80, 160)
DT_PER_CELL = 1.0
#: the resolution whose markers are drawn over the analytic lines
PLOT_NZ = 20
#: backend variants beyond each backend's defaults: (label, method, options)
VARIANTS: dict[str, tuple[str, dict]] = {"abm": ("abm", {"corrector": "solve"})}


def available_methods(problem: FractalProblem | FractionalProblem) -> list[str]:
    """Backends of the registry (``hydro.registry.METHODS``) that are installed and apply.

    Same as :func:`hydro.methods` except that a backend whose own module is absent (not yet
    written) is left out instead of raising; an ImportError *inside* a backend still raises.
    """
    out = []
    for name, module in METHODS.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as err:
            if err.name == module:
                log.debug("backend %s (%s) is not installed", name, module)
                continue
            raise
        if mod.applies(problem) is None:
            out.append(name)
    return out


def numerical_methods(problem: FractalProblem | FractionalProblem) -> list[str]:
    """:func:`available_methods` without ``"analytic"``."""
    return [m for m in available_methods(problem) if m != "analytic"]


def max_error(sol: Solution, ref: Solution, t_min: float = 0.0) -> float:
    """max |theta - theta_ref| over the nodes of ``sol`` and its output times >= ``t_min``.

    ``ref`` is interpolated (linearly, :meth:`Solution.at`) onto ``sol``'s nodes when the two
    grids differ; on shared nodes and times it is read directly.
    """
    keep = sol.t >= t_min - 1e-12
    if not np.any(keep):
        raise ValueError(f"t_min={t_min!r} is invalid: no output time >= t_min in {sol.t}")
    t = sol.t[keep]
    th = sol.theta[keep]
    same_z = ref.z.shape == sol.z.shape and np.allclose(ref.z, sol.z, rtol=0, atol=1e-12)
    same_t = ref.t.shape == t.shape and np.allclose(ref.t, t, rtol=0, atol=1e-12)
    if same_z and same_t:
        th_ref = ref.theta
    elif same_z and np.all(np.isin(np.round(t, 12), np.round(ref.t, 12))):
        idx = [int(np.argmin(np.abs(ref.t - ti))) for ti in t]
        th_ref = ref.theta[idx]
    else:
        zz, tt = np.meshgrid(sol.z, t)
        th_ref = ref.at(zz, tt)
    return float(np.max(np.abs(th - th_ref)))


def fit_order(h: ArrayLike, err: ArrayLike) -> float:
    """Observed order: least-squares slope of log(err) against log(h) (h = step or cell size)."""
    h = np.asarray(h, dtype=float)
    err = np.asarray(err, dtype=float)
    if h.size < 2 or h.shape != err.shape:
        raise ValueError(f"h={h!r} is invalid: need >= 2 step sizes matching err={err!r}")
    if np.any(err <= 0) or np.any(h <= 0):
        raise ValueError(f"err={err!r} is invalid: errors and step sizes must be > 0 for a "
                         "log-log fit")
    return float(np.polyfit(np.log(h), np.log(err), 1)[0])


# --- the cases -------------------------------------------------------------------------------
def fig2_problem(alpha: float, d: float = 0.0, d_rate: float = 0.0) -> FractalProblem:
    """A Fig. 2 case, eq. (3): beta = 2, constant D, no noise, theta(0, t) = a t."""
    return FractalProblem(L=L, D=D, alpha=alpha, beta=2.0, a=A, d=d, d_rate=d_rate)


def fig3_problems() -> dict[str, FractalProblem]:
    """The four Fig. 3 cases of eq. (2) with alpha = 1, in the paper's panel order."""
    base = dict(L=L, alpha=1.0, a=A)
    return {
        "beta=2.5": FractalProblem(D=D, beta=2.5, **base),
        "beta=2.5 noise": FractalProblem(D=D, beta=2.5, noise=NOISE, **base),
        "beta=2.5 D0 z^-g noise": FractalProblem(D=POWER_LAW, beta=2.5, noise=NOISE, **base),
        "beta=1.6": FractalProblem(D=D, beta=1.6, **base),
    }


def study_cases() -> dict[str, FractalProblem | FractionalProblem]:
    """All cases of the study: Fig. 2 (by alpha), Fig. 3, and one fractional eq. (1) case."""
    cases = {f"fig2 alpha={a:.3g}": fig2_problem(a) for a in FIG2_ALPHAS}
    cases.update({f"fig3 {k}": p for k, p in fig3_problems().items()})
    # the fractional eq. (1) (Caputo in time) against its Mittag-Leffler solution (table only)
    cases["eq1 fractional alpha=0.75 beta=2"] = FractionalProblem(L=L, D=D, alpha=0.75,
                                                                  beta=2.0, a=A)
    return cases


#: the richards cases: Gardner soil, column, initial steady flux qA, surface flux qB from t = 0,
#: output times (hydro.richards_exact; the same case as tests/test_richards.py)
RICHARDS_SOIL = dict(theta_r=0.05, theta_s=0.45, alpha=2.0, Ks=1.0)
RICHARDS_CASE = dict(L=1.0, qA=0.1, qB=0.9, times=(0.05, 0.1, 0.25))
RICHARDS_NZ = (10, 20, 40, 80)
RICHARDS_DT = (0.01, 0.005, 0.0025, 0.00125)
RICHARDS_NZ_TIME = 200


def richards_rows(quick: bool = False) -> tuple[list[Row], float]:
    """Method "richards" against the exact Gardner infiltration (module docstring): the rows
    of the space case (nz = 10, 20, 40[, 80], dt = T/(2 nz^2), order against dz) and of the
    time case (nz = 200, dt = 0.02, 0.01, 0.005[, 0.0025], order against dt), error = max over
    nodes and the output times, with the worst relative water-balance closure of all runs."""
    import time as _time

    from .richards_exact import GardnerInfiltration
    from .richards_problem import Gardner
    from .stepper import Stepper

    c = RICHARDS_CASE
    ex = GardnerInfiltration(Gardner(**RICHARDS_SOIL), c["L"], c["qA"], c["qB"], "free")
    pb = ex.problem()
    times = c["times"]
    t_end = times[-1]
    ref = "exact Gardner (Srivastava & Yeh 1991)"
    closure = 0.0

    def one(case: str, nz: int, dt: float) -> Row:
        nonlocal closure
        t0 = _time.perf_counter()
        st = Stepper("richards", pb, nz=nz, dt=t_end, dt_init=dt, adapt=False)
        err = 0.0
        for t in times:
            st.advance(t)
            err = max(err, float(np.max(np.abs(st.theta[0] - ex.theta(st.z, t)))))
        wall = _time.perf_counter() - t0
        s = st.stats()
        closure = max(closure, float(s["closure_relative_max"]))
        return Row(case, "richards", nz, dt, ref, err, wall_time=wall, steps=int(s["substeps"]))

    n = 3 if quick else len(RICHARDS_NZ)
    space = [one("richards gardner space (dt = T/(2 nz^2))", nz, t_end / (2 * nz * nz))
             for nz in RICHARDS_NZ[:n]]
    space[-1].order = fit_order([c["L"] / r.nz for r in space], [r.error for r in space])
    tim = [one(f"richards gardner time (nz = {RICHARDS_NZ_TIME})", RICHARDS_NZ_TIME, dt)
           for dt in RICHARDS_DT[:n]]
    tim[-1].order = fit_order([r.dt for r in tim], [r.error for r in tim])
    for r in space + tim:
        r.note = f"max balance closure {closure:.1e} (relative)"
    log.info("richards: space order %.2f, time order %.2f, closure %.1e", space[-1].order,
             tim[-1].order, closure)
    return space + tim, closure


def _l_star(problem) -> float:
    """Column length in the variable the grid is uniform in (z* for eq. (2), z for eq. (1))."""
    return problem.L_star if isinstance(problem, FractalProblem) else problem.L


@dataclass
class Row:
    """One line of the study table."""

    case: str
    backend: str
    nz: int
    dt: float
    reference: str  # "analytic" or "finest <backend> nz=..."
    error: float
    order: float | None = None  # filled on the finest row of each (case, backend)
    wall_time: float = math.nan
    steps: int = 0
    note: str = ""


def _solve(problem, method, nz, dt, t_eval, options, t_end: float = T_END):
    return solve(problem, t_end, method=method, nz=nz, dt=dt, t_eval=t_eval, **options)


def _refused(method: str, problem, t_eval) -> str | None:
    """The backend's own cost refusal at these output times (``refuses``), if any."""
    return refuses(backend(method), problem, np.asarray(t_eval, dtype=float))


def _variants(problem, t_eval=None) -> list[tuple[str, str, dict]]:
    out = []
    for m in numerical_methods(problem):
        if t_eval is not None and _refused(m, problem, t_eval) is not None:
            continue
        label, opts = m, {}
        if m in VARIANTS:
            _, opts = VARIANTS[m]
        out.append((label, m, opts))
    return out


#: two backends whose results differ by less than this (relative to the solution's scale) at
#: every common resolution agree to round-off: the same algebra, not independent checks
ROUNDOFF = 1e-12


@dataclass
class Setup:
    """What a study solves: end time, output times, and dt = t_end / (steps_per_cell nz)."""

    t_end: float = T_END
    times: tuple[float, ...] = TIMES
    steps_per_cell: float = T_END / DT_PER_CELL

    def dt(self, nz: int) -> float:
        """The physical step at ``nz`` cells (dt proportional to dz*)."""
        return self.t_end / (self.steps_per_cell * nz)


def _reference_backend(cname, labels, sols, nz_levels) -> str | None:
    """The backend whose two finest runs differ least (its own error estimate): the reference
    where no analytic solution exists."""
    best, best_diff = None, math.inf
    for label in labels:
        have = [nz for nz in nz_levels if (cname, label, nz) in sols]
        if len(have) < 2:
            continue
        diff = max_error(sols[(cname, label, have[-2])], sols[(cname, label, have[-1])])
        if diff < best_diff:
            best, best_diff = label, diff
    return best


def _study(cases: dict[str, FractalProblem | FractionalProblem], nz_levels: tuple[int, ...],
           progress: bool, setup: Setup | None = None):
    """Run every (case, backend, nz); return rows, the solutions and the references.

    Reference of a case: the analytic solution where it applies (and is affordable at these
    output times), else the run of the most accurate backend (:func:`_reference_backend`) at
    twice the finest nz -- the same reference for every backend of the case.
    """
    setup = setup or Setup()
    t_eval = np.asarray(setup.times, dtype=float)
    jobs = _jobs(cases, nz_levels, t_eval)
    _warm_up(jobs)
    sols, refused = _run_jobs(jobs, setup, t_eval, progress)
    refs, ref_names = _references(cases, sols, nz_levels, setup, t_eval)
    rows: list[Row] = []
    for cname, p in cases.items():
        for label, _m, _o in _variants(p, t_eval):
            rows += refused.get((cname, label), [])
            if cname in ref_names:
                rows += _error_rows(cname, p, label, sols, refs, ref_names[cname], nz_levels,
                                    setup)
    analytic = {k: v for k, v in refs.items() if ref_names.get(k[0]) == "analytic"}
    return rows, sols, analytic


def _jobs(cases: dict, nz_levels: tuple[int, ...], t_eval: np.ndarray) -> list[tuple]:
    """Every (case name, problem, backend label, method, options, nz) of the study."""
    jobs = []
    for cname, p in cases.items():
        for label, method, opts in _variants(p, t_eval):
            for nz in nz_levels:
                jobs.append((cname, p, label, method, opts, nz))
    return jobs


def _warm_up(jobs: list[tuple]) -> None:
    """One tiny run of each backend label: imports and first-call caches are not timed."""
    warm = {}
    for _c, p, label, method, opts, _nz in jobs:
        if label not in warm:
            warm[label] = solve(p, 1.0, method=method, nz=4, dt=0.5, t_eval=[1.0], **opts)


def _run_jobs(jobs: list[tuple], setup: Setup, t_eval: np.ndarray, progress: bool
              ) -> tuple[dict[tuple[str, str, int], Solution], dict[tuple[str, str], list[Row]]]:
    """Solve every job: the solutions by (case, label, nz) and the rows of the resolutions a
    backend refused (reported, not fatal) by (case, label)."""
    from tqdm import tqdm

    sols: dict[tuple[str, str, int], Solution] = {}
    bar = tqdm(jobs, desc="verify", unit="run", disable=not progress)
    refused: dict[tuple[str, str], list[Row]] = {}
    for cname, p, label, method, opts, nz in bar:
        bar.set_postfix_str(f"{cname} {label} nz={nz}", refresh=False)
        dt = setup.dt(nz)
        try:
            sols[(cname, label, nz)] = _solve(p, method, nz, dt, t_eval, opts, setup.t_end)
        except ValueError as err:
            log.warning("%s %s nz=%d refused: %s", cname, label, nz, err)
            refused.setdefault((cname, label), []).append(
                Row(cname, label, nz, dt, "-", math.nan, note=f"refused: {err}"))
    return sols, refused


def _references(cases: dict, sols: dict, nz_levels: tuple[int, ...], setup: Setup,
                t_eval: np.ndarray) -> tuple[dict[tuple[str, int], Solution], dict[str, str]]:
    """The reference solutions by (case, nz) and each case's reference name: the analytic
    solution at every nz where it applies, else the most accurate backend at twice the
    finest nz (no reference where no backend has two runs)."""
    refs: dict[tuple[str, int], Solution] = {}
    ref_names: dict[str, str] = {}
    for cname, p in cases.items():
        if "analytic" in available_methods(p) and _refused("analytic", p, t_eval) is None:
            for nz in sorted(set(nz_levels) | {PLOT_NZ, 200}):
                refs[(cname, nz)] = solve(p, setup.t_end, method="analytic", nz=nz,
                                          dt=setup.t_end, t_eval=t_eval)
            ref_names[cname] = "analytic"
            continue
        variants = {lab: (m, o) for lab, m, o in _variants(p, t_eval)}
        best = _reference_backend(cname, list(variants), sols, nz_levels)
        if best is None:
            continue
        nz_ref = 2 * max(nz_levels)
        m, o = variants[best]
        log.info("%s: no analytic solution; reference %s at nz=%d", cname, best, nz_ref)
        ref = _solve(p, m, nz_ref, setup.dt(nz_ref), t_eval, o, setup.t_end)
        refs[(cname, nz_ref)] = ref
        ref_names[cname] = f"{best} nz={nz_ref}"
    return refs, ref_names


def _error_rows(cname: str, p, label: str, sols: dict, refs: dict, ref_name: str,
                nz_levels: tuple[int, ...], setup: Setup) -> list[Row]:
    """The rows of one (case, backend): the max error against the reference at each nz it
    ran, the order (least-squares slope of log error vs log dz*) on the finest row."""
    rows: list[Row] = []
    errs, hs = [], []
    for nz in (nz for nz in nz_levels if (cname, label, nz) in sols):
        s = sols[(cname, label, nz)]
        ref = refs.get((cname, nz)) if ref_name == "analytic" else \
            refs[(cname, 2 * max(nz_levels))]
        err = max_error(s, ref)
        rows.append(Row(cname, label, nz, setup.dt(nz), ref_name, err,
                        wall_time=float(s.stats.get("wall_time", math.nan)),
                        steps=int(s.stats.get("steps", 0))))
        errs.append(err)
        hs.append(_l_star(p) / nz)
    if len(errs) >= 2 and min(errs) > 0:
        rows[-1].order = fit_order(hs, errs)
    return rows


def _agreement(cases, sols) -> list[dict]:
    """Max difference between every pair of backends at the finest common resolution, and
    whether they agree to round-off (``identical``: < ROUNDOFF x the solution's scale at every
    common resolution, i.e. the same algebra, not an independent check)."""
    out = []
    for cname, _p in cases.items():
        labels = sorted({lab for (c, lab, _nz) in sols if c == cname},
                        key=lambda lab: list(METHODS).index(lab) if lab in METHODS else 99)
        for i, a in enumerate(labels):
            for b in labels[i + 1:]:
                common = sorted(nz for (c, lab, nz) in sols if c == cname and lab == a
                                and (cname, b, nz) in sols)
                if not common:
                    continue
                diffs = [max_error(sols[(cname, a, nz)], sols[(cname, b, nz)]) for nz in common]
                scale = max(float(np.max(np.abs(sols[(cname, a, nz)].theta))) for nz in common)
                nz = common[-1]
                out.append({"case": cname, "a": a, "b": b, "nz": nz, "max_diff": diffs[-1],
                            "identical": bool(max(diffs) <= ROUNDOFF * max(scale, 1e-300))})
    return out


def summarize(rows: list[Row], agreement: list[dict] | None = None) -> list[dict]:
    """Each backend's own result per case: error at its finest resolution, observed order,
    wall time there, the reference, and the backends it agrees with to round-off."""
    agreement = agreement or []
    out = []
    for r in rows:
        if r.order is None:
            continue
        same = sorted({a["b"] if a["a"] == r.backend else a["a"] for a in agreement
                       if a["case"] == r.case and a["identical"]
                       and r.backend in (a["a"], a["b"])})
        out.append({"case": r.case, "backend": r.backend, "nz": r.nz, "error": r.error,
                    "order": r.order, "wall_time": r.wall_time, "reference": r.reference,
                    "identical_to": same})
    return out


def format_table(rows: list[Row], agreement: list[dict] | None = None) -> str:
    """The study table as markdown text (what ``rainslide verify`` prints): each backend's own
    error and observed order per case first, then every run, then the pairwise agreement."""
    summary = summarize(rows, agreement)
    lines = ["Each backend's own error (finest nz, max over nodes and output times) and observed "
             "order:", "",
             "| case | backend | nz | error (max) | vs | order | wall [s] | same algebra as |",
             "|---|---|---:|---:|---|---:|---:|---|"]
    for r in summary:
        wall = f"{r['wall_time']:.3f}" if math.isfinite(r["wall_time"]) else ""
        same = ", ".join(r["identical_to"]) or "-"
        lines.append(f"| {r['case']} | {r['backend']} | {r['nz']} | {r['error']:.3e} | "
                     f"{r['reference']} | {r['order']:.2f} | {wall} | {same} |")
    lines += ["", "Every run:", "",
              "| case | backend | nz | dt | error (max) | vs | order | wall [s] |",
              "|---|---|---:|---:|---:|---|---:|---:|"]
    for r in rows:
        order = f"{r.order:.2f}" if r.order is not None else ""
        err = f"{r.error:.2e}" if math.isfinite(r.error) else r.note
        wall = f"{r.wall_time:.3f}" if math.isfinite(r.wall_time) else ""
        lines.append(f"| {r.case} | {r.backend} | {r.nz} | {r.dt:.3g} | {err} | {r.reference} "
                     f"| {order} | {wall} |")
    if agreement:
        lines += ["", "Agreement between backends (finest common resolution; 'round-off': "
                  f"< {ROUNDOFF:g} x the solution's scale at every common nz, the same algebra, "
                  "not an independent check):", "",
                  "| case | backend A | backend B | nz | max abs diff | |",
                  "|---|---|---|---:|---:|---|"]
        for a in agreement:
            flag = "round-off: not independent" if a.get("identical") else ""
            lines.append(f"| {a['case']} | {a['a']} | {a['b']} | {a['nz']} | "
                         f"{a['max_diff']:.2e} | {flag} |")
    return "\n".join(lines) + "\n"


def plot_convergence(rows: list[Row], path: str | os.PathLike, title: str = "") -> Path:
    """Log-log convergence figure: per case one row of two panels, max error against nz and
    against wall time, one line per backend (PNG, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r.case for r in rows if math.isfinite(r.error)))
    fig, axes = plt.subplots(max(len(cases), 1), 2, figsize=(10, 3.2 * max(len(cases), 1)),
                             squeeze=False)
    for (ax_n, ax_w), cname in zip(axes, cases, strict=False):
        mine = [r for r in rows if r.case == cname and math.isfinite(r.error) and r.error > 0]
        ref = mine[0].reference if mine else ""
        for label in dict.fromkeys(r.backend for r in mine):
            rs = sorted((r for r in mine if r.backend == label), key=lambda r: r.nz)
            order = next((r.order for r in rs if r.order is not None), None)
            lab = label + (f" (order {order:.2f})" if order is not None else "")
            mk = _MARKERS.get(label, "x")
            ax_n.loglog([r.nz for r in rs], [r.error for r in rs], marker=mk, mfc="none",
                        label=lab)
            walls = [(r.wall_time, r.error) for r in rs if math.isfinite(r.wall_time)
                     and r.wall_time > 0]
            if walls:
                ax_w.loglog(*zip(*walls, strict=True), marker=mk, mfc="none", label=label)
        ax_n.set_xlabel("nz (cells)")
        ax_w.set_xlabel("wall time [s]")
        for ax in (ax_n, ax_w):
            ax.set_ylabel(f"max error vs {ref}" if ref else "max error")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=7)
        ax_n.set_title(cname, fontsize=9)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    log.info("wrote %s", path)
    return path


_MARKERS = {"abm": "^", "fipy": "s", "skfem": "o", "skfem-p2": "v", "caputo-abm": "D"}


def _plot(cases, sols, analytic, names, path: Path, title: str, nz_plot: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 8), sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, cname in zip(axes.ravel(), names, strict=False):
        p = cases[cname]
        ref = analytic.get((cname, 200))
        for j, t in enumerate(TIMES):
            c = colors[j % len(colors)]
            tlabel = f"t={t:g}"
            if ref is not None:
                ax.plot(ref.z, ref.theta[list(ref.t).index(t)], "-", color=c, lw=1.5,
                        label=tlabel + (" (analytic)" if j == 0 else ""))
                tlabel = None
            for k, (label, _m, _o) in enumerate(_variants(p)):
                s = sols.get((cname, label, nz_plot))
                if s is None:
                    continue
                mk = _MARKERS.get(label, "x")
                parts = [x for x in (tlabel if k == 0 else None,
                                     f"{label} nz={nz_plot}" if j == 0 else None) if x]
                ax.plot(s.z, s.theta[list(s.t).index(t)], marker=mk,
                        ls="none" if ref is not None else "-", color=c, ms=5, mfc="none",
                        alpha=0.9, lw=0.8, label=", ".join(parts) or None)
        ax.set_title(cname.split(" ", 1)[1])
        ax.set_xlabel("depth z")
        ax.set_ylabel(r"water content $\theta$")
        ax.set_xlim(0, p.L)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _write(out: Path, rows, agreement, header: str, constants: dict,
           tol_rows: list[dict] | None = None) -> list[Path]:
    table = format_table(rows, agreement)
    if tol_rows:
        table += "\n" + format_tolerance_table(tol_rows)
    md = out / "verify.md"
    md.write_text("# Verification study (rainslide verify)\n\n" + header + "\n\n" + table)
    js = out / "verify.json"
    js.write_text(json.dumps({
        "constants": constants,
        "summary": summarize(rows, agreement),
        "rows": [asdict(r) for r in rows],
        "agreement": agreement,
        **({"tolerance": tol_rows} if tol_rows else {}),
    }, indent=1, default=float))
    return [md, js]


def problem_setup(problem: FractalProblem | FractionalProblem, t_end: float) -> Setup:
    """The study's setup for a user's problem: output times t_end/4, t_end/2, 3t_end/4, t_end,
    and the standard study's ratio of steps to cells (dt proportional to dz*)."""
    if not (isinstance(t_end, (int, float)) and math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end={t_end!r} is invalid: t_end must be a finite number > 0")
    return Setup(t_end=float(t_end), times=tuple(float(t_end) * np.array([0.25, 0.5, 0.75, 1.0])))


def run_study(out_dir: str | os.PathLike, quick: bool = False, progress: bool = True,
              problem: FractalProblem | FractionalProblem | None = None,
              t_end: float | None = None, name: str = "problem") -> list[Path]:
    """Run the verification study and write its figures and tables.

    Without ``problem``: the paper's cases (Figs. 2-3, eqs. (2)-(5)); writes ``fig2.png``,
    ``fig3.png``, ``convergence.png``, ``verify.md`` and ``verify.json``. With ``problem`` (a
    user's, e.g. a hydro-only scene's, :func:`coupling.scene.files.load_scene`): that one case up to
    ``t_end`` (required then), with every backend of :func:`hydro.methods` for it, against the
    analytic solution if one applies, else against the most accurate backend's run at twice
    the finest nz; writes ``convergence.png``, ``verify.md``, ``verify.json``. Returns the
    paths; ``verify.md`` holds the table (:func:`format_table`) the CLI prints. ``quick`` uses
    three coarse resolutions only (nz = 10, 20, 40).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    nz_levels = NZ_LEVELS[:3] if quick else NZ_LEVELS
    if problem is None:
        return _paper_study(out, nz_levels, quick, progress)
    from .richards_problem import RichardsProblem

    if not isinstance(problem, (FractalProblem, FractionalProblem, RichardsProblem)):
        raise ValueError(f"problem={problem!r} is invalid: expected a FractalProblem, "
                         "FractionalProblem or RichardsProblem")
    if t_end is None:
        raise ValueError("t_end=None is invalid: a user problem needs its end time")
    return _user_study(out, nz_levels, progress, problem, t_end, name)


def _user_study(out: Path, nz_levels: tuple[int, ...], progress: bool, problem,
                t_end: float, name: str) -> list[Path]:
    """:func:`run_study` of a user's problem: convergence.png, verify.md, verify.json."""
    setup = problem_setup(problem, t_end)
    cases = {name: problem}
    rows, sols, _analytic = _study(cases, nz_levels, progress, setup)
    if not any(math.isfinite(r.error) for r in rows):
        raise ValueError(f"problem={problem!r} is invalid for the study: no backend "
                         "produced a comparable run")
    agreement = _agreement(cases, sols)
    paths = [plot_convergence(rows, out / "convergence.png",
                              f"{name}: max error, dt = t_end/({setup.steps_per_cell:g} nz)")]
    header = _user_header(problem, setup, name)
    constants = {"problem": repr(problem), "t_end": setup.t_end, "times": setup.times,
                 "steps_per_cell": setup.steps_per_cell, "nz_levels": list(nz_levels)}
    paths += _write(out, rows, agreement, header, constants)
    log.info("verification study of %s written to %s", name, out)
    return paths


def _user_header(problem, setup: Setup, name: str) -> str:
    """The text above a user problem's table: the problem, its times and how it is measured."""
    from .richards_problem import RichardsProblem

    return (f"Problem {name}: {problem}, t_end={setup.t_end}, output times "
            f"{setup.times}, dt = t_end/({setup.steps_per_cell:g} nz). Error: max over "
            "nodes and output times; order: least-squares slope of log error vs log "
            "dz*. Reference: the analytic solution where it applies, else the most "
            "accurate backend (smallest difference of its two finest runs) at twice the "
            "finest nz. Wall times are noisy."
            + (" richards: its sub-steps adapt inside each dt (its own control); a "
               "scene's hydro.noise is not part of this study."
               if isinstance(problem, RichardsProblem) else ""))


#: the tolerance of the error-control rows (:func:`tolerance_rows`): hydro.tolerance's default
TOLERANCE_RTOL = 1e-4
#: richards' tolerance under ``--quick`` (at 1e-4 it takes ~14 s: nz = 640, 20 480 sub-steps)
TOLERANCE_RTOL_QUICK_RICHARDS = 1e-3
#: the generated problems of the error-control rows (hydro.tolerance_cases; as
#: tests/test_tolerance.py: one fractal column with beta != 2, one fractional column)
TOLERANCE_SEEDS = {"fractal": 21, "fractional": 31}


def tolerance_rows(quick: bool = False) -> list[dict]:
    """Each backend solving a problem with an exact solution to a tolerance (``hydro.solve(...,
    rtol=TOLERANCE_RTOL)``): the tolerance asked, the error measured against the exact
    solution (between the nodes, at every output time t > 0: :func:`hydro.tolerance_cases.
    true_error`; richards: the Gardner infiltration of :mod:`hydro.richards_exact` at 1001
    depths), the estimate, the resolution chosen and the cost (every level's wall time).

    Problems: a generated fractal column (beta != 2; ``abm``, ``fipy``, ``skfem``,
    ``skfem-p2``, ``analytic``) against its series, a generated fractional column
    (``caputo-abm``) against its Mittag-Leffler expansion, and the study's Gardner column
    (``richards``). ``quick``: ``abm``, ``skfem``, ``caputo-abm`` and ``richards`` at
    ``TOLERANCE_RTOL_QUICK_RICHARDS``."""
    import time as _time
    import warnings

    from .richards_exact import GardnerInfiltration
    from .richards_problem import Gardner
    from .tolerance import ToleranceWarning
    from .tolerance_cases import generate, true_error

    fractal = generate("fractal", 1, seed=TOLERANCE_SEEDS["fractal"], rain_end=False)[0]
    fractional = generate("fractional", 1, seed=TOLERANCE_SEEDS["fractional"],
                          bottom_jump=False)[0]
    fractal_methods = ("abm", "skfem") if quick else ("abm", "fipy", "skfem", "skfem-p2",
                                                      "analytic")
    fp = fractal.problem
    jobs = [(f"fractal column (generated, beta={fp.beta:.3g}, alpha={fp.alpha:.3g})", fp,
             fractal.t_end, m, TOLERANCE_RTOL) for m in fractal_methods]
    jobs.append((f"fractional column (generated, alpha={fractional.problem.alpha:.3g})",
                 fractional.problem, fractional.t_end, "caputo-abm", TOLERANCE_RTOL))
    c = RICHARDS_CASE
    ex = GardnerInfiltration(Gardner(**RICHARDS_SOIL), c["L"], c["qA"], c["qB"], "free")
    jobs.append(("richards gardner (exact infiltration)", ex.problem(), float(max(c["times"])),
                 "richards", TOLERANCE_RTOL_QUICK_RICHARDS if quick else TOLERANCE_RTOL))
    rows = []
    for name, problem, t_end, method, rtol in jobs:
        t0 = _time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ToleranceWarning)
            sol = solve(problem, t_end, method=method, rtol=rtol)
        wall_all = _time.perf_counter() - t0
        st = sol.stats
        if method == "richards":
            z = np.linspace(0.0, problem.L, 1001)
            ratio = err = scale = 0.0
            for t in sol.t[1:]:
                ref = ex.theta(z, float(t))
                e = np.abs(sol.at(z, float(t)) - ref)
                ratio = max(ratio, float(np.max(e / (st["atol"] + rtol * np.abs(ref)))))
                err = max(err, float(np.max(e)))
                scale = max(scale, float(np.max(np.abs(ref))))
            rel, reference = err / scale, "Gardner exact"
        else:
            te = true_error(sol, problem, rtol, st["atol"])
            ratio, err, rel = te.ratio, te.absolute, te.relative
            reference = "series" if isinstance(problem, FractalProblem) else "Mittag-Leffler"
        rows.append({"problem": name, "backend": method, "rtol": rtol, "atol": st["atol"],
                     "error_estimate": st["error_estimate"], "tolerance_met":
                     bool(st["tolerance_met"]), "error": err, "error_relative": rel,
                     "error_ratio": ratio, "reference": reference, "nz": int(st["nz"]),
                     "dt": float(st["dt"]), "levels": len(st["refinements"]),
                     "wall_time": float(st["wall_time"]), "wall_time_with_estimate": wall_all})
        log.info("tolerance %s on %s: error %.3g (%.3g x the tolerance) in %.2f s", method,
                 name, err, ratio, st["wall_time"])
    return rows


def format_tolerance_table(rows: list[dict]) -> str:
    """The error-control rows (:func:`tolerance_rows`) as markdown text."""
    lines = ["Error control (hydro.solve(..., rtol=...); atol = rtol x max |theta|): the "
             "tolerance asked, the error measured against the exact solution (max between the "
             "nodes and over the output times t > 0; x tol: max of |error| / (atol + rtol "
             "|exact|), <= 1 within the tolerance), the estimate, the resolution chosen and "
             "the cost (every refinement level together):", "",
             "| problem | backend | rtol | error (max) | relative | x tol | estimate | met "
             "| nz | dt | levels | cost [s] | vs |",
             "|---|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['problem']} | {r['backend']} | {r['rtol']:g} | {r['error']:.2e} | "
                     f"{r['error_relative']:.2e} | {r['error_ratio']:.2f} | "
                     f"{r['error_estimate']:.2e} | {'yes' if r['tolerance_met'] else 'no'} | "
                     f"{r['nz']} | {r['dt']:.3g} | {r['levels']} | {r['wall_time']:.2f} | "
                     f"{r['reference']} |")
    return "\n".join(lines) + "\n"


def _paper_study(out: Path, nz_levels: tuple[int, ...], quick: bool,
                 progress: bool) -> list[Path]:
    """:func:`run_study` of the paper's cases: fig2.png, fig3.png, convergence.png,
    verify.md, verify.json."""
    cases = study_cases()
    rows, sols, analytic = _study(cases, nz_levels, progress)
    agreement = _agreement(cases, sols)
    rich, closure = richards_rows(quick)
    names2 = [c for c in cases if c.startswith("fig2")]
    names3 = [c for c in cases if c.startswith("fig3")]
    paths = [
        _plot(cases, sols, analytic, names2, out / "fig2.png",
              f"Fig. 2: beta=2, D={D}, a={A}, d=0, L={L}: analytic (lines) vs numerical "
              "(markers)", PLOT_NZ),
        _plot(cases, sols, analytic, names3, out / "fig3.png",
              f"Fig. 3: alpha=1, D={D} (or {POWER_LAW}), noise amplitude {NOISE.amplitude}",
              2 * PLOT_NZ),
        plot_convergence(rows + [r for r in rich if "space" in r.case],
                         out / "convergence.png", f"max error, dt = {DT_PER_CELL}/nz "
                         "(richards: dt = T/(2 nz^2))"),
    ]
    header = _paper_header(closure)
    rows = rows + rich
    tol_rows = tolerance_rows(quick)
    constants = {"L": L, "D": D, "a": A, "t_end": T_END, "times": TIMES,
                 "richards": {"soil": RICHARDS_SOIL, **RICHARDS_CASE,
                              "balance_closure_relative_max": closure},
                 "dt_per_cell": DT_PER_CELL, "nz_levels": list(nz_levels),
                 "noise": asdict(NOISE), "power_law": asdict(POWER_LAW)}
    paths += _write(out, rows, agreement, header, constants, tol_rows)
    log.info("verification study written to %s", out)
    return paths


def _paper_header(closure: float) -> str:
    """The text above the paper study's table: the constants, how errors and orders are
    measured, the Richards cases and their water balance ``closure``."""
    return (f"Constants: L={L}, D={D}, a={A}, d=0, t_end={T_END}, output times {TIMES}, "
            f"dt = {DT_PER_CELL}/nz, noise {NOISE}, power law {POWER_LAW}.\n"
            "Error: max over nodes and output times; order: least-squares slope of "
            "log error vs log dz* (on the finest row). Reference: the analytic solution "
            "where it applies, else the most accurate backend (smallest difference of its "
            "two finest runs) at twice the finest nz. Wall times are noisy.\n"
            f"richards (the classical Richards equation): Gardner soil {RICHARDS_SOIL}, "
            f"{RICHARDS_CASE}, free drainage, fixed sub-steps; against the exact solution "
            "(hydro.richards_exact); space order against dz at dt = T/(2 nz^2), time order "
            f"against dt at nz = {RICHARDS_NZ_TIME}; water balance closes to "
            f"{closure:.1e} (relative, worst run).")
