"""Comparing what two runs wrote."""

from __future__ import annotations

from pathlib import Path


def files_equal(a: Path, b: Path, name: str) -> None:
    """``a/name`` and ``b/name`` hold the same bytes (the run's bit identity)."""
    assert (a / name).read_bytes() == (b / name).read_bytes(), name
