"""The `tune:` section: what `smcd tune` searches over and how it scores (docs/tune.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..control._meta import spec


@dataclass(frozen=True)
class TuneWeights:
    """J = mean over scenarios of the weighted terms below (lower is better)."""

    rmse: float = field(default=1.0, metadata=spec(0.0, None, lo_open=False, doc=(
        "per mrad of position RMSE after `settle_after`, summed over joints")))
    settle: float = field(default=0.5, metadata=spec(0.0, None, lo_open=False, doc=(
        "per second of the slowest joint's settle time to |e| < 1e-2")))
    chattering: float = field(default=0.01, metadata=spec(0.0, None, lo_open=False, doc=(
        "per N m/s of chattering (sum |d2 tau| after 2 s, per second), summed over joints")))
    torque: float = field(default=20.0, metadata=spec(0.0, None, lo_open=False, doc=(
        "per N m s of law torque beyond the torque limit (integrated), summed over joints")))
    noise: float = field(default=30.0, metadata=spec(0.0, None, lo_open=False, doc=(
        "per N m of torque_noise_rms (after 2 s, docs/control.md), summed over joints")))
    noise_cap: float = field(default=1000.0, metadata=spec(0.0, None, lo_open=False, doc=(
        "per N m of torque_noise_rms above `tune.max_torque_noise`, summed over joints")))
    slew: float = field(default=1.0, metadata=spec(0.0, None, lo_open=False, doc=(
        "per N m of torque steps beyond the slew limit per cycle (summed); 0 without one")))


@dataclass(frozen=True)
class TuneCfg:
    loads: tuple[float, ...] = field(default=(1.0, 1.5, 2.0), metadata=spec(
        0.0, doc="plant payloads (load) [kg] of the search scenarios"))
    mismatch: bool = field(default=True, metadata=spec(
        doc="also score each load with the nominal model at the loads' mean"))
    disturbances: int = field(default=2, metadata=spec(1, 16, lo_open=False, hi_open=False,
                                                       doc="disturbance realisations per load"))
    noise_std: tuple[float, float] = field(default=(1.0, 0.5), metadata=spec(
        0.0, None, lo_open=False, doc="band-limited noise added per realisation [N m]"))
    duration: float = field(default=6.0, metadata=spec(2.0, 60.0, lo_open=False, hi_open=False,
                                                       doc="scenario length [s]"))
    substep: float = field(default=1e-3, metadata=spec(0.0, 0.01, hi_open=False,
                                                       doc="RK4 sub-step during the search [s]"))
    settle_after: float = field(default=2.0, metadata=spec(0.0, None, lo_open=False, doc=(
        "RMSE counted after this time, past the reaching phase [s]")))
    budget: int = field(default=60, metadata=spec(1, None, lo_open=False,
                                                  doc="CMA-ES generations (--budget)"))
    popsize: int = field(default=12, metadata=spec(4, 256, lo_open=False, hi_open=False,
                                                   doc="candidates per generation"))
    sigma0: float = field(default=0.15, metadata=spec(0.0, 0.5, hi_open=False,
                                                      doc="initial step in normalised space"))
    sensor: bool = field(default=True, metadata=spec(
        doc="search and held-out scenarios measure through the emulator's sensor model and "
            "the frame's rounding (as `emulator.sim_sensor`), so tuned gains see the buzz"))
    max_torque_noise: float = field(default=0.3, metadata=spec(
        0.0, None, lo_open=False, doc="torque_noise_rms per joint above which "
                                      "`weights.noise_cap` applies [N m]"))
    max_observer_gain: float = field(default=1000.0, metadata=spec(
        1.0, doc="upper bound of the observer gain searched [rad/s]"))
    weights: TuneWeights = field(default_factory=TuneWeights)
