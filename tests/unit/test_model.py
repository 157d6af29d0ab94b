"""The 2-DOF model: the matrix form against eqs (1)-(4), the scalar twin, physics."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from smcd.control.model import ArmModel, ArmParams
from smcd.control.plant import Friction, Plant2

M0 = ArmModel.from_params(ArmParams())
angle = st.floats(-math.pi, math.pi)
speed = st.floats(-5.0, 5.0)
torque = st.floats(-200.0, 200.0)


def test_lumped_coefficients_from_physical_parameters():
    # a = I1 + m1 lc1^2 + Ie + me lce^2 + me l1^2 with the paper's values and
    # me = link 2 (1 kg) + its load (2 kg) = 3 kg
    assert math.isclose(M0.a, 1 / 12 + 0.25 + 0.4 + 3.0 + 3.0)
    assert math.isclose(M0.b, 0.4 + 3.0)
    assert math.isclose(M0.e, 3.0)
    assert math.isclose(M0.e1, 0.5 - 1 / 12 - 1.0)
    assert math.isclose(M0.e2, 9.8)


@given(angle, angle)
def test_inertia_is_symmetric_positive_definite(q1, q2):
    M = M0.M(np.array([q1, q2]))
    assert M[0, 1] == M[1, 0]
    assert np.all(np.linalg.eigvalsh(M) > 0)


@given(angle, angle, speed, speed, torque, torque)
def test_scalar_forward_dynamics_equals_matrix_form(q1, q2, v1, v2, t1, t2):
    q, dq = np.array([q1, q2]), np.array([v1, v2])
    a = M0.accel(q, dq, np.array([t1, t2]))
    b = M0.accel2(q1, q2, v1, v2, t1, t2)
    assert np.allclose(a, b, rtol=1e-10, atol=1e-9)


@given(angle, angle, speed, speed)
def test_mdot_is_the_time_derivative_of_m_and_passivity_holds(q1, q2, v1, v2):
    q, dq, h = np.array([q1, q2]), np.array([v1, v2]), 1e-6
    numeric = (M0.M(q + h * dq) - M0.M(q - h * dq)) / (2 * h)
    assert np.allclose(M0.Mdot(q, dq), numeric, atol=1e-6)
    # q'^T (Mdot / 2 - C) q' = 0: C q' does no work
    assert abs(dq @ (0.5 * M0.Mdot(q, dq) - M0.C(q, dq)) @ dq) < 1e-9


def test_gravity_only_motion_conserves_energy():
    plant = Plant2(M0, (0.3, -0.4), (0.0, 0.0), substep=1e-4)
    e0 = M0.energy(np.array([0.3, -0.4]), np.zeros(2))
    drift = 0.0
    for _ in range(2000):  # 2 s of free swinging
        plant.advance((0.0, 0.0), 1e-3)
        q = np.array([plant.q1, plant.q2])
        dq = np.array([plant.dq1, plant.dq2])
        drift = max(drift, abs(M0.energy(q, dq) - e0))
    assert drift < 1e-6 * max(1.0, abs(e0))
    assert abs(plant.dq1) + abs(plant.dq2) > 0.1  # it really moved


def test_friction_dissipates_energy():
    plant = Plant2(M0, (0.3, -0.4), (0.0, 0.0), friction=Friction((0.5, 0.5), (0.2, 0.2)))
    energies = []
    for _ in range(20):
        plant.advance((0.0, 0.0), 0.05)
        energies.append(M0.energy(np.array([plant.q1, plant.q2]),
                                  np.array([plant.dq1, plant.dq2])))
    assert all(b <= a + 1e-9 for a, b in zip(energies, energies[1:]))


def test_plant_time_does_not_drift_and_survives_variable_steps():
    plant = Plant2(M0, (0.0, 0.0), (0.0, 0.0), substep=1e-4)
    for _ in range(10_000):
        plant.advance((0.0, 0.0), 1e-3)
    assert plant.t == 10.0  # counted, not summed: exactly 10 s after 10,000 periods
    plant.advance((0.0, 0.0), 3.7e-4)
    plant.advance((0.0, 0.0), 1e-3)
    assert abs(plant.t - 10.00137) < 1e-12
