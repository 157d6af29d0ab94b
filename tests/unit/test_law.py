"""The law of eq (27), its fast 2-DOF twin, and the switching/reaching/surface pieces."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smcd.control.fast import FastLaw2, FastObserver2
from smcd.control.law import JointGains, LawSpec, SlidingModeLaw
from smcd.control.model import ArmModel, ArmParams
from smcd.control.observer import MomentumObserver
from smcd.control.sliding import REACHING_LAWS, SURFACES, SWITCHING

MODEL = ArmModel.from_params(ArmParams())
SPEC = LawSpec()


def sgn(x):
    return (x > 0) - (x < 0)


def test_eq27_term_by_term_on_a_hand_derived_case():
    """Every term written out from the paper's formulas, independently of the library."""
    q, dq = (0.2, -0.4), (0.3, 0.1)
    qd, dqd, ddqd = (0.7, -0.1), (-0.2, 0.5), (0.4, -0.3)
    p_hat = (1.5, -0.5)
    # me = 3 kg (link 2 of 1 kg with the 2 kg load)
    a_, b_, e_, e1, e2 = 1 / 12 + 0.25 + 0.4 + 6, 3.4, 3.0, 0.5 - 1 / 12 - 1, 9.8
    c1, c2, a = (0.05, 0.06), (3.0, 3.0), 0.6
    k1, al1, k2, al2 = 1.0, 1.2, 1.5, 0.5
    v = []
    for i in range(2):
        e, de = qd[i] - q[i], dqd[i] - dq[i]
        s = de + c1[i] * (abs(e) ** a * sgn(e) + e**3) + c2[i] * e
        feed = (c1[i] * a * abs(e) ** (a - 1) + 3 * c1[i] * e**2 + c2[i]) * de
        R = k1 * abs(s) ** al1 * sgn(s) + k2 * abs(s) ** al2 * sgn(s)
        v.append(ddqd[i] + feed + R)
    c = math.cos(q[1])
    sn = math.sin(q[1])
    M = [[a_ + 2 * e_ * c, b_ + e_ * c], [b_ + e_ * c, b_]]
    C = [[-2 * e_ * dq[1] * sn, -e_ * dq[1] * sn], [e_ * dq[0] * sn, 0.0]]
    G = [e_ * e2 * math.cos(q[0] + q[1]) + (a_ - b_ + e1) * e2 * math.cos(q[0]),
         e_ * e2 * math.cos(q[0] + q[1])]
    expected = [M[i][0] * v[0] + M[i][1] * v[1] + C[i][0] * dq[0] + C[i][1] * dq[1] + G[i]
                - p_hat[i] for i in range(2)]
    law = SlidingModeLaw(MODEL, SPEC)
    out = law.compute(*(np.array(x) for x in (q, dq, qd, dqd, ddqd, p_hat)))
    assert np.allclose(out.tau, expected, rtol=1e-12)
    fast = FastLaw2(MODEL, SPEC).compute(*q, *dq, *qd, *dqd, *ddqd, *p_hat)
    assert np.allclose(fast[:2], expected, rtol=1e-12)


def test_singularity_guard_keeps_torque_finite_at_zero_error():
    law = FastLaw2(MODEL, SPEC)
    tau = law.compute(0.1, 0.2, 0.0, 0.0, 0.1, 0.2, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0)
    assert all(math.isfinite(x) for x in tau)
    # with e exactly 0 the slope uses eps: c1 a eps^(a-1) + c2
    spec = SPEC
    slope = spec.surface_obj().slope(np.zeros(2))
    assert np.allclose(slope, 0.05 * 0.6 * 1e-4 ** -0.4 * np.array([1, 1.2]) + 3.0)


finite = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(SURFACES), st.sampled_from(REACHING_LAWS), st.sampled_from(SWITCHING),
       st.lists(finite, min_size=12, max_size=12))
def test_fast_path_equals_general_implementation(surface, reaching, switching, x):
    spec = LawSpec(surface=surface, reaching=reaching, switching=switching, phi=0.1,
                   joints=(JointGains("j1", 0.1, 2.0, 0.7, 1.3, 1.4, 0.8, 0.3),
                           JointGains("j2", 0.2, 1.0, 0.5, 0.9, 1.1, 2.0, 0.6)))
    general = SlidingModeLaw(MODEL, spec).compute(*(np.array(x[i:i + 2])
                                                    for i in range(0, 12, 2)))
    fast = FastLaw2(MODEL, spec).compute(*(x[i + j] for i in range(0, 12, 2) for j in (0, 1)))
    assert np.allclose(fast[:2], general.tau, rtol=1e-9, atol=1e-9)
    assert np.allclose(fast[2:], general.s, rtol=1e-9, atol=1e-12)


def test_fast_observer_equals_general_observer():
    rng = np.random.default_rng(1)
    g = MomentumObserver(MODEL, 200.0, 1e-3)
    f = FastObserver2(MODEL, 200.0, 1e-3)
    for _ in range(50):
        q, dq, tau = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2) * 10
        assert np.allclose(g.estimate(q, dq), f.estimate(*q, *dq), rtol=1e-9, atol=1e-9)
        g.advance(tau)
        f.advance(*tau)


@pytest.mark.parametrize("kind", SWITCHING)
def test_switching_functions_are_odd_and_bounded(kind):
    from smcd.control.sliding import switching

    s = np.linspace(-2, 2, 401)
    y = switching(kind, s, 0.1)
    assert np.allclose(y, -switching(kind, -s, 0.1))
    assert np.all(np.abs(y) <= 1.0)
    assert y[-1] > 0.99


def test_ct_pd_preset_is_computed_torque_pd():
    """linear surface + exponential reaching at k1 = 0: tau = M (qd'' + Kd e' + Kp e) + C q'
    + G - p_hat with Kd = c2 + k2, Kp = c2 k2 (docs/control.md, "Baseline")."""
    from smcd.config import load_config
    from smcd.control.fast import FastLaw2

    cfg = load_config(preset="ct-pd")
    spec = cfg.controller.law
    model = ArmModel.from_params(cfg.model)
    law = FastLaw2(model, spec)
    rng = np.random.default_rng(5)
    for _ in range(50):
        q, dq, qd, dqd, ddqd, p = (rng.normal(size=2) for _ in range(6))
        t1, t2, _, _ = law.compute(*q, *dq, *qd, *dqd, *ddqd, *p)
        kd = np.array([j.c2 + j.k2 for j in spec.joints])
        kp = np.array([j.c2 * j.k2 for j in spec.joints])
        want = model.M(q) @ (ddqd + kd * (dqd - dq) + kp * (qd - q)) + model.C(q, dq) @ dq \
            + model.G(q) - p
        assert np.allclose((t1, t2), want, rtol=1e-10, atol=1e-9)
