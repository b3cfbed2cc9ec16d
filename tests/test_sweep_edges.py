"""rainslide sweep at its edges (issue 18): the point limit and the progress of resolving the
points, --workers capped at the usable cores, an unreachable --scheduler refused before
anything is written, sweep.collect paths checked at load, and no dashboard warning."""

from __future__ import annotations

import contextlib
import csv
import logging
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers.limits import HANG_S
from helpers.scenes import TINY as TINY_COUPLED
from helpers.scenes import with_keys

from coupling import cli
from coupling.sweep import spec as sweep
from coupling.sweep.spec import (
    MAX_POINTS,
    Sweep,
    SweepError,
    collect_paths,
    load_sweep,
    loads_sweep,
)

ROOT = Path(__file__).resolve().parents[1]

TINY = with_keys(TINY_COUPLED, scene='mode = "first_trigger"', particles="nx = 3",
                 dem="steps = 100")


def write(d: Path, vary: str, sweep_extra: str = "") -> Path:
    d.mkdir(parents=True, exist_ok=True)
    (d / "tiny.toml").write_text(TINY)
    f = d / "sweep.toml"
    f.write_text(f'[sweep]\nscene = "tiny.toml"\n{sweep_extra}\n[vary]\n{vary}\n')
    return f


def tree(d: Path) -> dict[str, bytes | None]:
    """Every path under ``d`` with its bytes (None: a directory)."""
    return {str(p.relative_to(d)): (None if p.is_dir() else p.read_bytes())
            for p in sorted(d.rglob("*"))}


# ------------------------------------------------------------------------------------------
# item 1: the limit, and progress while resolving
# ------------------------------------------------------------------------------------------
def test_the_point_limit_is_what_resolves_in_seconds(tmp_path):
    assert MAX_POINTS == 10_000
    with pytest.raises(SweepError, match=r'vary."scene.seed".range=\[0, 10001\] is invalid: '
                                         r".*1 to 10000 integers"):
        load_sweep(write(tmp_path, '"scene.seed" = { range = [0, 10001] }'))
    with pytest.raises(SweepError, match="the grid has 10100 points, more than a sweep may "
                                         r"have \(10000\)"):
        load_sweep(write(tmp_path, '"scene.seed" = { range = [0, 101] }\n'
                                   '"rain.a" = { linspace = [1, 5, 100] }'))


def test_resolving_reports_progress_and_shares_repeated_points(tmp_path):
    spec = load_sweep(write(tmp_path, '"rain.a" = { choice = [2.0, 3.0] }',
                            'mode = "random"\nsamples = 300\nseed = 4'))
    calls = []
    scenes = spec.resolve_points(lambda done, total: calls.append((done, total)))
    assert calls == [(k, 300) for k in range(1, 301)]
    assert len({id(s) for s in scenes}) == 2
    for p, s in zip(spec.points, scenes, strict=True):
        assert s.resolved["rain"]["a"] == p["rain.a"]


def test_cli_shows_the_resolving_progress(tmp_path, capsys, monkeypatch):
    f = write(tmp_path, '"rain.a" = { linspace = [1.0, 5.0, 40] }')
    monkeypatch.setattr(cli, "LOG_EVERY_S", 0.0)
    taken = tmp_path / "a_file"
    taken.write_text("x")
    assert cli.main(["sweep", str(f), "--out", str(taken), "--workers", "0"]) == 2
    err = capsys.readouterr().err.splitlines()
    lines = [x for x in err if x.startswith("rainslide sweep: resolving the points' scenes: ")]
    assert lines and lines[0].split(": ")[2].startswith("1/40 (2.5 %)")
    assert err[-1].startswith(f"rainslide sweep: out={str(taken)!r} is invalid")
    assert len(err) == len(lines) + 1
    # -q: no progress, only the refusal
    assert cli.main(["sweep", str(f), "--out", str(taken), "--workers", "0", "-q"]) == 2
    assert len(capsys.readouterr().err.splitlines()) == 1


# ------------------------------------------------------------------------------------------
# item 2: --workers capped at the usable cores
# ------------------------------------------------------------------------------------------
def test_workers_are_capped_at_the_usable_cores(tmp_path, monkeypatch, caplog):
    spec = load_sweep(write(tmp_path, '"rain.a" = [2.0]'))
    monkeypatch.setattr(sweep, "_usable_cores", lambda: 3)
    with caplog.at_level(logging.WARNING, logger="coupling.sweep.spec"):
        assert Sweep(spec, tmp_path / "o", workers=1000).workers == 3
    msgs = [r.getMessage() for r in caplog.records]
    assert msgs == ["workers=1000 is capped at 3, the usable cores of this machine (one worker "
                    "process each; a --scheduler's cluster sets its own size)"]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="coupling.sweep.spec"):
        assert Sweep(spec, tmp_path / "o", workers=3).workers == 3
        assert Sweep(spec, tmp_path / "o", workers=0).workers == 0
        assert Sweep(spec, tmp_path / "o", scheduler="tcp://127.0.0.1:1").workers is None
    assert caplog.records == []


# ------------------------------------------------------------------------------------------
# item 3: an unreachable scheduler, refused before anything is written
# ------------------------------------------------------------------------------------------
def test_an_unreachable_scheduler_is_refused_and_nothing_written(tmp_path, capsys):
    f = write(tmp_path, '"rain.a" = [2.0, 3.0]')
    out = tmp_path / "out"
    t0 = time.perf_counter()
    assert cli.main(["sweep", str(f), "--out", str(out), "--scheduler",
                     "tcp://127.0.0.1:1"]) == cli.EXIT_USAGE
    took = time.perf_counter() - t0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(
        "rainslide sweep: scheduler='tcp://127.0.0.1:1' is invalid: no Dask scheduler "
        "answered there within 4 s")
    assert took < HANG_S  # the 4 s probe, not a hang
    assert not out.exists()
    # a sweep folder to resume: not one byte changes, no lock or scratch file is left
    out.mkdir()
    (out / "sweep.toml").write_bytes(f.read_bytes())
    (out / "results.csv").write_text("point,rain.a,status\n0,2.0,pending\n")
    before = tree(out)
    assert cli.main(["sweep", str(f), "--out", str(out), "--resume", "--scheduler",
                     "tcp://127.0.0.1:1"]) == cli.EXIT_USAGE
    assert "tcp://127.0.0.1:1" in capsys.readouterr().err
    assert tree(out) == before


# ------------------------------------------------------------------------------------------
# item 4: collect paths
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("entry,below", [
    ("water_balance.nope.deeper", "below water_balance: water_balance.columns, "
                                  "water_balance.per_column, water_balance.surface, "
                                  "water_balance.totals, water_balance.variables"),
    ("water_balance.totals.nope", "below water_balance.totals: water_balance.totals.clipped"),
    ("scene.hydro.alpha.deeper", "scene.hydro.alpha is a value, with no keys below it"),
    ("scene.hydr.alpha", "below scene: scene.coupling, scene.dem, scene.hydro"),
    ("scene.hydro.alpa", "below scene.hydro: scene.hydro."),
    ("versions.tachi", "below versions: versions.meshio, versions.numpy"),
    ("dem_config.kc", "below dem_config: dem_config.base"),
    ("scene.", "below scene: scene.coupling"),
])
def test_unknown_collect_paths_are_refused_at_load(tmp_path, entry, below):
    f = write(tmp_path, '"rain.a" = [2.0]', f'collect = ["steps", "{entry}"]')
    with pytest.raises(SweepError) as e:
        load_sweep(f)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"sweep.collect[1]={entry!r} is invalid: sweep.collect[1] must be a "
                          "path a run's summary holds")
    assert below in msg


def test_every_example_sweep_collects_known_paths():
    files = sorted((ROOT / "examples" / "sweeps").glob("*.toml"))
    assert files
    for f in files:
        load_sweep(f)
    ok = loads_sweep('[sweep]\nscene = "simulation1"\ncollect = ["scene.hydro", '
                     '"scene.hydro.alpha", "water_balance.totals.runoff", "versions.taichi", '
                     '"dem_config.k_c", "dem_config.terrain.nx", "left_domain", '
                     '"water_balance.per_column.closure_relative"]\n[vary]\n"rain.a" = [1.0]\n')
    assert len(ok.collect) == 8


# ------------------------------------------------------------------------------------------
# items 2, 4 and 5 on a real embedded cluster (one worker)
# ------------------------------------------------------------------------------------------
def _leaves(d: dict, prefix: str = ""):
    for k, v in d.items():
        yield prefix + k
        if isinstance(v, dict):
            yield from _leaves(v, prefix + k + ".")


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="needs CPU affinity")
def test_embedded_sweep_prints_no_dashboard_warning(tmp_path):
    collect = ["water_balance.totals.runoff", "dem_config.k_c", "versions.taichi",
               "scene.rain.a"]
    f = write(tmp_path, '"rain.a" = [2.0, 3.0]',
              "collect = [" + ", ".join(f'"{c}"' for c in collect) + "]")
    out = tmp_path / "out"
    held = socket.socket()
    with contextlib.suppress(OSError):  # 8787 taken (by us or another cluster): the case
        held.bind(("127.0.0.1", 8787))
        held.listen()
    cpu = min(os.sched_getaffinity(0))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    try:
        p = subprocess.run([sys.executable, "-m", "coupling", "sweep", str(f), "--out",
                            str(out), "--workers", "1000", "-q"], capture_output=True,
                           text=True, env=env, timeout=300,
                           preexec_fn=lambda: os.sched_setaffinity(0, {cpu}))
    finally:
        held.close()
    assert p.returncode == 0, p.stderr
    assert "8787" not in p.stderr and "dashboard" not in p.stderr.lower(), p.stderr
    assert p.stderr.splitlines() == ["workers=1000 is capped at 1, the usable cores of this "
                                     "machine (one worker process each; a --scheduler's "
                                     "cluster sets its own size)"]
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["completed"] * 2
    assert all(r[c] != "" for r in rows for c in collect)
    # what the validation allows covers what a run's summary holds
    import json

    s = json.loads((out / "points" / "0000" / "summary.json").read_text())
    paths = collect_paths()
    for head in ("scene", "versions", "dem_config", "water_balance"):
        for leaf in _leaves(s[head]):
            assert leaf in paths[head], (head, leaf)
