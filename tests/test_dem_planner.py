"""The threads path's phase planner (dem.planner) on its own: the transition function the
kernel compiles, run in plain Python (no Taichi kernel, no compile)."""

import pytest

from dem import planner as pl
from dem.planner import (
    PH_CELLS,
    PH_OFFSETS,
    PH_PACK,
    PH_SCAN,
    PH_SORT,
    PH_STEP0,
    PH_STEP1,
    PH_STOP,
    encode,
    kind_of,
    plan,
    step_of,
    transition,
)

REBUILD = [PH_CELLS, PH_SORT, PH_SCAN, PH_OFFSETS, PH_PACK]


def test_encoding_round_trips():
    for s in (0, 1, 7, 10**12):
        for k in (PH_STEP0, PH_STEP1, *REBUILD, PH_STOP):
            c = encode(s, k)
            assert (step_of(c), kind_of(c)) == (s, k)


@pytest.mark.parametrize("nph", [1, 2])
def test_a_step_goes_on_to_the_next(nph):
    last = nph - 1
    assert transition(encode(3, last), nph, 10, 0, 1) == encode(4, PH_STEP0)
    if nph == 2:  # Heun / Verlet: r', then the body of the same step
        assert transition(encode(3, PH_STEP0), nph, 10, 1, 1) == encode(3, PH_STEP1)


@pytest.mark.parametrize("nph", [1, 2])
def test_the_last_step_stops_even_with_a_rebuild_due(nph):
    for due in (0, 1):
        assert transition(encode(9, nph - 1), nph, 10, due, 1) == encode(10, PH_STOP)


@pytest.mark.parametrize("nph", [1, 2])
def test_a_rebuild_request_inserts_the_five_rebuild_phases(nph):
    code = transition(encode(2, nph - 1), nph, 10, 1, 1)
    assert code == encode(3, PH_CELLS)
    seen = [kind_of(code)]
    while kind_of(code) != PH_STEP0:
        code = transition(code, nph, 10, 0, 1)
        seen.append(kind_of(code))
        assert step_of(code) == 3  # the rebuild belongs to the step it precedes
    assert seen == REBUILD + [PH_STEP0]


def test_a_list_that_does_not_fit_stops_before_its_step():
    assert transition(encode(5, PH_OFFSETS), 1, 10, 0, 0) == encode(5, PH_STOP)
    assert transition(encode(5, PH_OFFSETS), 1, 10, 0, 1) == encode(5, PH_PACK)


def test_the_request_is_read_only_at_the_end_of_a_step():
    """``rebuild_due`` at the end of a rebuild phase (or Heun's r' phase) changes nothing."""
    for kind in REBUILD:
        assert transition(encode(4, kind), 2, 10, 1, 1) == transition(encode(4, kind), 2, 10,
                                                                      0, 1)
    assert transition(encode(4, PH_STEP0), 2, 10, 1, 1) == encode(4, PH_STEP1)


@pytest.mark.parametrize("nph", [1, 2])
def test_a_whole_call(nph):
    steps = [(s, k) for s in range(4) for k in range(nph)]
    assert plan(nph, 4) == steps + [(4, PH_STOP)]
    with_rebuild = plan(nph, 4, rebuild_after={1})
    i = with_rebuild.index((2, PH_CELLS))
    assert with_rebuild[:i] == steps[:2 * nph]
    assert with_rebuild[i:i + 6] == [(2, k) for k in REBUILD] + [(2, PH_STEP0)]
    assert with_rebuild[-1] == (4, PH_STOP) and len(with_rebuild) == len(steps) + 6
    # the list overflows at the rebuild before step 2: the call ends after 2 steps
    over = plan(nph, 4, rebuild_after={1}, overflow_at=2)
    assert over[-1] == (2, PH_STOP) and (2, PH_PACK) not in over


def test_phase_ring_holds_a_plan_per_open_phase():
    """The kernel keeps at most the running phase and the next one: the ring is big enough."""
    assert pl.N_PLANS >= 2 and pl.N_TICKETS == pl.T_PLAN + pl.N_PLANS
    assert PH_STOP < pl.KINDS and max(PH_STEP1, *REBUILD) < PH_STOP
