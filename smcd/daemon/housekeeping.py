"""Housekeeping, once per period on the loop thread: the heartbeat frame, systemd's
watchdog and status line, the measured cycle rate."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .notify import Notifier, watchdog_interval_s
from .states import HEARTBEAT_STATE, Fault
from .stats import LoopStats
from .supervisor import Supervisor


class Housekeeping:
    def __init__(self, dcfg: Any, profile: Any, bus: Any, notifier: Notifier,
                 supervisor: Supervisor, stats: LoopStats, healthy: Callable[[], bool]) -> None:
        self.d = dcfg
        self.profile = profile
        self.bus = bus
        self.notifier = notifier
        self.sup = supervisor
        self.stats = stats
        self.healthy = healthy
        self.hb_next = self.wd_next = self.status_next = 0
        self.hb_period = int(1e9 / dcfg.heartbeat_hz) if dcfg.heartbeat_hz > 0 else 0
        wd = dcfg.watchdog_interval_s if dcfg.watchdog_interval_s is not None else (
            watchdog_interval_s())
        self.wd_period = int(wd * 1e9) if wd else 0
        self.status_period = int(dcfg.status_interval_s * 1e9)
        self.rate_mark = (0, 0)
        self.rate_hz = 0.0

    def start(self, now: int) -> None:
        self.rate_mark = (now, 0)

    def heartbeat_now(self) -> None:
        """A heartbeat on the next tick (every transition: the bus sees it at once)."""
        self.hb_next = 0

    def tick(self, now: int) -> None:
        if self.hb_period and now >= self.hb_next:
            self.hb_next = now + self.hb_period
            sup = self.sup
            f = self.profile.heartbeat_frame(HEARTBEAT_STATE[sup.state], int(sup.fault))
            if f is not None:  # a bus group's: one per bus
                for frame in f if isinstance(f, tuple) else (f,):
                    self.bus.send(frame)
        if self.wd_period and now >= self.wd_next:
            if self.healthy():
                self.wd_next = now + self.wd_period
                self.notifier.watchdog()
        if self.status_period and now >= self.status_next:
            self.status_next = now + self.status_period
            t0, c0 = self.rate_mark
            if now > t0:
                self.rate_hz = (self.stats.cycles - c0) * 1e9 / (now - t0)
            self.rate_mark = (now, self.stats.cycles)
            self.notifier.status(self.status_line())

    def status_line(self) -> str:
        s = self.stats
        sup = self.sup
        text = (f"{sup.state.name} {self.d.timing} {self.rate_hz:.0f} Hz cycles={s.cycles}"
                f" overruns={s.overruns} bad={s.bad_cycles}"
                f" late_p99={s.lateness.percentile_us(0.99):.0f}us")
        if sup.fault != Fault.NONE:
            text += f" fault={sup.fault.name}"
        return text
