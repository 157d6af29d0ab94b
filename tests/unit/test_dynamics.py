"""The dynamics interface and the paper's closed form behind it; the `gravity` option."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from smcd.config import load_config
from smcd.control.dynamics import Dynamics, PaperDynamics, Payload
from smcd.control.model import ArmModel, ArmParams
from smcd.errors import ConfigError

angle = st.floats(-math.pi, math.pi)
speed = st.floats(-5.0, 5.0)
torque = st.floats(-200.0, 200.0)
PAPER = PaperDynamics(ArmModel.from_params(ArmParams()))
PHYSICAL = PaperDynamics(ArmModel.from_params(ArmParams(gravity="physical")))


def test_paper_dynamics_is_a_dynamics():
    assert isinstance(PAPER, Dynamics) and PAPER.n == 2


def test_paper_gravity_keeps_the_papers_e1():
    # e1 = m1 l1 lc1 - I1 - m1 l1^2 as printed; the default stays the paper's
    assert ArmParams().gravity == "paper"
    assert PAPER.model.e1 == 0.5 - 1 / 12 - 1.0
    assert PAPER.model == ArmModel.from_params(ArmParams(gravity="paper"))


@given(angle, angle)
def test_physical_gravity_is_two_rigid_links(q1, q2):
    # G1 = (m1 lc1 + me l1) g cos q1 + me lce g cos(q1 + q2), G2 = me lce g cos(q1 + q2)
    g = PHYSICAL.G(np.array([q1, q2]))
    g12 = 3.0 * 1.0 * 9.8 * math.cos(q1 + q2)
    assert np.allclose(g, [(0.5 + 3.0) * 9.8 * math.cos(q1) + g12, g12], atol=1e-12)
    # the paper's G1 misses m1 (l1^2 - lc1^2) g / l1 cos q1 = 7.35 cos q1 N m
    d = PHYSICAL.G(np.array([q1, q2])) - PAPER.G(np.array([q1, q2]))
    assert np.allclose(d, [7.35 * math.cos(q1), 0.0], atol=1e-12)


@given(angle, angle)
def test_gravity_option_changes_only_g(q1, q2):
    q = np.array([q1, q2])
    assert np.array_equal(PHYSICAL.M(q), PAPER.M(q))


@given(angle, angle, speed, speed, st.floats(-20.0, 20.0), st.floats(-20.0, 20.0))
def test_momentum_bias_is_c_dq_plus_g_minus_mdot_dq(q1, q2, v1, v2, a1, a2):
    # d(M q')/dt = M q'' + Mdot q' = tau - momentum_bias, checked by a central difference
    q, dq, ddq = np.array([q1, q2]), np.array([v1, v2]), np.array([a1, a2])
    tau = PAPER.inverse_dynamics(q, dq, ddq)
    eps = 1e-6
    dp = (PAPER.M(q + eps * dq + 0.5 * eps**2 * ddq) @ (dq + eps * ddq)
          - PAPER.M(q - eps * dq + 0.5 * eps**2 * ddq) @ (dq - eps * ddq)) / (2 * eps)
    assert np.allclose(dp, tau - PAPER.momentum_bias(q, dq), atol=1e-5)


@given(angle, angle, speed, speed, torque, torque)
def test_forward_inverts_inverse_dynamics(q1, q2, v1, v2, t1, t2):
    q, dq, tau = np.array([q1, q2]), np.array([v1, v2]), np.array([t1, t2])
    ddq = PAPER.forward(q, dq, tau)
    assert np.allclose(PAPER.inverse_dynamics(q, dq, ddq), tau, atol=1e-9)
    assert np.allclose(PAPER.h(q, dq), PAPER.inverse_dynamics(q, dq, np.zeros(2)), atol=1e-12)


def test_gravity_is_a_config_key_of_model_and_plant(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("model:\n  gravity: physical\nplant:\n  params:\n    gravity: physical\n")
    cfg = load_config(path)
    assert cfg.model.gravity == "physical" and cfg.plant.params.gravity == "physical"
    path.write_text("model:\n  gravity: newtonian\n")
    with pytest.raises(ConfigError, match="model.gravity"):
        load_config(path)


def test_payload_validates_its_shape():
    assert np.array_equal(Payload("l", 1.0, inertia=(1, 2, 3, 4, 5, 6)).inertia_matrix(),
                          [[1, 4, 5], [4, 2, 6], [5, 6, 3]])
    with pytest.raises(ValueError):
        Payload("l", -1.0)
    with pytest.raises(ValueError):
        Payload("l", 1.0, com=(0.0, 0.0))
