"""The rainslide command: run / overwrite refusal / resume / analyze and verify wiring."""

from __future__ import annotations

import json
import subprocess
import sys
import types

import pytest
from helpers.scenes import SMALL

from coupling.cli import EXIT_USAGE, main

SCENE = SMALL


@pytest.fixture
def scene_file(write_scene):
    return write_scene(SCENE, "s.toml")


def test_run_refuses_to_overwrite_then_overwrites_and_resumes(tmp_path, scene_file, capsys):
    out = tmp_path / "run"
    assert main(["run", str(scene_file), "--out", str(out), "-q"]) == 0
    first = json.loads((out / "summary.json").read_text())
    assert first["status"] == "completed" and first["steps"] == 60
    capsys.readouterr()
    # a second run into the same directory is refused and leaves it untouched
    assert main(["run", str(scene_file), "--out", str(out), "-q"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "--overwrite" in err and str(out) in err
    assert json.loads((out / "summary.json").read_text()) == first
    # --overwrite replaces it
    assert main(["run", str(scene_file), "--out", str(out), "-q", "--overwrite",
                 "--steps", "30"]) == 0
    assert json.loads((out / "summary.json").read_text())["steps"] == 30
    # --resume continues it to the scene's step count
    assert main(["run", str(scene_file), "--out", str(out), "-q", "--resume"]) == 0
    assert json.loads((out / "summary.json").read_text())["steps"] == 60
    assert "completed" in capsys.readouterr().out


def test_overwrite_never_deletes_a_foreign_directory(tmp_path, scene_file, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert main(["run", str(scene_file), "--out", str(out), "-q", "--overwrite"]) == EXIT_USAGE
    assert (out / "thesis.tex").read_text() == "precious"
    assert "the first: 'thesis.tex'" in capsys.readouterr().err


def test_resume_needs_a_checkpoint_and_the_same_scene(tmp_path, scene_file, write_scene, capsys):
    assert main(["run", str(scene_file), "--out", str(tmp_path / "none"), "-q",
                 "--resume"]) == EXIT_USAGE
    assert "checkpoints" in capsys.readouterr().err
    out = tmp_path / "r"
    assert main(["run", str(scene_file), "--out", str(out), "-q", "--steps", "30"]) == 0
    other = write_scene(SCENE.replace("a = 3.0", "a = 2.0"), "other.toml")
    assert main(["run", str(other), "--out", str(out), "-q", "--resume"]) == EXIT_USAGE
    assert "differs" in capsys.readouterr().err


def test_bad_scene_is_a_usage_error(tmp_path, write_scene, capsys):
    p = write_scene(SCENE.replace("nz = 8", "nz = 8\nnzz = 3"), "bad.toml")
    assert main(["run", str(p), "--out", str(tmp_path / "x")]) == EXIT_USAGE
    assert "hydro.nzz" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_run_a_packaged_scene_by_name(tmp_path):
    out = tmp_path / "sim1"
    assert main(["run", "simulation1", "--out", str(out), "--steps", "20", "-q"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["n_particles"] == 3000 and s["steps"] == 20
    assert s["scene"]["scene"]["name"] == "simulation1"


def test_packaged_scene_names(capsys):
    assert main(["scenes"]) == 0
    names = capsys.readouterr().out.split()
    assert "simulation1" in names and "simulation2" in names
    assert main(["scenes", "simulation1"]) == 0
    assert "[dem]" in capsys.readouterr().out


def test_analyze_and_verify_call_their_libraries(tmp_path, monkeypatch, capsys):
    calls = {}

    def analyze(run_dir, out_dir=None):
        calls["analyze"] = (run_dir, out_dir)
        return [tmp_path / "fig8.png"]

    def run_study(out_dir, quick=False):
        calls["verify"] = (out_dir, quick)
        (tmp_path / "verify.md").write_text("| method | order |\n")
        return [tmp_path / "verify.md"]

    import coupling.analysis
    import hydro

    monkeypatch.setitem(sys.modules, "coupling.analysis.sections",
                        types.SimpleNamespace(analyze=analyze))
    monkeypatch.setattr(coupling.analysis, "sections", sys.modules["coupling.analysis.sections"],
                        raising=False)
    monkeypatch.setitem(sys.modules, "hydro.verify", types.SimpleNamespace(run_study=run_study))
    monkeypatch.setattr(hydro, "verify", sys.modules["hydro.verify"], raising=False)
    assert main(["analyze", str(tmp_path / "run"), "--out", str(tmp_path / "a")]) == 0
    assert calls["analyze"] == (tmp_path / "run", tmp_path / "a")
    assert "fig8.png" in capsys.readouterr().out
    assert main(["verify", "--out", str(tmp_path / "v"), "--quick"]) == 0
    assert calls["verify"] == (tmp_path / "v", True)
    assert "| method | order |" in capsys.readouterr().out


def test_python_dash_m_coupling_is_rainslide():
    r = subprocess.run([sys.executable, "-m", "coupling", "--help"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0
    for cmd in ("run", "analyze", "verify"):
        assert cmd in r.stdout
