"""The run contract: events see a run only through coupling.run.context.RunContext, a user's
event changes no result, and run() returns a RunResult that is the summary.json it wrote."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from helpers.scenes import TINY, with_keys

from coupling.run import events as ev
from coupling.run.context import RunContext
from coupling.run.driver import Run, build, drive, run
from coupling.run.result import STATUSES, RunResult
from coupling.scene import sections as sections_module
from coupling.scene.files import example_scenes, load_scene, loads_scene
from coupling.scene.reference import section_keys, sections_source

ROOT = Path(__file__).resolve().parents[1]

# 200 steps and a time-series row every 20: the steps the event below must see
SCENE = with_keys(TINY, scene="seed = 3", hydro="nz = 10", dem="steps = 200",
                  output="timeseries_every = 20")


def _members() -> set[str]:
    ann = set(RunContext.__annotations__)
    meths = {n for n, v in vars(RunContext).items() if callable(v) and not n.startswith("_")}
    return ann | meths


def test_every_event_uses_only_the_run_context():
    tree = ast.parse((ROOT / "coupling" / "run" / "events.py").read_text())
    used: dict[str, set[str]] = {}
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
        for fn in (n for n in cls.body if isinstance(n, ast.FunctionDef)):
            args = [a.arg for a in fn.args.args]
            if "ctx" not in args:
                continue
            assert "run" not in args, f"{cls.name}.{fn.name} takes the run itself"
            for node in ast.walk(fn):
                if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                        and node.value.id == "ctx"):
                    used.setdefault(node.attr, set()).add(f"{cls.name}.{fn.name}")
    assert used, "no event reads the context"
    outside = {a: sorted(w) for a, w in used.items() if a not in _members()}
    assert outside == {}
    # and every event class of the module takes (ctx, step)
    for name, obj in vars(ev).items():
        if isinstance(obj, type) and issubclass(obj, ev.Event) and obj is not ev.Event:
            assert list(inspect.signature(obj.__call__).parameters)[:3] == ["self", "ctx",
                                                                           "step"], name


def test_a_run_is_a_run_context(tmp_path):
    r = Run(loads_scene(SCENE), tmp_path / "r")
    assert isinstance(r, RunContext)
    missing = [m for m in _members() if not hasattr(r, m)]
    assert missing == []


@dataclass
class MeanTheta(ev.Event):
    """A user's event: the mean theta the particles use, every ``every`` steps."""

    seen: list[tuple[int, float]] = field(default_factory=list)

    def __call__(self, ctx: RunContext, step: int) -> None:
        self.seen.append((step, float(np.mean(ctx.theta_now()))))


@dataclass
class StopAt(ev.Event):
    """A user's terminal event: ends the run at the first multiple where ``step >= at``."""

    at: int = 0
    terminal: bool = True

    def __call__(self, ctx: RunContext, step: int) -> bool:
        return ctx.step >= self.at


def _csv(path: Path) -> list[list[str]]:
    return [line.split(",") for line in path.read_text().splitlines()]


def test_a_users_event_sees_the_run_and_changes_no_result(tmp_path):
    scene = loads_scene(SCENE)
    plain = run(scene, tmp_path / "plain")
    mine = MeanTheta(every=7, at_end=True)
    watched = run(scene, tmp_path / "watched", events=[mine])
    for name in ("timeseries.csv", "triggers.csv"):
        assert (tmp_path / "plain" / name).read_bytes() == \
            (tmp_path / "watched" / name).read_bytes(), name
    assert plain.first_trigger_time == watched.first_trigger_time
    steps = [s for s, _ in mine.seen]
    assert steps == list(range(0, 200, 7)) + [200]
    # where the time series has a row, the event saw the same mean theta
    rows = _csv(tmp_path / "watched" / "timeseries.csv")
    col = rows[0].index("mean_theta")
    table = {int(r[0]): float(r[col]) for r in rows[1:]}
    common = [(s, th) for s, th in mine.seen if s in table]
    assert len(common) >= 2  # steps 0 and 140
    for s, th in common:
        assert abs(th - table[s]) <= 1e-12 * max(1.0, abs(th)), s


def test_a_terminal_user_event_ends_the_run(tmp_path):
    res = run(loads_scene(SCENE), tmp_path / "r", events=[StopAt(every=30, at=60)])
    assert res.status == "completed" and res.steps == 60
    rows = _csv(tmp_path / "r" / "timeseries.csv")
    assert int(rows[-1][0]) == 60


def test_run_result_is_the_summary_it_wrote(tmp_path):
    res = run(loads_scene(SCENE), tmp_path / "r")
    assert isinstance(res, RunResult) and isinstance(res, dict)
    assert res.status in STATUSES and res.ok
    assert res.to_json() == (tmp_path / "r" / "summary.json").read_text()
    on_disk = json.loads((tmp_path / "r" / "summary.json").read_text())
    for key in ("status", "message", "steps", "time", "exchanges", "first_trigger_time",
                "triggered_fraction", "n_particles", "mode"):
        assert getattr(res, key) == on_disk[key], key
    assert res.steps == 200 and res.exchanges == 21  # the nodes 0, 10, ..., 200
    assert "status" in dir(res)


def test_typed_sections_are_generated_from_the_key_table():
    assert (ROOT / "coupling" / "scene" / "sections.py").read_text() == sections_source()


KIND = {"int": int, "float": (int, float), "str": str, "bool": bool, "list": list}


def test_every_scene_resolves_into_its_typed_frozen_sections():
    keys = section_keys()
    for name in ["simulation1", "simulation2", *example_scenes()]:
        scene = load_scene(name)
        secs = scene.sections
        for sec, table in scene.resolved.items():
            typed = getattr(secs, sec)
            for key, value in table.items():  # every resolved value, typed as the table says
                assert getattr(typed, key) == value, (name, sec, key)
                k = keys[sec][key]
                if value is not None and k.kind in KIND:
                    assert isinstance(value, KIND[k.kind]) and not (
                        k.kind != "bool" and isinstance(value, bool)), (name, sec, key, value)
        for sec in set(keys) - set(scene.resolved):
            assert getattr(secs, sec) is None, (name, sec)
        with pytest.raises(dataclasses.FrozenInstanceError):
            secs.output.timeseries_every = 1  # type: ignore[misc]
    assert {f.name for f in dataclasses.fields(sections_module.Sections)} == set(keys)


def test_build_then_drive_is_the_run(tmp_path):
    scene = loads_scene(SCENE)
    straight = run(scene, tmp_path / "run")
    state = build(scene, tmp_path / "split")
    assert not (tmp_path / "split").exists()  # built: particles, columns, map; nothing written
    assert isinstance(state, RunContext) and state.sim is not None
    assert state.radii.shape == (36,) and state.hyd.theta.shape[0] == 12  # 4 x 3 columns
    assert state.hyd.time == 0.0
    res = drive(state, [MeanTheta(every=50)])
    assert res.status == "completed" and res.steps == straight.steps
    for name in ("timeseries.csv", "triggers.csv", "columns.npz"):
        assert (tmp_path / "run" / name).read_bytes() == (tmp_path / "split" / name).read_bytes()
    assert state.hyd.time >= 0.2  # the same state, driven to the end (and its look-ahead)
