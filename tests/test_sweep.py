"""rainslide sweep: the sweep file (every spec form, refusals by name), the point list, and real
sweeps on an embedded LocalCluster, on a `dask scheduler` + `dask worker` started here, and in
one process: each point's result equals coupling.run.driver.run of that point, bit for bit."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers.scenes import TINY

from coupling import cli
from coupling.io.rundir import RunDirError
from coupling.run.driver import run
from coupling.scene.files import load_scene
from coupling.sweep.spec import (
    RESULT_COLUMNS,
    SUMMARY_KEYS,
    SweepError,
    load_sweep,
    loads_sweep,
    read_results,
    run_sweep,
)
from coupling.sweep.worker import run_point

# six points in both modes, with different particle counts one after the other on a worker
# (Taichi fields of one point must not leak into the next) and one diverging point (3)
SWEEP = """
[sweep]
scene = "tiny.toml"
mode = "zip"
collect = ["steps", "n_particles", "scene.hydro.method"]

[set]
"dem.steps" = 300

[vary]
"scene.mode" = ["first_trigger", "coupled", "first_trigger", "coupled", "coupled", "first_trigger"]
"particles.nx" = [3, 4, 4, 3, 5, 5]
"rain.a" = [3.0, 5.0, 2.0, 3.0, 4.0, 6.0]
"dem.max_kinetic_energy" = [1000.0, 1000.0, 1000.0, 1e-9, 1000.0, 1000.0]
"""
NPOINTS = 6
DIVERGING = 3


def write_sweep(d: Path, text: str = SWEEP, name: str = "sweep.toml") -> Path:
    d.mkdir(parents=True, exist_ok=True)
    (d / "tiny.toml").write_text(TINY)
    (d / name).write_text(text)
    return d / name


def sweep_text(vary: str, sweep: str = "", set_: str = "") -> str:
    return f'[sweep]\nscene = "tiny.toml"\n{sweep}\n[set]\n{set_}\n[vary]\n{vary}\n'


def spec_of(tmp_path: Path, vary: str, sweep: str = "", set_: str = ""):
    return load_sweep(write_sweep(tmp_path, sweep_text(vary, sweep, set_)))


# ------------------------------------------------------------------------------------------
# the sweep file
# ------------------------------------------------------------------------------------------
def test_grid_of_every_list_form(tmp_path):
    s = spec_of(tmp_path, '"hydro.alpha" = [0.5, 0.75, 1.0]\n'
                          '"dem.slope_deg" = { linspace = [40, 70, 4] }\n'
                          '"hydro.D" = { logspace = [0, 2, 3] }\n'
                          '"scene.seed" = { range = [3, 9, 3] }\n')
    assert s.mode == "grid" and s.keys == ["hydro.alpha", "dem.slope_deg", "hydro.D",
                                           "scene.seed"]
    alpha, slope, D, seed = [0.5, 0.75, 1.0], [40.0, 50.0, 60.0, 70.0], [1.0, 10.0, 100.0], [3, 6]
    assert len(s.points) == 3 * 4 * 3 * 2
    # the cartesian product in file order, the last key fastest
    assert [tuple(p.values()) for p in s.points] == list(itertools.product(alpha, slope, D,
                                                                           seed))
    assert all(isinstance(p["scene.seed"], int) for p in s.points)
    assert all(isinstance(p["dem.slope_deg"], float) for p in s.points)
    # [set] is in every point's overrides, the varied values after it
    s2 = spec_of(tmp_path, '"hydro.alpha" = [0.5, 1.0]', set_='"dem.steps" = 200')
    assert s2.overrides(1) == {"dem.steps": 200, "hydro.alpha": 1.0}


def test_bare_dotted_keys_are_the_quoted_ones(tmp_path):
    a = spec_of(tmp_path, '"hydro.alpha" = [0.5, 1.0]\n"dem.slope_deg" = [40, 50]\n')
    b = spec_of(tmp_path, "hydro.alpha = [0.5, 1.0]\ndem.slope_deg = [40, 50]\n")
    assert a.points == b.points and len(a.points) == 4


def test_zip_pairs_lists_and_checks_lengths(tmp_path):
    s = spec_of(tmp_path, '"hydro.alpha" = [0.5, 0.75, 1.0]\n'
                          '"dem.slope_deg" = { linspace = [40, 60, 3] }\n', 'mode = "zip"')
    assert [tuple(p.values()) for p in s.points] == [(0.5, 40.0), (0.75, 50.0), (1.0, 60.0)]
    with pytest.raises(SweepError, match=r'vary\."dem\.slope_deg".*has 4'):
        spec_of(tmp_path, '"hydro.alpha" = [0.5, 0.75, 1.0]\n'
                          '"dem.slope_deg" = [40, 50, 60, 70]\n', 'mode = "zip"')


RANDOM = ('"dem.k1" = { uniform = [0.002, 0.01] }\n'
          '"dem.gamma" = { loguniform = [0.001, 0.1] }\n'
          '"scene.seed" = { randint = [0, 3] }\n'
          '"hydro.method" = { choice = ["abm", "skfem"] }\n')


def test_random_samples_are_reproducible_from_the_seed(tmp_path):
    a = spec_of(tmp_path, RANDOM, 'mode = "random"\nsamples = 64\nseed = 7')
    b = spec_of(tmp_path, RANDOM, 'mode = "random"\nsamples = 64\nseed = 7')
    c = spec_of(tmp_path, RANDOM, 'mode = "random"\nsamples = 64\nseed = 8')
    assert len(a.points) == 64 and a.points == b.points and a.points != c.points
    k1 = np.array([p["dem.k1"] for p in a.points])
    g = np.array([p["dem.gamma"] for p in a.points])
    seeds = [p["scene.seed"] for p in a.points]
    assert k1.min() >= 0.002 and k1.max() < 0.01 and len(set(k1)) == 64
    assert g.min() >= 0.001 and g.max() <= 0.1
    # log-uniform: about half the draws below the geometric mean (binomial(64, 1/2) bounds)
    assert 16 < (g < 0.01).sum() < 48
    assert set(seeds) == {0, 1, 2, 3} and all(isinstance(x, int) for x in seeds)
    assert {p["hydro.method"] for p in a.points} == {"abm", "skfem"}
    # each key has its own generator: dropping a key leaves the others' draws; more samples
    # extend the same sequence
    fewer = spec_of(tmp_path, RANDOM.split("\n", 1)[1], 'mode = "random"\nsamples = 64\nseed = 7')
    assert [p["dem.gamma"] for p in fewer.points] == list(g)
    more = spec_of(tmp_path, RANDOM, 'mode = "random"\nsamples = 80\nseed = 7')
    assert more.points[:64] == a.points


@pytest.mark.parametrize("sweep, vary, set_, named", [
    ('bogus = 1', '"hydro.alpha" = [1.0]', "", "sweep.bogus"),
    ('mode = "cube"', '"hydro.alpha" = [1.0]', "", "sweep.mode"),
    ('samples = 4', '"hydro.alpha" = [1.0]', "", "sweep.samples"),
    ('seed = 4', '"hydro.alpha" = [1.0]', "", "sweep.seed"),
    ('mode = "random"', '"dem.k1" = { uniform = [0, 1] }', "", "sweep.samples"),
    ('mode = "random"\nsamples = 0', '"dem.k1" = { uniform = [0, 1] }', "", "sweep.samples"),
    ('collect = ["bogus"]', '"hydro.alpha" = [1.0]', "", "sweep.collect[0]"),
    ('collect = ["steps.x"]', '"hydro.alpha" = [1.0]', "", "sweep.collect[0]"),
    ('keep_runs = 1', '"hydro.alpha" = [1.0]', "", "sweep.keep_runs"),
    ("", '"hydro.alpa" = [1.0]', "", 'vary."hydro.alpa"'),
    ("", '"hydrology.alpha" = [1.0]', "", 'vary."hydrology.alpha"'),
    ("", '"alpha" = [1.0]', "", 'vary.alpha'),
    ("", '"hydro.alpha" = []', "", 'vary."hydro.alpha"'),
    ("", '"hydro.alpha" = 0.5', "", 'vary."hydro.alpha"'),
    ("", '"hydro.alpha" = { uniform = [0.1, 1] }', "", 'vary."hydro.alpha"'),
    ("", '"hydro.alpha" = { linspace = [0.1, 1] }', "", 'vary."hydro.alpha".linspace'),
    ("", '"hydro.alpha" = { linspace = [0.1, 1, 2.5] }', "", 'vary."hydro.alpha".linspace'),
    ("", '"hydro.alpha" = { linspace = [0.1, nan, 2] }', "", 'vary."hydro.alpha".linspace'),
    ("", '"scene.seed" = { range = [0, 4, 0] }', "", 'vary."scene.seed".range'),
    ("", '"scene.seed" = { range = [4, 0] }', "", 'vary."scene.seed".range'),
    ("", '"hydro.alpha" = { steps = [1, 2] }', "", 'vary."hydro.alpha"'),
    ('mode = "random"\nsamples = 2', '"hydro.alpha" = [0.5, 1.0]', "", 'vary."hydro.alpha"'),
    ('mode = "random"\nsamples = 2', '"dem.k1" = { uniform = [1, 0] }', "",
     'vary."dem.k1".uniform'),
    ('mode = "random"\nsamples = 2', '"dem.k1" = { loguniform = [0, 1] }', "",
     'vary."dem.k1".loguniform'),
    ('mode = "random"\nsamples = 2', '"scene.seed" = { randint = [0, 1.5] }', "",
     'vary."scene.seed".randint'),
    ("", "", "", "vary"),
    ("", '"hydro.alpha" = [1.0]', '"hydro.alpha" = 0.5', 'vary."hydro.alpha"'),
    ("", '"hydro.alpha" = [1.0]', '"dem.bogus" = 1', 'set."dem.bogus"'),
])
def test_bad_sweep_files_are_refused_by_name(tmp_path, sweep, vary, set_, named):
    with pytest.raises(SweepError) as err:
        spec_of(tmp_path, vary, sweep, set_)
    assert str(err.value).startswith(named + "="), str(err.value)


def test_bad_files_and_sections_are_refused(tmp_path):
    with pytest.raises(SweepError, match=r"^extra=.*unknown section \[extra\]"):
        loads_sweep('[sweep]\nscene = "simulation1"\n[vary]\n"hydro.alpha" = [1.0]\n[extra]\n')
    with pytest.raises(SweepError, match=r"^sweep.scene=None"):
        loads_sweep('[vary]\n"hydro.alpha" = [1.0]\n')
    with pytest.raises(SweepError, match=r"^sweep.scene='nope.toml' is invalid"):
        loads_sweep('[sweep]\nscene = "nope.toml"\n[vary]\n"hydro.alpha" = [1.0]\n',
                    base_dir=tmp_path)
    with pytest.raises(SweepError, match="not valid TOML"):
        loads_sweep("[sweep\n")
    with pytest.raises(SweepError, match="no such file"):
        load_sweep(tmp_path / "missing.toml")
    # a packaged scene by name; a path relative to the sweep file, not the working directory
    assert loads_sweep('[sweep]\nscene = "simulation1"\n[vary]\n"hydro.alpha" = [1.0]\n') \
        .scene_source == "simulation1.toml"
    sub = tmp_path / "sub"
    p = write_sweep(sub, sweep_text('"hydro.alpha" = [1.0]'))
    assert Path(load_sweep(p).scene_source) == sub / "tiny.toml"


def test_every_point_is_resolved_before_anything_runs(tmp_path):
    s = spec_of(tmp_path, '"hydro.alpha" = [0.5, 1.0]\n"rain.a" = [1.0, -2.0]\n')
    with pytest.raises(SweepError, match=r"^point 1 \(hydro.alpha=0.5, rain.a=-2.0\): "
                                         r"rain.a=-2.0 is invalid"):
        s.resolve_points()
    out = tmp_path / "out"
    with pytest.raises(SweepError, match="^point 1 "):
        run_sweep(s, out, workers=0)
    assert not out.exists()  # refused before the directory was made
    ok = spec_of(tmp_path, '"hydro.alpha" = [0.5, 1.0]')
    scenes = ok.resolve_points()
    assert [sc.resolved["hydro"]["alpha"] for sc in scenes] == [0.5, 1.0]


# ------------------------------------------------------------------------------------------
# real sweeps
# ------------------------------------------------------------------------------------------
def _serial(sweep_file: Path, tmp: Path) -> list[dict]:
    """Each point run on its own with coupling.run.driver.run, in this process."""
    spec = load_sweep(sweep_file)
    out = []
    for i in range(len(spec.points)):
        scene = load_scene(sweep_file.parent / "tiny.toml", spec.overrides(i))
        out.append(run(scene, tmp / f"serial{i}"))
    return out


@pytest.fixture(scope="module")
def embedded(tmp_path_factory):
    """The sweep on an embedded LocalCluster with 2 workers, and each point run serially."""
    d = tmp_path_factory.mktemp("embedded")
    f = write_sweep(d)
    seen = []
    result = run_sweep(load_sweep(f), d / "out", workers=2,
                       progress=lambda done, total, info: seen.append((done, total, info)))
    return {"dir": d, "file": f, "out": d / "out", "result": result, "progress": seen,
            "serial": _serial(f, d)}


def _same_bits(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a.hex() == b.hex()
    return type(a) is type(b) and a == b


RESULTS = ("status", "message", "first_trigger_time", "triggered_fraction",
           "final_mean_velocity", "steps", "n_particles")


def test_embedded_sweep_equals_serial_runs_bit_for_bit(embedded):
    res, out = embedded["result"], embedded["out"]
    assert res["status"] == "completed" and res["ran"] == list(range(NPOINTS))
    assert res["counts"] == {"completed": NPOINTS - 1, "diverged": 1}
    # points ran on 2 worker processes (not this one), at least one ran several points
    workers = res["workers"]
    assert len(set(workers)) == 2 and str(os.getpid()) not in {w.split(":")[-1]
                                                               for w in workers}
    assert max(workers.count(w) for w in set(workers)) >= 2
    for i, serial in enumerate(embedded["serial"]):
        s = json.loads((out / "points" / f"{i:04d}" / "summary.json").read_text())
        for key in RESULTS:
            assert _same_bits(s[key], serial[key]) if not isinstance(serial[key], list) else \
                all(map(_same_bits, s[key], serial[key])), (i, key, s[key], serial[key])
        assert s["scene"] == json.loads(json.dumps(serial["scene"]))
    assert embedded["serial"][DIVERGING]["status"] == "diverged"
    assert {s["mode"] for s in embedded["serial"]} == {"coupled", "first_trigger"}
    assert len({s["n_particles"] for s in embedded["serial"]}) == 3


def test_results_csv_has_one_row_per_point(embedded):
    out = embedded["out"]
    rows = read_results(out / "results.csv")
    spec = load_sweep(embedded["file"])
    assert list(rows[0]) == ["point", *spec.keys, *RESULT_COLUMNS, "steps", "n_particles",
                             "scene.hydro.method"]
    assert [int(r["point"]) for r in rows] == list(range(NPOINTS))
    for r, serial, values in zip(rows, embedded["serial"], spec.points, strict=True):
        assert r["scene.mode"] == values["scene.mode"]
        assert int(r["particles.nx"]) == values["particles.nx"]
        assert float(r["rain.a"]) == values["rain.a"]
        assert r["status"] == serial["status"] and r["message"] == serial["message"]
        ft = serial["first_trigger_time"]
        assert (r["first_trigger_time"] == "") if ft is None else \
            float(r["first_trigger_time"]).hex() == ft.hex()
        assert float(r["triggered_fraction"]).hex() == serial["triggered_fraction"].hex()
        v = [float(r[f"final_mean_velocity_{c}"]) for c in "xyz"]
        assert [x.hex() for x in v] == [x.hex() for x in serial["final_mean_velocity"]]
        assert int(r["steps"]) == serial["steps"]
        assert r["scene.hydro.method"] == "abm"
        assert float(r["wall_time"]) > 0
    assert rows[DIVERGING]["status"] == "diverged" and "diverged at step" in \
        rows[DIVERGING]["message"]
    # the directory: the sweep file, the points, a summary per point, no run folders
    assert (out / "sweep.toml").read_text() == SWEEP
    pts = json.loads((out / "points.json").read_text())
    assert [p["values"] for p in pts["points"]] == spec.points
    assert sorted(p.name for p in (out / "points").iterdir()) == [f"{i:04d}"
                                                                  for i in range(NPOINTS)]
    assert all(sorted(x.name for x in p.iterdir()) == ["summary.json"]
               for p in (out / "points").iterdir())
    # progress: done counts up to every point, never more running than workers
    seen = embedded["progress"]
    assert seen[-1][:2] == (NPOINTS, NPOINTS) and seen[-1][2]["running"] == 0
    assert seen[-1][2]["failed"] == 1
    assert all(info["running"] <= 2 for _, _, info in seen)


def test_summary_keys_are_a_runs(embedded):
    # left_domain: only in a terrain run's summary
    assert set(SUMMARY_KEYS) == set(embedded["serial"][0]) | {"left_domain"}


@pytest.fixture(scope="module")
def scheduler():
    """A real `dask scheduler` and two `dask worker` processes on 127.0.0.1 (self-stopping:
    idle timeout, worker lifetime), stopped in the finally."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    addr = f"tcp://127.0.0.1:{port}"
    env = {k: v for k, v in os.environ.items() if k != "RAINSLIDE_THREADS"}
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
                               "--idle-timeout", "300"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nthreads", "1",
                 "--no-nanny", "--no-dashboard", "--death-timeout", "60", "--lifetime",
                 "300s"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(addr, timeout=60) as c:
            c.wait_for_workers(2, timeout=60)
        yield addr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def _rows_without_wall(path: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in read_results(path)]


def test_external_scheduler_gives_the_embedded_results(embedded, scheduler, tmp_path):
    out = tmp_path / "out"
    res = run_sweep(load_sweep(embedded["file"]), out, scheduler=scheduler)
    assert res["status"] == "completed" and res["ran"] == list(range(NPOINTS))
    assert len(set(res["workers"])) == 2
    assert _rows_without_wall(out / "results.csv") == \
        _rows_without_wall(embedded["out"] / "results.csv")
    for i in range(NPOINTS):
        a = json.loads((out / "points" / f"{i:04d}" / "summary.json").read_text())
        b = json.loads((embedded["out"] / "points" / f"{i:04d}" / "summary.json").read_text())
        for key in RESULTS + ("scene", "dem_config", "exchanges"):
            assert a[key] == b[key], (i, key)


def test_ctrl_c_on_a_cluster_cancels_and_resumes(embedded, scheduler, tmp_path):
    out = tmp_path / "out"

    def ctrl_c(done, total, info):
        raise KeyboardInterrupt

    res = run_sweep(load_sweep(embedded["file"]), out, scheduler=scheduler, progress=ctrl_c)
    assert res["status"] == "interrupted" and res["ran"] == []
    assert [r["status"] for r in read_results(out / "results.csv")] == ["pending"] * NPOINTS
    res = run_sweep(load_sweep(embedded["file"]), out, scheduler=scheduler, resume=True)
    assert res["status"] == "completed" and res["ran"] == list(range(NPOINTS))
    assert _rows_without_wall(out / "results.csv") == \
        _rows_without_wall(embedded["out"] / "results.csv")


def test_resume_runs_only_the_points_not_completed(embedded, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(embedded["out"], out)
    before = {p.parent.name: p.read_bytes() for p in out.glob("points/*/summary.json")}
    (out / "points" / "0002" / "summary.json").unlink()  # never finished
    s4 = out / "points" / "0004" / "summary.json"
    s4.write_text(json.dumps({"status": "error", "message": "worker lost"}))
    (out / "results.csv").unlink()
    res = run_sweep(load_sweep(embedded["file"]), out, workers=0, resume=True)
    # the diverged point (3) runs again: only completed points are skipped
    assert res["ran"] == [2, 3, 4] and res["skipped"] == [0, 1, 5]
    assert res["counts"] == {"completed": NPOINTS - 1, "diverged": 1}
    after = {p.parent.name: p.read_bytes() for p in out.glob("points/*/summary.json")}
    for name in ("0000", "0001", "0005"):  # untouched
        assert after[name] == before[name]
    assert _rows_without_wall(out / "results.csv") == \
        _rows_without_wall(embedded["out"] / "results.csv")
    # a second resume runs only the diverged point again
    again = run_sweep(load_sweep(embedded["file"]), out, workers=0, resume=True)
    assert again["ran"] == [DIVERGING] and len(again["skipped"]) == NPOINTS - 1


def test_resume_refuses_another_sweep_file_and_a_fresh_sweep_a_full_dir(embedded, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(embedded["out"], out)
    other = write_sweep(tmp_path / "other", SWEEP.replace("6.0]", "7.0]"))
    with pytest.raises(RunDirError, match="differs from"):
        run_sweep(load_sweep(other), out, workers=0, resume=True)
    with pytest.raises(RunDirError, match="not empty; pass --resume"):
        run_sweep(load_sweep(embedded["file"]), out, workers=0)
    with pytest.raises(RunDirError, match="no sweep.toml"):
        run_sweep(load_sweep(embedded["file"]), tmp_path / "empty", workers=0, resume=True)
    # a completed summary whose scene is not the point's (the base scene changed) is refused
    changed = write_sweep(tmp_path / "changed")
    (changed.parent / "tiny.toml").write_text(TINY.replace("seed = 1", "seed = 2"))
    shutil.copy(embedded["out"] / "sweep.toml", out / "sweep.toml")
    with pytest.raises(RunDirError, match="point 0's summary was run with another scene"):
        run_sweep(load_sweep(changed), out, workers=0, resume=True)


FAST = sweep_text('"rain.a" = [2.0, 3.0, 4.0, 5.0]', set_='"scene.mode" = "first_trigger"')


def test_ctrl_c_leaves_a_resumable_sweep(tmp_path):
    f = write_sweep(tmp_path, FAST)
    out = tmp_path / "out"

    def ctrl_c(done, total, info):
        if done == 1:
            raise KeyboardInterrupt

    res = run_sweep(load_sweep(f), out, workers=0, progress=ctrl_c)
    assert res["status"] == "interrupted" and res["ran"] == [0]
    rows = read_results(out / "results.csv")
    assert [r["status"] for r in rows] == ["completed", "pending", "pending", "pending"]
    res2 = run_sweep(load_sweep(f), out, workers=0, resume=True)
    assert res2["status"] == "completed" and res2["ran"] == [1, 2, 3]
    assert [r["status"] for r in read_results(out / "results.csv")] == ["completed"] * 4


def test_keep_runs_keeps_the_run_folders(tmp_path):
    f = write_sweep(tmp_path, FAST.replace('scene = "tiny.toml"',
                                           'scene = "tiny.toml"\nkeep_runs = true'))
    out = tmp_path / "out"
    res = run_sweep(load_sweep(f), out, workers=0)
    assert res["counts"] == {"completed": 4}
    for i in range(4):
        kept = json.loads((out / "points" / f"{i:04d}" / "run" / "summary.json").read_text())
        assert kept == json.loads((out / "points" / f"{i:04d}" / "summary.json").read_text())
        assert (out / "points" / f"{i:04d}" / "run" / "timeseries.csv").is_file()


def test_a_point_that_cannot_run_is_an_error_summary():
    r = run_point("[scene\n", "broken.toml", {})
    assert r["summary"]["status"] == "error" and "not valid TOML" in r["summary"]["message"]
    assert r["worker"].endswith(f":{os.getpid()}")


def test_cli_sweep(tmp_path, capsys):
    f = write_sweep(tmp_path, FAST)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(f), "--out", str(out), "--workers", "0", "-q"]) == 0
    text = capsys.readouterr().out
    assert "4 points (4 completed)" in text and str(out / "results.csv") in text
    assert cli.main(["sweep", str(f), "--out", str(out), "--workers", "0", "-q",
                     "--resume"]) == 0
    assert "ran 0, 4 completed before" in capsys.readouterr().out
    bad = write_sweep(tmp_path / "bad", sweep_text('"hydro.alpa" = [1.0]'))
    assert cli.main(["sweep", str(bad), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('rainslide sweep: vary."hydro.alpa"=')
    assert cli.main(["sweep", str(f), "--out", str(out), "--workers", "-1"]) == 2
    assert "workers=-1" in capsys.readouterr().err
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o3"), "--workers", "1",
                     "--scheduler", "tcp://127.0.0.1:1"]) == 2
    capsys.readouterr()


def test_cli_progress_lines_when_not_a_terminal(tmp_path, capsys, monkeypatch):
    f = write_sweep(tmp_path, FAST)
    monkeypatch.setattr(cli, "LOG_EVERY_S", 0.0)
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "out"), "--workers", "0"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith("rainslide sweep: 4/4 points (100.0 %), 0 running, 0 failed")
    assert any("1 running" in line for line in err)
