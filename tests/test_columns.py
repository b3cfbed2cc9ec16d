"""ColumnBatch: many columns stepped together equal the single-column "abm" solves."""

import math

import numpy as np
import pytest

import hydro
from hydro.columns import ColumnBatch


def _pb(**kw):
    base = dict(L=2.0, D=0.2, alpha=0.6, beta=2.5, a=1.0, d=0.1, d_rate=0.2, rain_duration=0.55)
    base.update(kw)
    return hydro.FractalProblem(**base)


@pytest.mark.parametrize("corrector, dt", [("solve", 1e-2), ("pece", 1e-3)])
def test_batch_without_noise_equals_single_column(corrector, dt):
    pb = _pb()
    k = np.array([1.0, 0.5, 2.0])
    batch = ColumnBatch(pb, 3, nz=20, dt=dt, k=k, corrector=corrector)
    batch.advance(1.0)  # t_end = 1: the abm grid's t* step is dt, the same nodes
    single = hydro.solve(pb, 1.0, method="abm", nz=20, dt=dt, corrector=corrector,
                         t_eval=[1.0])
    assert batch.steps == single.stats["steps"]
    assert np.allclose(batch.theta, k[:, None] * single.theta[-1], rtol=1e-13, atol=1e-15)
    assert np.allclose(batch.z, single.z, rtol=1e-15)


def test_batch_with_noise_equals_each_own_single_column():
    noise = hydro.Noise(0.5, seed=3)
    pb = _pb()
    # 10 columns: the multi-column Thomas sweep (the single solves use LAPACK gttrs)
    batch = ColumnBatch(pb, 10, nz=16, dt=1e-2, noise=noise)
    batch.advance(1.0)
    for i in (0, 3, 9):
        pbi = _pb(noise=noise.for_column(i))
        s = hydro.solve(pbi, 1.0, method="abm", nz=16, dt=1e-2, t_eval=[1.0])
        assert np.allclose(batch.theta[i], s.theta[-1], rtol=1e-13, atol=1e-15)
    # and the columns do differ (own noise per column)
    assert np.max(np.abs(batch.theta[0] - batch.theta[1])) > 1e-3


def test_state_round_trip_is_bit_identical():
    noise = hydro.Noise(0.3, seed=11)
    for corrector, dt in [("solve", 0.02), ("pece", 1e-3)]:
        times = [0.13, 0.4, 0.55, 0.61, 0.9]

        def make(dt=dt, corrector=corrector):
            # 9 columns: the Thomas sweep path for "solve"
            return ColumnBatch(_pb(), 9, nz=12, dt=dt, noise=noise, corrector=corrector,
                               k=np.linspace(0.5, 1.5, 9))

        a = make()
        a.advance(times[0])
        a.advance(times[1])
        saved = a.state()
        for t in times[2:]:
            a.advance(t)
        b = make()
        b.load_state(saved)
        for t in times[2:]:
            b.advance(t)
        assert np.array_equal(a.theta, b.theta) and a.steps == b.steps and a.time == b.time
        # the same sequence of times from scratch gives the same bits too
        c = make()
        for t in times:
            c.advance(t)
        assert np.array_equal(a.theta, c.theta)


def test_advance_lands_exactly_and_rain_end_is_a_node():
    pb = _pb(alpha=1.0)
    batch = ColumnBatch(pb, 2, nz=10, dt=0.1)
    batch.advance(0.37)
    assert batch.time == 0.37 and batch.steps == 4  # 0.1, 0.2, 0.3, 0.37
    batch.advance(0.6)  # 0.4, 0.5, 0.55 (rain end), 0.6
    assert batch.steps == 8
    with pytest.raises(ValueError, match="^t="):
        batch.advance(0.5)


def test_k_scaling_and_at_depth():
    pb = _pb()
    k = np.array([1.0, 3.0])
    batch = ColumnBatch(pb, 2, nz=10, dt=0.05, k=k)
    batch.advance(0.5)
    th = batch.theta
    assert np.allclose(th[1], 3 * th[0], rtol=1e-15)
    # at the nodes at_depth returns the node values; between nodes it is linear in z*
    z = batch.z
    cols = np.array([0, 1, 1, 0])
    got = batch.at_depth(z[[0, 3, 7, 10]], cols)
    assert np.allclose(got, th[cols, [0, 3, 7, 10]], rtol=1e-14)
    zs = 0.5 * (z[4] ** (pb.beta / 2) + z[5] ** (pb.beta / 2))
    mid = batch.at_depth(np.array([zs ** (2 / pb.beta)]), np.array([1]))
    assert np.isclose(mid[0], 0.5 * (th[1, 4] + th[1, 5]), rtol=1e-13)
    # depths outside the column are clipped to its ends
    ends = batch.at_depth(np.array([-1.0, 5.0]), np.array([0, 1]))
    assert np.allclose(ends, [th[0, 0], th[1, -1]])


def test_invalid_arguments():
    pb = _pb()
    with pytest.raises(ValueError, match="^ncol="):
        ColumnBatch(pb, 0)
    with pytest.raises(ValueError, match="^k "):
        ColumnBatch(pb, 3, k=np.ones(2))
    with pytest.raises(ValueError, match="^dt="):
        ColumnBatch(pb, 3, dt=-1.0)
    with pytest.raises(ValueError, match=r"^dt=1 .*corrector='solve'"):
        ColumnBatch(pb, 3, nz=50, dt=1.0, corrector="pece")
    batch = ColumnBatch(pb, 3)
    with pytest.raises(ValueError, match="^column="):
        batch.at_depth(np.array([0.5]), np.array([3]))


@pytest.mark.parametrize("corrector, nz, dts", [("pece", 20, [2e-3, 1e-3, 5e-4]),
                                                ("solve", 40, [5e-3, 2.5e-3, 1.25e-3])])
def test_irregular_exchange_times_keep_second_order(corrector, nz, dts):
    # exchange times off the step lattice force shortened steps and, after them, step ratios
    # >> 1 (variable-step AB2, Heun restart beyond ratio 2): the profiles at every exchange
    # time still converge like dt^2 (self-convergence at fixed nz, so space error cancels)
    pb = _pb(d=0.0, rain_duration=np.inf, D=0.05)
    times = [0.0731, 0.2017, 0.4433, 0.61, 0.8999]
    runs = []
    for dt in dts:
        batch = ColumnBatch(pb, 1, nz=nz, dt=dt, corrector=corrector)
        out = []
        for t in times:
            batch.advance(t)
            out.append(batch.theta[0].copy())
        runs.append(np.array(out))
    diffs = [np.max(np.abs(a - b)) for a, b in zip(runs[:-1], runs[1:], strict=True)]
    order = math.log2(diffs[0] / diffs[1])
    # measured: pece 2.02, solve 2.18 (its Rannacher start-up steps are pre-asymptotic)
    assert 1.8 < order < 2.4, diffs
