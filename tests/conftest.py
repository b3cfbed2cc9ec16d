"""Fixtures several test modules share (the plain helpers are in ``tests/helpers/``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from helpers.scenes import tiny


@pytest.fixture
def write_scene(tmp_path: Path) -> Callable[[str, str], Path]:
    """A function writing a scene text to ``tmp_path / name`` and returning that path."""

    def write(text: str, name: str = "scene.toml") -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


@pytest.fixture
def tiny_toml(write_scene) -> Path:
    """:func:`helpers.scenes.tiny` written to ``tmp_path / "tiny.toml"``."""
    return write_scene(tiny(), "tiny.toml")
