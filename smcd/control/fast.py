"""Scalar 2-DOF twins of `law.SlidingModeLaw` and `observer.MomentumObserver` for the hot
loop: plain floats and closures chosen once at construction, no arrays per cycle.
About an order of magnitude faster than small-array numpy; tests check they agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from .law import JointGains, LawSpec
from .model import ArmModel

_copysign = math.copysign


def _sgn(x: float) -> float:
    return 0.0 if x == 0.0 else _copysign(1.0, x)


def _switch(kind: str, phi: float) -> Callable[[float], float]:
    if kind == "sgn":
        return _sgn
    if kind == "tanh":
        tanh, inv = math.tanh, 1.0 / phi
        return lambda s: tanh(s * inv)
    if kind == "sat":
        inv = 1.0 / phi
        return lambda s: max(-1.0, min(1.0, s * inv))
    raise ValueError(f"unknown switching function {kind!r}")


def _surface(kind: str, g: JointGains, eps: float) -> Callable[[float, float], tuple[float, float]]:
    """(e, e') -> (s, ds/de)."""
    c1, c2, a = g.c1, g.c2, g.a
    am1 = a - 1.0
    c1a = c1 * a
    c2a = c2 * a
    if kind == "mtsm":
        def mtsm(e: float, de: float) -> tuple[float, float]:
            ae = abs(e)
            s = de + c1 * (_copysign(ae**a, e) if e else 0.0) + c1 * e * e * e + c2 * e
            return s, c1a * max(ae, eps) ** am1 + 3.0 * c1 * e * e + c2
        return mtsm
    if kind == "tsm":
        def tsm(e: float, de: float) -> tuple[float, float]:
            ae = abs(e)
            return de + c2 * (_copysign(ae**a, e) if e else 0.0), c2a * max(ae, eps) ** am1
        return tsm
    if kind == "linear":
        return lambda e, de: (de + c2 * e, c2)
    raise ValueError(f"unknown surface {kind!r}")


def _fractional(alpha: float, delta: float) -> Callable[[float], float]:
    """|s|^alpha with the boundary layer `delta` (`sliding.fractional`), for a = |s|."""
    if delta == 0.0:
        return lambda a: a**alpha
    am1 = alpha - 1.0
    return lambda a: a * (a if a > delta else delta) ** am1


def _reaching(kind: str, g: JointGains, sw: Callable[[float], float], delta: float = 0.0
              ) -> Callable[[float], float]:
    k1, k2, a1, a2 = g.k1, g.k2, g.alpha1, g.alpha2
    if kind == "dprl":
        if delta == 0.0:
            return lambda s: (k1 * abs(s) ** a1 + k2 * abs(s) ** a2) * sw(s)
        frac = _fractional(a2, delta)
        return lambda s: (k1 * abs(s) ** a1 + k2 * frac(abs(s))) * sw(s)
    if kind == "prl":
        frac = _fractional(a2, delta)
        return lambda s: k1 * frac(abs(s)) * sw(s)
    if kind == "constant":
        return lambda s: k1 * sw(s)
    if kind == "exponential":
        return lambda s: k1 * sw(s) + k2 * s
    raise ValueError(f"unknown reaching law {kind!r}")


class FastLaw2:
    """eq (27) for the 2-DOF arm in floats. `compute` returns (tau1, tau2, s1, s2)."""

    __slots__ = ("model", "_s1", "_s2", "_r1", "_r2")

    def __init__(self, model: ArmModel, spec: LawSpec) -> None:
        if len(spec.joints) != 2:
            raise ValueError("FastLaw2 is for two joints")
        sw = _switch(spec.switching, spec.phi)
        self.model = model
        self._s1 = _surface(spec.surface, spec.joints[0], spec.eps)
        self._s2 = _surface(spec.surface, spec.joints[1], spec.eps)
        self._r1 = _reaching(spec.reaching, spec.joints[0], sw, spec.delta)
        self._r2 = _reaching(spec.reaching, spec.joints[1], sw, spec.delta)

    def compute(self, q1: float, q2: float, dq1: float, dq2: float,
                qd1: float, qd2: float, dqd1: float, dqd2: float, ddqd1: float, ddqd2: float,
                p1: float, p2: float) -> tuple[float, float, float, float]:
        return self.compute_with(self.model.terms2(q1, q2, dq1, dq2), q1, q2, dq1, dq2,
                                 qd1, qd2, dqd1, dqd2, ddqd1, ddqd2, p1, p2)

    def compute_with(self, terms: tuple[float, float, float, float, float, float],
                     q1: float, q2: float, dq1: float, dq2: float,
                     qd1: float, qd2: float, dqd1: float, dqd2: float, ddqd1: float,
                     ddqd2: float, p1: float, p2: float) -> tuple[float, float, float, float]:
        """`compute` with the model terms of this state already evaluated (shared with the
        observer in one cycle)."""
        e1 = qd1 - q1
        e2 = qd2 - q2
        de1 = dqd1 - dq1
        de2 = dqd2 - dq2
        s1, k1 = self._s1(e1, de1)
        s2, k2 = self._s2(e2, de2)
        v1 = ddqd1 + k1 * de1 + self._r1(s1)
        v2 = ddqd2 + k2 * de2 + self._r2(s2)
        m11, m12, m22, h1, h2, _ = terms
        return m11 * v1 + m12 * v2 + h1 - p1, m12 * v1 + m22 * v2 + h2 - p2, s1, s2


class FastObserver2:
    """The momentum observer of `observer.MomentumObserver` in floats."""

    __slots__ = ("model", "period", "k1", "k2", "g1", "g2", "r1", "r2", "_pm1", "_pm2", "_n1",
                 "_n2", "_t1", "_t2", "_have_prev")

    def __init__(self, model: ArmModel, gain: float | tuple[float, float], period: float
                 ) -> None:
        k1, k2 = (gain, gain) if isinstance(gain, (int, float)) else gain
        self.model = model
        self.period = period
        self.k1, self.k2 = float(k1), float(k2)
        self.g1 = 1.0 - math.exp(-k1 * period)
        self.g2 = 1.0 - math.exp(-k2 * period)
        self.reset()

    def reset(self) -> None:
        self.r1 = self.r2 = 0.0
        self._pm1 = self._pm2 = self._n1 = self._n2 = self._t1 = self._t2 = 0.0
        self._have_prev = False

    def estimate(self, q1: float, q2: float, dq1: float, dq2: float) -> tuple[float, float]:
        return self.estimate_with(self.model.terms2(q1, q2, dq1, dq2), dq1, dq2)

    def estimate_with(self, terms: tuple[float, float, float, float, float, float],
                      dq1: float, dq2: float, dt: float | None = None) -> tuple[float, float]:
        """`estimate` with the model terms of this state already evaluated; `dt`: the time
        since the last estimate when it is not one period (a skipped cycle), for which the
        exact discretisation is g = 1 - exp(-K dt) and the momentum's difference over dt."""
        m11, m12, m22, h1, h2, es = terms
        pm1 = m11 * dq1 + m12 * dq2
        pm2 = m12 * dq1 + m22 * dq2
        d = -es * dq2  # Mdot = [[2d, d], [d, 0]]
        n1 = h1 - (2.0 * d * dq1 + d * dq2)
        n2 = h2 - d * dq1
        if self._have_prev:
            T, g1, g2 = self.period, self.g1, self.g2
            if dt is not None and abs(dt - T) > 1e-9 * T:
                T, g1, g2 = dt, 1.0 - math.exp(-self.k1 * dt), 1.0 - math.exp(-self.k2 * dt)
            self.r1 += g1 * ((pm1 - self._pm1) / T - self._t1 + 0.5 * (self._n1 + n1)
                             - self.r1)
            self.r2 += g2 * ((pm2 - self._pm2) / T - self._t2 + 0.5 * (self._n2 + n2)
                             - self.r2)
        self._pm1, self._pm2, self._n1, self._n2 = pm1, pm2, n1, n2
        return self.r1, self.r2

    def advance(self, tau1: float, tau2: float) -> None:
        """Record the torque applied from now until the next `estimate`."""
        self._t1, self._t2 = tau1, tau2
        self._have_prev = True
