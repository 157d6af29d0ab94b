"""The one module that touches `can.BusABC`: opening an interface from the config, sending
`Frame`s, and a dispatcher keyed by arbitration id (canopen `network.py` style).

Everything else in smcd sees `protocol.Frame` objects only. `notify(msg)` is public so tests
and log replay can feed the dispatcher without a bus. SocketCAN error frames are decoded
into counters (bus-off, error-passive) and an optional callback.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import can

from .errors import InitError
from .protocol import Frame

log = logging.getLogger(__name__)

Handler = Callable[[Frame, float], None]

# linux/can/error.h
CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20


def bus_kwargs(cfg: Any) -> dict[str, Any]:
    """python-can keyword arguments for a `BusCfg`."""
    i = cfg.interface
    if i == "socketcand":
        # tcp_tune: TCP_NODELAY and TCP_QUICKACK. Without it Nagle's algorithm holds the
        # second torque frame of a cycle until the gateway's delayed ACK (~40 ms on Linux).
        return {"interface": i, "host": cfg.host, "port": cfg.port, "channel": cfg.channel,
                "tcp_tune": True}
    if i == "socketcan":
        return {"interface": i, "channel": cfg.channel, "fd": cfg.data_bitrate is not None}
    if i == "slcan":
        return {"interface": i, "channel": cfg.channel, "bitrate": cfg.bitrate,
                "tty_baudrate": cfg.tty_baudrate}
    if i == "serial":
        return {"interface": i, "channel": cfg.channel, "baudrate": cfg.tty_baudrate}
    if i == "virtual":
        return {"interface": i, "channel": cfg.channel}
    raise ValueError(f"unknown interface {i!r}")


def _probe_tcp(host: str, port: int, budget_s: float = 2.0) -> None:
    """Fail fast when nothing listens: python-can's socketcand client retries a refused
    connection in a tight loop for 10 s, logging every attempt."""
    end = time.monotonic() + budget_s
    while True:
        try:
            socket.create_connection((host, port), timeout=1.0).close()
            return
        except OSError as err:
            if time.monotonic() >= end:
                raise InitError(f"bus unavailable: socketcand {host}:{port}: {err}") from err
            time.sleep(0.1)


def open_bus(cfg: Any, filters: list[dict] | None = None, **extra: Any) -> can.BusABC:
    """Open the configured interface, or raise `InitError` with a one-line reason."""
    kw = bus_kwargs(cfg) | extra
    if kw["interface"] == "socketcand":
        _probe_tcp(kw["host"], kw["port"])
    try:
        return can.Bus(can_filters=filters, **kw)
    except (can.CanError, OSError, ValueError, ImportError) as err:
        where = kw.get("channel")
        if kw["interface"] == "socketcand":
            where = f"{kw['host']}:{kw['port']} ({kw['channel']})"
        raise InitError(f"bus unavailable: {kw['interface']} {where}: {err}") from err


def to_message(frame: Frame) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                       is_extended_id=frame.is_extended_id, is_fd=frame.is_fd,
                       is_remote_frame=frame.is_remote_frame,
                       dlc=len(frame.data) if not frame.is_remote_frame else 8)


def to_frame(msg: can.Message) -> Frame:
    return Frame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id, msg.is_fd,
                 msg.is_remote_frame)


class CanBus:
    """A python-can bus (injected) with a dispatcher, counters and an optional receiver thread.

    Handlers run on whichever thread receives (`poll` or the receiver thread) and must be
    quick. `on_message` observers (recorders) see every frame, rx and tx.
    """

    def __init__(self, bus: can.BusABC, name: str = "can0") -> None:
        self.bus = bus
        self.name = name
        self._handlers: dict[int, list[Handler]] = {}
        self._any: list[Handler] = []
        self.observers: list[Callable[[can.Message, bool], None]] = []
        self.on_bus_error: Callable[[str], None] | None = None
        self.rx = self.tx = self.tx_failures = self.consecutive_tx_failures = 0
        self.error_frames = self.bus_off = self.error_passive = 0
        self.handler_errors = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.receiver_error: BaseException | None = None

    # -- dispatch ------------------------------------------------------------------------
    def subscribe(self, arbitration_ids: Iterable[int] | None, handler: Handler) -> None:
        """Call `handler(frame, timestamp)` for these ids (None: every data frame)."""
        if arbitration_ids is None:
            self._any.append(handler)
            return
        for i in arbitration_ids:
            self._handlers.setdefault(i, []).append(handler)

    def unsubscribe(self, handler: Handler) -> None:
        """Stop calling `handler` (for every id it was subscribed to)."""
        if handler in self._any:
            self._any.remove(handler)
        for hs in self._handlers.values():
            while handler in hs:
                hs.remove(handler)

    def notify(self, msg: can.Message) -> None:
        """Dispatch one received message (public: tests and replay feed it directly)."""
        self.rx += 1
        for obs in self.observers:
            obs(msg, False)
        if msg.is_error_frame:
            self._error_frame(msg)
            return
        frame = to_frame(msg)
        ts = msg.timestamp
        for h in self._handlers.get(frame.arbitration_id, ()):
            self._call(h, frame, ts)
        for h in self._any:
            self._call(h, frame, ts)

    def _call(self, h: Handler, frame: Frame, ts: float) -> None:
        try:
            h(frame, ts)
        except Exception:
            self.handler_errors += 1
            log.exception("handler for id 0x%X failed", frame.arbitration_id)

    def _error_frame(self, msg: can.Message) -> None:
        self.error_frames += 1
        cls = msg.arbitration_id
        kind = None
        if cls & CAN_ERR_BUSOFF:
            self.bus_off += 1
            kind = "bus-off"
        elif cls & CAN_ERR_CRTL and len(msg.data) > 1 and msg.data[1] & (
                CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
            self.error_passive += 1
            kind = "error-passive"
        if kind and self.on_bus_error is not None:
            self.on_bus_error(kind)

    # -- receive -------------------------------------------------------------------------
    def poll(self, timeout: float, received: Callable[[], None] | None = None) -> bool:
        """Receive and dispatch at most one message; False if none came within `timeout`.
        `received` runs when one came, before it is dispatched."""
        msg = self.bus.recv(timeout)
        if msg is None:
            return False
        if received is not None:
            received()
        self.notify(msg)
        return True

    def start(self) -> None:
        """Receive on a daemon thread until `close()`; `receiver_alive` tells if it died."""
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._receive, name=f"rx-{self.name}",
                                        daemon=True)
        self._thread.start()

    @property
    def receiver_alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _receive(self) -> None:
        try:
            while not self._stop.is_set():
                self.poll(0.05)
        except Exception as err:  # the daemon turns a dead receiver into a FAULT
            if not self._stop.is_set():
                self.receiver_error = err
                log.exception("receive thread on %s died", self.name)

    # -- send ----------------------------------------------------------------------------
    def send(self, frame: Frame) -> bool:
        """Send one frame; count and log a failure instead of raising (the caller decides)."""
        msg = to_message(frame)
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as err:
            self.tx_failures += 1
            self.consecutive_tx_failures += 1
            if self.consecutive_tx_failures in (1, 10, 100, 1000):
                log.warning("send of id 0x%X on %s failed (%d in a row): %s",
                            frame.arbitration_id, self.name, self.consecutive_tx_failures, err)
            return False
        self.tx += 1
        self.consecutive_tx_failures = 0
        if self.observers:
            msg.timestamp = time.time()
            for obs in self.observers:
                obs(msg, True)
        return True

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.bus.shutdown()

    def __enter__(self) -> CanBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
