"""The tiny scene texts several test modules run, and setting keys in a scene text.

A test that asserts a number of its scene (a step count, an interval) sets it with
:func:`with_keys` where the test can be read, even where it equals the text's own."""

from __future__ import annotations

TINY = """
[scene]
mode = "coupled"
seed = 1
[rain]
a = 3.0
duration = 0.2
[hydro]
L = 3.0
nz = 12
k_sigma = 0.2
[particles]
kind = "simulation1"
nx = 4
ny = 3
nz = 3
[dem]
steps = 300
[coupling]
exchange_interval = 10
[output]
timeseries_every = 10
snapshot_interval = 100
checkpoint_interval = 100
columns_every = 50
"""
"""A coupled run of 4 x 3 x 3 particles, 300 steps, that triggers: a few seconds."""

SMALL = """
[scene]
mode = "coupled"
seed = 2
[rain]
a = 3.0
[hydro]
L = 3.0
nz = 8
[particles]
nx = 3
ny = 2
nz = 2
[dem]
steps = 60
[output]
snapshot_interval = 30
checkpoint_interval = 30
columns_every = 30
"""
"""A coupled run of 3 x 2 x 2 particles, 60 steps: what a command-line test runs."""

ONE_PARTICLE = """
[scene]
mode = "first_trigger"
[rain]
a = 1.0
duration = inf
[hydro]
L = 2.0
nz = 40
beta = 2.0
D = 1.0
[particles]
nx = 1
ny = 1
nz = 1
jitter = 0.0
[dem]
steps = 2000
cohesion_variation = 0.0
[coupling]
exchange_interval = 1
[output]
columns_every = 0
"""
"""One particle with no neighbours under endless rain (eq. (9) by hand), checked every step."""

HYDRO = """
[scene]
mode = "hydro"
[hydro]
L = 1.0
D = 1.0
nz = 10
t_end = 1.0
"""
"""A hydrology-only column with the default rain (no ``[rain]``: a test adds its own)."""

FRACTIONAL_HYDRO = """
[scene]
mode = "hydro"
[rain]
a = 1.0
duration = 0.5
[hydro]
equation = "fractional"
alpha = 0.8
beta = 1.8
D = 1.0
L = 3.0
nz = 16
dt = 0.01
t_end = 1.0
k_sigma = 0.2
columns = [2, 2]
[output]
columns_every = 10
"""
"""A hydrology-only run of the fractional (Caputo) equation on 2 x 2 columns."""


def with_keys(text: str, **lines: str) -> str:
    """``text`` with each keyword's ``key = value`` lines set in the ``[section]`` it names: a
    key already there loses its old line, each line goes to the section's end, and a section
    the text lacks is appended (``with_keys(TINY, dem="steps = 100")``)."""
    for section, block in lines.items():
        text = _set_in_section(text, section, block)
    return text


def _set_in_section(text: str, section: str, block: str) -> str:
    head = f"[{section}]\n"
    if head not in text:
        return text + head + block + "\n"
    before, rest = text.split(head, 1)
    body, sep, after = rest.partition("\n[")
    kept = body.splitlines()
    for line in block.splitlines():
        name = line.split("=")[0].strip()
        kept = [x for x in kept if x.split("=")[0].strip() != name] + [line]
    return before + head + "\n".join(kept) + "\n" + sep + after


def tiny(dem_extra: str = "", **replace: str) -> str:
    """:data:`TINY` with ``dem_extra`` lines set in its ``[dem]`` and each ``old`` text of
    ``replace`` replaced by its value."""
    text = with_keys(TINY, dem=dem_extra) if dem_extra else TINY
    for old, new in replace.items():
        text = text.replace(old, new)
    return text
