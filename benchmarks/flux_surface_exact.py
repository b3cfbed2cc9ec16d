"""The flux surface against its exact solutions: the errors of ``tests/test_flux_surface.py``.

Regenerates the table "Exact solutions used as tests" of docs/model/hydrology.md (``--docs``
writes table ``flux-surface-exact`` there). The cases are those of the tests (which assert
bounds and print nothing): a semi-infinite column (L = 1, D = 0.01, theta(z, 0) = 0),
i = 0.5, t = 0.2, nz = 20, 40, 80, successive orders log2(e_n / e_2n):

* alpha = 1, beta = 2, eqs. (1) and (2): max error over the column against
  2 i sqrt(t/D) ierfc(z / (2 sqrt(D t))); abm at dt = t/nz, caputo-abm at dt = 5 t/nz²;
* eq. (2), q* = (i/alpha) t*^(1/alpha - 1): the surface value's error, alpha = 0.5, beta = 3
  and alpha = 0.7, beta = 2, dt* = t*/nz;
* eq. (1), beta = 2, alpha = 0.6, q_c = D^alpha R: the surface value's error, dt = 5 t/nz²;
* ponding (alpha = 1, beta = 2, theta_s - theta_r = 1): the first output (every dt = 2e-4,
  nz = 160) at which the surface has ponded, against t_p = pi D ((theta_s - theta_r)/2i)², and
  the runoff's share of the rain by t = 0.2, both backends.

Writes ``benchmarks/results/flux_surface_exact.json``.

    python benchmarks/flux_surface_exact.py [--docs]  # ~10-30 s
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.special import erfc, gamma

from hydro import FractalProblem, FractionalProblem, Soil, Stepper

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "python benchmarks/flux_surface_exact.py --docs"
I, D, T = 0.5, 0.01, 0.2
NZ = (20, 40, 80)
METHODS = ("abm", "caputo-abm")


def ierfc(x):
    return np.exp(-x * x) / math.sqrt(math.pi) - x * erfc(x)


def orders(errs) -> list[float]:
    errs = np.asarray(errs)
    return [float(o) for o in np.log2(errs[:-1] / errs[1:])]


def constant_flux(method: str) -> list[float]:
    """alpha = 1, beta = 2: max error over the column at t = 0.2 against the erfc solution."""
    P = FractalProblem if method == "abm" else FractionalProblem
    errs = []
    for nz in NZ:
        pb = P(L=1.0, D=D, alpha=1.0, beta=2.0, a=I, surface_condition="flux")
        dt = T / nz if method == "abm" else 5 * T / nz**2  # caputo: backward Euler at alpha 1
        st = Stepper(method, pb, nz=nz, dt=dt, t_end=T)
        st.advance(T)
        exact = 2 * I * math.sqrt(T / D) * ierfc(st.z / (2 * math.sqrt(D * T)))
        errs.append(float(np.max(np.abs(st.theta[0] - exact))))
    return errs


def fractal_flux(alpha: float, beta: float) -> list[float]:
    """eq. (2): the surface value's error against (i/alpha) Gamma(1/alpha) t*^(1/alpha - 1/2)
    / (sqrt(D) Gamma(1/alpha + 1/2))."""
    ts, p = T**alpha, 1 / alpha
    exact = (I / alpha) * gamma(p) * ts ** (p - 0.5) / (math.sqrt(D) * gamma(p + 0.5))
    errs = []
    for nz in NZ:
        pb = FractalProblem(L=1.0, D=D, alpha=alpha, beta=beta, a=I, surface_condition="flux")
        st = Stepper("abm", pb, nz=nz, dt=ts / nz)
        st.advance(T)
        errs.append(float(abs(st.theta[0, 0] - exact)))
    return errs


def caputo_flux(alpha: float = 0.6) -> list[float]:
    """eq. (1), beta = 2: the surface value's error against i t^(1 - alpha/2) / (sqrt(D)
    Gamma(2 - alpha/2))."""
    exact = I * T ** (1 - alpha / 2) / (math.sqrt(D) * gamma(2 - alpha / 2))
    errs = []
    for nz in NZ:
        pb = FractionalProblem(L=1.0, D=D, alpha=alpha, beta=2.0, a=I, surface_condition="flux")
        st = Stepper("caputo-abm", pb, nz=nz, dt=5 * T / nz**2, t_end=T)
        st.advance(T)
        errs.append(float(abs(st.theta[0, 0] - exact)))
    return errs


def ponding(method: str, cap: float = 1.0, dt: float = 2e-4, nz: int = 160) -> dict:
    """The first output at which the surface has ponded, and the runoff's share by t = 0.2."""
    P = FractalProblem if method == "abm" else FractionalProblem
    pb = P(L=1.0, D=D, alpha=1.0, beta=2.0, a=I, surface_condition="flux",
           soil=Soil(0.0, cap))
    st = Stepper(method, pb, nz=nz, dt=dt, t_end=T)
    seen = None
    for t in np.arange(1, int(round(T / dt)) + 1) * dt:
        st.advance(float(t))
        if seen is None and st.stats()["switches"] > 0:
            seen = float(t)
    b = st.balance()
    return {"first_ponded_output": seen, "previous_output": seen - dt,
            "runoff_share": float(b["runoff"][0] / b["offered"][0]),
            "t_p": math.pi * D * (cap / (2 * I)) ** 2}


def fmt_orders(errs) -> str:
    return ", ".join(f"{o:.2f}" for o in orders(errs))


def rows_of(res: dict) -> list[list[str]]:
    c = res["constant_flux"]
    cells = {m: (", ".join(f"{e:.3g}" for e in c[m]), fmt_orders(c[m])) for m in METHODS}
    if cells["abm"] == cells["caputo-abm"]:
        const = f"max error {cells['abm'][0]}: order {cells['abm'][1]} (abm and caputo-abm)"
    else:
        const = "; ".join(f"{m}: max error {cells[m][0]}, order {cells[m][1]}" for m in METHODS)
    f = res["fractal_flux"]
    fractal = "; ".join(f"α = {k.split(',')[0]}, β = {k.split(',')[1]}: orders "
                        f"{fmt_orders(v)}" for k, v in f.items())
    p = res["ponding"]
    first = {m: f"({p[m]['previous_output']:.4g}, {p[m]['first_ponded_output']:.4g}]"
             for m in METHODS}
    share = {m: f"{100 * p[m]['runoff_share']:.0f} %" for m in METHODS}
    if len(set(first.values())) == 1 and len(set(share.values())) == 1:
        pond = (f"first ponded output in {first['abm']} (dt = 2e-4, nz = 160), both backends; "
                f"runoff {share['abm']} of the rain by t = 0.2")
    else:
        pond = "; ".join(f"{m}: first ponded output in {first[m]}, runoff {share[m]} of the "
                         f"rain by t = 0.2" for m in METHODS) + " (dt = 2e-4, nz = 160)"
    t_p = p["abm"]["t_p"]
    return [
        ["α = 1, β = 2, eqs. (1) and (2)",
         "θ = 2i √(t/D) ierfc(z/(2√(Dt))), θ(0,t) = 2i √(t/(πD))", const],
        ["eq. (2), any α, β: q* = (i/α) t*^{1/α−1}",
         "θ(0,t*) = (i/α) Γ(1/α) t*^{1/α−1/2} / (√D Γ(1/α+1/2)) (surface value of a power-law "
         "flux c t*^ν: c Γ(ν+1) t*^{ν+1/2}/(√D Γ(ν+3/2)))", fractal],
        ["eq. (1), β = 2, any α: q_c = D^α R",
         "Laplace: θ̂(0,s) = q̂_c/(√D s^{α/2}) = i s^{α/2−2}/√D, so θ(0,t) = i t^{1−α/2}/(√D "
         "Γ(2−α/2))", f"α = 0.6: orders {fmt_orders(res['caputo_flux'])}"],
        ["ponding time, α = 1, β = 2",
         f"2i √(t_p/(πD)) = θ_s − θ_r: t_p = πD((θ_s−θ_r)/2i)² = {t_p:.3g} (θ_s − θ_r = 1)", pond],
    ]


HEADER = ["case", "exact", "measured (D = 0.01, i = 0.5, t = 0.2, nz = 20, 40, 80)"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    load = doc_tables.load_average()
    t0 = time.perf_counter()
    res = {"constant_flux": {m: constant_flux(m) for m in METHODS},
           "fractal_flux": {f"{a:g},{b:g}": fractal_flux(a, b) for a, b in ((0.5, 3.0),
                                                                           (0.7, 2.0))},
           "caputo_flux": caputo_flux(),
           "ponding": {m: ponding(m) for m in METHODS}}
    wall = time.perf_counter() - t0
    rows = rows_of(res)
    print(doc_tables.markdown_table(HEADER, rows))
    print(f"\nwall time {wall:.0f} s")
    doc_tables.save_json("flux_surface_exact.json", {**res, "nz": NZ, "wall_time_s": wall},
                         load)
    if args.docs:
        doc_tables.write_table(doc_tables.DOCS / "model" / "hydrology.md", "flux-surface-exact",
                               rows, HEADER, COMMAND, doc_tables.caption(load=load))


if __name__ == "__main__":
    main()
