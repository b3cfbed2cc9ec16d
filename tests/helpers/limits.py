"""Bounds shared by tests that guard against a hang, not a speed.

A test never asserts how fast something is (speed lives in ``benchmarks/``); a refusal that
must come *before* unbounded work (a FIFO, ``/dev/zero``, a loop over 10⁶ layers, a series of
10⁵ terms) is asserted to return at all, within a bound no loaded CI machine reaches."""

HANG_S = 60.0
