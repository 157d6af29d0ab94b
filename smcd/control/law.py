"""The DPRL-MTSM law, eq (27), general (numpy) form.

  tau = M(q) (qd'' + (ds/de) e' + R(s)) + C(q, q') q' + G(q) - p_hat

With the exact model and p_hat = p this gives s' = -R(s) (eq 7). `p_hat` is the true p
(`known`, as the paper does), a disturbance-observer estimate (`observer`) or zero (`none`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ._meta import spec as _range
from .model import ArmModel
from .sliding import REACHING_LAWS, SURFACES, SWITCHING, Reaching, Surface


@dataclass(frozen=True, slots=True)
class JointGains:
    """One joint's gains (eq 31). Which of them a surface or reaching law uses: see sliding."""

    name: str = "joint"
    c1: float = field(default=0.05, metadata=_range(0.0, None, lo_open=False,
                                                     doc="MTSM nonlinear gain c_i1"))
    c2: float = field(default=3.0, metadata=_range(0.0, doc="linear surface gain c_i2 (TSM c)"))
    a: float = field(default=0.6, metadata=_range(0.0, 1.0, doc="terminal exponent, 0 < a < 1"))
    k1: float = field(default=1.0, metadata=_range(0.0, None, lo_open=False,
                                                   doc="reaching gain k_i1"))
    alpha1: float = field(default=1.2, metadata=_range(1.0, None, doc="alpha_i1 > 1"))
    k2: float = field(default=1.5, metadata=_range(0.0, doc="reaching gain k_i2"))
    alpha2: float = field(default=0.5, metadata=_range(0.0, 1.0, doc="0 < alpha_i2 < 1"))


@dataclass(frozen=True, slots=True)
class LawSpec:
    """Which surface, reaching law and switching function, and the per-joint gains."""

    surface: str = field(default="mtsm", metadata=_range(choices=SURFACES, doc="sliding surface"))
    reaching: str = field(default="dprl", metadata=_range(choices=REACHING_LAWS,
                                                           doc="reaching law"))
    switching: str = field(default="sgn", metadata=_range(choices=SWITCHING,
                                                           doc="switching function"))
    phi: float = field(default=0.05, metadata=_range(0.0, doc="boundary layer of tanh/sat"))
    eps: float = field(default=1e-4, metadata=_range(0.0, doc="|e| floor in |e|^(a-1)"))
    delta: float = field(default=0.01, metadata=_range(
        0.0, None, lo_open=False,
        doc="boundary layer of the fractional reaching term |s|^alpha2: linear inside "
            "|s| < delta (0: the paper's law)"))
    joints: tuple[JointGains, ...] = (
        JointGains("joint1", c1=0.05, c2=3.0),
        JointGains("joint2", c1=0.06, c2=3.0),
    )

    def arrays(self, name: str) -> np.ndarray:
        return np.array([getattr(j, name) for j in self.joints], dtype=float)

    def surface_obj(self) -> Surface:
        return Surface(self.surface, self.arrays("c1"), self.arrays("c2"), self.arrays("a"),
                       self.eps)

    def reaching_obj(self) -> Reaching:
        return Reaching(self.reaching, self.arrays("k1"), self.arrays("alpha1"),
                        self.arrays("k2"), self.arrays("alpha2"), self.switching, self.phi,
                        self.delta)


class LawOutput(NamedTuple):
    tau: np.ndarray
    e: np.ndarray
    de: np.ndarray
    s: np.ndarray


class SlidingModeLaw:
    """eq (27) evaluated with numpy: the reference the fast path is tested against."""

    def __init__(self, model: ArmModel, spec: LawSpec) -> None:
        self.model = model
        self.spec = spec
        self.surface = spec.surface_obj()
        self.reaching = spec.reaching_obj()

    def compute(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                ddqd: np.ndarray, p_hat: np.ndarray) -> LawOutput:
        e = qd - q
        de = dqd - dq
        s = self.surface.s(e, de)
        v = ddqd + self.surface.slope(e) * de + self.reaching.R(s)
        m = self.model
        tau = m.M(q) @ v + m.C(q, dq) @ dq + m.G(q) - p_hat
        return LawOutput(tau, e, de, s)
