"""Scene files: validation names the dotted key, defaults resolve, packaged scenes load."""

from __future__ import annotations

import math

import pytest

from coupling.scene import SceneError, load_scene, loads_scene, packaged_scenes


def hydro_scene(text: str) -> str:
    """``text`` as a hydrology-only scene (scene.mode = "hydro" added to its [scene])."""
    if "[scene]\n" in text:
        return text.replace("[scene]\n", '[scene]\nmode = "hydro"\n', 1)
    return '[scene]\nmode = "hydro"\n' + text

HYDRO_ONLY = """
[scene]
mode = "hydro"
seed = 3
[rain]
a = 0.5
duration = 1.0
[hydro]
alpha = 0.9
beta = 2.5
D = 100
L = 5.0
nz = 20
"""


def test_hydro_only_scene_resolves_defaults():
    s = loads_scene(HYDRO_ONLY, "x.toml")
    assert s.mode == "hydro"
    assert s.name == "x"
    h = s.resolved["hydro"]
    assert h["method"] == "abm" and h["dt"] == 1e-3 and h["t_end"] == 2.0
    assert s.problem.alpha == 0.9 and s.problem.beta == 2.5 and s.problem.a == 0.5
    assert s.problem.rain_duration == 1.0 and s.problem.L == 5.0
    assert s.steps == 2000
    assert "dem" not in s.resolved and "particles" not in s.resolved


@pytest.mark.parametrize("text, key", [
    ("[hydro]\nalfa = 1.0\n", "hydro.alfa"),            # unknown key
    ("[hydro]\nalpha = 1.5\n", "hydro.alpha"),          # bad value
    ("[hydro]\nalpha = 'one'\n", "hydro.alpha"),        # wrong type
    ("[hydro]\nnz = 2.5\n", "hydro.nz"),                # float for an int
    ("[hydro]\nequation = 'richards'\n", "hydro.equation"),
    ("[rain]\na = -1.0\n", "rain.a"),
    ("[rain]\nduration = 0.0\n", "rain.duration"),
    ("[output]\nwrite = ['timeseries', 'movie']\n", "output.write"),
    ("[coupling]\nexchange_interval = 0\n", "coupling.exchange_interval"),
    ("[scene]\nseed = true\n", "scene.seed"),
    ("[weather]\nwind = 1\n", "weather"),
    ("[hydro]\nD = 1.0\nD0 = 1.0\ngamma = 0.5\n", "hydro.D0"),
    ("[hydro]\nD0 = 1.0\n", "hydro.gamma"),
    ("[hydro]\nequation = 'fractional'\nbeta = 2.5\n", "hydro.beta"),
])
def test_invalid_scene_names_the_key(text, key):
    text = hydro_scene(text)
    with pytest.raises(SceneError) as err:
        loads_scene(text)
    msg = str(err.value)
    assert msg.startswith(key), msg


def test_error_message_names_value_and_range():
    with pytest.raises(ValueError, match=r"hydro\.alpha=1\.5 .*\(0, 1\]"):
        loads_scene(hydro_scene("[hydro]\nalpha = 1.5\n"))


def test_power_law_diffusivity_and_fractional_method():
    s = loads_scene(hydro_scene("[hydro]\nD0 = 2.0\ngamma = 0.5\n"))
    assert s.problem.D.D0 == 2.0 and s.problem.D.gamma == 0.5
    f = loads_scene(hydro_scene("[hydro]\nequation = 'fractional'\nbeta = 1.8\nD = 1.0\n"))
    assert f.resolved["hydro"]["method"] == "caputo-abm"
    with pytest.raises(SceneError, match="hydro.method"):
        loads_scene(hydro_scene("[hydro]\nequation = 'fractional'\nbeta = 1.8\nmethod = 'abm'\n"))


def test_infinite_rain_is_allowed():
    s = loads_scene(hydro_scene("[rain]\nduration = inf\n[hydro]\nt_end = 0.5\n"))
    assert math.isinf(s.problem.rain_duration) and s.steps == 500


def test_dem_sections_need_each_other():
    coupled = '[scene]\nmode = "coupled"\n'
    with pytest.raises(SceneError, match="^particles=None.*scene.mode='coupled'"):
        loads_scene(coupled + "[dem]\nsteps = 10\n")
    with pytest.raises(SceneError, match="^dem=None"):
        loads_scene(coupled + "[particles]\nnx = 2\n")


def test_dem_keys_validated_against_demconfig():
    base = '[scene]\nmode = "coupled"\n[particles]\nnx = 4\nny = 3\nnz = 3\n[dem]\nsteps = 10\n'
    s = loads_scene(base)
    assert s.mode == "coupled"
    assert s.resolved["dem"]["integrator"] == "euler"
    assert s.resolved["dem"]["force"] == "eq10"
    assert s.dem_config.k1 == 0.006  # Table 1
    assert s.resolved["hydro"]["t_end"] == pytest.approx(10 * 1e-3)
    s2 = loads_scene(base.replace("nx = 4", "kind = 'simulation2'\nnx = 4"))
    assert s2.resolved["dem"]["integrator"] == "heun" and s2.dem_config.force == "eq11"
    with pytest.raises(SceneError, match=r"^dem\.k1"):
        loads_scene(base + "k1 = -1.0\n")
    with pytest.raises(SceneError, match=r"^dem\.k3"):
        loads_scene(base + "k3 = 1.0\n")
    with pytest.raises(SceneError, match=r"^dem\.walls"):
        loads_scene(base + "walls = 1\n")
    with pytest.raises(SceneError, match=r"^dem\.stop=.*unknown key"):  # now scene.mode
        loads_scene(base + "stop = 'first_trigger'\n")
    with pytest.raises(SceneError, match=r"^particles\.jitter=0\.9"):
        loads_scene(base.replace("nz = 3", "nz = 3\njitter = 0.9"))
    with pytest.raises(SceneError, match=r"^particles\.jiter"):
        loads_scene(base.replace("nz = 3", "nz = 3\njiter = 0.1"))
    ft = loads_scene(base.replace('"coupled"', '"first_trigger"'))
    assert ft.mode == "first_trigger"


def test_with_steps_changes_only_the_step_count():
    s = loads_scene('[scene]\nmode = "coupled"\n[particles]\nnx = 4\nny = 3\nnz = 3\n'
                    '[dem]\nsteps = 10\n')
    t = s.with_steps(20)
    assert t.steps == 20 and s.steps == 10
    assert t.resolved["dem"]["k1"] == s.resolved["dem"]["k1"]


def test_packaged_scenes_load_and_match_examples():
    from pathlib import Path

    names = packaged_scenes()
    assert "simulation1" in names and "simulation2" in names
    root = Path(__file__).resolve().parents[1]
    for name in ("simulation1", "simulation2"):
        s = load_scene(name)
        assert s.mode == "coupled"
        ex = root / "examples" / f"{name}.toml"
        assert ex.read_text() == (root / "coupling" / "scenes" / f"{name}.toml").read_text()
    s1, s2 = load_scene("simulation1"), load_scene("simulation2")
    # Tables 1 and 2 and the run lengths of Sections 3.1 and 3.2
    assert s1.dem_config.k1 == 0.006 and s1.dem_config.k2 == 0.002
    assert s2.dem_config.k1 == 0.003 and s2.dem_config.k2 == 0.001
    for s in (s1, s2):
        assert s.resolved["dem"]["steps"] == 100_000 and s.resolved["dem"]["dt"] == 1e-3
        assert s.problem.alpha == 1.0 and s.problem.beta == 2.5 and s.problem.D == 100.0
        assert s.dem_config.slope_deg == 60.0 and s.dem_config.friction_angle_deg == 40.0
        p = s.resolved["particles"]
        assert p["nx"] * p["ny"] * p["nz"] == 3000
    assert s1.resolved["dem"]["integrator"] == "euler" and s1.dem_config.force == "eq10"
    assert s2.resolved["dem"]["integrator"] == "heun" and s2.dem_config.force == "eq11"
    assert s2.problem.d_rate > 0 and s1.problem.d_rate == 0


def test_missing_scene_file():
    with pytest.raises(SceneError, match="scene="):
        load_scene("no_such_scene_anywhere")
