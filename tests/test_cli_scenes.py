"""`rainslide scenes`: the packaged scenes and the examples of a source checkout with one line
on what each shows, `rainslide run NAME` finding an example, and the scene keys as a terminal
view (`--keys [SECTION]`) or Markdown (`--markdown`)."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

from coupling.cli import EXIT_OK, EXIT_USAGE, _scene_summary, main
from coupling.scene.files import example_scenes
from coupling.scene.keys import SCHEMA
from coupling.scene.reference import key_reference, key_tables

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _terrain_ready() -> bool:
    import dem.config
    import dem.initial

    return hasattr(dem.initial, "on_terrain") and "terrain" in {
        f.name for f in dataclasses.fields(dem.config.DEMConfig)}


def test_scenes_lists_the_examples_with_one_line_each(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    assert main(["scenes"]) == EXIT_OK
    out = capsys.readouterr().out
    assert max(len(x) for x in out.splitlines()) <= 80
    assert example_scenes() == {p.stem: p for p in sorted(EXAMPLES.glob("*.toml"))}
    flat = re.sub(r"\s+", " ", out)
    for name in ("simulation1", "simulation2", "hillslope", "hyetograph", "hyetograph_flux",
                 "richards"):
        assert re.search(rf"^  {name} ", out, re.M), name
    # each line is the start of the scene's own leading comment
    assert "hillslope A rain-triggered slide on a synthetic hillslope (issue 14)" in flat
    assert "simulation1 Simulation 1 of the paper (Sec. 3.1): 3000 equal-radius" in flat
    assert "richards The Simulation 1 block (Sec. 3.1) wetted by the classical Richards" in flat
    # examples/simulation1.toml is the packaged scene: listed once
    assert len(re.findall(r"^  simulation1 ", out, re.M)) == 1
    assert f"examples in {EXAMPLES}" in flat


def test_scene_summary_is_the_first_clause_of_the_leading_comment():
    text = "\n# A slope (Sec. 3.1): wet; then dry.\n# More. Other.\n\n# later\n[scene]\n"
    assert _scene_summary(text) == "A slope (Sec. 3.1): wet"
    long = "# " + "x" * 30 + " (a: b): " + "y " * 100 + "\n"
    assert _scene_summary(long) == "x" * 30 + " (a: b)"  # cut at the top-level colon
    assert _scene_summary("[scene]\nmode = 'hydro'\n") == "(no description)"


@pytest.mark.skipif(not _terrain_ready(), reason="the particle side of issue 14 is not there")
def test_run_an_example_by_name_from_anywhere(tmp_path, monkeypatch, capsys):
    """`rainslide run hillslope` from another folder: the example's grids resolve beside it."""
    monkeypatch.chdir(tmp_path)
    assert main(["run", "hillslope", "--steps", "2", "--out", "hill", "-q"]) == EXIT_OK
    s = json.loads((tmp_path / "hill" / "summary.json").read_text())
    assert s["status"] == "completed" and s["steps"] == 2 and s["n_particles"] > 0
    assert s["scene"]["terrain"]["file"] == "hillslope/terrain.asc"
    capsys.readouterr()
    assert main(["run", "hilslope", "--out", "x", "-q"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "examples: ['hillslope'," in err
    assert not (tmp_path / "x").exists()


def test_scenes_keys_is_a_terminal_table(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    assert main(["scenes", "--keys"]) == EXIT_OK
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert max(len(x) for x in lines) <= 80 and not any(x.startswith("|") for x in lines)
    assert re.search(r"^rain\.a +float +1\.0 .*a number in \[0, 1000\]", out, re.M)
    assert re.search(r"^dem\.dt +float ", out, re.M)
    every = {r[0] for _, _, rows in key_tables() for r in rows}
    shown = {x.split()[0] for x in lines if x and not x.startswith((" ", "-", "[", "key"))}
    assert every <= shown  # every key heads a row (long ones wrap below it)
    monkeypatch.setenv("COLUMNS", "1000")  # at most 100 columns however wide the terminal
    main(["scenes", "--keys"])
    assert max(len(x) for x in capsys.readouterr().out.splitlines()) <= 100


def test_scenes_keys_of_one_section_and_markdown(capsys):
    assert main(["scenes", "--keys", "terrain"]) == EXIT_OK
    out = capsys.readouterr().out
    keys = [x.split()[0] for x in out.splitlines() if re.match(r"^[a-z_]+\.[a-z_]+ ", x)]
    assert keys and all(k.startswith("terrain.") for k in keys)
    assert "terrain.file" in keys
    assert main(["scenes", "--keys", "soil", "--markdown"]) == EXIT_OK
    md = capsys.readouterr().out
    rows = [x for x in md.splitlines() if x.startswith("| `")]
    assert rows and all(x.startswith("| `soil.") for x in rows)
    ref = key_reference().splitlines()
    assert all(x in ref for x in rows)  # the rows of docs/scenes.md
    assert main(["scenes", "--markdown"]) == EXIT_OK
    assert capsys.readouterr().out == key_reference()


def test_scenes_keys_refuses_an_unknown_section_in_one_line(capsys):
    assert main(["scenes", "--keys", "hydrology"]) == EXIT_USAGE
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1
    assert "--keys 'hydrology' is invalid: not a section" in cap.err
    assert all(sec in cap.err for sec in SCHEMA)
