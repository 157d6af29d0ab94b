"""The paper's 2-DOF rigid arm: M(q) q'' + C(q, q') q' + G(q) = tau + p(t)  (eqs 1-4).

Built from physical parameters so a payload or an inertia error is a change of one number.
`ArmModel` gives the general matrix form (numpy) and a scalar fast path for the plant
integrator and the hot loop; tests check that both agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._meta import spec


@dataclass(frozen=True, slots=True)
class ArmParams:
    """Physical parameters (SI). Link 2 and its load act as one body of mass `me` = `m2` +
    `load` (the paper: "M_e = 3 kg and the load is 2 kg"), whose centre of mass is `lce` from
    joint 2 and whose inertia is `Ie`; the paper keeps lce and Ie when the load changes."""

    m1: float = field(default=1.0, metadata=spec(0.0, doc="mass of link 1 [kg]"))
    l1: float = field(default=1.0, metadata=spec(0.0, doc="length of link 1 [m]"))
    lc1: float = field(default=0.5, metadata=spec(0.0, doc="joint 1 to centre of mass 1 [m]"))
    I1: float = field(default=1.0 / 12.0, metadata=spec(0.0, doc="inertia of link 1 [kg m^2]"))
    m2: float = field(default=1.0, metadata=spec(0.0, doc="mass of link 2 without its load [kg]"))
    load: float = field(default=2.0, metadata=spec(0.0, None, lo_open=False,
                                                   doc="payload carried by link 2 [kg]"))
    lce: float = field(default=1.0, metadata=spec(0.0, doc="joint 2 to centre of mass 2 [m]"))
    Ie: float = field(default=2.0 / 5.0, metadata=spec(0.0, doc="inertia of link 2 [kg m^2]"))
    g: float = field(default=9.8, metadata=spec(0.0, None, lo_open=False, doc="gravity [m/s^2]"))
    gravity: str = field(default="paper", metadata=spec(choices=("paper", "physical"), doc=(
        "G(q) as the paper prints it (e1 = m1 l1 lc1 - I1 - m1 l1^2, not physical) or of two "
        "rigid links (e1 = m1 l1 lc1 - I1 - m1 lc1^2, what a URDF gives)")))

    @property
    def me(self) -> float:
        """Mass of link 2 with its load, M_e of the paper [kg]."""
        return self.m2 + self.load


@dataclass(frozen=True, slots=True)
class ArmModel:
    """Lumped coefficients a, b, e, e1, e2 of eqs (2)-(4), derived once from `ArmParams`.

    G1 = (a - b + e1) e2 cos q1 + e e2 cos(q1 + q2). With the paper's e1, a - b + e1 =
    m1 lc1^2 + me l1^2 + m1 l1 lc1 - m1 l1^2, so link 1's own weight acts with the lever
    lc1 (lc1 + l1) / l1 - l1 instead of lc1 (-0.25 m instead of 0.5 m for the paper's arm);
    `gravity: physical` uses e1 = m1 l1 lc1 - I1 - m1 lc1^2, giving (m1 lc1 + me l1) l1."""

    a: float
    b: float
    e: float
    e1: float
    e2: float
    k_g1: float = field(init=False, repr=False)  # (a - b + e1) e2, precomputed for the hot path
    k_g12: float = field(init=False, repr=False)  # e e2

    def __post_init__(self) -> None:
        object.__setattr__(self, "k_g1", (self.a - self.b + self.e1) * self.e2)
        object.__setattr__(self, "k_g12", self.e * self.e2)

    @classmethod
    def from_params(cls, p: ArmParams) -> ArmModel:
        return cls(
            a=p.I1 + p.m1 * p.lc1**2 + p.Ie + p.me * p.lce**2 + p.me * p.l1**2,
            b=p.Ie + p.me * p.lce**2,
            e=p.me * p.l1 * p.lce,
            e1=p.m1 * p.l1 * p.lc1 - p.I1 - p.m1 * (p.l1 if p.gravity == "paper" else p.lc1)**2,
            e2=p.g / p.l1,
        )

    # -- general matrix form -------------------------------------------------------------
    def M(self, q: np.ndarray) -> np.ndarray:
        c2 = math.cos(q[1])
        m12 = self.b + self.e * c2
        return np.array([[self.a + 2.0 * self.e * c2, m12], [m12, self.b]])

    def C(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        es = self.e * math.sin(q[1])
        return np.array([[-2.0 * es * dq[1], -es * dq[1]], [es * dq[0], 0.0]])

    def G(self, q: np.ndarray) -> np.ndarray:
        g12 = self.e * self.e2 * math.cos(q[0] + q[1])
        return np.array([g12 + (self.a - self.b + self.e1) * self.e2 * math.cos(q[0]), g12])

    def Mdot(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """dM/dt along the motion (only q2 enters M)."""
        d = -self.e * math.sin(q[1]) * dq[1]
        return np.array([[2.0 * d, d], [d, 0.0]])

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """The torque M q'' + C q' + G that moves the arm along (q, q', q'') (eq 1)."""
        return self.M(q) @ ddq + self.C(q, dq) @ dq + self.G(q)

    def accel(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Forward dynamics q'' = M^-1 (tau - C q' - G), with tau including p."""
        return np.linalg.solve(self.M(q), tau - self.C(q, dq) @ dq - self.G(q))

    # -- scalar fast path (2-DOF only) ---------------------------------------------------
    def terms2(
        self, q1: float, q2: float, dq1: float, dq2: float
    ) -> tuple[float, float, float, float, float, float]:
        """(M11, M12, M22, h1, h2, e sin q2) as floats, with h = C q' + G."""
        c2 = math.cos(q2)
        s2 = math.sin(q2)
        e = self.e
        m11 = self.a + 2.0 * e * c2
        m12 = self.b + e * c2
        es = e * s2
        g12 = self.k_g12 * math.cos(q1 + q2)
        h1 = -2.0 * es * dq2 * dq1 - es * dq2 * dq2 + g12 + self.k_g1 * math.cos(q1)
        h2 = es * dq1 * dq1 + g12
        return m11, m12, self.b, h1, h2, es

    def accel2(
        self, q1: float, q2: float, dq1: float, dq2: float, t1: float, t2: float
    ) -> tuple[float, float]:
        """Scalar forward dynamics; equals `accel` (tested)."""
        return self.accel_with(self.terms2(q1, q2, dq1, dq2), t1, t2)

    @staticmethod
    def accel_with(terms: tuple[float, float, float, float, float, float], t1: float,
                   t2: float) -> tuple[float, float]:
        """`accel2` with the terms of this state already evaluated; floats or arrays."""
        m11, m12, m22, h1, h2, _ = terms
        r1 = t1 - h1
        r2 = t2 - h2
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    def energy(self, q: np.ndarray, dq: np.ndarray) -> float:
        """Kinetic + potential energy, with the potential V chosen so that dV/dq = G."""
        kin = 0.5 * float(dq @ self.M(q) @ dq)
        pot = self.e * self.e2 * math.sin(q[0] + q[1]) + self.k_g1 * math.sin(q[0])
        return kin + pot
