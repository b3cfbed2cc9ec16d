"""The README's Python snippets run as written (in a temporary folder) and say what they claim."""

from __future__ import annotations

import re
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def _snippets() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_python_snippets_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocks = _snippets()
    assert len(blocks) >= 3
    env: dict = {}
    for code in blocks:
        exec(compile(code, str(README), "exec"), env)  # noqa: S102 - the README's own code
    # what the snippets claim
    assert env["hydro"].methods(env["p"]) == ["abm", "fipy", "skfem", "skfem-p2"]
    assert env["cols"].theta.shape == (10_000, 51)
    assert env["sol"].theta.shape[1] == 101
    s = env["summary"]
    assert s["status"] == "completed" and s["steps"] == 300
    assert s["scene"]["hydro"]["method"] == "skfem"
    assert s["first_trigger_time"] is not None and 0.1 < s["first_trigger_time"] < 0.3
    assert np.isfinite(env["sim"].kinetic_energy())


def test_readme_test_command_is_what_ci_runs():
    """The README's second command runs, after the install, exactly what .ci/run runs:
    ruff, then mypy on what pyproject names (hydro, dem and coupling's contract), then the
    tests."""
    readme = re.search(r"```bash\n.*?\n(pip install -e '\.\[test\]' && .*?)\n", README.read_text(),
                       flags=re.S)
    assert readme is not None
    ci = (README.parent / ".ci" / "run").read_text().strip().splitlines()[-1]
    after = readme.group(1).removeprefix("pip install -e '.[test]' && ")
    assert ci == "pip install -q -e '.[test]' && " + after
    steps = after.split(" && ")
    assert steps[:2] == ["ruff check .", "mypy"], steps
    files = tomllib.loads((README.parent / "pyproject.toml").read_text())["tool"]["mypy"]["files"]
    assert {"hydro", "dem", "coupling/run/context.py", "coupling/run/result.py",
            "coupling/scene/sections.py"} <= set(files)
    assert steps[2].startswith("python -m pytest -q") and len(steps) == 3, steps
