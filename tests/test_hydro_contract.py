"""Every registered hydrology backend against the backend contract (hydro.contract): the module's
attributes and a core it builds on a small problem it applies to; the one registry; StepFailed."""

from __future__ import annotations

import importlib
import inspect
import math
import pickle

import numpy as np
import pytest

import hydro
from hydro import contract, registry
from hydro.richards import RichardsConvergenceError
from hydro.stepper import column_nodes

DEG = math.pi / 180
GARDNER = hydro.Gardner(theta_r=0.05, theta_s=0.45, alpha=2.0, Ks=1.0)

#: per backend: a small problem it applies to, the step dt* its core is built with
PROBLEMS = {
    "analytic": (hydro.FractalProblem(L=10.0, D=100.0, alpha=0.9, beta=2.5, a=1.0,
                                      rain_duration=0.5), 0.01),
    "abm": (hydro.FractalProblem(L=10.0, D=100.0, alpha=1.0, beta=2.5, a=1.0,
                                 rain_duration=0.5), 0.01),
    "fipy": (hydro.FractalProblem(L=10.0, D=100.0, alpha=1.0, beta=2.5, a=1.0,
                                  rain_duration=0.5), 0.01),
    "skfem": (hydro.FractalProblem(L=10.0, D=100.0, alpha=1.0, beta=2.5, a=1.0,
                                   rain_duration=0.5), 0.01),
    "skfem-p2": (hydro.FractalProblem(L=10.0, D=100.0, alpha=1.0, beta=2.5, a=1.0,
                                      rain_duration=0.5), 0.01),
    "caputo-abm": (hydro.FractionalProblem(L=1.0, D=1.0, alpha=0.8, beta=1.8, a=1.0,
                                           rain_duration=0.5), 0.01),
    "richards": (hydro.RichardsProblem(L=1.0, soil=GARDNER, h0=-1.0,
                                       rain=[(0.0, 0.5), (0.3, 0.0)]), 0.01),
    "iverson": (hydro.SlopeProblem(slope=31 * DEG, z_max=2.0, water_table=1.2, Ks=1e-5,
                                   D0=2e-5, theta_s=0.4), 60.0),
    "srivastava-yeh": (hydro.SlopeProblem(slope=35 * DEG, z_max=2.5, water_table=2.0, Ks=2e-5,
                                          D0=5e-5, theta_s=0.4, theta_r=0.05, alpha=3.5,
                                          Iz=2e-7, base="finite",
                                          rain=[(0.0, 1e-5), (3600.0, 3e-5), (5400.0, 0.0)]),
                       60.0),
}
NZ = 12


def test_every_registered_backend_has_a_contract_problem():
    assert set(PROBLEMS) == set(hydro.METHODS)


def test_one_registry():
    """hydro.METHODS, hydro.solve's and hydro.stepper's backend() are the registry's."""
    solve_module = importlib.import_module("hydro.solve")  # hydro.solve is the function
    stepper_module = importlib.import_module("hydro.stepper")

    assert hydro.METHODS is registry.METHODS is solve_module.METHODS
    assert stepper_module.backend is registry.backend
    with pytest.raises(ValueError, match=r"method='nope' is invalid: method must be one of"):
        registry.backend("nope")


@pytest.mark.parametrize("method", sorted(hydro.METHODS))
def test_module_satisfies_the_backend_protocol(method):
    mod = registry.backend(method)
    assert isinstance(mod, contract.Backend)
    for flag in contract.FLAGS:
        assert type(getattr(mod, flag)) is bool, f"{method}.{flag} is not a bool"
    assert mod.BATCHED is True  # the driver steps one core of every column
    params = inspect.signature(mod.make_core).parameters
    names = list(params)
    assert names[:4] == list(contract.MAKE_CORE_PARAMETERS[:4])
    for kw in contract.MAKE_CORE_PARAMETERS[4:]:
        assert params[kw].kind is inspect.Parameter.KEYWORD_ONLY, f"{method}: {kw}"
    assert params["t_end"].default is None
    if hasattr(mod, "refuses"):
        assert isinstance(mod, contract.Refusing)
        assert list(inspect.signature(mod.refuses).parameters) == ["problem", "t_eval"]
    problem, _ = PROBLEMS[method]
    assert registry.why_not(mod, problem) is None


def _core(method):
    mod = registry.backend(method)
    problem, dt = PROBLEMS[method]
    zstar, z = column_nodes(problem, NZ)
    return mod.make_core(problem, zstar, z, None, dt=dt, t_end=40 * dt), dt


@pytest.mark.parametrize("method", sorted(hydro.METHODS))
def test_core_satisfies_the_core_protocol(method):
    core, dt = _core(method)
    assert isinstance(core, contract.Core)
    assert core.tstar == 0.0
    theta = np.asarray(core.theta)
    assert theta.ndim == 2 and theta.shape[0] == NZ + 1 and theta.shape[1] >= 1
    core.step(dt)
    assert core.tstar == pytest.approx(dt, rel=1e-12)
    saved = core.state()
    for key, value in saved.items():
        assert isinstance(key, str)
        assert isinstance(value, (np.ndarray, int, float, bool, str, type(None), dict, list,
                                  tuple)), f"{method}: state[{key!r}] is {type(value)}"
    assert not {"time", "steps", "k"} & set(saved), "the driver's keys"
    core.step(2 * dt)
    after = np.array(core.theta, copy=True)
    core.load_state(saved)
    assert core.tstar == pytest.approx(dt, rel=1e-12)
    core.step(2 * dt)
    np.testing.assert_array_equal(np.asarray(core.theta), after)  # bit-identical resume
    assert isinstance(core.stats(), dict)
    # the optional members, where present, are the contract's
    optional = {"check_stability": contract.Stable, "balance": contract.Balanced,
                "theta_at": contract.ExactAt}
    for name, proto in optional.items():
        if hasattr(core, name):
            assert isinstance(core, proto), f"{method}: {name}"
    if getattr(core, "psi", None) is not None:
        assert isinstance(core, contract.PressureHead)
        assert np.shape(core.psi) == np.shape(core.theta)
    if hasattr(core, "balance"):
        b = core.balance()
        assert all(np.shape(v) == (theta.shape[1],) for v in b.values())


def test_step_failed_is_the_one_class_drivers_catch():
    """richards' error is a StepFailed (and still a RuntimeError), picklable with its fields."""
    assert issubclass(RichardsConvergenceError, hydro.StepFailed)
    assert issubclass(hydro.StepFailed, RuntimeError)
    err = RichardsConvergenceError("no convergence", time=0.5, column=3)
    back = pickle.loads(pickle.dumps(err))
    assert (type(back), str(back), back.time, back.column, back.method) == (
        RichardsConvergenceError, "no convergence", 0.5, 3, "richards")


def test_richards_raises_step_failed_at_dt_min():
    problem = hydro.RichardsProblem(L=1.0, soil=GARDNER, h0=-1.0, rain=[(0.0, 3.0)])
    st = hydro.Stepper("richards", problem, nz=8, dt=0.1, max_iter=1, dt_min=0.05,
                       dt_init=0.1)
    with pytest.raises(hydro.StepFailed, match=r"richards: no convergence at t=0 ") as info:
        st.advance(0.1)
    assert info.value.method == "richards" and info.value.time == 0.0


def test_abm_iterate_failure_is_step_failed_and_floating_point_error():
    from hydro import abm

    assert issubclass(abm.ABMStepFailed, hydro.StepFailed)
    assert issubclass(abm.ABMStepFailed, FloatingPointError)  # what callers caught before
