"""``--set SECTION.KEY=VALUE`` overrides: parsed as TOML values and applied to a parsed scene.
"""

from __future__ import annotations

import copy
import re
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from coupling.scene.keys import SceneError


def parse_override(text: str) -> tuple[str, Any]:
    """``"section.key=value"`` -> ``("section.key", value)``: the value is read as a TOML value
    (``0.5``, ``true``, ``[2, 3]``, ``"abm"``); anything that is not one is a string
    (``hydro.method=skfem``)."""
    key, sep, value = str(text).partition("=")
    key = key.strip()
    if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*\.[A-Za-z_][A-Za-z0-9_]*", key):
        raise SceneError(f"--set {text!r} is invalid: --set must be SECTION.KEY=VALUE, e.g. "
                         "hydro.method=skfem or rain.a=0.5")
    value = value.strip()
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except (ValueError, RecursionError):
        parsed = value
    return key, parsed


def apply_overrides(raw: dict, overrides: dict[str, Any]) -> dict:
    """A copy of the parsed scene ``raw`` with each dotted key set (sections created as
    needed; what is allowed is checked by :func:`resolve`)."""
    out = copy.deepcopy(raw)
    for key, value in overrides.items():
        section, _, name = str(key).partition(".")
        if not section or not name or "." in name:
            raise SceneError(f"{key}={value!r} is invalid: an override names SECTION.KEY")
        table = out.setdefault(section, {})
        if not isinstance(table, dict):
            raise SceneError(f"{section}={table!r} is invalid: {section} must be a table")
        table[name] = value
    return out
