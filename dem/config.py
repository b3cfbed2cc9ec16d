"""Every parameter of the particle model (paper Sections 2.3 and 3, Table 1) in one dataclass.

Defaults are the paper's Table 1 (Simulation 1); values the paper leaves open carry the default
documented in docs/model.md (dem).  Invalid values raise ``ValueError`` naming the field, the
value and the allowed range: a :class:`dem.errors.ParameterError` (a ``ValueError``) whose
``owner``, ``name``, ``value`` and ``allowed`` say the same for code; :data:`RANGES` is the
range of every numeric field.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from dem.errors import ParameterError, Range
from dem.terrain import HeightField

FORCES = ("eq10", "eq11")

_INF = math.inf
_GE0 = Range(0.0, _INF, hi_open=True)
_GT0 = Range(0.0, _INF, lo_open=True, hi_open=True)
_FORCE_CONSTANT = "force constant (model: mass length / time^2)"


def _p(default: Any, doc: str, unit: str | None = None, valid: Range | None = None,
       scene: tuple | None = None) -> Any:
    """A DEMConfig field with everything known about it, in one place: its ``default``, its
    meaning ``doc``, its ``unit`` (a physical dimension such as "length", "degrees",
    "length / time^2", or what a model-only quantity is), its valid range ``valid`` (checked
    by ``__post_init__``: :data:`RANGES`) and ``scene`` = (lo, hi[, note]), the tighter bounds a
    scene may ask for (None: the valid range's). Read by :func:`field_info`."""
    info = {"doc": doc, "unit": unit, "range": valid, "scene": scene}
    return field(default=default, metadata=info)


@dataclass(frozen=True)
class DEMConfig:
    """Constants of eqs. (6)-(16) and the stochastic variations of Section 3.

    Geometry is in the frame of the inclined plane: x down-slope, y across, z normal to the
    plane, base at z = 0.  ``container_length`` / ``container_width`` of ``None`` are inferred
    from the initial positions by :class:`dem.Simulation` (tight box around the particles).

    ``terrain`` (a :class:`dem.terrain.HeightField`): the base is that surface in a global
    frame with gravity (0, 0, -g); ``slope_deg`` is then not used (the local slope under each
    particle replaces phi), the container walls are off and the grid's extent bounds the
    domain (docs/model.md (dem), "The base as a height field").
    """

    # Table 1
    slope_deg: float = _p(60.0, "phi, slope angle (eq. 7, 13, gravity)", "degrees",
                          Range(0.0, 90.0, hi_open=True))
    friction_angle_deg: float = _p(40.0, "phi', friction angle (eq. 6, 7)", "degrees",
                                   Range(0.0, 90.0, hi_open=True))
    k1: float = _p(0.006, "repulsive coefficient (eq. 10, 11)", _FORCE_CONSTANT, _GE0,
                   scene=(None, 1e3))
    k2: float = _p(0.002, "attractive coefficient (eq. 10, 11)", _FORCE_CONSTANT, _GE0,
                   scene=(None, 1e3))
    g: float = _p(1.0, "gravity acceleration", "length / time^2", _GE0, scene=(None, 1e3))
    c_k0: float = _p(0.5, "cohesion coefficient (Section 3)", "cohesion (model)", _GE0,
                     scene=(None, 1e3))
    mu_d0: float = _p(0.69, "upper dynamic friction (eq. 13)", "dimensionless", _GE0,
                      scene=(None, 10.0))
    mu_dlow0: float = _p(0.4, "lower dynamic friction (eq. 13)", "dimensionless", _GE0,
                         scene=(None, 10.0))
    gamma: float = _p(0.01, "viscosity (eq. 12)", "viscosity (model: mass / time)", _GE0,
                      scene=(None, 1e3))
    # pair force
    force: str = _p("eq10", "pair force: 'eq10' (one diameter D) or 'eq11' (R_i + R_j)")
    diameter: float = _p(1.0, "D of eq. (10)", "length", _GT0, scene=(1e-3, 100.0))
    interaction_range: float = _p(
        math.sqrt(2.0), "L_r of eq. (16); eq11 uses L_r (R_i+R_j)/D", "length", _GT0,
        scene=(1e-3, 400.0, "and in [diameter, 4 diameter]: the neighbour grid stays finite"))
    # triggering and water (values the paper leaves open)
    v_d: float = _p(1e-3, "velocity threshold of eq. (9)", "length / time", _GE0,
                    scene=(None, 100.0))
    k_c: float = _p(20.0, "cohesion decay C' = c_k exp(-k_c theta) (eq. 7)", "dimensionless",
                    _GE0, scene=(None, 1e3))
    k_theta: float = _p(5.0, "mu_D(theta) decay rate (eq. 13)", "dimensionless", _GE0,
                        scene=(None, 1e3))
    k_p: float = _p(0.1, "pore pressure normalisation (eq. 8)", "dimensionless", _GE0,
                    scene=(None, 1e3))
    cohesion_depth_gradient: float = _p(0.1, "c_k grows by this fraction per unit depth",
                                        "1 / length", _GE0, scene=(None, 100.0))
    cohesion_variation: float = _p(0.05, "c_k = c_k0 (1 + 0.05 rn1), rn1 ~ U[0, 1] (Section 3)",
                                   "dimensionless", Range(0.0, 1.0))
    friction_variation: float = _p(0.1, "mu = mu0 (1 + 0.1 rgn), rgn ~ N(0, 1) (Section 3)",
                                   "dimensionless", Range(0.0, 0.25))
    gaussian_clip: float = _p(4.0, "|rgn| is clipped here so mu never changes sign",
                              "dimensionless", Range(0.0, 8.0, lo_open=True))
    column_spacing: float = _p(1.0, "(x, y) bin size for depth and rn1(x, y)", "length", _GT0,
                               scene=(1e-3, 1e3))
    # container and walls
    wall_stiffness: float = _p(1.0, "linear wall spring, force per unit penetration",
                               "force / length (model: mass / time^2)", _GE0,
                               scene=(None, 1e6))
    base_contact_gap: float = _p(0.05, "a particle touches the base when z <= R + gap (eq. 13)",
                                 "length", _GE0, scene=(None, 10.0))
    container_length: float | None = _p(
        None, "L_x; up-slope wall at x = 0, open front at x = L_x (default: the particle "
        "block's max(x + R))", "length", _GT0,
        scene=(None, 1e6, "and >= the particle block's max(x + R)"))
    container_width: float | None = _p(
        None, "W; side walls at y = 0 and y = W (default: the particle block's max(y + R))",
        "length", _GT0, scene=(None, 1e6, "and >= the particle block's max(y + R)"))
    open_front: bool = _p(True, "False closes the box with a wall at x = L_x")
    # the base as a height field (issue #14); None: the inclined plane z = 0
    terrain: HeightField | None = _p(None, "height field base (global frame, vertical gravity)")
    # component switches
    gravity: bool = _p(True, "gravity on")
    base: bool = _p(True, "the base z = 0 on")
    walls: bool = _p(True, "the container walls on")
    triggering: bool = _p(True, "the Mohr-Coulomb triggering of eq. (9) on (off: every "
                          "particle moves)")
    friction: bool = _p(True, "the dynamic friction of eq. (13) on")
    water: bool = _p(True, "water content acts (eqs. 7, 8, 13)")
    # neighbour list
    skin: float = _p(0.2, "Verlet skin; lists are rebuilt when a particle moved more than skin/2",
                     "length", _GT0, scene=(None, 100.0, "and <= diameter"))
    max_neighbours: int = _p(48, "initial capacity per particle (grows automatically)", None,
                             Range(4, 4096, integer=True))

    def __post_init__(self) -> None:
        _check(self)

    @classmethod
    def table1(cls, **changes: object) -> DEMConfig:
        """Simulation 1 (Table 1): eq. (10), k1 = 0.006, k2 = 0.002 (the defaults)."""
        return cls(**changes)  # type: ignore[arg-type]

    @classmethod
    def table2(cls, **changes: object) -> DEMConfig:
        """Simulation 2 (Table 2): eq. (11), k1 = 0.003, k2 = 0.001, otherwise as Table 1."""
        kw: dict[str, object] = {"force": "eq11", "k1": 0.003, "k2": 0.001}
        kw.update(changes)
        return cls(**kw)  # type: ignore[arg-type]

    @property
    def slope(self) -> float:
        """Slope angle phi in radians."""
        return math.radians(self.slope_deg)

    @property
    def friction_angle(self) -> float:
        """Friction angle phi' in radians."""
        return math.radians(self.friction_angle_deg)

    def replace(self, **changes: object) -> DEMConfig:
        """A copy with ``changes`` applied (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, object]:
        """Plain dict of every field (for scene files and checkpoints); a terrain is
        described by its grid (x0, y0, cellsize, nx, ny, nodata), not its heights."""
        t = self.terrain
        d = asdict(self.replace(terrain=None)) if t is not None else asdict(self)
        if t is not None:
            d["terrain"] = {"x0": t.x0, "y0": t.y0, "cellsize": t.cellsize, "nx": t.nx,
                            "ny": t.ny, "nodata": t.nodata}
        return d


RANGES: dict[str, Range] = {f.name: f.metadata["range"] for f in fields(DEMConfig)
                            if f.metadata.get("range") is not None}
"""The range of every numeric DEMConfig field (what ``__post_init__`` checks; the scene key
reference reads it from here). ``container_length`` / ``container_width`` may also be None."""


def field_info(name: str) -> dict[str, Any]:
    """What :func:`_p` holds about field ``name``: ``doc``, ``unit``, ``range``, ``scene``."""
    return dict(next(f for f in fields(DEMConfig) if f.name == name).metadata)


_OPTIONAL = ("container_length", "container_width")


def _fail(name: str, value: object, message: str, allowed: str) -> ParameterError:
    return ParameterError(f"DEMConfig.{name}={value!r} {message}", "DEMConfig", name, value,
                          allowed)


def _range(name: str, value: object, r: Range) -> None:
    text = r.text()
    if r.integer:
        if not isinstance(value, int) or isinstance(value, bool) or not r.contains(value):
            raise _fail(name, value, f"is outside the valid range {text}",
                        f"an integer in {text}")
        return
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)):
        # checked before any comparison: a str or None would raise a bare TypeError there
        raise _fail(name, value, f"is outside the valid range {text}: {name} must be a number "
                    f"(int or float, not {type(value).__name__})", f"a number in {text}")
    if not r.contains(value):
        raise _fail(name, value, f"is outside the valid range {text}", f"in {text}")


def check_field(name: str, value: object) -> None:
    """Check one field's value on its own, as ``DEMConfig(**{name: value})`` would (its range
    in :data:`RANGES`, the choices of ``force``, True / False for a switch); raises the
    :class:`~dem.errors.ParameterError` it would raise. Cross-field rules
    (``interaction_range >= diameter``) need the whole config and are checked there."""
    if name in RANGES:
        if not (name in _OPTIONAL and value is None):
            _range(name, value, RANGES[name])
    elif name == "force":
        if not isinstance(value, str) or value not in FORCES:
            raise _fail(name, value, f"is not one of {FORCES}", f"one of {FORCES}")
    elif name == "terrain":
        if value is not None and not isinstance(value, HeightField):
            raise _fail(name, value, "is not a dem.terrain.HeightField or None",
                        "a dem.terrain.HeightField or None")
    elif _FIELD_TYPES.get(name) == "bool" and not isinstance(value, bool):
        raise _fail(name, value, "must be True or False", "True or False")


def _check(c: DEMConfig) -> None:
    for f in fields(c):
        check_field(f.name, getattr(c, f.name))
    if c.interaction_range < c.diameter:
        allowed = (f">= diameter={c.diameter!r} (range [diameter, inf))"
                   + (" so that the attractive branch exists" if c.force == "eq10"
                      else ": eq11 uses L_r (R_i+R_j)/D"))
        raise _fail("interaction_range", c.interaction_range, f"must be {allowed}", allowed)


_FIELD_TYPES = {f.name: f.type for f in fields(DEMConfig)}
