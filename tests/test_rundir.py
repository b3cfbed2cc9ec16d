"""The run directory never loses data: --overwrite, locks, full disks, corrupt checkpoints,
unwritable outputs, and a confined analysis (issue: reliability)."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from helpers.outputs import files_equal
from helpers.scenes import tiny

from coupling.cli import EXIT_IO, EXIT_OK, EXIT_USAGE, _Progress, main
from coupling.io import output, rundir
from coupling.io.readers import list_snapshots
from coupling.run.driver import RunDirError, run
from coupling.scene.files import loads_scene

FILES = ("timeseries.csv", "triggers.csv", "particles.pvd")


@pytest.fixture(scope="module")
def scene():
    return loads_scene(tiny(), "tiny.toml")


@pytest.fixture(scope="module")
def reference(scene, tmp_path_factory):
    """The uninterrupted run every fault test is compared with, bit for bit."""
    out = tmp_path_factory.mktemp("ref") / "run"
    s = run(scene, out)
    assert s["status"] == "completed" and s["first_trigger_time"] is not None
    return out


def _same_as_reference(ref, out):
    for name in FILES:
        files_equal(ref, out, name)
    for p in (ref / "snapshots").iterdir():
        files_equal(ref, out, f"snapshots/{p.name}")
    with np.load(ref / "columns.npz") as a, np.load(out / "columns.npz") as b:
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def _no_partial_files(out):
    """No 0-byte file that looks finished and no temporary of an atomic write is left."""
    for p in out.rglob("*"):
        if p.is_file():
            assert ".tmp" not in p.name, p
            assert p.stat().st_size > 0 or p.name == rundir.LOCK_NAME, p  # (a pid while held)


# ------------------------------------------------------------------------------------------
# --overwrite removes only what a run writes
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("marker", ["summary.json", "run.log", "checkpoints"])
def test_overwrite_keeps_foreign_files_and_names_the_first(tmp_path, scene, marker, capsys):
    out = tmp_path / "proj"
    (out / "data").mkdir(parents=True)
    (out / "data" / "thesis.tex").write_text("precious")
    if marker == "checkpoints":
        (out / marker).mkdir()
    else:
        (out / marker).write_text("{}")
    with pytest.raises(RunDirError, match=r"the first: 'data/thesis.tex'"):
        run(scene, out, overwrite=True)
    assert (out / "data" / "thesis.tex").read_text() == "precious"
    assert (out / marker).exists()


def test_overwrite_replaces_a_previous_run_completely(tmp_path, scene, reference):
    out = tmp_path / "again"
    shutil.copytree(reference, out)
    with rundir.RunDirLock(out):  # files an older, longer run of this tool wrote
        (out / "snapshots" / "particles_999999.vtu").write_text("stale")
        (out / "analysis").mkdir()
        output.atomic_write_bytes(out / "analysis" / "report.md", b"old report")
        rundir.note_written(out / "snapshots" / "particles_999999.vtu")
    s = run(scene, out, overwrite=True)
    assert s["status"] == "completed"
    assert not (out / "snapshots" / "particles_999999.vtu").exists()
    assert not (out / "analysis").exists()
    _same_as_reference(reference, out)


@pytest.mark.parametrize("user_file", ["analysis/my_figure.png", "analysis/report.md",
                                       "runout/my_dem.asc", "snapshots/particles_user.vtu",
                                       "checkpoints/step_000000007.npz"])
def test_overwrite_refuses_user_files_with_a_runs_names(tmp_path, tiny_toml, reference,
                                                         user_file, capsys):
    """--overwrite deletes only what the manifest says this tool wrote: a file of the user's
    under one of a run's names (or a run's file edited by hand) is refused, naming it, and
    nothing at all is removed."""
    out = tmp_path / "mine"
    shutil.copytree(reference, out)
    (out / user_file).parent.mkdir(parents=True, exist_ok=True)
    (out / user_file).write_text("the user's own")
    before = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*")
              if p.is_file()}
    assert main(["run", str(tiny_toml), "--out", str(out), "-q", "--overwrite"]) \
        == EXIT_USAGE
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and f"the first: {user_file!r}" in err, err
    after = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*")
             if p.is_file() and p.name != rundir.LOCK_NAME}
    assert after == {k: v for k, v in before.items() if k != rundir.LOCK_NAME}


def test_overwrite_refuses_a_hand_edited_run_file(tmp_path, scene, reference):
    out = tmp_path / "edited"
    shutil.copytree(reference, out)
    manifest = rundir.read_manifest(out)
    assert "timeseries.csv" in manifest and "summary.json" in manifest
    assert all(rundir.is_own(rel) for rel in manifest)
    with open(out / "triggers.csv", "a") as f:
        f.write("# checked by hand\n")
    with pytest.raises(RunDirError, match="changed since.*'triggers.csv'"):
        run(scene, out, overwrite=True)
    assert (out / "triggers.csv").read_text().endswith("# checked by hand\n")


def test_foreign_file_patterns():
    assert rundir.is_own("snapshots/particles_000100.vtu")
    assert rundir.is_own("checkpoints/step_000000100.npz.sha256")
    assert not rundir.is_own("snapshots/sub/particles_000100.vtu")  # one segment per '*'
    assert not rundir.is_own("data/thesis.tmp.tex")
    assert not rundir.is_own("notes.txt")


def test_overwrite_refuses_a_link_out(tmp_path, scene, reference):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "keep.txt").write_text("x")
    out = tmp_path / "linked"
    shutil.copytree(reference, out)
    shutil.rmtree(out / "snapshots")
    (out / "snapshots").symlink_to(outside, target_is_directory=True)
    with pytest.raises(RunDirError, match="'snapshots'"):
        run(scene, out, overwrite=True)
    assert (outside / "keep.txt").exists()


# ------------------------------------------------------------------------------------------
# --resume checks everything before it writes
# ------------------------------------------------------------------------------------------
def _tree(d):
    """{relative path: bytes} of every file below d (the lock file included)."""
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file()}


def _wrong_shape_checkpoint(out):
    """The newest checkpoint with its DEM positions cut to one particle (checksum renewed)."""
    path = output.list_checkpoints(out)[-1]
    dem_state, hyd_state, meta = output.load_checkpoint(path)
    dem_state["positions"] = dem_state["positions"][:1]
    arrays = meta.pop("arrays")
    output.save_checkpoint(out, meta["step"], dem_state, hyd_state, meta, arrays=arrays)


@pytest.mark.parametrize("how", ["another rain", "another scene", "wrong shapes"])
def test_a_refused_resume_leaves_the_directory_byte_identical(tmp_path, reference, tiny_toml,
                                                             how, capsys):
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    args = ["run", str(tiny_toml), "--out", str(out), "-q", "--resume"]
    if how == "another rain":
        args += ["--set", "rain.a=2.0"]
    elif how == "another scene":
        tiny_toml.write_text(tiny(**{"nx = 4": "nx = 5"}))
    else:
        _wrong_shape_checkpoint(out)
    before = _tree(out)
    assert main(args) == EXIT_USAGE
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert ("does not fit this scene" if how == "wrong shapes" else "differs from the scene") \
        in err
    assert _tree(out) == before


def test_resume_of_a_missing_directory_creates_nothing(tmp_path, tiny_toml, capsys):
    out = tmp_path / "nothing" / "here"
    assert main(["run", str(tiny_toml), "--out", str(out), "-q", "--resume"]) == EXIT_USAGE
    assert "no such directory" in capsys.readouterr().err
    assert not (tmp_path / "nothing").exists()


# ------------------------------------------------------------------------------------------
# one run at a time
# ------------------------------------------------------------------------------------------
def test_a_second_run_is_refused_with_the_holders_pid(tmp_path, scene):
    out = tmp_path / "busy"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            from coupling.io.rundir import RunDirLock
            with RunDirLock({str(out)!r}):
                print("locked", flush=True)
                time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(RunDirError, match=rf"in use by another rainslide process \(pid "
                                              rf"{holder.pid} run\)"):
            run(scene, out)
        assert not (out / "summary.json").exists()
    finally:
        holder.kill()
        holder.wait()
    # the kernel released the lock of the killed process (kill -9 leaves nothing stale)
    assert run(scene, out)["status"] == "completed"


def test_two_cli_runs_into_one_directory_one_is_refused(tmp_path, tiny_toml):
    out = tmp_path / "race"
    cmd = [sys.executable, "-m", "coupling.cli", "run", str(tiny_toml), "--out", str(out),
           "-q", "--steps", "200"]
    procs = [subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes == [EXIT_OK, EXIT_USAGE], results
    err = next(e for rc, e in results if rc == EXIT_USAGE)
    assert ("in use by another rainslide process" in err or "is not empty" in err), err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------------------------------
# a full disk: one line, nothing half-written, summary "failed", resume after freeing space
# ------------------------------------------------------------------------------------------
@contextlib.contextmanager
def _tmpfs(path, size):
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({r.stderr.strip() or 'not root'}); "
                    "the full-disk test needs one")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def test_full_disk_fails_cleanly_and_resumes_bit_identically(tmp_path, scene, tiny_toml,
                                                           reference, capsys):
    # the disk's use at step 150 of the same run, measured on a roomy tmpfs (deterministic:
    # the same files of the same sizes); a disk of that size fills up at the next checkpoint
    used = {}

    def probe(step, total, info):
        if step == 150:
            used["150"] = shutil.disk_usage(roomy).used

    roomy = tmp_path / "roomy"
    with _tmpfs(roomy, "64m"):
        run(scene, roomy / "run", progress=probe)
    fs = tmp_path / "fs"
    with _tmpfs(fs, str(used["150"] + 8192)):
        out = fs / "run"
        rc = main(["run", str(tiny_toml), "--out", str(out), "-q"])
        err = capsys.readouterr().err
        assert rc == EXIT_IO, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, err
        assert "No space left on device" in lines[0] and "free space there:" in lines[0]
        assert str(out) in lines[0]
        summary = json.loads((out / "summary.json").read_text())
        assert summary["status"] == "failed" and "No space left" in summary["message"]
        assert 150 <= summary["steps"] < 300
        _no_partial_files(out)
        assert output.list_checkpoints(out), "at least the first checkpoint was written"
        # free space, then resume: the uninterrupted run's files, bit for bit
        subprocess.run(["mount", "-o", "remount,size=64m", str(fs)], check=True)
        assert main(["run", str(tiny_toml), "--out", str(out), "-q", "--resume"]) == EXIT_OK
        capsys.readouterr()
        _same_as_reference(reference, out)
        _no_partial_files(out)
        assert not (out / rundir.RESERVE_NAME).exists()


def test_disk_too_small_for_the_column_record_fails_up_front(tmp_path, tiny_toml, capsys):
    text = tiny().replace("columns_every = 50", "columns_every = 1")
    text = text.replace("steps = 300", "steps = 3000")
    tiny_toml.write_text(text)
    fs = tmp_path / "fs"
    with _tmpfs(fs, "256k"):  # the record needs 3001 x 12 x 13 x 8 B = 3.7 MB
        rc = main(["run", str(tiny_toml), "--out", str(fs / "run"), "-q"])
        err = capsys.readouterr().err
        assert rc == EXIT_IO and "columns" in err and "No space left" in err, err
        assert len(err.strip().splitlines()) == 1
        _no_partial_files(fs / "run")
        # no checkpoint was written: the advice is a fresh run, not a --resume it would refuse
        assert not output.list_checkpoints(fs / "run")
        assert "--overwrite" in err and "--resume" not in err, err
        summary = json.loads((fs / "run" / "summary.json").read_text())
        assert summary["status"] == "failed" and "--resume" not in summary["message"]


def test_describe_os_error_names_the_directory_when_the_error_names_no_file(tmp_path):
    import errno

    line = rundir.describe_os_error(OSError(errno.ENOSPC, "No space left on device"), tmp_path)
    assert str(tmp_path) in line and "free space there:" in line


# ------------------------------------------------------------------------------------------
# Ctrl-C, twice
# ------------------------------------------------------------------------------------------
_TWICE = """
import json, signal, sys
from coupling.io import output
from coupling.run.driver import run
from coupling.scene.files import loads_scene

def ctrl_c(step, total, info):
    if step == 150:
        signal.raise_signal(signal.SIGINT)

real = output.save_checkpoint

def second_ctrl_c(out, step, *a, **k):
    if step == 150:
        signal.raise_signal(signal.SIGINT)  # lands while the run closes
    return real(out, step, *a, **k)

output.save_checkpoint = second_ctrl_c
before = signal.getsignal(signal.SIGINT)
s = run(loads_scene(open(sys.argv[1]).read(), "tiny.toml"), sys.argv[2], progress=ctrl_c)
print(json.dumps({"status": s["status"], "steps": s["steps"],
                  "restored": signal.getsignal(signal.SIGINT) is before}))
"""


def test_a_second_ctrl_c_while_closing_loses_nothing(tmp_path, scene, reference):
    """Ctrl-C at step 150, and again while the run writes its checkpoint: the checkpoint and
    a summary with status "interrupted" at step 150 are written all the same (it used to stay
    "running" at step 0), and --resume gives the straight run's files. In a process of its own,
    as a user's run: no other test's state (signal handlers, threads) shares its signals."""
    (tmp_path / "tiny.toml").write_text(tiny())
    out = tmp_path / "twice"
    r = subprocess.run([sys.executable, "-c", _TWICE, str(tmp_path / "tiny.toml"), str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout.strip().splitlines()[-1])
    on_disk = json.loads((out / "summary.json").read_text())
    assert s["status"] == on_disk["status"] == "interrupted", on_disk
    assert s["steps"] == on_disk["steps"] == 150, on_disk
    assert "--resume" in on_disk["message"], on_disk
    assert s["restored"]  # the handler the run found is back
    assert output.list_checkpoints(out)[-1].name == "step_000000150.npz"
    assert run(scene, out, resume=True)["status"] == "completed"
    _same_as_reference(reference, out)


def test_ctrl_c_before_the_first_checkpoint_advises_a_fresh_run(tmp_path, scene, monkeypatch):
    from coupling.run import driver as run_module

    def interrupted(self, *a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(run_module.Run, "_build_particles", interrupted)
    out = tmp_path / "early"
    s = run(scene, out)
    on_disk = json.loads((out / "summary.json").read_text())
    assert s["status"] == on_disk["status"] == "interrupted" and on_disk["steps"] == 0
    assert "--overwrite" in on_disk["message"] and "--resume" not in on_disk["message"]


# ------------------------------------------------------------------------------------------
# corrupt checkpoints
# ------------------------------------------------------------------------------------------
def _truncate(p):
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _flip(p):
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0x10
    p.write_bytes(bytes(b))


def _empty(p):
    p.write_bytes(b"")


@pytest.mark.parametrize("damage", [_truncate, _flip, _empty], ids=["truncated", "bitflip",
                                                                      "empty"])
def test_corrupt_newest_checkpoint_resumes_from_the_previous(tmp_path, scene, reference, damage,
                                                            capsys, tiny_toml):
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    newest = output.list_checkpoints(out)[-1]
    assert newest.name == "step_000000300.npz"
    damage(newest)
    assert main(["run", str(tiny_toml), "--out", str(out), "-q", "--resume"]) == EXIT_OK
    said = capsys.readouterr().out
    assert "resumed from checkpoints/step_000000200.npz" in said
    assert "step_000000300.npz" in said  # the one skipped, and why
    _same_as_reference(reference, out)


def test_bitflip_in_a_checkpoint_without_checksum_is_caught_by_the_zip_crc(tmp_path, reference):
    out = tmp_path / "old"
    shutil.copytree(reference, out)
    newest = output.list_checkpoints(out)[-1]
    output._sha_path(newest).unlink()  # as written before checksums
    output.load_checkpoint(newest)  # still loads
    b = bytearray(newest.read_bytes())
    i = b.find(b"dem/positions")
    b[i + 200] ^= 0x01  # inside the array data
    newest.write_bytes(bytes(b))
    with pytest.raises(output.CheckpointError, match="step_000000300.npz"):
        output.load_checkpoint(newest)


def test_no_valid_checkpoint_is_one_clear_line(tmp_path, reference, tiny_toml, capsys):
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    for p in output.list_checkpoints(out):
        _empty(p)
    assert main(["run", str(tiny_toml), "--out", str(out), "-q", "--resume"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no valid checkpoint" in err[0] and "step_000000100.npz" in err[0]


# ------------------------------------------------------------------------------------------
# unwritable outputs, missing folders, a confined analysis
# ------------------------------------------------------------------------------------------
def test_out_naming_a_file_is_one_line(tmp_path, tiny_toml, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["run", str(tiny_toml), "--out", str(f), "-q"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a directory" in err[0]
    assert f.read_text() == "x"


def test_read_only_mount_is_one_line(tmp_path, tiny_toml, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here ({r.stderr.strip()})")
    try:
        for out in (ro, ro / "sub"):
            assert main(["run", str(tiny_toml), "--out", str(out), "-q"]) == EXIT_USAGE
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and "Read-only file system" in err[0], err
    finally:
        subprocess.run(["umount", "-l", str(ro)], check=False)


def test_analyze_a_missing_folder_is_one_line(tmp_path, capsys):
    assert main(["analyze", str(tmp_path / "nope")]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such directory" in err[0]


def test_analyze_reads_nothing_outside_the_run_directory(tmp_path, reference):
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    secret = tmp_path / "secret.vtu"
    shutil.copy(out / "snapshots" / "particles_000000.vtu", secret)
    entries = output.read_pvd(out / "particles.pvd")
    output.write_pvd(out / "particles.pvd", entries + [(9.0, "../secret.vtu"),
                                                       (9.5, str(secret))])
    listed = [p for _, p in list_snapshots(out)]
    assert len(listed) == len(entries)
    assert all(p.resolve().is_relative_to(out.resolve()) for p in listed)


def test_analyze_holds_the_run_lock(tmp_path, reference, capsys):
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    with rundir.RunDirLock(out):
        assert main(["analyze", str(out)]) == EXIT_USAGE
    assert "in use by another rainslide process" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------
# the first hour
# ------------------------------------------------------------------------------------------
def test_progress_without_a_terminal_is_periodic_lines(monkeypatch):
    import coupling.cli as cli

    buf = io.StringIO()
    p = _Progress(1000, disable=False, stream=buf)
    assert p.bar is None
    monkeypatch.setattr(cli, "LOG_EVERY_S", 0.0)
    for step in (0, 500, 1000):
        p(step, 1000, {"n_mobile": 3})
        time.sleep(0.01)
    p.close()
    text = buf.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == 3 and lines[-1].startswith("rainslide: step 1000/1000 (100.0 %)")
    assert "3 mobile" in lines[1] and "steps/s" in lines[1] and "s left" in lines[1]


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    import importlib.metadata as md

    assert capsys.readouterr().out.strip() == f"rainslide {md.version('rainslide')}"


def test_completed_message_printed_once(tmp_path, tiny_toml, capsys):
    assert main(["run", str(tiny_toml), "--out", str(tmp_path / "r"), "-q", "--steps",
                 "50"]) == EXIT_OK
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "completed 50 steps"


def test_never_triggered_particles_carry_nan(reference):
    import meshio

    m = meshio.read(reference / "snapshots" / "particles_000000.vtu")
    tt = m.point_data["trigger_time"]
    assert np.all(np.isnan(tt))  # nothing has moved at t = 0
    last = sorted((reference / "snapshots").iterdir())[-1]
    tt = meshio.read(last).point_data["trigger_time"]
    assert np.all(np.isnan(tt) | (tt >= 0)) and not np.any(tt < 0)


def test_columns_xdmf_reads_from_any_working_directory(reference, tmp_path, monkeypatch):
    import meshio

    monkeypatch.chdir(tmp_path)
    with meshio.xdmf.TimeSeriesReader(str(reference / "columns.xdmf")) as r:
        points, _ = r.read_points_cells()
        t, data, _ = r.read_data(r.num_steps - 1)
    with np.load(reference / "columns.npz") as c:
        np.testing.assert_array_equal(data["theta"], c["theta"][-1].reshape(-1))
        assert t == pytest.approx(c["t"][-1])
        # columns in the particles' frame: the surface at height L, the bottom on the base
        z = c["z"]
        np.testing.assert_array_equal(points[: z.size, 2], z[-1] - z)


def test_scenes_keys_is_the_key_reference(capsys):
    from coupling.scene.reference import key_reference

    assert main(["scenes", "--keys", "--markdown"]) == EXIT_OK
    out = capsys.readouterr().out
    assert out == key_reference()
    for key in ("hydro.method", "hydro.corrector", "dem.dt", "scene.mode", "output.write",
                "scene.threads", "dem.k1", "particles.jitter"):
        assert f"| `{key}` |" in out, key


def test_a_chain_lock_lets_its_own_tools_in_and_keeps_everyone_else_out(tmp_path):
    """RunDirLock(chain=True): the tools a chain runs (coupling.trigrs.runout) enter the
    directory again without a second flock; another lock on it, in this process or outside
    it, is refused while the chain holds it, and taken once it is released."""
    out = tmp_path / "run"
    out.mkdir()
    plain = rundir.RunDirLock(out, "first")
    with plain, pytest.raises(RunDirError, match="first"), rundir.RunDirLock(out, "second"):
        pass
    with rundir.RunDirLock(out, "the chain", chain=True):
        with rundir.RunDirLock(out, "a tool of the chain"):
            with rundir.RunDirLock(out, "another tool"):
                pass
        code = ("import sys; from pathlib import Path; from coupling.io import rundir\n"
                "try:\n    rundir.RunDirLock(Path(sys.argv[1])).__enter__()\n"
                "except rundir.RunDirError as e:\n    print('refused', e)\n")
        r = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True,
                           text=True, timeout=60)
        assert r.stdout.startswith("refused") and "the chain" in r.stdout
    with rundir.RunDirLock(out, "after the chain"):  # released: an ordinary lock again
        assert (out / rundir.LOCK_NAME).read_text().split()[1:] == ["after", "the", "chain"]


def test_a_nested_run_directory_is_judged_by_its_own_manifest(tmp_path, scene, reference):
    """A run inside a run directory (a runout chain's DIR/particles) is the outer directory's
    own: --overwrite clears both, a foreign file inside it is named with its path, and a
    hand-edited file inside it is caught."""
    outer = tmp_path / "chain"
    outer.mkdir()
    output.atomic_write_bytes(outer / "released.asc", b"ncols 1\n")
    inner = outer / "particles"
    assert run(scene, inner).status == "completed"
    assert rundir.nested_runs(outer) == [inner]
    assert rundir.foreign_files(outer) == []
    (inner / "mine.txt").write_text("x")
    assert rundir.foreign_files(outer) == ["particles/mine.txt"]
    (inner / "mine.txt").unlink()
    ts = inner / "timeseries.csv"
    ts.write_text(ts.read_text() + "edited\n")
    assert "particles/timeseries.csv" in rundir.unwritten_files(outer)
    ts.unlink()
    n = rundir.clear_run_files(outer)
    assert n > 3 and not inner.exists() and not (outer / "released.asc").exists()
