"""Property-based proof that the scene loader refuses every bad scene with one SceneError.

Generated mutations of valid scenes (unknown and missing keys at every level, wrong types,
NaN / inf / huge / negative numbers, syntax garbage, non-UTF-8 bytes, the packaged scene cut
at every byte offset) either load and resolve to themselves, or are refused with a
:class:`SceneError` naming the dotted key (or ``scene=`` for a file-level problem) within a
second; no other exception type ever escapes.  Scenes are only loaded, never run.
"""

from __future__ import annotations

import copy
import math
import re
import tempfile
import time
from pathlib import Path

from helpers.limits import HANG_S
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coupling.scene.files import load_scene, loads_scene, scene_text
from coupling.scene.keys import SCHEMA, SceneError, dem_keys, key_path, particle_keys
from coupling.scene.resolver import resolve

SIM1_TEXT, _ = scene_text("simulation1")
SIM2_TEXT, _ = scene_text("simulation2")
SMALL = {"scene": {"mode": "coupled", "seed": 1}, "rain": {"a": 3.0, "duration": 0.2},
         "hydro": {"L": 3.0, "nz": 12, "k_sigma": 0.2},
         "particles": {"kind": "simulation1", "nx": 4, "ny": 3, "nz": 3},
         "dem": {"steps": 300}, "coupling": {"exchange_interval": 10},
         "output": {"columns_every": 50}}
HYDRO = {"scene": {"mode": "hydro", "seed": 3}, "rain": {"a": 0.5, "duration": 1.0},
         "hydro": {"alpha": 0.9, "beta": 2.5, "D": 100.0, "L": 5.0, "nz": 20,
                   "columns": [3, 2], "noise": 0.01}}
FIRST = copy.deepcopy(SMALL)
FIRST["scene"]["mode"] = "first_trigger"
BASES = [loads_scene(SIM1_TEXT).extra["raw"], loads_scene(SIM2_TEXT).extra["raw"], SMALL, HYDRO,
         FIRST]

SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
COUNT = {"cases": 0}
# a refusal names a key: "section.key=", "section.key[i]=", "section=" or "scene=" (file);
# a name that is not a bare TOML key is quoted ("n z")
_PART = r'(?:[A-Za-z0-9_-]+|"(?:[^"\\]|\\.)*")'
NAMED = re.compile(rf"^(?P<key>{_PART}(?:\.{_PART})?)(?:\[\d+\])?=")


def _known_keys() -> set[str]:
    keys = {f"{s}.{k}" for s in SCHEMA for k in SCHEMA[s]} | set(SCHEMA) | {"scene"}
    keys |= {f"dem.{k}" for k in dem_keys()}
    for kind in ("simulation1", "simulation2"):
        keys |= {f"particles.{k}" for k in particle_keys(kind)}
    return keys


KNOWN = _known_keys()


def _key_kind(section: str, key: str) -> str | None:
    """The schema type of section.key (None if unknown)."""
    spec = dict(SCHEMA.get(section, {}))
    if section == "dem":
        spec = dem_keys()
    elif section == "particles":
        spec = {**particle_keys("simulation1"), **particle_keys("simulation2")}
    return spec[key].kind if key in spec else None


def check(load, mutated: str | None = None, strict: bool = False):
    """Run ``load()``; assert the contract. ``mutated``: the dotted key that was changed;
    ``strict``: the change alone is invalid (wrong type / NaN), so it must be named."""
    COUNT["cases"] += 1
    t0 = time.perf_counter()
    try:
        scene = load()
    except SceneError as err:
        elapsed = time.perf_counter() - t0
        assert elapsed < HANG_S, f"refusal took {elapsed:.2f} s (a hang): {err}"
        msg = str(err)
        m = NAMED.match(msg)
        assert m, f"the refusal names no key: {msg}"
        named = m.group("key")
        assert "\n" not in msg and len(msg) < 2000, msg
        if mutated is not None and named == mutated.split(".", 1)[0] and "." not in named:
            return None  # the section as a whole (not a table, missing, not allowed)
        # a key of the schema, or the unknown key itself
        assert named in KNOWN or named == mutated or " is invalid: unknown " in msg or (
            mutated is not None and named.startswith(mutated.split(".", 1)[0] + ".")), msg
        if strict:
            assert named == mutated, f"{mutated} changed, but {named} refused: {msg}"
        return None
    # accepted: the resolved scene is valid and a fixed point
    again = resolve(copy.deepcopy(scene.resolved), source=scene.source)
    assert again.resolved == scene.resolved
    assert again.problem == scene.problem and again.dem_config == scene.dem_config
    assert scene.mode in ("coupled", "first_trigger", "hydro")
    assert not strict, f"{mutated}: an invalid value was accepted: {scene.resolved}"
    return scene


# ------------------------------------------------------------------------------------------
# values
# ------------------------------------------------------------------------------------------
NASTY = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-300, 5e-324, -0.0, 0.0, -1.0, -1,
         0, 1, 2**31, 2**32, 2**32 - 1, 2**62, 2**64, -2**64, 10**400, True, False, "", "x",
         "nan", "1e3", "first_trigger", "cuda", [], [1], [1, 2], [2**62, 2**62], ["timeseries"],
         {}, {"a": 1}]
VALUES = st.one_of(
    st.sampled_from(NASTY),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-2**70, max_value=2**70),
    st.text(max_size=8),
    st.lists(st.one_of(st.integers(-3, 2**40), st.floats(), st.text(max_size=3)), max_size=3),
)


def _type_wrong(kind: str | None, v) -> bool:
    """True if v can never be valid for a key of this schema kind (or is a NaN)."""
    if kind is None:
        return False
    if isinstance(v, float) and math.isnan(v):
        return kind in ("int", "float")
    if kind == "bool":
        return not isinstance(v, bool)
    if kind == "int":
        return not (isinstance(v, int) and not isinstance(v, bool))
    if kind == "float":
        return not (isinstance(v, (int, float)) and not isinstance(v, bool))
    if kind == "str":
        return not isinstance(v, str)
    if kind == "list":
        return not isinstance(v, list)
    return False


@st.composite
def mutations(draw):
    """(raw dict, dotted key mutated, strict) from one valid base scene."""
    raw = copy.deepcopy(draw(st.sampled_from(BASES)))
    op = draw(st.sampled_from(["set", "set", "set", "unknown", "delete", "section", "nested"]))
    sections = sorted(SCHEMA)
    sec = draw(st.sampled_from(sections))
    if op == "section":  # a whole section replaced by a non-table, or an unknown section
        if draw(st.booleans()):
            raw[sec] = draw(VALUES)
            return raw, sec, not isinstance(raw[sec], dict)
        name = draw(st.sampled_from(["weather", "Scene", "dem2", "", "hydro.x"]))
        raw[name] = {"a": 1}
        return raw, key_path(name), True
    table = raw.setdefault(sec, {})
    if op == "delete":
        if table and draw(st.booleans()):
            key = draw(st.sampled_from(sorted(table)))
            del table[key]
            return raw, key_path(sec, key), False
        raw.pop(sec)
        return raw, sec, False
    if op == "unknown":
        key = draw(st.sampled_from(["alfa", "stop", "Dt", "n z", "k3", "mode2", ""]))
        table[key] = draw(VALUES)
        return raw, key_path(sec, key), True
    if sec == "particles":
        keys = sorted(particle_keys(table.get("kind", "simulation1")
                                    if isinstance(table.get("kind"), str) and
                                    table.get("kind") in ("simulation1", "simulation2")
                                    else "simulation1"))
    elif sec == "dem":
        keys = sorted(dem_keys())
    else:
        keys = sorted(SCHEMA[sec])
    key = draw(st.sampled_from(keys))
    if op == "nested":
        table[key] = {"deeper": draw(VALUES)}
        return raw, f"{sec}.{key}", True
    v = draw(VALUES)
    table[key] = v
    return raw, f"{sec}.{key}", _type_wrong(_key_kind(sec, key), v)


@settings(max_examples=700, **SETTINGS)
@given(mutations())
def test_mutated_scenes_are_refused_naming_the_key_or_accepted(case):
    raw, key, strict = case
    # (a refusal of another key may come first when the base lacks the section: not strict)
    check(lambda: resolve(raw, source="fuzz.toml"), key, strict)


# ------------------------------------------------------------------------------------------
# text and bytes
# ------------------------------------------------------------------------------------------
GARBAGE = st.one_of(st.text(max_size=12),
                    st.sampled_from(["[", "]", "=", "[[dem]]", "[dem", "\"", "'''", "\\",
                                     "\x00", "\x7f", "nan", "= =", "a.b.c = 1", "x = [" * 50,
                                     "\n[scene]\n", "\r", "\u2028", "\ud7ff", "#", "{a=1}",
                                     "seed = 1" + "0" * 5000]))


@settings(max_examples=200, **SETTINGS)
@given(st.sampled_from([SIM1_TEXT, SIM2_TEXT]), st.integers(0, 4000), GARBAGE,
       st.integers(0, 3))
def test_syntax_garbage_is_refused_or_accepted(text, where, junk, cut):
    where = where % (len(text) + 1)
    mutated = text[:where] + junk + text[where + cut:]
    check(lambda: loads_scene(mutated, "fuzz.toml"))


_TMP = Path(tempfile.mkdtemp(prefix="rainslide-fuzz-"))


def _load_bytes(data: bytes):
    p = _TMP / "s.toml"
    p.write_bytes(data)
    return load_scene(p)


@settings(max_examples=150, **SETTINGS)
@given(st.sampled_from([SIM1_TEXT.encode(), SIM2_TEXT.encode()]), st.integers(0, 4000),
       st.binary(min_size=1, max_size=6))
def test_non_utf8_bytes_in_a_file_are_refused(data, where, junk):
    where = where % (len(data) + 1)
    mutated = data[:where] + junk + data[where:]
    try:
        mutated.decode("utf-8")
        utf8 = True
    except UnicodeDecodeError:
        utf8 = False
    scene = check(lambda: _load_bytes(mutated))
    if not utf8:
        assert scene is None
        try:
            _load_bytes(mutated)
        except SceneError as err:
            assert re.match(r"^scene='.*' is invalid: not UTF-8 text \(byte 0x[0-9a-f]{2} at "
                            r"offset \d+\)$", str(err)), str(err)


def test_every_truncation_of_the_packaged_scene():
    """The packaged Simulation 1 cut at every byte offset (as a file, as bytes): never a
    silent hydrology-only run, never another exception."""
    data = SIM1_TEXT.encode()
    for n in range(len(data) + 1):
        scene = check(lambda n=n: _load_bytes(data[:n]))
        if scene is not None:  # what is left says what it is: a coupled scene
            assert scene.mode == "coupled" and "particles" in scene.resolved


def test_the_fuzz_ran_enough_cases():
    """More than 1000 generated cases per run (this test runs last in this file)."""
    assert COUNT["cases"] >= 1000, COUNT
