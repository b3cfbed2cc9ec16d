"""Physical units in scenes (coupling.scene.units): conversion at load, refusals, bare numbers."""

from __future__ import annotations

import copy
import json
import logging

import pytest
from helpers.limits import HANG_S
from helpers.scenes import SMALL, with_keys

import coupling.scene.files as files
import coupling.scene.hydrology as hydrology
import coupling.scene.reference as reference
import coupling.scene.resolver as resolver
from coupling.cli import EXIT_USAGE, main
from coupling.scene.files import load_scene, loads_scene
from coupling.scene.keys import SceneError
from coupling.scene.resolver import resolve

FLUX = """
[scene]
mode = "hydro"
length_scale = "1 cm"
time_scale = "1 min"
[rain]
surface = "flux"
a = "20 mm/h"
duration = "6 h"
[hydro]
L = "0.1 m"
nz = 10
dt = "6 s"
t_end = "12 h"
"""

RICHARDS = """
[scene]
mode = "hydro"
length_scale = "0.01 m"
time_scale = "1 s"
[rain]
periods = [["0 s", "20 mm/h"], ["1 h", 0]]
[soil]
theta_r = "5 %"
theta_s = 0.45
alpha = "2 1/m"
n = 2.0
K_s = "2.8e-6 m/s"
h0 = "-1.5 m"
[hydro]
method = "richards"
L = "1.5 m"
nz = 10
dt = "10 s"
t_end = "2 h"
"""


def test_rain_k_s_and_durations_convert_to_model_units():
    s = loads_scene(FLUX)
    r, h = s.resolved["rain"], s.resolved["hydro"]
    # 20 mm/h in m/s over (0.01 m / 60 s), 6 h in minutes, 0.1 m in cm
    assert r["a"] == pytest.approx((20e-3 / 3600) / (0.01 / 60), abs=1e-12)
    assert r["duration"] == pytest.approx(360.0, abs=1e-12)
    assert h["L"] == pytest.approx(10.0, abs=1e-12) and h["dt"] == pytest.approx(0.1, abs=1e-12)
    assert h["t_end"] == pytest.approx(720.0, abs=1e-12)
    assert s.problem.a == r["a"] and s.problem.L == h["L"]
    sc = s.resolved["scene"]
    assert sc["length_scale"] == pytest.approx(0.01) and sc["time_scale"] == 60.0
    assert sc["given_units"] == {"scene.length_scale": "1 cm", "scene.time_scale": "1 min",
                                 "rain.a": "20 mm/h", "rain.duration": "6 h",
                                 "hydro.L": "0.1 m", "hydro.dt": "6 s", "hydro.t_end": "12 h"}

    s = loads_scene(RICHARDS)
    soil, rain = s.resolved["soil"], s.resolved["rain"]
    assert soil["K_s"] == pytest.approx(2.8e-6 / 0.01, abs=1e-12)
    assert soil["alpha"] == pytest.approx(0.02, abs=1e-12)  # 2 / m = 0.02 per cm
    assert soil["h0"] == pytest.approx(-150.0, abs=1e-12)
    assert soil["theta_r"] == pytest.approx(0.05, abs=1e-12)  # dimensionless: no scale
    assert rain["periods"] == [[0.0, pytest.approx(20e-3 / 3600 / 0.01, abs=1e-12)],
                               [3600.0, 0.0]]
    assert s.resolved["scene"]["given_units"]["rain.periods"] == [["0 s", "20 mm/h"],
                                                                  ["1 h", 0]]


def test_the_resolved_scene_resolves_to_itself_and_keeps_the_strings():
    for text in (FLUX, RICHARDS):
        s = loads_scene(text)
        again = resolve(copy.deepcopy(s.resolved))
        assert again.resolved == s.resolved  # (a resumed run compares equal)
        assert json.dumps(again.resolved) == json.dumps(s.resolved)
    # a record that no longer holds (the number was changed by hand) is dropped
    res = copy.deepcopy(loads_scene(FLUX).resolved)
    res["rain"]["a"] = 0.5
    assert "rain.a" not in resolve(res).resolved["scene"]["given_units"]
    # with_overrides converts the scene as written again
    s = loads_scene(FLUX).with_overrides({"rain.a": "40 mm/h"})
    assert s.resolved["rain"]["a"] == pytest.approx(2 * (20e-3 / 3600) / (0.01 / 60))


@pytest.mark.parametrize("key, value, words", [
    # an intensity in mm (a length): the expected dimension is named
    ("rain.a", '"20 mm"', ["rain.a='20 mm' is invalid", "length / time",
                           "'20 mm' is length"]),
    # a length for K_s, a time for L, an angle for a length
    ("soil.K_s", '"2 m"', ["soil.K_s='2 m'", "length / time"]),
    ("hydro.L", '"3 h"', ["hydro.L='3 h'", "dimension length", "is time"]),
    ("dem.slope_deg", '"2 m"', ["dem.slope_deg='2 m'", "degrees"]),
    # garbage
    ("rain.a", '"20 mm/fortnightx"', ["rain.a='20 mm/fortnightx' is invalid",
                                      "'fortnightx' is not defined"]),
    ("rain.a", '"twenty"', ["rain.a='twenty' is invalid", "a quantity such as"]),
    ("rain.duration", '"9**9**9 s"', ["rain.duration='9**9**9 s'"]),
    ("rain.a", '"nan mm/h"', ["rain.a='nan mm/h'"]),
    # a mass has no scale
    ("dem.k1", '"3 N/m"', ["dem.k1='3 N/m'", "model units", "do not convert"]),
    ("scene.length_scale", '"1 s"', ["scene.length_scale='1 s'", "metres"]),
])
def test_units_that_do_not_convert_are_refused_in_one_line(key, value, words):
    sec, name = key.split(".")
    text = FLUX if sec in ("scene", "rain", "hydro") else RICHARDS
    if sec == "dem":
        text = "[scene]\nmode = 'coupled'\n[dem]\n"
    raw = files.tomllib.loads(text)
    raw.setdefault(sec, {})[name] = files.tomllib.loads(f"v = {value}")["v"]
    with pytest.raises(SceneError) as err:
        resolve(raw)
    msg = str(err.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


def test_a_unit_without_its_scale_is_refused_naming_the_scale_key():
    for missing, other in (("time_scale", "length_scale"), ("length_scale", "time_scale")):
        text = FLUX.replace(f"{missing} =", f"# {missing} =")
        with pytest.raises(SceneError) as err:
            loads_scene(text)
        msg = str(err.value)
        assert f"scene.{missing}" in msg and f"scene.{other}" not in msg and "\n" not in msg
    # value mode: rain.a is water content per time, so mm/h is the wrong dimension
    with pytest.raises(SceneError, match=r"rain\.a='20 mm/h'.*1 / time \(water content"):
        loads_scene(FLUX.replace('surface = "flux"', 'surface = "value"'))
    msg = ""
    try:
        loads_scene('[scene]\nmode = "hydro"\n[rain]\na = "0.5 1/h"\n')
    except SceneError as err:
        msg = str(err)
    assert msg.startswith("rain.a='0.5 1/h' is invalid") and "scene.time_scale" in msg
    assert "scene.length_scale" not in msg
    # a range refusal after conversion shows the string beside the number
    with pytest.raises(SceneError, match=r"rain\.a=[0-9.e+]+ \(given as '1e6 m/s'\)"):
        loads_scene(FLUX.replace('a = "20 mm/h"', 'a = "1e6 m/s"'))


def test_fractional_orders_set_the_dimension_of_dt_and_d():
    text = FLUX.replace("[hydro]", "[hydro]\nalpha = 0.8\nbeta = 2.5\nD = \"2 cm**2.5/min**0.8\"")
    text = text.replace('dt = "6 s"', "dt = 0.1")
    s = loads_scene(text)
    assert s.resolved["hydro"]["D"] == pytest.approx(2.0, abs=1e-12)
    with pytest.raises(SceneError, match=r"hydro\.dt='6 s'.*time\^0\.8"):
        loads_scene(text.replace("dt = 0.1", 'dt = "6 s"'))


def test_bare_numbers_resolve_exactly_as_without_the_unit_pass(monkeypatch):
    """A bare-number scene never enters the conversion: the resolved scene is the one the
    loader gave before units existed (no new keys, the same JSON bytes)."""
    scenes = [load_scene(n) for n in ("simulation1", "simulation2")]
    scenes += [load_scene(p) for p in files.example_scenes().values()]
    for s in scenes:
        raw = s.extra["raw"]
        assert resolver._convert_units(raw)[0] is raw  # the very dict: nothing converted or copied
        sc = s.resolved["scene"]
        assert not {"length_scale", "time_scale", "given_units"} & set(sc)
    monkeypatch.setattr(resolver, "_convert_units", lambda raw: (raw, {}))
    for s in scenes:
        before = resolve(copy.deepcopy(s.extra["raw"]), source=s.source)
        for k in ("length_scale", "time_scale", "given_units"):
            before.resolved["scene"].pop(k, None)
        assert json.dumps(before.resolved) == json.dumps(s.resolved)


def test_rain_far_above_k_s_without_ponding_is_warned_once(caplog):
    text = RICHARDS.replace('"20 mm/h"', '"200 mm/h"')
    hydrology._WARNED.clear()
    with caplog.at_level(logging.WARNING, logger="coupling.scene.keys"):
        loads_scene(text)
        loads_scene(text)
    msgs = [r.getMessage() for r in caplog.records if "soil.K_s" in r.getMessage()]
    assert len(msgs) == 1
    assert msgs[0].startswith("rain.periods: the largest rain intensity")
    assert "given as" in msgs[0] and "soil.ponding_depth = 0" in msgs[0]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="coupling.scene.keys"):
        loads_scene(RICHARDS)  # 20 mm/h on 2.8e-6 m/s: ~2 x K_s, no warning
        # ponding (the [soil] table precedes [hydro]): no warning
        loads_scene(text.replace("[hydro]", "ponding_depth = 1.0\n[hydro]"))
    assert not [r for r in caplog.records if "soil.K_s" in r.getMessage()]


def test_every_number_key_states_its_unit():
    for _sec, _head, rows in reference.key_tables():
        for key, kind, _default, _allowed, doc in rows:
            if kind in ("integer", "float"):
                assert doc.startswith("unit: "), key


CLI_SCENE = with_keys(SMALL, dem="steps = 40",
                      output="snapshot_interval = 0\ncheckpoint_interval = 20\ncolumns_every = 20")


def test_units_via_set_on_the_cli(tmp_path, write_scene, capsys):
    scene = write_scene(CLI_SCENE, "s.toml")
    out = tmp_path / "run"
    sets = ["--set", "scene.length_scale=0.01 m", "--set", 'scene.time_scale="1 s"',
            "--set", "rain.surface=flux", "--set", "rain.a=36 mm/s", "--set",
            "hydro.L=3 cm"]
    assert main(["run", str(scene), "--out", str(out), "-q", "--steps", "20", *sets]) == 0
    s = json.loads((out / "summary.json").read_text())["scene"]
    assert s["rain"]["a"] == pytest.approx(3.6, abs=1e-12)  # 36 mm/s / (1 cm / 1 s)
    assert s["hydro"]["L"] == pytest.approx(3.0, abs=1e-12)
    assert s["scene"]["given_units"]["rain.a"] == "36 mm/s"
    # a resumed run with the same --set compares equal
    capsys.readouterr()
    assert main(["run", str(scene), "--out", str(out), "-q", "--resume", *sets]) == 0
    assert json.loads((out / "summary.json").read_text())["steps"] == 40
    # a unit that does not convert: one line naming the key, the usage exit code
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["run", str(scene), "--out", str(bad), "-q", *sets[:-4], "--set",
                 "rain.a=20 mm"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "rain.a='20 mm' is invalid" in err
    assert "length / time" in err and not bad.exists()


def test_rain_csv_header_units(tmp_path):
    (tmp_path / "r.csv").write_text("time [h],intensity [mm/h],note\n0,20,a\n0.5,0,b\n")
    text = FLUX.replace('a = "20 mm/h"\nduration = "6 h"', 'file = "r.csv"')
    s = load_scene_text(tmp_path, text)
    assert s.resolved["rain"]["periods"] == [
        [0.0, pytest.approx((20e-3 / 3600) / (0.01 / 60), abs=1e-12)],
        [pytest.approx(30.0, abs=1e-12), 0.0]]
    assert s.resolved["scene"]["given_units"]["rain.file"] == ["r.csv", "time [h]",
                                                               "intensity [mm/h]"]
    assert resolve(copy.deepcopy(s.resolved)).resolved == s.resolved
    (tmp_path / "r.csv").write_text("time [h],intensity [mm]\n0,20\n")
    with pytest.raises(SceneError) as err:
        load_scene_text(tmp_path, text)
    msg = str(err.value)
    assert msg.startswith("rain.file='r.csv' is invalid") and "'intensity [mm]'" in msg
    assert "length / time" in msg and "\n" not in msg
    # without the scales a header unit is refused naming the scale key
    with pytest.raises(SceneError, match=r"rain\.file='r\.csv'.*scene\.time_scale"):
        (tmp_path / "r.csv").write_text("time [h],intensity\n0,1\n")
        load_scene_text(tmp_path, '[scene]\nmode = "hydro"\n[rain]\nfile = "r.csv"\n')


def load_scene_text(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return load_scene(p)


def test_unit_strings_are_bounded_before_pint_reads_them():
    import time

    for text in ("1 " + "a" * 190 + "!", "1 " + "a " * 95 + "!", "1 m" + "**9" * 60):
        t0 = time.perf_counter()
        with pytest.raises(SceneError, match=r"^rain\.duration="):
            loads_scene(FLUX.replace('duration = "6 h"', f"duration = {json.dumps(text)}"))
        assert time.perf_counter() - t0 < HANG_S  # no backtracking blow-up in pint
    # a value that overflows in model units (rain.duration may be inf, a unit string not)
    with pytest.raises(SceneError, match=r"rain\.duration='1e308 yr' .*finite"):
        loads_scene(FLUX.replace('duration = "6 h"', 'duration = "1e308 yr"'))


def test_terrain_scale_is_the_length_scale():
    hill = files.example_scenes()["hillslope"]
    s = load_scene(hill, {"scene.length_scale": "1 m"})
    assert s.resolved["terrain"]["scale"] == 1.0 and s.resolved["scene"]["length_scale"] == 1.0
    raw = copy.deepcopy(s.extra["raw"])
    del raw["terrain"]["scale"]
    raw["scene"]["length_scale"] = 2.0  # a bare number: metres
    assert resolve(raw, source=s.source).resolved["terrain"]["scale"] == 2.0
    with pytest.raises(SceneError, match=r"^terrain\.scale=1\.0 is invalid: terrain\.scale "
                                         r"must be scene\.length_scale = 0\.5 m or left out"):
        load_scene(hill, {"scene.length_scale": 0.5, "terrain.scale": 1.0})
