"""The status the loop publishes: an immutable snapshot swapped in by one assignment, so a
`status` request on another thread never reads the loop's objects mid-change and never holds
anything the loop needs.

The loop publishes one every `EVERY` cycles, after every state transition and whenever
`status()` is called on the loop thread itself. The histograms' percentiles are computed by
the reader from the live histograms (plain integer bins the loop only increments).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

from ..protocol import DriveState
from .states import FAULT_TEXT, Fault, State
from .stats import LoopStats

EVERY = 10  # cycles between snapshots (10 ms at 1 kHz)


class Snapshot(NamedTuple):
    state: str
    fault: dict[str, Any] | None
    faults: tuple[dict[str, Any], ...]
    transitions: tuple[dict[str, Any], ...]
    joints: tuple[dict[str, Any], ...]
    counters: dict[str, Any]
    bus: dict[str, Any]
    recorder: dict[str, Any] | None
    control: dict[str, Any] | None
    rate_hz: float
    reloads: int
    reload_errors: int


def num(x: float) -> float | None:
    return x if math.isfinite(x) else None


def take(state: State, fault: Fault, detail: str, faults: Iterable[dict[str, Any]],
         transitions: Iterable[dict[str, Any]], names: Sequence[str],
         q: Sequence[float], dq: Sequence[float], e: Sequence[float], tau: Sequence[float],
         drives: Sequence[DriveState | None], counters: dict[str, Any], bus: Any,
         recorder: dict[str, Any] | None, control: dict[str, Any] | None, rate_hz: float,
         reloads: int, reload_errors: int) -> Snapshot:
    """Copy what `status` shows out of the loop's objects (on the loop thread)."""
    return Snapshot(
        state=state.name,
        fault=None if fault == Fault.NONE else {"code": int(fault), "cause": fault.name,
                                                "text": FAULT_TEXT[fault], "detail": detail},
        faults=tuple(faults), transitions=tuple(transitions)[-10:],
        joints=tuple({"name": nm, "q": num(q[j]), "dq": num(dq[j]), "e": num(e[j]),
                      "tau": num(tau[j]), "drive": None if drives[j] is None
                      else drives[j].name}  # type: ignore[union-attr]
                     for j, nm in enumerate(names)),
        counters=counters,
        bus={"rx": bus.rx, "tx": bus.tx, "tx_failures": bus.tx_failures,
             "error_frames": bus.error_frames, "bus_off": bus.bus_off,
             "error_passive": bus.error_passive},
        recorder=recorder, control=control, rate_hz=rate_hz, reloads=reloads,
        reload_errors=reload_errors)


def render(s: Snapshot, stats: LoopStats, *, timing: str, period: float,
           realtime: dict[str, Any], percentiles: bool = True) -> dict[str, Any]:
    """The `status` answer: the snapshot, and the histograms read live (any thread; with
    `percentiles` False their summaries are left out and `lateness_p99_us` is None)."""
    hist = stats.histograms() if percentiles else {}
    return {
        "state": s.state, "timing": timing, "rate_hz": round(s.rate_hz, 3),
        "period_s": period, "fault": s.fault, "faults": list(s.faults),
        "transitions": list(s.transitions), "joints": [dict(j) for j in s.joints],
        "stats": {**s.counters, **hist},
        "lateness_p99_us": hist["lateness"]["p99_us"] if hist else None,
        "bus": dict(s.bus), "recorder": s.recorder, "control": s.control,
        "reloads": s.reloads, "reload_errors": s.reload_errors, "realtime": realtime,
    }
