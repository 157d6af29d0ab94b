"""Sliding surfaces, reaching laws and switching functions, per joint (numpy, general path).

Surfaces give s(e, e') and the slope ds/de used by the law's feed-forward term:
  MTSM (eq 15): s = e' + c1 (|e|^a sgn e + e^3) + c2 e
  TSM:          s = e' + c |e|^a sgn e              (c = c2 of the joint)
  linear:       s = e' + c e                        (c = c2 of the joint)
Reaching laws give R(s) with s' = -R(s):
  DPRL (eq 7):  R = k1 |s|^alpha1 sw(s) + k2 |s|^alpha2 sw(s)
  PRL:          R = k1 |s|^alpha2 sw(s)             (the paper's comparison: k = k_i1, alpha = 0.5)
  constant:     R = k1 sw(s)
  exponential:  R = k1 sw(s) + k2 s
sw is the switching function: sgn, tanh(s/phi) or sat(s/phi).
Boundary layer `delta` on the fractional term (alpha2 < 1, DPRL and PRL): |s|^alpha2 becomes
|s| max(|s|, delta)^(alpha2 - 1), linear inside |s| < delta, so its slope is bounded by
delta^(alpha2 - 1) instead of unbounded at s = 0 (delta = 0: the paper's law). What it gives
up: |s| <= delta is still reached in finite time (eqs 9-13 with |s| = delta), inside it s
decays exponentially at a rate >= k2 delta^(alpha2 - 1), not in finite time.
|e|^(a-1) is singular at e = 0: the slope uses max(|e|, eps) there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

SurfaceKind = Literal["mtsm", "tsm", "linear"]
ReachingKind = Literal["dprl", "prl", "constant", "exponential"]
SwitchingKind = Literal["sgn", "tanh", "sat"]
SURFACES: tuple[str, ...] = ("mtsm", "tsm", "linear")
REACHING_LAWS: tuple[str, ...] = ("dprl", "prl", "constant", "exponential")
SWITCHING: tuple[str, ...] = ("sgn", "tanh", "sat")


def fractional(a: np.ndarray, alpha: np.ndarray | float, delta: float) -> np.ndarray:
    """|s|^alpha with the boundary layer `delta` (a = |s|; module doc)."""
    return a**alpha if delta == 0.0 else a * np.maximum(a, delta) ** (alpha - 1.0)


def switching(kind: str, s: np.ndarray, phi: float) -> np.ndarray:
    """sgn(s), tanh(s/phi) or sat(s/phi) elementwise."""
    if kind == "sgn":
        return np.sign(s)
    if kind == "tanh":
        return np.tanh(s / phi)
    if kind == "sat":
        return np.clip(s / phi, -1.0, 1.0)
    raise ValueError(f"unknown switching function {kind!r}")


@dataclass(frozen=True)
class Surface:
    """A sliding surface with per-joint gains (arrays of the joint count)."""

    kind: str
    c1: np.ndarray
    c2: np.ndarray
    a: np.ndarray
    eps: float

    def s(self, e: np.ndarray, de: np.ndarray) -> np.ndarray:
        ae = np.abs(e)
        if self.kind == "mtsm":
            return de + self.c1 * (ae**self.a * np.sign(e) + e**3) + self.c2 * e
        if self.kind == "tsm":
            return de + self.c2 * ae**self.a * np.sign(e)
        if self.kind == "linear":
            return de + self.c2 * e
        raise ValueError(f"unknown surface {self.kind!r}")

    def slope(self, e: np.ndarray) -> np.ndarray:
        """ds/de (without the e' term), guarded at e = 0."""
        ae = np.maximum(np.abs(e), self.eps)
        if self.kind == "mtsm":
            return self.c1 * self.a * ae ** (self.a - 1.0) + 3.0 * self.c1 * e**2 + self.c2
        if self.kind == "tsm":
            return self.c2 * self.a * ae ** (self.a - 1.0)
        if self.kind == "linear":
            return np.array(self.c2, dtype=float)
        raise ValueError(f"unknown surface {self.kind!r}")


@dataclass(frozen=True)
class Reaching:
    """A reaching law R(s) (s' = -R(s) in closed loop) with per-joint gains."""

    kind: str
    k1: np.ndarray
    alpha1: np.ndarray
    k2: np.ndarray
    alpha2: np.ndarray
    switching: str
    phi: float
    delta: float = 0.0

    def R(self, s: np.ndarray) -> np.ndarray:
        sw = switching(self.switching, s, self.phi)
        a = np.abs(s)
        if self.kind == "dprl":
            return (self.k1 * a**self.alpha1 + self.k2 * fractional(a, self.alpha2, self.delta)
                    ) * sw
        if self.kind == "prl":
            return self.k1 * fractional(a, self.alpha2, self.delta) * sw
        if self.kind == "constant":
            return self.k1 * sw
        if self.kind == "exponential":
            return self.k1 * sw + self.k2 * s
        raise ValueError(f"unknown reaching law {self.kind!r}")
