"""Scene files: validation names the dotted key, defaults resolve, packaged scenes load."""

from __future__ import annotations

import math

import pytest
from helpers.scenes import with_keys

from coupling.scene.files import load_scene, loads_scene, packaged_scenes
from coupling.scene.keys import SceneError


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


# ------------------------------------------------------------------------------------------
# refused up front: what a run cannot do, would crash on, or would do silently wrong
# ------------------------------------------------------------------------------------------
COUPLED = """
[scene]
mode = "coupled"
[particles]
nx = 4
ny = 3
nz = 3
[dem]
steps = 10
"""


def coupled(section: str, line: str, text: str = COUPLED) -> str:
    """``text`` with ``line`` (``key = value`` lines) set in its ``[section]``."""
    return with_keys(text, **{section: line})


def refused(text: str, key: str) -> str:
    with pytest.raises(SceneError) as err:
        loads_scene(text, "t.toml")
    msg = str(err.value)
    assert msg.startswith(key + "="), msg
    return msg


def test_hydro_step_count_beyond_the_checkpoint_names_is_refused():
    msg = refused(hydro_scene("[hydro]\ndt = 1e-300\n"), "hydro.dt")
    assert "999999999 steps" in msg
    # in range, but t_end = 2 x rain.duration = 2 takes 2e12 steps
    msg = refused(hydro_scene("[hydro]\ndt = 1e-12\n"), "hydro.dt")
    assert "2e+12 hydrology steps" in msg and "at most 999999999" in msg
    refused(coupled("hydro", "dt = 1e-12"), "hydro.dt")  # the coupled hydrology too
    refused(coupled("dem", "steps = 1_000_000_000"), "dem.steps")
    long = coupled("dem", "steps = 999_999_999", coupled("output", "columns_every = 0"))
    long = coupled("coupling", "exchange_interval = 100_000", long)
    assert loads_scene(long).steps == 999_999_999  # the limit itself is fine


def test_threads_beyond_the_usable_cores_are_refused():
    from dem.runtime import usable_cores

    n = usable_cores()
    for v in (1_000_000, 2**40, n + 1):
        msg = refused(coupled("scene", f"threads = {v}"), "scene.threads")
        assert f"[0, {n}]" in msg and "spin" in msg
    assert loads_scene(coupled("scene", f"threads = {n}")).resolved["scene"]["threads"] == n


@pytest.mark.parametrize("arch", ["gpu", "cuda", "vulkan"])
def test_gpu_arch_without_a_gpu_is_refused_without_starting_taichi(monkeypatch, arch):
    from dem import runtime

    monkeypatch.setattr(runtime, "_loadable", lambda names: False)
    msg = refused(coupled("scene", f'arch = "{arch}"'), "scene.arch")
    assert "['cpu']" in msg and "cannot be loaded" in msg
    # driver and device present: accepted (Taichi is not initialised by the loader)
    monkeypatch.setattr(runtime, "_loadable", lambda names: True)
    monkeypatch.setattr(runtime, "_device_nodes", lambda patterns: True)
    assert loads_scene(coupled("scene", f'arch = "{arch}"')).resolved["scene"]["arch"] == arch
    assert runtime.arch() in (None, "cpu")


@pytest.mark.parametrize("section, line, key", [
    ("particles", "nx = 4611686018427387904", "particles.nx"),  # 2**62
    ("particles", "nz = 4611686018427387904", "particles.nz"),
    ("hydro", "nz = 4611686018427387904", "hydro.nz"),
])
def test_grid_sizes_beyond_the_memory_are_refused(section, line, key):
    msg = refused(coupled(section, line), key)
    assert "GiB" in msg and "available" in msg
    refused(hydro_scene(f"[hydro]\nnz = {2**62}\n"), "hydro.nz")
    refused(hydro_scene(f"[hydro]\ncolumns = [{2**40}, {2**40}]\n"), "hydro.columns")


def test_memory_estimate_counts_the_column_record_and_the_particles(monkeypatch):
    import coupling.scene.machine as S

    text = hydro_scene("[hydro]\nnz = 99\ncolumns = [100, 100]\nt_end = 1.0\n"
                       "[output]\ncolumns_every = 1\n")
    s = loads_scene(text)
    parts = S.memory_estimate(s.resolved, "hydro")
    assert parts["column record"][0] == 1001 * 10_000 * 100 * 8  # frames x ncol x (nz+1) x 8
    monkeypatch.setattr(S, "available_memory", lambda: 10**9)
    msg = refused(text, "hydro.columns")  # 10^4 columns is the largest factor
    assert "column record" in msg and "0.931 GiB available" in msg
    c = loads_scene(COUPLED)
    assert S.memory_estimate(c.resolved, "coupled")["particles"][0] == 36 * S.PARTICLE_BYTES


def test_available_memory_reads_meminfo():
    from coupling.scene.machine import available_memory

    with open("/proc/meminfo") as f:
        kb = next(int(ln.split()[1]) for ln in f if ln.startswith("MemAvailable:"))
    assert 0 < available_memory() <= 2 * kb * 1024


@pytest.mark.parametrize("section, line, key", [
    ("scene", "seed = 4294967296", "scene.seed"),  # 2**32: dem.Simulation needs [0, 2**32)
    ("hydro", 'corrector = "bogus"', "hydro.corrector"),
    ("hydro", "beta = 1e300", "hydro.beta"),
    ("hydro", "L = 1e300", "hydro.L"),
    ("dem", "interaction_range = 1e300", "dem.interaction_range"),
    ("dem", "interaction_range = 5.0", "dem.interaction_range"),  # > 4 diameters
    ("dem", "skin = 1e300", "dem.skin"),
    ("dem", "skin = 1.5", "dem.skin"),  # > diameter
    ("dem", "dt = 1e300", "dem.dt"),
    ("dem", "dt = 1.0", "dem.dt"),
    ("dem", "container_width = 1e-9", "dem.container_width"),
    ("dem", "container_length = 2.0", "dem.container_length"),
    ("rain", "a = 1e300", "rain.a"),
    ("hydro", "D = 1e300", "hydro.D"),
    ("hydro", "noise = 1e300", "hydro.noise"),
    ("hydro", "k_sigma = 1e300", "hydro.k_sigma"),
    ("dem", "c_k0 = 1e300", "dem.c_k0"),
    ("dem", "mu_d0 = 1e300", "dem.mu_d0"),
    ("dem", "gamma = 1e300", "dem.gamma"),
    ("dem", "v_d = 1e300", "dem.v_d"),
    ("dem", "k_c = 1e300", "dem.k_c"),
    ("dem", "k_theta = 1e300", "dem.k_theta"),
    ("dem", "k_p = 1e300", "dem.k_p"),
    ("dem", "k1 = nan", "dem.k1"),
    ("dem", "wall_stiffness = inf", "dem.wall_stiffness"),
    ("hydro", "columns = [2, 2]", "hydro.columns"),  # coupled: the particle columns [4, 3]
    ("hydro", "t_end = 5.0", "hydro.t_end"),  # coupled: dem.steps x dem.dt
    ("hydro", "dt = 1e-300", "hydro.dt"),
])
def test_values_a_run_would_crash_on_or_get_wrong_are_refused(section, line, key):
    msg = refused(coupled(section, line), key)
    assert " must be " in msg


def test_container_smaller_than_the_particle_block_is_refused():
    msg = refused(coupled("dem", "container_width = 1e-9"), "dem.container_width")
    assert "36 of 36 particles" in msg and ">= 3" in msg  # ny = 3 rows of spacing 1
    s = loads_scene(coupled("dem", "container_width = 3.0\ncontainer_length = 4.0"))
    assert s.dem_config.container_width == 3.0


def test_pece_stability_limit_is_checked_at_load_time():
    # D = 100, L = 10, beta = 2, nz = 50: h = 0.2, r = D dt / h^2 = 2500 dt <= 0.5
    base = "[hydro]\nD = 100\nbeta = 2.0\nnz = 50\ncorrector = 'pece'\nt_end = 0.01\n"
    msg = refused(hydro_scene(base + "dt = 1e-3\n"), "hydro.dt")
    assert "stability limit 0.5" in msg and "pece" in msg
    assert loads_scene(hydro_scene(base + "dt = 1.9e-4\n")).resolved["hydro"]["dt"] == 1.9e-4
    refused(hydro_scene("[hydro]\nequation = 'fractional'\nbeta = 1.8\ncorrector = 'pece'\n"),
            "hydro.corrector")


def test_dem_step_stability_bound_by_hand():
    """dem.stability against a hand computation for Simulations 1 and 2 (Tables 1, 2)."""
    import dem.initial
    from dem import stability
    from dem.config import DEMConfig

    # Simulation 1: m_min = m0 (1 - 3.5 x 0.4/4) = 0.65 m0; k_max = max(2 x 2 k1 / D, k_w)
    m1 = 0.007 * 0.65
    assert stability.lightest_mass("simulation1", {"m0": 0.007, "mass_range": 0.4}) == \
        pytest.approx(m1)
    b1 = stability.max_stable_dt(DEMConfig.table1(), m1, 1.0, "euler")
    assert b1.k_max == 1.0  # the wall spring is stiffer than the pairs (0.024)
    assert b1.oscillator == pytest.approx(0.1 * 2 * math.sqrt(m1 / 1.0))  # 0.01349
    assert b1.viscous == pytest.approx(2 * m1 / 0.01)
    assert b1.euler_damping == pytest.approx(0.01 / 1.0)  # gamma / k_w
    assert b1.dt_max == pytest.approx(0.01) and b1.limit == "euler_damping"
    # Simulation 2 (Heun): m_min = density 4/3 pi r_min^3; sigma_min = 2 r_min
    m2 = 8e-3 * 4 / 3 * math.pi * 0.5**3
    assert stability.lightest_mass("simulation2", {}) == pytest.approx(m2)
    b2 = stability.max_stable_dt(DEMConfig.table2(), m2, 1.0, "heun")
    assert b2.dt_max == pytest.approx(0.2 * math.sqrt(m2)) and b2.limit == "oscillator"
    # the lightest drawn particle is never lighter than the bound's m_min
    for kind, m in (("simulation1", m1), ("simulation2", m2)):
        masses = getattr(dem.initial, kind)(30, 10, 10, seed=0)[2]
        assert masses.min() >= m * (1 - 1e-12)
    # the loader uses it: Simulation 1's dt = 1e-3 is 10x below it, 0.011 is refused
    s1 = load_scene("simulation1")
    assert s1.resolved["dem"]["dt"] == 1e-3
    msg = refused(coupled("dem", "dt = 0.011"), "dem.dt")
    assert "<= 0.01 " in msg and "gamma/k_max" in msg
    assert loads_scene(coupled("dem", "dt = 0.0099")).resolved["dem"]["dt"] == 0.0099


def test_scene_mode_is_required_and_matches_the_sections():
    msg = refused("[hydro]\nnz = 10\n", "scene.mode")
    assert "'coupled', 'first_trigger', 'hydro'" in msg
    refused(COUPLED.replace('"coupled"', '"sideways"'), "scene.mode")
    refused(COUPLED.replace('"coupled"', '"hydro"'), "particles")
    refused(hydro_scene("[dem]\nsteps = 10\n"), "dem")
    refused('[scene]\nmode = "first_trigger"\n[particles]\nnx = 2\n', "dem")
    # a packaged scene cut in half is not silently a hydrology-only run
    text, _ = scene_text_of("simulation1")
    with pytest.raises(SceneError):
        loads_scene(text[: len(text) // 2])


def scene_text_of(name):
    from coupling.scene.files import scene_text

    return scene_text(name)


def test_hydro_column_length_follows_the_particle_block():
    s = loads_scene(COUPLED)
    assert s.resolved["hydro"]["L"] == 3.0 and s.problem.L == 3.0  # nz = 3 layers x spacing 1
    s2 = loads_scene(coupled("particles", 'kind = "simulation2"'))
    assert s2.problem.L == pytest.approx(3 * 2 * 0.6666)  # spacing 2 r_max
    s3 = loads_scene(coupled("particles", "spacing = 1.5"))
    assert s3.problem.L == 4.5
    assert loads_scene(coupled("hydro", "L = 7.0")).problem.L == 7.0
    assert loads_scene(hydro_scene("[hydro]\nnz = 4\n")).problem.L == 10.0
    # Simulation 1: 10 layers of spacing 1, the L it states explicitly
    text, _ = scene_text_of("simulation1")
    assert loads_scene(text.replace("L = 10.0", "")).problem == load_scene("simulation1").problem


def test_resolved_scene_resolves_to_itself():
    from coupling.scene.resolver import resolve

    for s in (load_scene("simulation1"), load_scene("simulation2"), loads_scene(COUPLED),
              loads_scene(HYDRO_ONLY, "x.toml")):
        again = resolve(s.resolved, source=s.source)
        assert again.resolved == s.resolved
        assert again.problem == s.problem and again.dem_config == s.dem_config


# ------------------------------------------------------------------------------------------
# files the loader must refuse with one line, not a traceback
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("data, byte, offset", [
    (b"\x00\x01\x02\xff\xfe", 0xFF, 3),
    ("[scene]\nname = 'caf\u00e9'\n".encode("latin-1"), 0xE9, 19),
    ('[scene]\nmode = "hydro"\n'.encode("utf-16"), 0xFF, 0),
    (None, 0x8B, 1),  # gzip
])
def test_non_utf8_files_are_refused(tmp_path, data, byte, offset):
    import gzip

    if data is None:
        data = gzip.compress(b'[scene]\nmode = "hydro"\n')
    p = tmp_path / "bad.toml"
    p.write_bytes(data)
    with pytest.raises(SceneError) as err:
        load_scene(p)
    assert str(err.value) == (f"scene={str(p)!r} is invalid: not UTF-8 text (byte "
                              f"0x{byte:02x} at offset {offset})")


@pytest.mark.parametrize("text, what", [
    ("[scene]\nseed = " + "7" * 5000 + "\n", "not valid TOML"),
    ("[scene]\nmode = 'hydro'\n[hydro]\nx = " + "[" * 500 + "]" * 500 + "\n", "not valid TOML"),
    ("[scene\nmode = 'hydro'\n", "not valid TOML"),
    ("\ufeff[scene]\nmode = 'hydro'\n[hydro]\nnz = 2.5\n", None),  # BOM accepted, key refused
])
def test_unparsable_files_are_refused(tmp_path, text, what):
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(SceneError) as err:
        load_scene(p)
    msg = str(err.value)
    if what is None:
        assert msg.startswith("hydro.nz="), msg
    else:
        assert msg.startswith(f"scene={str(p)!r} is invalid: {what}"), msg


def test_non_regular_and_unreadable_files_are_refused(tmp_path):
    import os

    with pytest.raises(SceneError, match="is invalid: a directory"):
        load_scene(tmp_path)
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)  # reading it would block forever
    with pytest.raises(SceneError, match="not a regular file"):
        load_scene(fifo)
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (2 << 20))
    with pytest.raises(SceneError, match="more than a scene file may have"):
        load_scene(big)
    with pytest.raises(SceneError, match="scene="):
        load_scene("bad\x00name.toml")
    if os.geteuid() != 0:  # root reads anything
        locked = tmp_path / "locked.toml"
        locked.write_text('[scene]\nmode = "hydro"\n')
        locked.chmod(0)
        with pytest.raises(SceneError, match="cannot be read"):
            load_scene(locked)


def test_key_reference_is_docs_scenes_md():
    from pathlib import Path

    from coupling.scene.keys import SCHEMA, dem_keys, particle_keys
    from coupling.scene.reference import key_reference

    ref = key_reference()
    path = Path(__file__).resolve().parents[1] / "docs" / "scenes.md"
    assert path.exists() and path.read_text() == ref, (
        "docs/scenes.md is out of date; regenerate it with: python -c \"from coupling.scene.keys "
        "import key_reference; print(key_reference(), end='')\" > docs/scenes.md")
    keys = [f"{s}.{k}" for s in SCHEMA for k in SCHEMA[s]]
    keys += [f"dem.{k}" for k in dem_keys()]
    keys += [f"particles.{k}" for kind in ("simulation1", "simulation2")
             for k in particle_keys(kind)]
    for k in keys:
        assert f"`{k}`" in ref, k
    # every number has a finite documented range, checked by the scene's own limits or by
    # the class that owns it (key.owner: its RANGES table)
    for section, spec in [(s, SCHEMA[s]) for s in SCHEMA] + [("dem", dem_keys())] + [
            ("particles", particle_keys(kind)) for kind in ("simulation1", "simulation2")]:
        for name, key in spec.items():
            if key.kind in ("int", "float"):
                assert key.check is not None or key.owner is not None, f"{section}.{name}"
                assert key.allowed and "inf" not in key.allowed.replace(" or inf", ""), \
                    f"{section}.{name}: {key.allowed}"
                assert key.doc, f"{section}.{name}"


def test_overrides_are_validated_like_the_file_and_recorded():
    from coupling.scene.files import load_scene
    from coupling.scene.overrides import parse_override

    assert parse_override("hydro.method=skfem") == ("hydro.method", "skfem")
    assert parse_override("rain.a=0.5") == ("rain.a", 0.5)
    assert parse_override("hydro.columns=[2, 3]") == ("hydro.columns", [2, 3])
    assert parse_override('scene.name="x y"') == ("scene.name", "x y")
    with pytest.raises(SceneError, match="SECTION.KEY=VALUE"):
        parse_override("rain=1")
    s = load_scene("simulation1", {"hydro.method": "skfem", "rain.a": 0.5})
    assert s.resolved["hydro"]["method"] == "skfem" and s.resolved["rain"]["a"] == 0.5
    assert s.problem.a == 0.5
    base = load_scene("simulation1")
    assert base.with_overrides({"rain.a": 1.0}).resolved == base.resolved
    with pytest.raises(SceneError, match=r"rain\.a=-1"):
        load_scene("simulation1", {"rain.a": -1})
    with pytest.raises(SceneError, match=r"unknown key hydro\.bogus"):
        load_scene("simulation1", {"hydro.bogus": 1})
    with pytest.raises(SceneError, match=r"hydro\.method='fipyy'"):
        load_scene("simulation1", {"hydro.method": "fipyy"})


def test_method_must_apply_to_the_scene_and_the_refusal_says_why():
    from coupling.scene.files import load_scene

    # noise rules out the analytic series: refused naming the methods that apply and why
    with pytest.raises(SceneError, match=r"hydro\.method='analytic' is invalid.*one of "
                                         r"\['abm', 'fipy', 'skfem', 'skfem-p2'\]"
                                         r".*analytic: .*noise"):
        load_scene("simulation1", {"hydro.method": "analytic", "hydro.noise": 0.01})
    with pytest.raises(SceneError, match=r"caputo-abm: "):
        load_scene("simulation1", {"hydro.method": "caputo-abm"})
    with pytest.raises(SceneError, match=r"hydro\.corrector='pece'.*'solve' for "
                                         r"hydro\.method='skfem'"):
        load_scene("simulation1", {"hydro.method": "skfem", "hydro.corrector": "pece"})


# ------------------------------------------------------------------------------------------
# class refusals are named by their dotted key through a table, whatever their wording
# ------------------------------------------------------------------------------------------
def _bad(r) -> float:
    """A value below the range ``r`` of a class's RANGES table."""
    lo = r.lo if math.isfinite(r.lo) else -1.0
    return int(lo) - 1 if r.integer else float(lo) - 1.0


def _class_refusals():
    """(owner, name, provoke, dotted scene text) for every parameter a class range-checks:
    ``provoke()`` raises the class's ParameterError; the scene text sets the same value."""
    import dem.config
    import dem.initial
    import hydro
    from hydro.problems import OWNERS

    base = dict(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=1.0)
    scene_of = {"L": "hydro", "D": "hydro", "alpha": "hydro", "beta": "hydro", "d": "hydro",
                "d_rate": "hydro", "a": "rain", "rain_duration": "rain"}
    key_of = {"rain_duration": "duration"}
    for owner in ("FractalProblem", "FractionalProblem"):
        cls = OWNERS[owner]
        for name, r in cls.RANGES.items():
            v = _bad(r)
            kw = dict(base, **{name: v}, **({"beta": 1.5} if name != "beta" and
                                               owner == "FractionalProblem" else {}))
            eq = "fractal" if owner == "FractalProblem" else "fractional"
            text = coupled("hydro", f"equation = '{eq}'" + (
                "\nbeta = 1.5" if eq == "fractional" else ""), hydro_scene(""))
            text = coupled(scene_of[name], f"{key_of.get(name, name)} = {v}", text)
            yield owner, name, lambda cls=cls, kw=kw: cls(**kw), text
    # refused by the class after the schema's check: beta in (1, 2], a constant D
    yield "FractionalProblem", "beta", lambda: hydro.FractionalProblem(**dict(base, beta=2.5)), \
        hydro_scene("[hydro]\nequation = 'fractional'\nbeta = 2.5\n")
    yield "FractionalProblem", "D", lambda: hydro.FractionalProblem(
        **dict(base, beta=1.5, D=hydro.PowerLaw(1.0, 0.5))), hydro_scene(
        "[hydro]\nequation = 'fractional'\nbeta = 1.5\nD0 = 1.0\ngamma = 0.5\n")
    for name, r in hydro.PowerLaw.RANGES.items():
        kw = {"D0": 1.0, "gamma": 0.5, name: _bad(r)}
        yield "PowerLaw", name, lambda kw=kw: hydro.PowerLaw(**kw), hydro_scene(
            f"[hydro]\nD0 = {kw['D0']}\ngamma = {kw['gamma']}\n")
    noise_key = {"amplitude": "noise", "modes": "noise_modes", "frequency": "noise_frequency"}
    for name, r in hydro.Noise.RANGES.items():
        kw = {"amplitude": 0.1, name: _bad(r)}
        sec, key = ("scene", "seed") if name == "seed" else ("hydro", noise_key[name])
        yield "Noise", name, lambda kw=kw: hydro.Noise(**kw), coupled(
            sec, f"{key} = {kw[name]}", hydro_scene("[hydro]\nnoise = 0.1\n"))
    for name, r in dem.config.RANGES.items():
        v = _bad(r)
        yield "DEMConfig", name, lambda name=name, v=v: dem.config.DEMConfig(**{name: v}), \
            coupled("dem", f"{name} = {v}")
    yield "DEMConfig", "force", lambda: dem.config.DEMConfig(force="eq12"), \
        coupled("dem", 'force = "eq12"')
    yield "DEMConfig", "interaction_range", \
        lambda: dem.config.DEMConfig(interaction_range=0.5), \
        coupled("dem", "interaction_range = 0.5")  # below the diameter: a cross-field rule
    for kind in ("simulation1", "simulation2"):
        build = getattr(dem.initial, kind)
        params = {"nx", "ny", "nz", *inspect_params(build)}
        for name, r in dem.initial.RANGES.items():
            if name not in params:
                continue
            v = _bad(r)
            counts = {"nx": 2, "ny": 2, "nz": 2}
            kw = {name: v} if name not in counts else {}
            counts.update({name: v} if name in counts else {})
            yield kind, name, lambda b=build, c=counts, kw=kw: b(c["nx"], c["ny"], c["nz"],
                                                                 **kw), \
                coupled("particles", f"kind = '{kind}'\n{name} = {v}")
    yield "simulation1", "spacing", lambda: dem.initial.simulation1(2, 2, 2, spacing=0.5), \
        coupled("particles", "spacing = 0.5")  # below min_fraction x diameter: cross-field
    yield "simulation2", "r_max", lambda: dem.initial.simulation2(2, 2, 2, r_max=0.1), \
        coupled("particles", "kind = 'simulation2'\nr_max = 0.1")


def inspect_params(fn) -> set[str]:
    import inspect

    return set(inspect.signature(fn).parameters)


CLASS_REFUSALS = list(_class_refusals())


def test_every_class_range_is_provoked():
    import dem.config
    import hydro

    seen = {(o, n) for o, n, _, _ in CLASS_REFUSALS}
    for owner in ("FractalProblem", "FractionalProblem", "PowerLaw", "Noise"):
        assert {(owner, n) for n in hydro.problems.OWNERS[owner].RANGES} <= seen, owner
    assert {("DEMConfig", n) for n in dem.config.RANGES} <= seen
    assert len(CLASS_REFUSALS) > 60


@pytest.mark.parametrize("reworded", [False, True], ids=["as-worded", "reworded"])
@pytest.mark.parametrize("owner, name, provoke, text", CLASS_REFUSALS,
                         ids=[f"{o}.{n}" for o, n, _, _ in CLASS_REFUSALS])
def test_class_refusals_map_to_the_dotted_key_whatever_their_wording(
        monkeypatch, owner, name, provoke, text, reworded):
    """Each class's ParameterError names itself (owner, name); the scene's table maps it to
    the dotted key, and a scene setting that value is refused naming that key, even when
    every class message is reworded to something no pattern could read."""
    import dem.errors
    import hydro.errors
    from coupling.scene.keys import dem_keys, parameter_keys, particle_keys

    with pytest.raises(ValueError) as err:
        provoke()
    e = err.value
    assert (e.owner, e.name) == (owner, name) and e.allowed and e.value is not None
    key = parameter_keys()[(owner, name)]
    sec, k = key.split(".")
    known = {"dem": dem_keys(), "particles": {**particle_keys("simulation1"),
                                              **particle_keys("simulation2")}}
    from coupling.scene.keys import SCHEMA

    assert k in known.get(sec, SCHEMA[sec]), key
    if reworded:
        for mod in (hydro.errors, dem.errors):
            monkeypatch.setattr(mod.ParameterError, "__str__",
                                lambda self: "that will not do, sorry")
    msg = refused(text, key)
    assert f" is invalid: {key} must be " in msg and "sorry" not in msg
