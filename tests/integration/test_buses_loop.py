"""The real loop on python-can's virtual interface, in this process, against the emulator on a
thread: the paper's arm on CAN FD (every frame an FD frame with bit-rate switching, as a
python-can listener on the channel sees it), and on two buses (each bus carries its own
joint's frames; a listener per channel)."""

from __future__ import annotations

import threading
import uuid

import can

from smcd.bus import open_buses
from smcd.config import factory, load_config
from smcd.daemon import Daemon
from smcd.emulator import start_in_thread
from smcd.protocol import smcd_layout as L

# nothing is lost in process: a slow round trip on a loaded machine is waited for, never
# retried, so the counts below are exact
LOCKSTEP = {"daemon": {"timing": "lockstep", "lockstep_wait_s": 5.0, "lockstep_retry_s": 5.0},
            "emulator": {"mode": "lockstep", "wall_watchdog_ms": 5000.0}}


def run_loop(overrides: dict, cycles: int) -> tuple[dict, dict[str, list[can.Message]]]:
    """`cycles` lockstep cycles of the daemon against the emulator; what a listener on each
    bus's channel received, by channel."""
    cfg = load_config(overrides={**overrides, **LOCKSTEP})
    parts = factory.bus_parts(cfg)
    listeners = {p.section.channel: can.Bus(interface="virtual", channel=p.section.channel)
                 for p in parts}
    got: dict[str, list[can.Message]] = {c: [] for c in listeners}
    stop_listen = threading.Event()

    def listen(channel: str, bus: can.BusABC) -> None:
        while not stop_listen.is_set():
            m = bus.recv(0.05)
            if m is not None:
                got[channel].append(m)

    threads = [threading.Thread(target=listen, args=item, daemon=True)
               for item in listeners.items()]
    for t in threads:
        t.start()
    th, stop, box = start_in_thread(cfg, interface="virtual")
    ctrl = factory.controller_profile(cfg)
    roles = getattr(ctrl, "parts", (ctrl,))
    bus = open_buses([p.section for p in parts], [r.can_filters() for r in roles],
                     [p.name for p in parts])
    try:
        daemon = Daemon(cfg, bus)
        code = daemon.run(duration=cycles * cfg.controller.period)
        status = daemon.status()
    finally:
        bus.close()
        stop.set()
        th.join(5)
        stop_listen.set()
        for t in threads:
            t.join(2)
        for b in listeners.values():
            b.shutdown()
    assert code == 0 and status["faults"] == [], status["faults"]
    assert status["stats"]["cycles"] == cycles
    return status, got


def _channel() -> str:
    return f"t-{uuid.uuid4().hex[:8]}"


def test_the_paper_arm_on_can_fd_every_frame_fd_with_bit_rate_switching():
    ch = _channel()
    _, got = run_loop({"bus": {"interface": "virtual", "channel": ch,
                               "data_bitrate": 5_000_000}}, 100)
    frames = got[ch]
    assert len(frames) > 5 * 100
    assert all(m.is_fd and m.bitrate_switch for m in frames), "a classical frame on FD"
    ids = [m.arbitration_id for m in frames]
    assert ids.count(L.ID_SYNC) == 100 and ids.count(L.feedback_id(1)) == 100
    assert ids.count(L.torque_id(2)) >= 100


def test_two_buses_each_carries_its_own_joints_frames():
    a, b = _channel(), _channel()
    status, got = run_loop({"bus": {"interface": "virtual", "channel": a, "joints": [
        {"node_id": 1}, {"node_id": 1, "bus": b}]}, "buses": [{"interface": "virtual",
                                                               "channel": b}]}, 100)
    for ch in (a, b):  # node 1 on both; each bus has one SYNC and one joint per cycle
        ids = [m.arbitration_id for m in got[ch]]
        assert ids.count(L.ID_SYNC) == 100 and ids.count(L.feedback_id(1)) == 100, ch
        assert L.feedback_id(2) not in ids and L.torque_id(2) not in ids
        assert not any(m.is_fd for m in got[ch])
    assert status["bus"]["rx"] >= 200
