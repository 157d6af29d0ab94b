"""Prometheus metrics of a running daemon (the `metrics` extra, prometheus-client).

Nothing is counted twice and nothing runs per cycle: a custom Collector reads the daemon's
own counters on each scrape (`Daemon.status()`, and the loop's two histograms of 1 us bins,
regrouped into Prometheus buckets), and prometheus-client's HTTP server answers from its own
thread. Names follow Prometheus' conventions: `smcd_..._total` counters, base units (seconds,
radians, newton metres), labels for the joint, the fault cause and the rejection reason.
"""

from __future__ import annotations

import logging
import platform
from collections.abc import Iterator
from typing import Any

from .. import __version__
from ..daemon.stats import BUCKET_EDGES_US

logger = logging.getLogger(__name__)


def _bucketed(hist: Any) -> tuple[list[tuple[str, float]], float]:
    """Cumulative (le, count) pairs in seconds and the sum [s] of a `daemon.stats.Histogram`,
    from its buckets (`BUCKET_EDGES_US`, counted as the loop records)."""
    counts = list(hist.buckets)  # one copy of a few ints: buckets and count agree
    out, acc = [], 0
    for edge, c in zip(BUCKET_EDGES_US, counts):
        acc += c
        out.append((f"{edge * 1e-6:g}", acc))
    out.append(("+Inf", acc + counts[-1]))
    return out, hist.sum_ns * 1e-9


class DaemonCollector:
    """Reads `daemon` (and, if given, the live view `live`) on each scrape."""

    def __init__(self, daemon: Any, live: Any = None) -> None:
        from ..daemon import Fault, State
        from ..protocol import RejectReason

        self.daemon = daemon
        self.live = live
        self._states = [s.name for s in State]
        self._causes = [f.name for f in Fault if f != Fault.NONE]
        self._reasons = [r.name for r in RejectReason]
        self._faults = dict.fromkeys(self._causes, 0)  # cumulative, by cause
        self._seen: set[tuple[Any, ...]] = set()  # the daemon's recent faults already counted

    def _count_faults(self, faults: list[dict[str, Any]]) -> None:
        """The daemon keeps its latest faults; each one new since the last scrape counts."""
        now = set()
        for f in faults:
            key = (f.get("cycle"), f.get("wall_t"), f.get("cause"))
            now.add(key)
            if key not in self._seen:
                self._faults[f["cause"]] = self._faults.get(f["cause"], 0) + 1
        self._seen = now

    def _status(self) -> dict[str, Any]:
        for _ in range(3):
            try:
                return self.daemon.status(percentiles=False)
            except RuntimeError:  # a collection changed size under us: read again
                continue
        return self.daemon.status(percentiles=False)

    def collect(self) -> Iterator[Any]:
        from prometheus_client.core import (
            CounterMetricFamily,
            GaugeMetricFamily,
            HistogramMetricFamily,
            InfoMetricFamily,
            StateSetMetricFamily,
        )

        d = self.daemon
        st = self._status()
        s = st["stats"]
        yield InfoMetricFamily("smcd_build", "smcd version and the daemon's configuration", {
            "version": __version__, "python": platform.python_version(),
            "profile": str(getattr(d.cfg.bus, "profile", "")), "timing": st["timing"],
            "period_seconds": f"{st['period_s']:g}", "joints": ",".join(d.joint_names),
            "config": str(d.config_path or "")})
        yield StateSetMetricFamily("smcd_state", "the daemon's state machine",
                                   {name: name == st["state"] for name in self._states})
        for key, help_ in (
                ("cycles", "control cycles run"),
                ("overruns", "deadlines missed (cycles skipped after an overrun)"),
                ("bad_cycles", "cycles without valid feedback from every joint"),
                ("saturated_cycles", "cycles with a saturated torque"),
                ("lockstep_timeouts", "lockstep cycles whose feedback did not come"),
                ("lockstep_retries", "lockstep triggers sent again"),
                ("late_feedback", "realtime: feedback used one cycle old")):
            yield CounterMetricFamily(f"smcd_{key}", help_, value=s[key])
        for name, hist, help_ in (
                ("smcd_wakeup_lateness_seconds", d.stats.lateness,
                 "how late the loop woke for its deadline"),
                ("smcd_compute_seconds", d.stats.compute,
                 "from the newest feedback to the torque frames sent")):
            buckets, total = _bucketed(hist)
            yield HistogramMetricFamily(name, help_, buckets=buckets, sum_value=total)
        self._count_faults(st["faults"])
        faults = CounterMetricFamily("smcd_faults", "faults latched, by cause", labels=["cause"])
        for cause, n in self._faults.items():
            faults.add_metric([cause], n)
        yield faults
        bus = st["bus"]
        yield CounterMetricFamily("smcd_frames_received", "CAN frames received",
                                  value=bus["rx"])
        yield CounterMetricFamily("smcd_frames_sent", "CAN frames sent", value=bus["tx"])
        rejected = CounterMetricFamily("smcd_frames_rejected", "feedback frames rejected, "
                                       "by reason", labels=["reason"])
        rej = s["rejections"]
        for reason in self._reasons:
            rejected.add_metric([reason], rej.get(reason, 0))
        yield rejected
        errors = CounterMetricFamily("smcd_bus_errors", "bus errors, by kind", labels=["kind"])
        errors.add_metric(["error_frame"], bus["error_frames"])
        errors.add_metric(["send_failure"], bus["tx_failures"])
        yield errors
        yield GaugeMetricFamily("smcd_bus_off", "1 while the controller is bus-off",
                                value=float(bool(bus["bus_off"])))
        yield GaugeMetricFamily("smcd_bus_error_passive", "1 while error-passive",
                                value=float(bool(bus["error_passive"])))
        for key, name, help_ in (
                ("q", "smcd_joint_position_radians", "joint position used by the law"),
                ("dq", "smcd_joint_velocity_radians_per_second", "joint velocity"),
                ("e", "smcd_joint_tracking_error_radians", "tracking error qd - q"),
                ("tau", "smcd_joint_torque_newton_metres", "torque commanded")):
            g = GaugeMetricFamily(name, help_, labels=["joint"])
            for j in st["joints"]:
                v = j[key]
                g.add_metric([j["name"]], float("nan") if v is None else float(v))
            yield g
        rec = st["recorder"]
        if rec is not None:
            yield CounterMetricFamily("smcd_recorder_records", "records queued for the "
                                      "recording", value=rec["submitted"])
            yield CounterMetricFamily("smcd_recorder_dropped", "records dropped (queue full)",
                                      value=rec["dropped"])
            yield CounterMetricFamily("smcd_recorder_write_errors", "records not written",
                                      value=rec["write_errors"])
        live = self.live
        if live is not None:
            yield CounterMetricFamily("smcd_live_samples", "samples queued for the live view "
                                      "(after decimation)", value=live.submitted)
            yield CounterMetricFamily("smcd_live_dropped", "live samples dropped (queue full)",
                                      value=live.dropped)
            yield GaugeMetricFamily("smcd_live_subscriptions", "channel subscriptions of the "
                                    "live view's clients", value=live.subscriptions)
        yield CounterMetricFamily("smcd_reloads", "SIGHUP reloads of the gains",
                                  value=st["reloads"])


class MetricsServer:
    """prometheus-client's HTTP server on `host:port` (0: a free one) with our collector."""

    def __init__(self, daemon: Any, host: str = "127.0.0.1", port: int = 9464,
                 live: Any = None) -> None:
        from ..errors import InitError, require

        prom = require("prometheus_client", "metrics", "the metrics endpoint")
        self.registry = prom.CollectorRegistry()
        self.registry.register(DaemonCollector(daemon, live))
        prom.ProcessCollector(registry=self.registry)  # CPU, memory, fds: read on scrape
        try:
            self._httpd, self._thread = prom.start_http_server(port, host, self.registry)
        except OSError as err:
            raise InitError(f"metrics: cannot listen on {host}:{port}: "
                            f"{err.strerror or err}") from err
        self.host, self.port = host, self._httpd.server_address[1]

    @property
    def address(self) -> str:
        return f"http://{self.host}:{self.port}/metrics"

    def close(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(5.0)
