"""Glue between :mod:`hydro` and :mod:`dem`: scenes, the theta exchange, runs, the CLI.

This is the only package that imports both ``hydro`` and ``dem``. Submodules are imported
lazily so ``import coupling`` stays cheap (no Taichi start-up).
"""

from __future__ import annotations

__all__ = ["load_scene", "resolve", "Scene", "SceneError", "run_scene"]


def __getattr__(name: str):
    if name in ("load_scene", "resolve", "Scene", "SceneError"):
        from . import scene

        return getattr(scene, name)
    if name == "run_scene":
        from .run import run

        return run
    raise AttributeError(f"module 'coupling' has no attribute {name!r}")
