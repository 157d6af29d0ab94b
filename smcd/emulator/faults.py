"""Fault injection: parsing `KIND[:ARGS][@T]` specs and the per-frame decisions.

Kinds (other tools script these names): `drop:P`, `delay:MS`, `corrupt-crc:P`,
`counter-repeat:P`, `counter-skip:P`, `silence[:JOINT|:BUS]@T`, `stuck-encoder:JOINT@T`,
`rogue:HZ`, `flood:HZ`, `drive-fault:JOINT@T`. P is a fraction in [0, 1], MS milliseconds,
HZ frames per second, T seconds of scenario time (plant time), JOINT 1-based, BUS a bus's name
(every drive on that bus: an arm on several buses). Every kind
accepts `@T` (active from T on, default 0); for silence, stuck-encoder and drive-fault it is
required. Random decisions come from one `random.Random(seed)`, so a run is reproducible.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import random
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from ..errors import ConfigError
from ..protocol import smcd_layout as L
from ..protocol.frame import Frame
from ..protocol.smcd_native import feedback_crc

log = logging.getLogger(__name__)

# kind -> (argument kind, argument required, @T required)
KINDS: dict[str, tuple[str, bool, bool]] = {
    "drop": ("fraction", True, False),
    "delay": ("ms", True, False),
    "corrupt-crc": ("fraction", True, False),
    "counter-repeat": ("fraction", True, False),
    "counter-skip": ("fraction", True, False),
    "silence": ("joint", False, True),
    "stuck-encoder": ("joint", True, True),
    "rogue": ("hz", True, False),
    "flood": ("hz", True, False),
    "drive-fault": ("joint", True, True),
}
FRACTION_KINDS = ("drop", "corrupt-crc", "counter-repeat", "counter-skip")


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """One parsed fault. `joint` is 0-based (None: all joints, or those of `joints`: a
    bus's); `value` is P, MS or HZ."""

    kind: str
    value: float = 0.0
    joint: int | None = None
    at: float = 0.0
    text: str = ""
    joints: tuple[int, ...] = ()
    bus: str | None = None  # the bus whose drives `joints` are

    def hits(self, j: int) -> bool:
        """The fault acts on joint `j` (0-based)."""
        if self.joint is not None:
            return self.joint == j
        return not self.joints or j in self.joints


def parse_fault(text: str, n_joints: int = 2, where: str = "--fault",
                buses: Mapping[str, Sequence[int]] | None = None) -> FaultSpec:
    """Parse `KIND[:ARGS][@T]`; raise `ConfigError` naming `where` on a bad spec. `buses`
    maps each bus's name to its joints (0-based): `silence:BUS@T` silences that bus."""
    s = text.strip()
    body, sep, at_text = s.partition("@")
    kind, _, arg = body.partition(":")
    if kind not in KINDS:
        raise ConfigError(where, f"{text!r}: unknown fault kind {kind!r}; one of "
                          f"{', '.join(KINDS)}")
    arg_kind, arg_required, at_required = KINDS[kind]
    at = 0.0
    if sep:
        try:
            at = float(at_text)
        except ValueError:
            raise ConfigError(where, f"{text!r}: @T must be seconds, got {at_text!r}") from None
        if not (math.isfinite(at) and at >= 0.0):
            raise ConfigError(where, f"{text!r}: @T must be finite and >= 0")
    elif at_required:
        raise ConfigError(where, f"{text!r}: {kind} needs @T (seconds of scenario time)")
    if not arg:
        if arg_required:
            raise ConfigError(where, f"{text!r}: {kind} needs an argument ({arg_kind})")
        return FaultSpec(kind, 0.0, None, at, s)
    if arg_kind == "joint":
        try:
            j = int(arg)
        except ValueError:
            if kind == "silence" and buses and arg in buses:
                return FaultSpec(kind, 0.0, None, at, s, tuple(buses[arg]), arg)
            if kind == "silence" and buses and len(buses) > 1:
                raise ConfigError(where, f"{text!r}: JOINT must be an integer or a bus: "
                                  f"{', '.join(buses)}") from None
            raise ConfigError(where, f"{text!r}: JOINT must be an integer") from None
        if not 1 <= j <= n_joints:
            raise ConfigError(where, f"{text!r}: JOINT must be in 1..{n_joints} (1-based)")
        return FaultSpec(kind, 0.0, j - 1, at, s)
    try:
        v = float(arg)
    except ValueError:
        raise ConfigError(where, f"{text!r}: {arg_kind} must be a number") from None
    if not math.isfinite(v):
        raise ConfigError(where, f"{text!r}: {arg_kind} must be finite")
    if arg_kind == "fraction" and not 0.0 <= v <= 1.0:
        raise ConfigError(where, f"{text!r}: P must be a fraction in [0, 1]")
    if arg_kind == "ms" and not 0.0 <= v <= 10_000.0:
        raise ConfigError(where, f"{text!r}: MS must be in [0, 10000]")
    if arg_kind == "hz" and not 0.0 < v <= 100_000.0:
        raise ConfigError(where, f"{text!r}: HZ must be in (0, 100000]")
    return FaultSpec(kind, v, None, at, s)


def parse_faults(texts: Iterable[str], n_joints: int = 2, where: str = "--fault",
                 buses: Mapping[str, Sequence[int]] | None = None) -> tuple[FaultSpec, ...]:
    return tuple(parse_fault(t, n_joints, f"{where}[{i}]", buses) for i, t in enumerate(texts))


def rewrite_native_counter(frame: Frame, counter: int, cycle: int) -> Frame:
    """A native feedback frame answering SYNC(`cycle`) with another rolling counter and a
    matching (valid) CRC."""
    d = bytearray(frame.data)
    i = L.CRC_INDEX["feedback"] - 1
    d[i] = (d[i] & L.NIBBLE) | ((counter % L.COUNTER_MODULUS) << L.COUNTER_SHIFT)
    d[-1] = feedback_crc(frame.arbitration_id, cycle, bytes(d[:-1]))
    return dataclasses.replace(frame, data=bytes(d))


def native_counter(frame: Frame) -> int:
    return frame.data[L.CRC_INDEX["feedback"] - 1] >> L.COUNTER_SHIFT


def corrupt(frame: Frame, has_crc: bool) -> Frame:
    """Flip the E2E CRC byte (native); without a CRC (ODrive) flip the lowest payload bit,
    which the profile cannot detect (the CAN CRC would have dropped the frame instead)."""
    d = bytearray(frame.data)
    if d:
        if has_crc:
            d[-1] ^= 0xFF
        else:
            d[0] ^= 0x01
    return dataclasses.replace(frame, data=bytes(d))


class FaultPlan:
    """The active faults of one run, their counters and the event log.

    `counts[kind]` counts what each fault did (frames dropped, corrupted, delayed, rewritten,
    injected, suppressed; activations of timed faults). `events` lists (scenario time, kind,
    detail) of every activation and of the first frame each per-frame fault touched.
    """

    def __init__(self, specs: Sequence[FaultSpec], seed: int = 0) -> None:
        self.specs = tuple(specs)
        self.rng = random.Random(seed)
        self.counts: dict[str, int] = {k: 0 for k in KINDS}
        self.events: list[tuple[float, str, str]] = []
        self.by_kind: dict[str, tuple[FaultSpec, ...]] = {
            k: tuple(s for s in self.specs if s.kind == k) for k in KINDS
        }
        self.frame_faults = any(self.by_kind[k] for k in (*FRACTION_KINDS, "delay", "silence",
                                                          "stuck-encoder"))
        self._activated: set[FaultSpec] = set()

    def __bool__(self) -> bool:
        return bool(self.specs)

    def active(self, kind: str, t: float) -> tuple[FaultSpec, ...]:
        return tuple(s for s in self.by_kind[kind] if t >= s.at)

    def hit(self, kind: str, t: float) -> FaultSpec | None:
        """The first active `kind` fault whose random draw fires (fraction kinds)."""
        for s in self.by_kind[kind]:
            if t >= s.at and self.rng.random() < s.value:
                return s
        return None

    def count(self, spec: FaultSpec, t: float, detail: str = "", n: int = 1) -> bool:
        """Count `n` effects of `spec`; log it as an event the first time. True if new."""
        self.counts[spec.kind] += n
        if spec in self._activated:
            return False
        self._activated.add(spec)
        self.events.append((t, spec.kind, detail or spec.text))
        log.warning("fault %s injected at scenario time %.6f s: %s", spec.text, t,
                    detail or spec.kind)
        return True
