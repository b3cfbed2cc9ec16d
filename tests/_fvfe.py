"""Helpers shared by the FiPy / scikit-fem test modules (not a test module itself)."""

import numpy as np

from hydro import FractalProblem, Noise, PowerLaw


def order(ns, errs) -> float:
    """Observed order: minus the least-squares slope of log(error) against log(resolution)."""
    return -np.polyfit(np.log(ns), np.log(errs), 1)[0]


def forced_problem(**kw) -> FractalProblem:
    """A column with no analytic solution: D = D0 z^-gamma, noise, a rain end, both bottom terms."""
    base = dict(L=1.0, D=PowerLaw(1.0, 0.5), alpha=0.75, beta=2.5, a=1.0, d=0.2, d_rate=0.5,
                noise=Noise(2.0, seed=3), rain_duration=0.1)
    base.update(kw)
    return FractalProblem(**base)
