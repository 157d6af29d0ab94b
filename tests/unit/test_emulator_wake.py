"""The emulator endpoint's own lateness and stalls: only passes whose deadline had come are
counted, a sleep capped at MAX_SLEEP (no deadline near) is not, and the summary is exact."""

from __future__ import annotations

import math

from smcd.emulator.endpoint import MAX_SLEEP, Stalls, WakeLateness


def test_counts_only_deadlines_that_had_come():
    w = WakeLateness()
    w.woke(deadline=10.0, timeout=0.001, now=9.9995)  # woken early by a frame: not late
    w.woke(deadline=10.0, timeout=MAX_SLEEP, now=10.5)  # capped sleep: no deadline near
    w.woke(deadline=math.inf, timeout=0.001, now=10.0)  # nothing scheduled
    assert w.summary() == {"count": 0}
    for late_us in range(1, 101):  # 1 .. 100 us late
        w.woke(deadline=20.0, timeout=0.0005, now=20.0 + late_us * 1e-6)
    s = w.summary()
    assert s["count"] == 100
    assert abs(s["p50_us"] - 51) < 0.5 and abs(s["p99_us"] - 100) < 0.5
    assert abs(s["max_us"] - 100) < 0.5


class Told:
    def __init__(self) -> None:
        self.calls: list[tuple[float, bool]] = []

    def stalled(self, seconds: float, *, continued: bool = False) -> None:
        self.calls.append((round(seconds, 6), continued))


def test_a_stall_while_the_frames_are_handled_is_told_in_full_once():
    """The host can stall the emulator after it woke on time, while it handles the frames
    that came (a soak run: woken 384 ms late, no stall told): the check after the frames
    tells it, and a stall seen by both checks is one stall, its second part a continuation."""
    em, t = Told(), [10.0]
    s = Stalls(em, lambda: t[0])  # type: ignore[arg-type]
    s.start(10.0)
    t[0] = 10.001
    s.check()  # woken 1 ms late: not a stall
    t[0] = 10.384
    s.check()  # after the frames
    assert em.calls == [(0.384, False)]
    s.start(11.0)
    t[0] = 11.010
    s.check()
    t[0] = 11.050
    s.check()
    s.check()  # nothing more: told once
    assert em.calls[1:] == [(0.010, False), (0.040, True)]
    s.start(math.inf)  # nothing scheduled: no deadline to be late for
    t[0] = 100.0
    s.check()
    assert len(em.calls) == 3
