"""Glue between :mod:`hydro` and :mod:`dem`: scenes, the theta exchange, runs, the CLI.

This is the only package that imports both ``hydro`` and ``dem``. Submodules are imported
lazily so ``import coupling`` stays cheap (no Taichi start-up).
"""

from __future__ import annotations

__all__ = ["load_scene", "resolve", "Scene", "SceneError", "run_scene"]


def __getattr__(name: str):
    if name == "load_scene":
        from coupling.scene.files import load_scene

        return load_scene
    if name in ("resolve", "Scene"):
        from coupling.scene import resolver

        return getattr(resolver, name)
    if name == "SceneError":
        from coupling.scene.keys import SceneError

        return SceneError
    if name == "run_scene":
        from coupling.run.driver import run

        return run
    raise AttributeError(f"module 'coupling' has no attribute {name!r}")
