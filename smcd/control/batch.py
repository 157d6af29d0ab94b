"""Many arms per numpy step: the closed loop of `sim.simulate` vectorised over a batch,
for gain tuning. Same plant (RK4, zero-order hold, friction), same law (eq 27), same
observer and saturation as the single-arm path; a test checks they agree to round-off.

Arrays are (B,) per arm or (B, 2) per arm and joint. The reference trajectory is shared by
the batch; everything else (gains, nominal and true models, disturbances, initial states)
may differ per arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .estimator import kalman_step
from .model import ArmModel
from .sensor import differenced, encoder, frame_round
from .sliding import Reaching, Surface


@dataclass(frozen=True)
class BatchModel:
    """Lumped coefficients per arm, (B,) each."""

    a: np.ndarray
    b: np.ndarray
    e: np.ndarray
    e1: np.ndarray
    e2: np.ndarray

    @classmethod
    def of(cls, models: list[ArmModel]) -> BatchModel:
        return cls(*(np.array([getattr(m, k) for m in models]) for k in ("a", "b", "e", "e1",
                                                                         "e2")))

    def terms(self, q1, q2, v1, v2):
        """(m11, m12, m22, h1, h2, e sin q2) as in `ArmModel.terms2`, vectorised."""
        c2, s2 = np.cos(q2), np.sin(q2)
        e = self.e
        m11 = self.a + 2.0 * e * c2
        m12 = self.b + e * c2
        es = e * s2
        g12 = e * self.e2 * np.cos(q1 + q2)
        h1 = (-2.0 * es * v2 * v1 - es * v2 * v2 + g12
              + (self.a - self.b + self.e1) * self.e2 * np.cos(q1))
        h2 = es * v1 * v1 + g12
        return m11, m12, self.b, h1, h2, es

    def accel(self, q1, q2, v1, v2, t1, t2):
        return ArmModel.accel_with(self.terms(q1, q2, v1, v2), t1, t2)


@dataclass(frozen=True)
class BatchDisturbance:
    """p(t) per arm: sum of sines (B, 2, K) plus a step (B,) at `at` of size (B, 2)."""

    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray
    step_at: np.ndarray
    step_value: np.ndarray

    def __call__(self, t: float) -> np.ndarray:
        p = np.sum(self.amplitude * np.sin(self.omega * t + self.phase), axis=2)
        return p + self.step_value * (t >= self.step_at)[:, None]


@dataclass(frozen=True)
class BatchGains:
    """Per arm and joint (B, 2): c1, c2, a, k1, alpha1, k2, alpha2; per arm (B, 1): phi, K."""

    c1: np.ndarray
    c2: np.ndarray
    a: np.ndarray
    k1: np.ndarray
    alpha1: np.ndarray
    k2: np.ndarray
    alpha2: np.ndarray
    phi: np.ndarray
    observer_gain: np.ndarray
    # the `kalman` estimator's (l1, l2) per arm (B, 1) (`estimator.kalman_gains`); None: the
    # law sees the measurement as it is (`drive`)
    filter_l1: np.ndarray | None = None
    filter_l2: np.ndarray | None = None


@dataclass(frozen=True)
class BatchSensor:
    """What the controller sees of the arms and what the drives apply (`sim._Wire` for a
    batch, from the same `sensor` definitions): the encoder of `resolution` [rad], the
    drive's velocity (`ideal` or `estimated` with the low-pass `tau_f` [s]), the frame's
    rounding ((1 / LSB, LSB) of position, velocity, torque; None: none) and the velocity's
    range, and the drives' torque limits (2,)."""

    resolution: float
    velocity: str
    tau_f: float
    rounding: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] | None
    velocity_range: tuple[float, float]
    drive_limit: np.ndarray

    def measure(self, q: np.ndarray, v: np.ndarray, last: tuple[np.ndarray, np.ndarray] | None,
                dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(reported q, reported q', encoder q, drive's q') at one sample; `last` is the
        previous sample's (encoder q, drive's q'), None at the first."""
        qm = encoder(q, self.resolution, np.floor)
        vm = v if self.velocity == "ideal" or last is None else differenced(
            last[1], qm, last[0], dt, self.tau_f)
        if self.rounding is None:
            return qm, vm, qm, vm
        (pi, ps), (vi, vs), _ = self.rounding
        lo, hi = self.velocity_range
        return (frame_round(qm, pi, ps, np.round),
                frame_round(np.clip(vm, lo, hi), vi, vs, np.round), qm, vm)

    def applied(self, tau: np.ndarray) -> np.ndarray:
        if self.rounding is not None:
            ti, ts = self.rounding[2]
            tau = frame_round(tau, ti, ts, np.round)
        return np.clip(tau, -self.drive_limit, self.drive_limit)


@dataclass
class BatchResult:
    """Series at the control instants: (n, B, 2) arrays."""

    t: np.ndarray
    e: np.ndarray
    de: np.ndarray
    tau: np.ndarray
    tau_raw: np.ndarray


def simulate_batch(nominal: BatchModel, true: BatchModel, gains: BatchGains, reference,
                   disturbance: BatchDisturbance, q0: np.ndarray, dq0: np.ndarray, *,
                   period: float, substep: float, duration: float, surface: str = "mtsm",
                   reaching: str = "dprl", switching: str = "sgn", eps: float = 1e-4,
                   delta: float = 0.0,
                   torque_limit: np.ndarray | None = None, slew_limit: float | None = None,
                   compensation: str = "observer",
                   viscous: np.ndarray | None = None, coulomb: np.ndarray | None = None,
                   v_eps: float = 1e-3, sensor: BatchSensor | None = None) -> BatchResult:
    n = int(round(duration / period))
    B = q0.shape[0]
    surf = Surface(surface, gains.c1, gains.c2, gains.a, eps)
    reach = Reaching(reaching, gains.k1, gains.alpha1, gains.k2, gains.alpha2, switching,
                     gains.phi, delta)
    kalman = gains.filter_l1 is not None
    lim = np.full((B, 2), np.inf) if torque_limit is None else np.broadcast_to(
        torque_limit, (B, 2))
    g_obs = (1.0 - np.exp(-gains.observer_gain * period)).reshape(B, 1)
    fv = np.zeros((B, 2)) if viscous is None else np.broadcast_to(viscous, (B, 2))
    fc = np.zeros((B, 2)) if coulomb is None else np.broadcast_to(coulomb, (B, 2))
    friction = bool(np.any(fv) or np.any(fc))
    q = q0.astype(float).copy()
    v = dq0.astype(float).copy()
    r = np.zeros((B, 2))
    prev = None
    tau_prev = np.zeros((B, 2))
    out_e, out_de = np.empty((n, B, 2)), np.empty((n, B, 2))
    out_tau, out_raw = np.empty((n, B, 2)), np.empty((n, B, 2))
    steps = max(1, round(period / substep))
    h = period / steps
    hh = 0.5 * h
    max_step = None if slew_limit is None else slew_limit * period

    def acc(qq, vv, tau):
        t1, t2 = tau[:, 0], tau[:, 1]
        if friction:
            t1 = t1 - fv[:, 0] * vv[:, 0] - fc[:, 0] * np.tanh(vv[:, 0] / v_eps)
            t2 = t2 - fv[:, 1] * vv[:, 1] - fc[:, 1] * np.tanh(vv[:, 1] / v_eps)
        a1, a2 = true.accel(qq[:, 0], qq[:, 1], vv[:, 0], vv[:, 1], t1, t2)
        return np.stack((a1, a2), axis=1)

    qm, vm = q, v  # the state the law uses: measured, or the estimator's
    acc_model = np.zeros((B, 2))
    last = None  # the sensor's previous (encoder q, drive's q')
    t = 0.0
    for k in range(n):
        t = k * period
        qd, dqd, ddqd = (np.asarray(x) for x in reference.sample(t))
        if sensor is None:
            yq, yv = q, v
        else:
            yq, yv, *last = sensor.measure(q, v, None if k == 0 else last, period)
        if kalman and k > 0:  # over the time since the last update, as Controller2
            qm, vm = kalman_step(qm, vm, acc_model, yq, t - (k - 1) * period,
                                 gains.filter_l1, gains.filter_l2)
        else:
            qm, vm = yq, yv
        m11, m12, m22, h1, h2, es = terms = nominal.terms(qm[:, 0], qm[:, 1], vm[:, 0],
                                                          vm[:, 1])
        if compensation == "observer":
            pm = np.stack((m11 * vm[:, 0] + m12 * vm[:, 1], m12 * vm[:, 0] + m22 * vm[:, 1]), 1)
            d = -es * vm[:, 1]
            nn = np.stack((h1 - (2.0 * d * vm[:, 0] + d * vm[:, 1]), h2 - d * vm[:, 0]), 1)
            if prev is not None:
                pm0, n0 = prev
                r = r + g_obs * ((pm - pm0) / period - tau_prev + 0.5 * (n0 + nn) - r)
            prev = (pm, nn)
            p_hat = r
        elif compensation == "known":
            p_hat = disturbance(t)
        else:
            p_hat = np.zeros((B, 2))
        e = qd - qm
        de = dqd - vm
        s = surf.s(e, de)
        w = ddqd + surf.slope(e) * de + reach.R(s)
        raw = np.stack((m11 * w[:, 0] + m12 * w[:, 1] + h1, m12 * w[:, 0] + m22 * w[:, 1] + h2),
                       1) - p_hat
        tau = np.clip(raw, -lim, lim)
        if max_step is not None and k > 0:
            tau = tau_prev + np.clip(tau - tau_prev, -max_step, max_step)
        out_e[k], out_de[k], out_tau[k], out_raw[k] = qd - q, dqd - v, tau, raw
        tau_prev = tau
        if kalman:
            acc_model = np.stack(ArmModel.accel_with(terms, tau[:, 0] + p_hat[:, 0],
                                                     tau[:, 1] + p_hat[:, 1]), 1)
        held = tau if sensor is None else sensor.applied(tau)
        # plant: RK4 with tau held, p(t) at the stage times
        k0 = k * steps  # stage times as in Plant2: (sub-step count + i) * h
        p0 = disturbance(k0 * h)
        for i in range(steps):
            pm_ = disturbance((k0 + i + 0.5) * h)
            p1 = disturbance((k0 + i + 1) * h)
            a1 = acc(q, v, held + p0)
            k2q = v + hh * a1
            a2 = acc(q + hh * v, k2q, held + pm_)
            k3q = v + hh * a2
            a3 = acc(q + hh * k2q, k3q, held + pm_)
            k4q = v + h * a3
            a4 = acc(q + h * k3q, k4q, held + p1)
            q = q + h / 6.0 * (v + 2.0 * k2q + 2.0 * k3q + k4q)
            v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            p0 = p1
    return BatchResult(np.arange(n) * period, out_e, out_de, out_tau, out_raw)
