"""Every hydrology backend drives a run: coupled and hydrology-only runs with each method of
``hydro.methods``, stopped by Ctrl-C and resumed, give the uninterrupted run's files bit for
bit; the backends agree on the physics they share."""

from __future__ import annotations

import dataclasses
import signal

import numpy as np
import pytest
from helpers.outputs import files_equal
from helpers.scenes import FRACTIONAL_HYDRO as FRACTIONAL_HYDRO_RUN
from helpers.scenes import tiny

import hydro
from coupling.run.driver import run
from coupling.scene.files import loads_scene

FRACTIONAL_HYDRO = FRACTIONAL_HYDRO_RUN + "checkpoint_interval = 20\n"

FRACTAL_HYDRO = FRACTIONAL_HYDRO.replace('equation = "fractional"\n', "").replace(
    "beta = 1.8", "beta = 2.5").replace("alpha = 0.8", "alpha = 0.9")


def _methods(scene) -> list[str]:
    pb = scene.problem
    if scene.noise is not None:
        pb = dataclasses.replace(pb, noise=scene.noise)
    return hydro.methods(pb, scene.resolved["hydro"]["t_end"])


def _stop_at(step_stop):
    def ctrl_c(step, total, info):
        if step == step_stop:
            signal.raise_signal(signal.SIGINT)  # to this thread: handled at once
    return ctrl_c


def _columns_equal(a, b):
    with np.load(a / "columns.npz") as ca, np.load(b / "columns.npz") as cb:
        for k in ca.files:
            np.testing.assert_array_equal(ca[k], cb[k], err_msg=k)


COUPLED = loads_scene(tiny(), "tiny.toml")


@pytest.mark.parametrize("method", _methods(COUPLED))
def test_coupled_run_resumes_bit_identically_with_every_backend(tmp_path, method):
    scene = COUPLED.with_overrides({"hydro.method": method})
    straight = run(scene, tmp_path / "straight")
    assert straight["status"] == "completed" and straight["scene"]["hydro"]["method"] == method
    s = run(scene, tmp_path / "split", progress=_stop_at(150))
    assert s["status"] == "interrupted" and s["steps"] == 150
    assert run(scene, tmp_path / "split", resume=True)["status"] == "completed"
    for name in ("timeseries.csv", "triggers.csv", "particles.pvd"):
        files_equal(tmp_path / "straight", tmp_path / "split", name)
    _columns_equal(tmp_path / "straight", tmp_path / "split")


@pytest.mark.parametrize("text", [FRACTAL_HYDRO, FRACTIONAL_HYDRO], ids=["fractal", "fractional"])
def test_hydrology_only_run_resumes_bit_identically_with_every_backend(tmp_path, text):
    base = loads_scene(text, "h.toml")
    methods = _methods(base)
    assert len(methods) >= (1 if "fractional" in text else 3)
    for method in methods:
        scene = base.with_overrides({"hydro.method": method})
        a, b = tmp_path / f"{method}-a", tmp_path / f"{method}-b"
        assert run(scene, a)["status"] == "completed"
        s = run(scene, b, progress=_stop_at(40))
        assert s["status"] == "interrupted", method
        assert run(scene, b, resume=True)["status"] == "completed"
        _columns_equal(a, b)


def test_backends_agree_in_a_coupled_run(tmp_path):
    """The first trigger of the tiny scene is the same physics whatever the backend: within
    1 % of the analytic series' (exact in time) for every numeric backend."""
    t1 = {}
    for method in _methods(COUPLED):
        s = run(COUPLED.with_overrides({"hydro.method": method, "dem.steps": 200}),
                tmp_path / method)
        t1[method] = s["first_trigger_time"]
    assert "analytic" in t1 and t1["analytic"] is not None
    for t in t1.values():
        assert t is not None and abs(t - t1["analytic"]) <= 0.01 * t1["analytic"], t1


def test_coupled_fractional_scene_steps_and_resumes_bit_identically(tmp_path):
    """Eq. (1) in a coupled run: caputo-abm steps with the particles (its sum-of-exponentials
    memory in the checkpoint) and a Ctrl-C resume gives the uninterrupted files."""
    text = tiny().replace("[hydro]\n", '[hydro]\nequation = "fractional"\nalpha = 0.7\n'
                          "beta = 1.8\nD = 5.0\n", 1)
    scene = loads_scene(text, "tiny.toml")
    assert scene.resolved["hydro"]["method"] == "caputo-abm" and scene.problem.alpha == 0.7
    straight = run(scene, tmp_path / "straight")
    assert straight["status"] == "completed"
    assert run(scene, tmp_path / "split", progress=_stop_at(150))["status"] == "interrupted"
    assert run(scene, tmp_path / "split", resume=True)["status"] == "completed"
    for name in ("timeseries.csv", "triggers.csv", "particles.pvd"):
        files_equal(tmp_path / "straight", tmp_path / "split", name)
    _columns_equal(tmp_path / "straight", tmp_path / "split")
