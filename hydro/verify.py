"""Cross-backend verification study: the paper's Fig. 2 and Fig. 3 cases, errors and orders.

``run_study(out_dir)`` (the CLI's ``rainslide verify``) solves the Fig. 2 cases (eq. (3)-(5):
beta = 2, constant D, no noise, alpha in {1, 3/4, 1/2, 1/3}) and the Fig. 3 cases (eq. (2) with
alpha = 1: beta = 2.5 with constant D, with noise, with D = D0 z^-gamma and noise; beta = 1.6)
with every applicable backend at several resolutions, and writes

* ``fig2.png`` -- analytic profiles theta(z) (solid lines) at several times, each numerical
  backend as markers, one panel per alpha, like the paper's Fig. 2;
* ``fig3.png`` -- the four Fig. 3 panels with all backends overlaid (analytic where it exists);
* ``verify.md`` / ``verify.json`` -- per case, backend and resolution: the max-norm error
  (against the analytic solution, or against the same backend's finest run where no analytic
  solution exists), the observed order (least-squares slope of log error against log dz*) and
  the wall time.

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
from .result import Solution
from .solve import METHODS, solve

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
    """Backends of the registry (``hydro.solve.METHODS``) that are installed and apply.

    Same as :func:`hydro.methods` except that a backend whose own module is absent (not yet
    written) is left out instead of raising; an ImportError *inside* a backend still raises.
    """
    out = []
    for name, module in METHODS.items():
        try:
            backend = importlib.import_module(module)
        except ModuleNotFoundError as err:
            if err.name == module:
                log.debug("backend %s (%s) is not installed", name, module)
                continue
            raise
        if backend.applies(problem) is None:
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


def _solve(problem, method, nz, dt, t_eval, options):
    return solve(problem, T_END, method=method, nz=nz, dt=dt, t_eval=t_eval, **options)


def _variants(problem) -> list[tuple[str, str, dict]]:
    out = []
    for m in numerical_methods(problem):
        label, opts = m, {}
        if m in VARIANTS:
            _, opts = VARIANTS[m]
        out.append((label, m, opts))
    return out


def _study(cases: dict[str, FractalProblem | FractionalProblem], nz_levels: tuple[int, ...],
           progress: bool):
    """Run every (case, backend, nz); return rows and the solutions kept for the plots."""
    from tqdm import tqdm

    t_eval = np.asarray(TIMES)
    jobs = []
    for cname, p in cases.items():
        for label, method, opts in _variants(p):
            for nz in nz_levels:
                jobs.append((cname, p, label, method, opts, nz))
    rows: list[Row] = []
    sols: dict[tuple[str, str, int], Solution] = {}
    warm = {}
    for _c, p, label, method, opts, _nz in jobs:  # imports and first-call caches: not timed
        if label not in warm:
            warm[label] = solve(p, 1.0, method=method, nz=4, dt=0.5, t_eval=[1.0], **opts)
    bar = tqdm(jobs, desc="verify", unit="run", disable=not progress)
    for cname, p, label, method, opts, nz in bar:
        bar.set_postfix_str(f"{cname} {label} nz={nz}", refresh=False)
        dt = DT_PER_CELL / nz
        try:
            sols[(cname, label, nz)] = _solve(p, method, nz, dt, t_eval, opts)
        except ValueError as err:  # a backend refusing a resolution is reported, not fatal
            log.warning("%s %s nz=%d refused: %s", cname, label, nz, err)
            rows.append(Row(cname, label, nz, dt, "-", math.nan, note=f"refused: {err}"))
    analytic: dict[tuple[str, int], Solution] = {}
    for cname, p in cases.items():
        if "analytic" not in available_methods(p):
            continue
        for nz in sorted(set(nz_levels) | {PLOT_NZ, 200}):
            analytic[(cname, nz)] = solve(p, T_END, method="analytic", nz=nz, dt=T_END,
                                          t_eval=t_eval)
    for cname, p in cases.items():
        for label, _m, _o in _variants(p):
            have = [nz for nz in nz_levels if (cname, label, nz) in sols]
            if not have:
                continue
            errs, hs = [], []
            finest = max(have)
            for nz in have:
                s = sols[(cname, label, nz)]
                if (cname, nz) in analytic:
                    ref_name, err = "analytic", max_error(s, analytic[(cname, nz)])
                elif nz == finest:
                    continue
                else:
                    ref_name = f"finest {label} nz={finest}"
                    err = max_error(s, sols[(cname, label, finest)])
                rows.append(Row(cname, label, nz, DT_PER_CELL / nz, ref_name, err,
                                wall_time=float(s.stats.get("wall_time", math.nan)),
                                steps=int(s.stats.get("steps", 0))))
                errs.append(err)
                hs.append(_l_star(p) / nz)
            if len(errs) >= 2 and min(errs) > 0:
                rows[-1].order = fit_order(hs, errs)
    return rows, sols, analytic


def _agreement(cases, sols) -> list[dict]:
    """Max difference between every pair of backends at the finest common resolution."""
    out = []
    for cname, p in cases.items():
        labels = [lab for lab, _m, _o in _variants(p)]
        for i, a in enumerate(labels):
            for b in labels[i + 1:]:
                common = [nz for (c, lab, nz) in sols if c == cname and lab == a
                          and (cname, b, nz) in sols]
                if not common:
                    continue
                nz = max(common)
                diff = max_error(sols[(cname, a, nz)], sols[(cname, b, nz)])
                out.append({"case": cname, "a": a, "b": b, "nz": nz, "max_diff": diff})
    return out


def format_table(rows: list[Row], agreement: list[dict] | None = None) -> str:
    """The study table as markdown text (what ``rainslide verify`` prints)."""
    lines = ["| case | backend | nz | dt | error (max) | vs | order | wall [s] |",
             "|---|---|---:|---:|---:|---|---:|---:|"]
    for r in rows:
        order = f"{r.order:.2f}" if r.order is not None else ""
        err = f"{r.error:.2e}" if math.isfinite(r.error) else r.note
        wall = f"{r.wall_time:.3f}" if math.isfinite(r.wall_time) else ""
        lines.append(f"| {r.case} | {r.backend} | {r.nz} | {r.dt:.3g} | {err} | {r.reference} "
                     f"| {order} | {wall} |")
    if agreement:
        lines += ["", "Agreement between backends (finest common resolution):", "",
                  "| case | backend A | backend B | nz | max abs diff |",
                  "|---|---|---|---:|---:|"]
        for a in agreement:
            lines.append(f"| {a['case']} | {a['a']} | {a['b']} | {a['nz']} | "
                         f"{a['max_diff']:.2e} |")
    return "\n".join(lines) + "\n"


_MARKERS = {"abm": "^", "fipy": "s", "skfem": "o", "caputo-abm": "D"}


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


def run_study(out_dir: str | os.PathLike, quick: bool = False, progress: bool = True
              ) -> list[Path]:
    """Run the verification study of Figs. 2-3 (eqs. (2)-(5)) and write its figures and table.

    Writes ``fig2.png``, ``fig3.png``, ``verify.md`` and ``verify.json`` into ``out_dir``
    (created if needed) and returns their paths; ``verify.md`` holds the table
    (:func:`format_table`) the CLI prints. ``quick`` uses three coarse resolutions only.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cases = study_cases()
    nz_levels = NZ_LEVELS[:3] if quick else NZ_LEVELS
    rows, sols, analytic = _study(cases, nz_levels, progress)
    agreement = _agreement(cases, sols)
    names2 = [c for c in cases if c.startswith("fig2")]
    names3 = [c for c in cases if c.startswith("fig3")]
    paths = [
        _plot(cases, sols, analytic, names2, out / "fig2.png",
              f"Fig. 2: beta=2, D={D}, a={A}, d=0, L={L}: analytic (lines) vs numerical "
              "(markers)", PLOT_NZ),
        _plot(cases, sols, analytic, names3, out / "fig3.png",
              f"Fig. 3: alpha=1, D={D} (or {POWER_LAW}), noise amplitude {NOISE.amplitude}",
              2 * PLOT_NZ),
    ]
    table = format_table(rows, agreement)
    md = out / "verify.md"
    md.write_text("# Verification study (rainslide verify)\n\n"
                  f"Constants: L={L}, D={D}, a={A}, d=0, t_end={T_END}, output times {TIMES}, "
                  f"dt = {DT_PER_CELL}/nz, noise {NOISE}, power law {POWER_LAW}.\n"
                  "Error: max over nodes and output times; order: least-squares slope of "
                  "log error vs log dz* (on the finest row). Wall times are noisy.\n\n" + table)
    js = out / "verify.json"
    js.write_text(json.dumps({
        "constants": {"L": L, "D": D, "a": A, "t_end": T_END, "times": TIMES,
                      "dt_per_cell": DT_PER_CELL, "nz_levels": list(nz_levels),
                      "noise": asdict(NOISE), "power_law": asdict(POWER_LAW)},
        "rows": [asdict(r) for r in rows],
        "agreement": agreement,
    }, indent=1, default=float))
    paths += [md, js]
    log.info("verification study written to %s", out)
    return paths
