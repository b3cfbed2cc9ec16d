"""Observed orders of method "caputo-abm" (the fractional eq. 1) on manufactured solutions.

Regenerates the two order tables of docs/model/fractional.md, "Measured" (tables
``caputo-space-orders`` and ``caputo-time-orders``; ``--docs`` writes them there):

* space: theta = t (a + (d_rate - a) step(z)), step = (1 + erf((z - 1/2) / 0.08)) / 2, linear in
  t so the L1 rule is exact in time; the source is the Caputo derivative minus D times the Riesz
  derivative in closed form (d^beta/d|x|^beta erf(x) = -(2/pi) 4^s Gamma(s + 1/2) x
  1F1(s + 1/2; 3/2; -x^2), s = beta/2); alpha = 0.6, D = 0.05, dt = 0.05, error at t = 1,
  nz = 20, 40, 80, 160: successive orders log2(e_n / e_2n), expected 2;
* time: the semi-discrete theta_i = t^2 sin^2(pi z_i) with the source built from the discrete
  Riesz matrix (only the time error remains); beta = 1.5, nz = 16, dt = 0.1 ... 0.00625, error
  at t = 1: successive orders, expected 2 - alpha.

The source enters through ``hydro.solve(..., _source=f)`` (a test-only hook of the caputo core).

    python benchmarks/caputo_orders.py [--docs]  # ~5 s
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.special import erf, gamma, hyp1f1

import hydro
from hydro.problems import FractionalProblem
from hydro.riesz import riesz_dirichlet

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "python benchmarks/caputo_orders.py --docs"
BETAS = (1.1, 1.3, 1.5, 1.7, 1.9, 2.0)
ALPHAS = (0.1, 0.25, 0.5, 0.75, 0.9, 1.0)

WIDTH = 0.08


def riesz_erf(x, beta):
    """d^beta/d|x|^beta of erf(x), closed form."""
    s = beta / 2
    return -2 / math.pi * 4**s * gamma(s + 0.5) * x * hyp1f1(s + 0.5, 1.5, -x**2)


def step(z):
    return 0.5 * (1 + erf((z - 0.5) / WIDTH))


def riesz_step(z, beta):
    return 0.5 * riesz_erf((z - 0.5) / WIDTH, beta) * WIDTH**-beta


def successive(errs) -> np.ndarray:
    e = np.asarray(errs)
    return np.log2(e[:-1] / e[1:])


def space_orders(beta: float, a: float = 1.0, d_rate: float = 0.4, alpha: float = 0.6):
    pb = FractionalProblem(L=1.0, D=0.05, alpha=alpha, beta=beta, a=a, d_rate=d_rate)

    def src(z, t):
        return (t**(1 - alpha) / math.gamma(2 - alpha) * (a + (d_rate - a) * step(z))
                - pb.D * t * (d_rate - a) * riesz_step(z, beta))

    errs = []
    for nz in (20, 40, 80, 160):
        sol = hydro.solve(pb, 1.0, method="caputo-abm", nz=nz, dt=0.05, t_eval=[1.0],
                          _source=src)
        errs.append(np.max(np.abs(sol.theta[-1] - (a + (d_rate - a) * step(sol.z)))))
    return successive(errs)


def time_orders(alpha: float, beta: float = 1.5, nz: int = 16):
    pb = FractionalProblem(L=1.0, D=1.0, alpha=alpha, beta=beta, a=0.0)
    z = np.linspace(0, 1, nz + 1)
    phi = np.sin(np.pi * z)**2
    A, _, _ = riesz_dirichlet(nz, 1 / nz, beta)
    a_phi = np.concatenate([[0.0], A @ phi[1:-1], [0.0]])

    def src(zz, t):
        return 2 / math.gamma(3 - alpha) * t**(2 - alpha) * phi[:zz.size] - t**2 * a_phi[:zz.size]

    errs = []
    for dt in (0.1, 0.05, 0.025, 0.0125, 0.00625):
        sol = hydro.solve(pb, 1.0, method="caputo-abm", nz=nz, dt=dt, t_eval=[1.0], _source=src)
        errs.append(np.max(np.abs(sol.theta[-1] - phi)))
    return successive(errs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    load = doc_tables.load_average()
    space_header = ["β", *(str(b) for b in BETAS)]
    space = [["orders", *(", ".join(f"{o:.2f}" for o in space_orders(b)) for b in BETAS)]]
    print("Space (alpha 0.6, nz 20 -> 160), successive orders\n")
    print(doc_tables.markdown_table(space_header, space))
    time_header = ["α", *(str(a) for a in ALPHAS)]
    times = [["last order", *(f"{time_orders(a)[-1]:.2f}" for a in ALPHAS)]]
    print("\nTime (beta 1.5, nz 16, dt 0.1 -> 0.00625), last successive order (2 - alpha)\n")
    print(doc_tables.markdown_table(time_header, times))
    if args.docs:
        doc = doc_tables.DOCS / "model" / "fractional.md"
        cap = doc_tables.caption(load=load)
        doc_tables.write_table(doc, "caputo-space-orders", space, space_header, COMMAND, cap)
        doc_tables.write_table(doc, "caputo-time-orders", times, time_header, COMMAND, cap)


if __name__ == "__main__":
    main()
