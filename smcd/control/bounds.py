"""Finite-time bounds of the DPRL reaching phase and the MTSM sliding phase.

Reaching, s' = -k1 |s|^alpha1 sgn s - k2 |s|^alpha2 sgn s (alpha1 > 1 > alpha2 > 0):
  eq (9)   exact:  T_r = integral_0^|s0| ds / (k1 s^alpha1 + k2 s^alpha2)
  eq (11)  from |s0| <= 1:  T_r <= |s0|^(1-alpha2) / (k2 (1 - alpha2))
  eqs (10)-(12) |s0| > 1: T_r <= (1 - |s0|^(1-alpha1)) / (k1 (alpha1 - 1)) + 1 / (k2 (1 - alpha2))
  eq (13)  any s0 (fixed time): T_r <= 1 / (k1 (alpha1 - 1)) + 1 / (k2 (1 - alpha2))
PRL for comparison: T_r = |s0|^(1-alpha) / (k (1 - alpha)) exactly.
Sliding on the MTSM surface, e' = -(c1 (|e|^a sgn e + e^3) + c2 e):
  exact:  T_s = integral_0^|e_r| de / (c1 (e^a + e^3) + c2 e)  (the paper splits it at
          |e| = 1: eq (19) above, eq (22) below, eq (23) their sum)
  eq (22) from |e_r|: T_s <= ln(1 + (c2 / c1) |e_r|^(1-a)) / (c2 (1 - a))  (dropping e^3)
  eq (24)  total: T <= T_r + T_s(E), E = max(|e0|, f^-1(|s0|)), f(e) = c1 (e^a + e^3) + c2 e,
           since |e| cannot grow past E while |s| decreases from |s0|.
Function names keep the equation labels they were published with (docs/control.md).
The exact integrals are evaluated with Gauss-Legendre after the substitution that removes
the endpoint singularity; tests check them against scipy's adaptive quadrature.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

_X, _W = np.polynomial.legendre.leggauss(64)


def _integrate(f, lo: float, hi: float, pieces: int = 16) -> float:
    """Composite Gauss-Legendre of a smooth f on [lo, hi]."""
    if hi <= lo:
        return 0.0
    edges = np.linspace(lo, hi, pieces + 1)
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        x = 0.5 * (b - a) * _X + 0.5 * (b + a)
        total += 0.5 * (b - a) * float(np.dot(_W, f(x)))
    return float(total)


def dprl_reaching_time(s0: float, k1: float, alpha1: float, k2: float, alpha2: float) -> float:
    """eq (9): the exact reaching time, by quadrature in u = s^(1 - alpha2)."""
    s0 = abs(s0)
    if s0 == 0.0:
        return 0.0
    beta = 1.0 - alpha2
    # s = u^(1/beta), ds = u^(1/beta - 1) / beta du; integrand becomes smooth in u
    def f(u: np.ndarray) -> np.ndarray:
        s = u ** (1.0 / beta)
        return (u ** (1.0 / beta - 1.0) / beta) / (k1 * s**alpha1 + k2 * s**alpha2)
    # split where the k1 term starts to dominate, so each piece is well resolved
    u_end = s0**beta
    return _integrate(f, 0.0, min(u_end, 1.0)) + _integrate(f, min(u_end, 1.0), u_end)


def dprl_reaching_bound(s0: float, k1: float, alpha1: float, k2: float, alpha2: float) -> float:
    """eqs (10)-(12): the closed-form bound for a given |s0|."""
    s0 = abs(s0)
    if s0 <= 1.0:
        return s0 ** (1.0 - alpha2) / (k2 * (1.0 - alpha2))
    return (1.0 - s0 ** (1.0 - alpha1)) / (k1 * (alpha1 - 1.0)) + 1.0 / (k2 * (1.0 - alpha2))


def dprl_fixed_time_bound(k1: float, alpha1: float, k2: float, alpha2: float) -> float:
    """eq (13): a bound on the reaching time from any initial s."""
    return 1.0 / (k1 * (alpha1 - 1.0)) + 1.0 / (k2 * (1.0 - alpha2))


def prl_reaching_time(s0: float, k: float, alpha: float) -> float:
    return abs(s0) ** (1.0 - alpha) / (k * (1.0 - alpha))


def _f(e: float, c1: float, c2: float, a: float) -> float:
    return c1 * (e**a + e**3) + c2 * e


def mtsm_sliding_time(e_r: float, c1: float, c2: float, a: float, e_end: float = 0.0) -> float:
    """eq (19): exact time for |e| to go from |e_r| to e_end on the surface s = 0."""
    e_r = abs(e_r)
    if e_r <= e_end:
        return 0.0
    beta = 1.0 - a
    # e = u^(1/beta): integrand u^(1/beta - 1)/beta / f(e) is smooth at u = 0
    def g(u: np.ndarray) -> np.ndarray:
        e = u ** (1.0 / beta)
        return (u ** (1.0 / beta - 1.0) / beta) / (c1 * (e**a + e**3) + c2 * e)
    lo, hi = e_end**beta, e_r**beta
    return _integrate(g, lo, hi, pieces=32)


def mtsm_sliding_bound(e_r: float, c1: float, c2: float, a: float) -> float:
    """eqs (22)-(23): closed-form bound on the sliding time to e = 0."""
    e_r = abs(e_r)
    if c1 == 0.0:
        return math.inf if e_r > 0 else 0.0
    if c2 == 0.0:
        return e_r ** (1.0 - a) / (c1 * (1.0 - a))
    return math.log1p(c2 / c1 * e_r ** (1.0 - a)) / (c2 * (1.0 - a))


def error_envelope(e0: float, s0: float, c1: float, c2: float, a: float) -> float:
    """E = max(|e0|, f^-1(|s0|)): |e| stays below E during the reaching phase."""
    target = abs(s0)
    lo, hi = 0.0, max(1.0, target / max(c2, 1e-12) + 1.0)
    while _f(hi, c1, c2, a) < target:
        hi *= 2.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if _f(mid, c1, c2, a) < target:
            lo = mid
        else:
            hi = mid
    return max(abs(e0), hi)


@dataclass(frozen=True)
class JointBounds:
    name: str
    s0: float
    e0: float
    reaching_time_eq9: float
    reaching_bound_eq10_12: float
    reaching_fixed_time_eq13: float
    prl_reaching_time: float
    error_envelope: float
    sliding_time_eq19: float
    sliding_bound_eq22_23: float
    total_bound_eq24: float

    def as_dict(self) -> dict[str, float | str]:
        return asdict(self)


def joint_bounds(name: str, e0: float, de0: float, c1: float, c2: float, a: float, k1: float,
                 alpha1: float, k2: float, alpha2: float) -> JointBounds:
    """All bounds for one joint from its initial error and error rate."""
    s0 = de0 + c1 * (math.copysign(abs(e0) ** a, e0) + e0**3) + c2 * e0
    E = error_envelope(e0, s0, c1, c2, a)
    tr = dprl_reaching_bound(s0, k1, alpha1, k2, alpha2)
    ts = mtsm_sliding_bound(E, c1, c2, a)
    return JointBounds(
        name=name, s0=s0, e0=e0,
        reaching_time_eq9=float(dprl_reaching_time(s0, k1, alpha1, k2, alpha2)),
        reaching_bound_eq10_12=tr,
        reaching_fixed_time_eq13=dprl_fixed_time_bound(k1, alpha1, k2, alpha2),
        prl_reaching_time=prl_reaching_time(s0, k1, alpha2),
        error_envelope=E,
        sliding_time_eq19=float(mtsm_sliding_time(E, c1, c2, a)),
        sliding_bound_eq22_23=ts,
        total_bound_eq24=tr + ts,
    )
