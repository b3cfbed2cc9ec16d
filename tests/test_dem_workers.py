"""dem.workers: the threads path's choice of all threads or one per call, by measured speed."""

from __future__ import annotations

import pytest

from dem.workers import ALL, ONE, WorkerChooser


def _drive(chooser, cost, calls, steps=10):
    """Run ``calls`` calls with seconds per step ``cost[way]`` (a dict, or a function of the
    call index); returns the ways taken."""
    taken = []
    for k in range(calls):
        way = chooser.pick()
        c = cost(k) if callable(cost) else cost
        chooser.record(way, steps, steps * c[way])
        taken.append(way)
    return taken


@pytest.mark.parametrize("fast", [ALL, ONE])
def test_it_runs_the_faster_way_and_probes_the_other_rarely(fast):
    slow = ONE if fast == ALL else ALL
    ch = WorkerChooser(probe_every=32)
    taken = _drive(ch, {fast: 1e-3, slow: 2.3e-3}, 330)
    later = taken[10:]
    assert later.count(fast) / len(later) >= 0.96  # one probe per 32 calls at most
    assert 5 <= later.count(slow) <= 12  # but it keeps measuring the other way
    assert ch.cost[fast] == pytest.approx(1e-3) and ch.cost[slow] == pytest.approx(2.3e-3)


def test_it_follows_the_load_as_it_changes():
    """Idle for 200 calls (all threads 1.7x faster), then loaded (all threads 2.3x slower),
    then idle again: the chooser switches within a few probes each time."""
    def cost(k):
        loaded = 200 <= k < 400
        return {ALL: 2.3e-3 if loaded else 0.6e-3, ONE: 1e-3}

    taken = _drive(WorkerChooser(probe_every=16), cost, 600)
    assert taken[100:200].count(ALL) >= 90
    assert taken[300:400].count(ONE) >= 90
    assert taken[500:600].count(ALL) >= 90


def test_fixed_policies_and_refusal():
    assert set(_drive(WorkerChooser("one"), {ALL: 1e-4, ONE: 1.0}, 50)) == {ONE}
    assert set(_drive(WorkerChooser("all"), {ALL: 1.0, ONE: 1e-4}, 50)) == {ALL}
    with pytest.raises(ValueError, match="policy='fast'"):
        WorkerChooser("fast")


def test_the_warmup_call_is_not_counted():
    """The first call of each way compiles kernels: a 100x slower first call does not make
    that way look slow."""
    ch = WorkerChooser()
    first = {ALL: True, ONE: True}
    for _ in range(40):
        way = ch.pick()
        c = 1e-3 if way == ALL else 2e-3
        ch.record(way, 10, 10 * c * (100 if first[way] else 1))
        first[way] = False
    assert ch.cost[ALL] == pytest.approx(1e-3) and ch.pick() in (ALL, ONE)
    assert ch.cost[ALL] < ch.cost[ONE]
