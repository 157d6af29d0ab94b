"""What the law and the observer need from an arm with N joints: one small interface.

Every array is shaped (N,) (M is (N, N)). The plant is M(q) q'' + C(q, q') q' + G(q) = tau
(eq 1), and

  h(q, q')              = C(q, q') q' + G(q)            (the law's bias term, eq 27)
  momentum_bias(q, q')  = C(q, q') q' + G(q) - Mdot q'  (the momentum observer's n)
                        = G(q) - C(q, q')^T q'          (for a C with Mdot = C + C^T)

`PaperDynamics` is the closed form of eqs (1)-(4); a URDF arm comes through Pinocchio
(`smcd.dynamics.urdf`, outside `control` because it reads a file). Pure: no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .model import ArmModel


@runtime_checkable
class Dynamics(Protocol):
    """Rigid-body dynamics of an arm with `n` joints (SI, joint space)."""

    @property
    def n(self) -> int: ...

    def M(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia matrix, symmetric positive definite, (N, N)."""
        ...

    def h(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, q') q' + G(q)."""
        ...

    def G(self, q: np.ndarray) -> np.ndarray:
        """Generalised gravity."""
        ...

    def momentum_bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C q' + G - Mdot q' = G - C^T q': d(M q')/dt = tau + p - momentum_bias."""
        ...

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """M q'' + C q' + G: the torque that moves the arm along (q, q', q'')."""
        ...

    def forward(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' = M^-1 (tau - C q' - G)."""
        ...


class PaperDynamics:
    """The paper's closed-form 2-DOF arm (`ArmModel`, eqs 1-4) behind `Dynamics`."""

    n = 2

    def __init__(self, model: ArmModel) -> None:
        self.model = model

    def M(self, q: np.ndarray) -> np.ndarray:
        return self.model.M(q)

    def G(self, q: np.ndarray) -> np.ndarray:
        return self.model.G(q)

    def h(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        m = self.model
        return m.C(q, dq) @ dq + m.G(q)

    def momentum_bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        # the paper's C is not the Christoffel one (Mdot != C + C^T), so use Mdot itself
        m = self.model
        return m.C(q, dq) @ dq + m.G(q) - m.Mdot(q, dq) @ dq

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        return self.model.inverse_dynamics(q, dq, ddq)

    def forward(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return self.model.accel(q, dq, tau)


@dataclass(frozen=True, slots=True)
class Payload:
    """A rigid body fixed to `link`: its mass [kg], centre of mass [m] and inertia about
    that centre [kg m^2] as (ixx, iyy, izz, ixy, ixz, iyz), both in the link's frame."""

    link: str
    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float, float, float, float] = (0.0,) * 6

    def __post_init__(self) -> None:
        if not self.mass >= 0.0:
            raise ValueError(f"payload mass must be >= 0, got {self.mass}")
        if len(self.com) != 3 or len(self.inertia) != 6:
            raise ValueError("payload com has 3 entries and inertia 6 (ixx iyy izz ixy ixz iyz)")

    def inertia_matrix(self) -> np.ndarray:
        ixx, iyy, izz, ixy, ixz, iyz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)
