"""Rainfall series: piecewise-constant rain intensity and the cumulative rain R(t).

The paper's surface condition theta(0, t) = a t (eq. 3) is read as the cumulative rain of a
constant intensity a: R(t) = int_0^t i(s) ds with i = a. A :class:`Rainfall` generalises it
to periods of constant intensity, as TRIGRS's rainfall periods: ``periods`` is a tuple of
``(start, intensity)`` pairs, the first starting at t = 0, each lasting until the next
starts, the last one for ever. With the paper's surface condition the surface value is R(t)
capped at saturation (:meth:`hydro.problems.FractalProblem.surface`).

Units are the model's: times in model time units, intensities in water content per model
time unit (R(t) is a water content).

The rain ends (:attr:`Rainfall.end`) at the start of a last period of zero intensity; after
it the surface becomes a no-flux boundary, as after the paper's ``rain_duration``. A series
whose last period rains never ends (``end = inf``). The paper's constant a with a duration
T is :meth:`Rainfall.constant` ``(a, T)`` = ``((0, a), (T, 0))``.

:func:`read_rainfall_csv` reads a series from a CSV file with a header row (columns named
``time`` and ``intensity`` by default) and refuses bad input naming the file, the row and
the column.
"""

from __future__ import annotations

import csv
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .files import InputFileError, read_regular

log = logging.getLogger(__name__)

__all__ = ["Rainfall", "read_rainfall_csv"]


def _finite_number(x: object) -> bool:
    return (isinstance(x, (int, float, np.integer, np.floating))
            and not isinstance(x, (bool, np.bool_)) and math.isfinite(float(x)))


@dataclass(frozen=True)
class Rainfall:
    """Piecewise-constant rain: ``periods = ((t_0 = 0, i_0), (t_1, i_1), ...)``.

    Intensity i(t) = i_k for t_k <= t < t_{k+1} (the last period never ends); cumulative rain
    R(t) = sum_k i_k (min(t, t_{k+1}) - t_k)^+ (exact, piecewise linear). Starts must be
    finite, strictly increasing and begin at 0; intensities finite and >= 0. Raises
    ``ValueError`` naming the period otherwise.
    """

    periods: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        try:
            rows = tuple((p[0], p[1]) for p in self.periods) if len(self.periods[0]) == 2 \
                and all(len(p) == 2 for p in self.periods) else None
        except (TypeError, IndexError, KeyError):
            rows = None
        if not rows:
            raise ValueError(f"periods={self.periods!r} is invalid: periods must be a non-empty "
                             "sequence of (start, intensity) pairs")
        for k, (s, i) in enumerate(rows):
            if not _finite_number(s):
                raise ValueError(f"periods[{k}] start={s!r} is invalid: a start must be a "
                                 "finite number")
            if not (_finite_number(i) and i >= 0):
                raise ValueError(f"periods[{k}] intensity={i!r} is invalid: an intensity must "
                                 "be a finite number >= 0")
            if k == 0 and s != 0:
                raise ValueError(f"periods[0] start={s!r} is invalid: the first period must "
                                 "start at 0")
            if k > 0 and not s > rows[k - 1][0]:
                raise ValueError(f"periods[{k}] start={s!r} is invalid: starts must be strictly "
                                 f"increasing (the period before starts at {rows[k - 1][0]!r})")
        periods = tuple((float(s), float(i)) for s, i in rows)
        object.__setattr__(self, "periods", periods)
        # R at each start (exact sums of the full periods before it): R(t) in O(log n)
        starts = np.array([s for s, _ in periods])
        rates = np.array([i for _, i in periods])
        full = rates[:-1] * np.diff(starts)
        object.__setattr__(self, "_starts", starts)
        object.__setattr__(self, "_at_start", np.concatenate([[0.0], np.cumsum(full)]))

    # --- constructors ----------------------------------------------------------------------
    @classmethod
    def constant(cls, a: float, duration: float = math.inf) -> Rainfall:
        """The paper's shorthand: intensity ``a`` from t = 0 for ``duration`` (eq. 3,
        theta(0, t) = a t while it rains)."""
        if not (_finite_number(duration) and duration > 0) and duration != math.inf:
            raise ValueError(f"duration={duration!r} is invalid: duration must be > 0 "
                             "(inf allowed)")
        if math.isinf(duration):
            return cls(((0.0, a),))
        return cls(((0.0, a), (float(duration), 0.0)))

    # --- the series --------------------------------------------------------------------------
    @property
    def starts(self) -> np.ndarray:
        return np.array([p[0] for p in self.periods])

    @property
    def intensities(self) -> np.ndarray:
        return np.array([p[1] for p in self.periods])

    @property
    def end(self) -> float:
        """When the rain stops for good: the start of the trailing zero-intensity periods
        (inf if the last period rains). A series that never rains ends at its last start,
        or at inf when that is t = 0 (no rain: R(t) = 0 and the surface stays Dirichlet 0,
        as the paper's a = 0)."""
        k = len(self.periods)
        while k > 0 and self.periods[k - 1][1] == 0:
            k -= 1
        if k == len(self.periods):
            return math.inf
        t = self.periods[k][0]
        return t if t > 0 else math.inf

    def as_constant(self) -> tuple[float, float] | None:
        """``(a, duration)`` if this is the paper's shorthand (one raining period from t = 0,
        followed by none or by a dry period for ever), else None."""
        p = self.periods
        if len(p) == 1:
            return p[0][1], math.inf
        if len(p) == 2 and p[1][1] == 0 and p[0][1] > 0:
            return p[0][1], p[1][0]
        return None

    def intensity(self, t: float) -> float:
        """i(t), the intensity of the period holding t (0 before t = 0)."""
        if t < 0:
            return 0.0
        k = int(np.searchsorted(self._starts, t, side="right")) - 1
        return self.periods[k][1]

    def cumulative(self, t: float) -> float:
        """R(t) = int_0^t i(s) ds, exact (piecewise linear in t); 0 for t <= 0."""
        if not t > 0:
            return 0.0
        k = int(np.searchsorted(self._starts, t, side="right")) - 1
        s, i = self.periods[k]
        return float(self._at_start[k]) + (i * (t - s) if i > 0 else 0.0)

    def total(self) -> float:
        """R(inf): all the rain (inf if the last period rains)."""
        return math.inf if self.periods[-1][1] > 0 else float(self._at_start[-1])

    def as_lists(self) -> list[list[float]]:
        """``[[start, intensity], ...]`` (what a scene's ``rain.periods`` holds)."""
        return [[s, i] for s, i in self.periods]


MAX_RAIN_BYTES = 1 << 26
"""Largest rainfall CSV file read (64 MiB: 100 000 periods of a few hundred bytes each)."""


def read_rainfall_csv(path: str | Path, time_column: str = "time",
                      intensity_column: str = "intensity") -> Rainfall:
    """A :class:`Rainfall` from a CSV file with a header row.

    Each row is a period: its start in the column ``time_column`` (model time units) and its
    intensity in ``intensity_column`` (water content per model time unit); other columns are
    ignored. Refuses (``ValueError`` naming the file, the row as the file numbers it, the
    header being row 1, and the column) a missing file, a path that is not a regular file
    (a FIFO, a device: refused before it is opened) or a file over :data:`MAX_RAIN_BYTES`, a
    missing or unnamed column, no data rows, an unreadable number, unsorted or duplicate
    times, a first time other than 0, and negative or NaN intensities.
    """
    path = Path(path)
    name = str(path)
    try:
        text = read_regular(path, MAX_RAIN_BYTES).decode("utf-8-sig")
    except InputFileError as err:
        raise ValueError(f"rainfall file {name!r} is invalid: {err}") from None
    except UnicodeDecodeError as err:
        raise ValueError(f"rainfall file {name!r} is invalid: cannot be read ({err})") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or not any(c.strip() for c in rows[0]):
        raise ValueError(f"rainfall file {name!r} is invalid: row 1: no header row (the "
                         f"columns {time_column!r} and {intensity_column!r} must be named)")
    header = [c.strip() for c in rows[0]]
    for i, c in enumerate(header):
        if not c:
            raise ValueError(f"rainfall file {name!r} is invalid: row 1, column {i + 1}: an "
                             "unnamed column (every column of the header must be named)")
    if len(set(header)) != len(header):
        dup = next(c for c in header if header.count(c) > 1)
        raise ValueError(f"rainfall file {name!r} is invalid: row 1, column {dup!r}: named "
                         "twice")
    cols = {}
    for want in (time_column, intensity_column):
        if want not in header:
            raise ValueError(f"rainfall file {name!r} is invalid: row 1: column {want!r} is "
                             f"missing (the header has {header})")
        cols[want] = header.index(want)
    periods: list[tuple[float, float]] = []
    last_row = None
    for n, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue  # blank line
        values = {}
        for want, j in cols.items():
            cell = row[j].strip() if j < len(row) else ""
            try:
                v = float(cell)
            except ValueError:
                raise ValueError(f"rainfall file {name!r} is invalid: row {n}, column "
                                 f"{want!r}: {cell!r} is not a number") from None
            values[want] = v
        t, i = values[time_column], values[intensity_column]
        if not math.isfinite(t):
            raise ValueError(f"rainfall file {name!r} is invalid: row {n}, column "
                             f"{time_column!r}: time {t!r} must be finite")
        if not periods and t != 0:
            raise ValueError(f"rainfall file {name!r} is invalid: row {n}, column "
                             f"{time_column!r}: the first time must be 0 (got {t!r})")
        if periods and not t > periods[-1][0]:
            what = "a duplicate time" if t == periods[-1][0] else "times out of order"
            raise ValueError(f"rainfall file {name!r} is invalid: row {n}, column "
                             f"{time_column!r}: {what} ({t!r} after {periods[-1][0]!r} on row "
                             f"{last_row}); times must be strictly increasing")
        if not (math.isfinite(i) and i >= 0):
            raise ValueError(f"rainfall file {name!r} is invalid: row {n}, column "
                             f"{intensity_column!r}: intensity {i!r} must be a finite number "
                             ">= 0")
        periods.append((t, i))
        last_row = n
    if not periods:
        raise ValueError(f"rainfall file {name!r} is invalid: row 2: no data rows (at least "
                         f"one row of {time_column!r}, {intensity_column!r} is needed)")
    log.debug("rainfall %s: %d periods", name, len(periods))
    return Rainfall(tuple(periods))
