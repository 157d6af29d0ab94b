"""One control cycle, shared by the offline simulator and the daemon:
measurement -> state estimate -> reference -> disturbance estimate -> law (eq 27) ->
saturation and slew limit -> observer and estimator inputs for the next cycle.

Pure: the caller supplies time and measurements. Internals of the last cycle are kept as
attributes (no per-cycle allocation beyond the returned tuple) for logging and recording.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from .estimator import ESTIMATORS, filter_and_observer, kalman_step
from .fast import FastLaw2, FastObserver2
from .law import LawSpec
from .model import ArmModel
from .trajectory import Sample

COMPENSATIONS: tuple[str, ...] = ("known", "observer", "none")


class Reference(Protocol):
    def sample(self, t: float) -> Sample: ...


def saturate(value: float, limit: float) -> float:
    return limit if value > limit else (-limit if value < -limit else value)


class Controller2:
    """The 2-DOF controller: `step(t, q, dq)` returns the torque to apply (N m)."""

    def __init__(self, model: ArmModel, spec: LawSpec, reference: Reference,
                 compensation: str = "observer", observer_gain: float = 200.0,
                 torque_limit: Sequence[float] = (1e9, 1e9), slew_limit: float | None = None,
                 period: float = 1e-3, estimator: str = "drive",
                 disturbance_std: float = 0.015, position_std: float = 1.7e-6) -> None:
        if compensation not in COMPENSATIONS:
            raise ValueError(f"compensation must be one of {COMPENSATIONS}")
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}")
        self.estimator = estimator
        self.l1 = self.l2 = 0.0
        if estimator == "kalman":  # the observer is the filter's third row (estimator.py)
            self.l1, self.l2, observer_gain = filter_and_observer(disturbance_std,
                                                                   position_std, period)
        self.observer_gain = observer_gain
        self._accel = model.accel_with
        self.law = FastLaw2(model, spec)
        self._terms = model.terms2
        self.observer = FastObserver2(model, observer_gain, period)
        self.reference = reference
        self.compensation = compensation
        self.lim1, self.lim2 = float(torque_limit[0]), float(torque_limit[1])
        self.period = period
        self.max_step = None if slew_limit is None else slew_limit * period
        self.reset()

    def reset(self) -> None:
        """Forget the observer's integral and the last torque (on (re)arming)."""
        self.observer.reset()
        self.tau1 = self.tau2 = 0.0
        self.raw1 = self.raw2 = 0.0
        self.s1 = self.s2 = 0.0
        self.p1 = self.p2 = 0.0
        self.ref: Sample = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        self.q1 = self.q2 = self.v1 = self.v2 = 0.0  # the state the law used (estimate)
        self._a1 = self._a2 = 0.0  # the model's acceleration over the period just started
        self._t = 0.0  # the last cycle's time
        self.saturated = 0
        self._started = False

    def step(self, t: float, q1: float, q2: float, dq1: float, dq2: float,
             p_true: Sequence[float] = (0.0, 0.0)) -> tuple[float, float]:
        """One cycle with the measured position `q` and the drive's velocity `dq`. With the
        `kalman` estimator the drive's velocity is read on the first cycle only."""
        # the time since the last cycle: a skipped cycle (incomplete feedback) is two
        # periods for the filter's prediction and the observer's momentum difference
        T = t - self._t if self._started and t > self._t else self.period
        if self.estimator == "kalman":
            if self._started:
                l1, l2 = self.l1, self.l2
                q1, dq1 = kalman_step(self.q1, self.v1, self._a1, q1, T, l1, l2)
                q2, dq2 = kalman_step(self.q2, self.v2, self._a2, q2, T, l1, l2)
        self._t = t
        self.q1, self.q2, self.v1, self.v2 = q1, q2, dq1, dq2
        self.ref = (qd, dqd, ddqd) = self.reference.sample(t)
        comp = self.compensation
        terms = self._terms(q1, q2, dq1, dq2)
        if comp == "observer":
            p1, p2 = self.observer.estimate_with(terms, dq1, dq2, T)
        elif comp == "known":
            p1, p2 = p_true
        else:
            p1 = p2 = 0.0
        raw1, raw2, self.s1, self.s2 = self.law.compute_with(
            terms, q1, q2, dq1, dq2, qd[0], qd[1], dqd[0], dqd[1], ddqd[0], ddqd[1], p1, p2)
        tau1 = saturate(raw1, self.lim1)
        tau2 = saturate(raw2, self.lim2)
        if self.max_step is not None and self._started:
            tau1 = saturate(tau1 - self.tau1, self.max_step) + self.tau1
            tau2 = saturate(tau2 - self.tau2, self.max_step) + self.tau2
        if tau1 != raw1 or tau2 != raw2:
            self.saturated += 1
        if comp == "observer":
            self.observer.advance(tau1, tau2)
        if self.estimator == "kalman":
            self._a1, self._a2 = self._accel(terms, tau1 + p1, tau2 + p2)
        self._started = True
        self.raw1, self.raw2, self.tau1, self.tau2 = raw1, raw2, tau1, tau2
        self.p1, self.p2 = p1, p2
        return tau1, tau2
