"""Helpers shared by the FiPy / scikit-fem test modules."""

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


def lattice_problem(**kw) -> FractalProblem:
    """alpha = 1 (t* = t), a rain end between lattice nodes, power-law D, both bottom terms."""
    base = dict(L=1.5, D=PowerLaw(0.8, 0.4), alpha=1.0, beta=2.5, a=1.0, d=0.2, d_rate=0.3,
                rain_duration=0.237)
    base.update(kw)
    return FractalProblem(**base)


def core_for(method: str, problem: FractalProblem, nz: int, noises, **options):
    """A fresh stepper core of ``method`` on the uniform z* nodes (hydro.stepper.column_nodes)."""
    from hydro.registry import backend
    from hydro.stepper import column_nodes

    zstar, z = column_nodes(problem, nz)
    return backend(method).make_core(problem, zstar, z, noises, dt=0.01, **options)


def is_plain(state: dict) -> bool:
    """A checkpointable state: numpy arrays of numbers and Python scalars only (no objects)."""
    for v in state.values():
        if isinstance(v, np.ndarray):
            if v.dtype.kind not in "biuf":
                return False
        elif not isinstance(v, (bool, int, float)):
            return False
    return True


def round_trip(method: str, problem: FractalProblem, nodes: np.ndarray, split: int, nz: int,
               noises=None, **options) -> None:
    """Steps to ``nodes[split]``, state, fresh core, load_state, the rest == straight through."""
    straight = core_for(method, problem, nz, noises, **options)
    first = core_for(method, problem, nz, noises, **options)
    for t in nodes[1:]:
        straight.step(float(t))
    for t in nodes[1:split + 1]:
        first.step(float(t))
    saved = first.state()
    assert is_plain(saved), saved
    again = core_for(method, problem, nz, noises, **options)
    again.load_state(saved)
    for t in nodes[split + 1:]:
        again.step(float(t))
    np.testing.assert_array_equal(again.theta, straight.theta)
    assert again.tstar == straight.tstar
    assert again.stats() == straight.stats()


def batch_equals_single_columns(method: str, problem: FractalProblem, nodes: np.ndarray,
                                noises, nz: int, **options) -> None:
    """One core stepping len(noises) columns == one core per column, bit for bit."""
    batch = core_for(method, problem, nz, noises, **options)
    singles = [core_for(method, problem, nz, [n], **options) for n in noises]
    for t in nodes[1:]:
        batch.step(float(t))
        for c in singles:
            c.step(float(t))
    assert batch.theta.shape == (nz + 1, len(noises))
    np.testing.assert_array_equal(batch.theta, np.hstack([c.theta for c in singles]))


def stepper_equals_solve(method: str, nz: int, **options) -> None:
    """hydro.stepper.Stepper at exchange times == k x solve(t_eval=those times), bit for bit.

    With alpha = 1 and t_end = 1, solve's grid nodes are the Stepper's lattice (i * dt, the
    node nearest the rain end moved onto it), the exchange times are nodes, and the Recorder's
    weight there is exactly 1: both must give the same bits. Without noise one base column is
    scaled by k; with noise, column i is the problem with noise.for_column(i).
    """
    from hydro import solve
    from hydro.stepper import Stepper

    dt = 0.01
    # node 24 sits on the rain end 0.237 in both; the exchange times are nodes i * dt
    times = np.array([7, 23, 60, 100]) * dt
    k = np.array([0.5, 1.0, 2.0])
    for noise in (None, Noise(1.5, seed=4)):
        pb = lattice_problem(noise=noise)
        st = Stepper(method, pb, ncol=3, nz=nz, dt=dt, k=k, t_end=1.0, **options)
        got = []
        for t in times:
            st.advance(float(t))
            got.append(st.theta.copy())
        assert st.steps == round(1.0 / dt)
        for i in range(3):
            pbi = pb if noise is None else lattice_problem(noise=noise.for_column(i))
            s = solve(pbi, 1.0, method=method, nz=nz, dt=dt, t_eval=times, **options)
            assert s.stats["steps"] == st.steps
            for m in range(times.size):
                np.testing.assert_array_equal(got[m][i], k[i] * s.theta[m])
        if noise is not None:  # the columns do differ (own noise each)
            assert np.abs(got[-1][0] / k[0] - got[-1][1] / k[1]).max() > 1e-4
