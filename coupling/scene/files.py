"""Scene files: the packaged and example scenes, bounded reads, TOML parsing, ``load_scene``
(a path or a packaged name, with ``--set`` overrides).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from coupling.scene.keys import MAX_SCENE_BYTES, SceneError
from coupling.scene.resolver import Scene, resolve


def packaged_scenes() -> list[str]:
    """Names of the scenes shipped in ``coupling/scenes/``."""
    root = resources.files("coupling") / "scenes"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def example_scenes() -> dict[str, Path]:
    """The scenes ``examples/*.toml`` of a source checkout (the folder beside the package), by
    name; empty where the package is installed without them. A name is looked up among the
    packaged scenes first, then here (:func:`scene_bytes`)."""
    root = Path(__file__).resolve().parents[2] / "examples"
    try:
        return {p.stem: p for p in sorted(root.glob("*.toml")) if p.is_file()}
    except OSError:
        return {}


def _decode(data: bytes, source: str) -> str:
    """Strict UTF-8 (a leading byte-order mark is dropped); refuses anything else."""
    if len(data) > MAX_SCENE_BYTES:
        raise SceneError(f"scene={source!r} is invalid: {len(data)} bytes, more than a scene "
                         f"file may have ({MAX_SCENE_BYTES} bytes)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SceneError(f"scene={source!r} is invalid: not UTF-8 text (byte "
                         f"0x{data[err.start]:02x} at offset {err.start})") from None
    return text[1:] if text.startswith("\ufeff") else text


def scene_bytes(path_or_name: str | Path) -> tuple[bytes, str]:
    """(bytes, source) of a scene file, or of a packaged scene given by name."""
    p = Path(path_or_name)
    try:
        exists = p.exists()
        regular = p.is_file()
    except (OSError, ValueError) as err:
        raise SceneError(f"scene={str(path_or_name)!r} is invalid: not a usable path "
                         f"({err})") from None
    if regular:
        try:
            size = p.stat().st_size
            if size > MAX_SCENE_BYTES:
                raise SceneError(f"scene={str(p)!r} is invalid: {size} bytes, more than a "
                                 f"scene file may have ({MAX_SCENE_BYTES} bytes)")
            with p.open("rb") as f:
                return f.read(MAX_SCENE_BYTES + 1), str(p)
        except OSError as err:
            raise SceneError(f"scene={str(p)!r} is invalid: cannot be read "
                             f"({err.strerror or err})") from None
    if exists:
        what = "a directory" if p.is_dir() else "not a regular file"
        raise SceneError(f"scene={str(p)!r} is invalid: {what} (a scene is a TOML file)")
    name = str(path_or_name)
    if name.endswith(".toml"):
        name = name[:-5]
    if name in packaged_scenes():
        f = resources.files("coupling") / "scenes" / f"{name}.toml"
        return f.read_bytes(), f"{name}.toml"
    examples = example_scenes()
    if name in examples and Path(name).name == name:  # by its path: its grids resolve beside it
        return scene_bytes(examples[name])
    more = f", examples: {sorted(examples)}" if examples else ""
    raise SceneError(f"scene={str(path_or_name)!r} is invalid: no such file, and not a packaged "
                     f"scene (packaged: {packaged_scenes()}{more})")


def scene_text(path_or_name: str | Path) -> tuple[str, str]:
    """(TOML text, source) of a scene file, or of a packaged scene given by name."""
    data, source = scene_bytes(path_or_name)
    return _decode(data, source), source






def loads_scene(text: str, source: str = "") -> Scene:
    """Parse and resolve scene TOML text."""
    where = source or "<text>"
    if not isinstance(text, str):
        raise SceneError(f"scene={where!r} is invalid: the scene text must be a str, not "
                         f"{type(text).__name__}")
    return resolve(loads_toml(text, "scene", where, SceneError), source=source)


def loads_toml(text: str, kind: str, where: str, error: type[Exception]) -> dict:
    """The TOML of a ``kind`` file ("scene", "sweep") of at most :data:`MAX_SCENE_BYTES`
    characters; anything else is refused as ``error("<kind>='<where>' is invalid: ...")``."""
    if len(text) > MAX_SCENE_BYTES:
        raise error(f"{kind}={where!r} is invalid: {len(text)} characters, more than a "
                    f"{kind} file may have ({MAX_SCENE_BYTES})")
    try:
        return tomllib.loads(text)
    except RecursionError:
        raise error(f"{kind}={where!r} is invalid: not valid TOML (nested too deeply)") \
            from None
    except ValueError as err:  # TOMLDecodeError, and the int-str conversion limit
        raise error(f"{kind}={where!r} is invalid: not valid TOML ({err})") from None


def load_scene(path_or_name: str | Path, overrides: dict[str, Any] | None = None) -> Scene:
    """Load, validate and resolve a scene file or packaged scene name, with dotted-key
    ``overrides`` applied before validation."""
    text, source = scene_text(path_or_name)
    scene = loads_scene(text, source)
    return scene.with_overrides(overrides) if overrides else scene
