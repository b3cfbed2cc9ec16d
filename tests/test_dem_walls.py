"""Rigid open container: base, up-slope and side walls, open front (Sections 3.1, 3.2)."""

import numpy as np
import pytest

import dem

CFG = dem.DEMConfig(gravity=False, triggering=False, friction=False, water=False, gamma=0.0,
                    container_length=10.0, container_width=6.0)
#                 side wall y=W  beyond front   front        up-slope     base
X0 = np.array([[5.0, 5.0, 3.0], [15.0, 5.0, 3.0], [9.0, 2.0, 3.0], [1.0, 4.0, 3.0],
               [3.0, 1.0, 0.7]])
V0 = np.array([[0.0, 0.5, 0.0], [0.0, 0.5, 0.0], [0.5, 0.0, 0.0], [-0.5, 0.0, 0.0],
               [0.0, 0.0, -0.5]])


def _run(cfg):
    sim = dem.Simulation(X0, np.full(5, 0.5), np.full(5, 0.007), cfg, integrator="verlet")
    st = sim.state()
    st["velocities"] = V0.copy()
    sim.load_state(st)
    sim.step(4000)
    return sim


@pytest.fixture(scope="module")
def open_box():
    return _run(CFG)


def test_walls_reflect_elastically(open_box):
    v = open_box.velocities
    x = open_box.positions
    np.testing.assert_allclose(v[0], [0, -0.5, 0], atol=1e-3)  # side wall y = W
    np.testing.assert_allclose(v[3], [0.5, 0, 0], atol=1e-3)  # up-slope wall x = 0
    np.testing.assert_allclose(v[4], [0, 0, 0.5], atol=1e-3)  # base z = 0
    assert x[0, 1] < 6.0 - 0.5 and x[3, 0] > 0.5 and x[4, 2] > 0.5


def test_open_front_and_beyond_the_container(open_box):
    v = open_box.velocities
    x = open_box.positions
    # through the open front x = L_x, and across y = W where there is no side wall any more
    np.testing.assert_allclose(v[2], V0[2], atol=1e-14)
    np.testing.assert_allclose(x[2], X0[2] + 4.0 * V0[2], atol=1e-9)
    np.testing.assert_allclose(x[1], X0[1] + 4.0 * V0[1], atol=1e-9)


def test_closed_front_reflects():
    sim = _run(CFG.replace(open_front=False))
    np.testing.assert_allclose(sim.velocities[2], [-0.5, 0, 0], atol=1e-3)
    assert sim.positions[2, 0] < 10.0 - 0.5
