"""How many workers a call of the threads path starts: all of Taichi's CPU threads, or one.

The threads path's workers wait for each other between the phases of a step by spinning
(:mod:`dem.path_threads`). On an idle machine that pays; on a busy one a worker descheduled by
the kernel holds every other worker at the next phase, and a step with all threads costs more
than a step with one (2.3x measured on the shared 2-core machine at load 3-4, issue 23).
Both ways run the same kernel with the same phases on the same particles, so their results
are bit-identical (each particle gathers its own forces; the only cross-chunk reduction is an
integer maximum): which way a call runs changes its speed only.

:class:`WorkerChooser` measures the seconds per step of each way while the simulation runs and
takes the faster: it tries both at the start, then runs the faster and re-measures the other
every :attr:`probe_every` calls (a probe costs at most one slow call in ``probe_every``), so a
run follows the machine's load as it changes. Pure Python: the clock is the caller's.
"""

from __future__ import annotations

import math

ALL, ONE = "all", "one"


class WorkerChooser:
    """The faster of :data:`ALL` and :data:`ONE` by measured seconds per step.

    ``policy``: ``"auto"`` (measure and choose), ``"all"`` or ``"one"`` (fixed). Each way's
    estimate is an exponential moving average (weight ``alpha`` for the newest call) of
    seconds per step over its calls; the first ``warmup`` calls of each way are not counted
    (they compile kernels and fill caches)."""

    def __init__(self, policy: str = "auto", *, probe_every: int = 32, alpha: float = 0.3,
                 warmup: int = 1):
        if policy not in ("auto", ALL, ONE):
            raise ValueError(f"policy={policy!r} is not one of 'auto', 'all', 'one'")
        self.policy = policy
        self.probe_every = int(probe_every)
        self.alpha = float(alpha)
        self.warmup = int(warmup)
        self.cost = {ALL: math.nan, ONE: math.nan}  # seconds per step
        self.calls = {ALL: 0, ONE: 0}
        self.steps = {ALL: 0, ONE: 0}
        self._since_probe = 0

    def pick(self) -> str:
        """The way the next call runs."""
        if self.policy != "auto":
            return self.policy
        for way in (ALL, ONE):  # measure both first
            if self.calls[way] < self.warmup + 1:
                return way
        best = ALL if self.cost[ALL] <= self.cost[ONE] else ONE
        if self._since_probe >= self.probe_every:
            return ONE if best == ALL else ALL
        return best

    def record(self, way: str, steps: int, seconds: float) -> None:
        """A call of ``way`` advanced ``steps`` steps in ``seconds``."""
        self.calls[way] += 1
        self.steps[way] += steps
        best = ALL if not self.cost[ALL] > self.cost[ONE] else ONE
        self._since_probe = 0 if way != best else self._since_probe + 1
        if steps <= 0 or self.calls[way] <= self.warmup:
            return
        per = seconds / steps
        old = self.cost[way]
        self.cost[way] = per if math.isnan(old) else old + self.alpha * (per - old)

    def summary(self) -> dict:
        """Steps run each way and the current estimates (seconds per step)."""
        return {"policy": self.policy, "steps": dict(self.steps),
                "seconds_per_step": dict(self.cost)}
