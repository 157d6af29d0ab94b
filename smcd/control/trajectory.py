"""Reference trajectories with analytic qd, qd', qd'' (no evaluation of user strings).

Every trajectory maps t -> (qd, qd', qd'') as tuples of floats, one entry per joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Sample = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]


@dataclass(frozen=True, slots=True)
class Sine:
    """amplitude * sin(omega t + phase); omega in rad/s."""

    amplitude: float
    omega: float
    phase: float = 0.0


@dataclass(frozen=True)
class SumOfSines:
    """qd_i(t) = offset_i + sum_k A_ik sin(w_ik t + phi_ik)."""

    offsets: tuple[float, ...]
    terms: tuple[tuple[Sine, ...], ...]

    def __post_init__(self) -> None:
        # per joint: (offset, ((A, w, phase, A w, A w^2), ...)), precomputed for the hot loop
        object.__setattr__(self, "_flat", tuple(
            (off, tuple((s.amplitude, s.omega, s.phase, s.amplitude * s.omega,
                         s.amplitude * s.omega * s.omega) for s in joint))
            for off, joint in zip(self.offsets, self.terms)))

    def sample(self, t: float) -> Sample:
        sin, cos = math.sin, math.cos
        q, dq, ddq = [], [], []
        for off, joint in self._flat:  # type: ignore[attr-defined]
            x, v, a = off, 0.0, 0.0
            for A, w, ph, Aw, Aww in joint:
                arg = w * t + ph
                sn = sin(arg)
                x += A * sn
                v += Aw * cos(arg)
                a -= Aww * sn
            q.append(x)
            dq.append(v)
            ddq.append(a)
        return tuple(q), tuple(dq), tuple(ddq)


def paper() -> SumOfSines:
    """Eq (28): qd1 = 1 + 0.5 sin t + cos 2t, qd2 = sin 2t + sin t."""
    half_pi = math.pi / 2.0
    return SumOfSines(
        offsets=(1.0, 0.0),
        terms=((Sine(0.5, 1.0), Sine(1.0, 2.0, half_pi)), (Sine(1.0, 2.0), Sine(1.0, 1.0))),
    )


@dataclass(frozen=True)
class Hold:
    """A constant set-point."""

    q: tuple[float, ...]

    def sample(self, t: float) -> Sample:
        z = (0.0,) * len(self.q)
        return tuple(self.q), z, z


def min_jerk(s: float) -> tuple[float, float, float]:
    """Quintic 10s^3 - 15s^4 + 6s^5 on s in [0, 1] and its first two derivatives."""
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    s2 = s * s
    s3 = s2 * s
    return (10 * s3 - 15 * s3 * s + 6 * s3 * s2, 30 * s2 - 60 * s3 + 30 * s2 * s2,
            60 * s - 180 * s2 + 120 * s3)


@dataclass(frozen=True)
class Move:
    """A smooth (minimum-jerk) point-to-point move from `start` to `goal` over `duration`,
    beginning at `t0`; holds `start` before and `goal` after."""

    start: tuple[float, ...]
    goal: tuple[float, ...]
    duration: float
    t0: float = 0.0

    def __post_init__(self) -> None:
        if self.duration <= 0.0:
            raise ValueError("move duration must be > 0")
        if len(self.start) != len(self.goal):
            raise ValueError("move start and goal differ in length")

    def sample(self, t: float) -> Sample:
        x, v, a = min_jerk((t - self.t0) / self.duration)
        T = self.duration
        d = [g - s for s, g in zip(self.start, self.goal)]
        return (tuple(s + di * x for s, di in zip(self.start, d)),
                tuple(di * v / T for di in d), tuple(di * a / (T * T) for di in d))
