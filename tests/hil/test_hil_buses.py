"""One arm on several buses, across processes: the emulator serves every bus (one socketcand
server, one channel per bus), the daemon runs one cycle over all of them, the independent
recorder keeps each frame's bus. A bus that falls silent takes the whole arm to zero torque
on every bus, then none; the 6-DOF example at 1 kHz on three buses tracks as `smcd sim`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hil_helpers import LOCKSTEP, demo_tracks_sim, run_hil

from smcd.config.loader import read_config_file
from smcd.hil import deep_merge
from smcd.protocol import smcd_layout as L

pytestmark = pytest.mark.hil

ROOT = Path(__file__).resolve().parents[2]
PERIOD = 1e-3
# the paper's arm, one joint per bus, node 1 on both: the same id on two buses
TWO_BUSES = {"bus": {"name": "left", "channel": "can0", "joints": [
    {"node_id": 1}, {"node_id": 1, "bus": "right"}]},
    "buses": [{"name": "right", "channel": "can1"}]}


def test_two_buses_the_same_node_id_each_joint_on_its_own_bus(tmp_path):
    run = run_hil(tmp_path, overrides=deep_merge(LOCKSTEP, TWO_BUSES), duration=0.5)
    assert run.stats["faults"] == [] and run.stats["stats"]["cycles"] == 500
    s = run.stats["stats"]
    # nothing rejected but the second answers to a retried SYNC (a slow round trip on a
    # loaded machine: lockstep asks again after lockstep_retry_s), one per joint per retry
    assert set(s["rejections"]) <= {"STALE"}, s["rejections"]
    assert s["rejections"].get("STALE", 0) <= 2 * s["lockstep_retries"], s
    frames = run.bus_recording.frames
    assert set(frames) == {"left", "right"}  # the recorder keeps each frame's bus
    for name in ("left", "right"):  # one SYNC, one feedback and one torque frame per cycle
        ids = frames[name]["arbitration_id"]
        for fid in (L.ID_SYNC, L.feedback_id(1), L.torque_id(1)):
            assert 500 <= (ids == fid).sum() <= 510, (name, hex(fid), (ids == fid).sum())
        assert not np.isin(ids, [L.feedback_id(2), L.torque_id(2)]).any()
    tt = run.torque()
    for j, name in enumerate(("left", "right")):  # each bus's torques are its joint's
        assert (tt.joint == j).sum() == (frames[name]["arbitration_id"] == L.torque_id(1)).sum()
    assert run.daemon_recording.frames.keys() == {"left", "right"}
    # `smcd report` of the independent recording: frames and load per bus (the load at the
    # wall-clock rate lockstep ran at, from the bit rates of the config it recorded)
    from smcd.recorder.report import frames_section

    per_bus = frames_section(run.bus_recording)["buses"]
    for name in ("left", "right"):
        b = per_bus[name]
        assert b["total"] == frames[name].size and 0.0 < b["load"] < 0.34, (name, b)


def test_a_silent_bus_faults_the_arm_zero_then_no_torque_on_every_bus(tmp_path):
    timeout_periods = 5
    cfg = deep_merge(deep_merge(LOCKSTEP, TWO_BUSES), {"daemon": {
        "feedback_timeout_ms": timeout_periods * 1e3 * PERIOD, "max_bad_cycles": 100,
        "fault_zero_cycles": 10}})
    run = run_hil(tmp_path, overrides=cfg, faults=("silence:right@1.0",), duration=1.5,
                  daemon_ok=(4,))
    (f,) = run.stats["faults"]
    assert f["cause"] == "FEEDBACK_TIMEOUT" and (f["state"], f["from"]) == ("FAULT", "RUNNING")
    assert "joint2" in f["detail"], f  # the joint on the silent bus
    assert run.emulator["faults"]["silence"] > 0
    frames = run.bus_recording.frames
    fb = frames["right"]["arbitration_id"] == L.feedback_id(1)
    assert 990 <= fb.sum() <= 1002, fb.sum()  # the right bus answered until 1.0 s
    assert fb.sum() + timeout_periods - 2 <= f["cycle"] <= fb.sum() + timeout_periods + 1
    # the left bus went on answering: the fault is the silent bus's, not the arm's timing
    assert (frames["left"]["arbitration_id"] == L.feedback_id(1)).sum() >= f["cycle"] - 2
    t_fault = run.fault_ns()
    tt = run.torque()
    after = tt.t_ns > t_fault
    for j, name in enumerate(("left", "right")):  # zero, disabled torque, then none, per bus
        mine = after & (tt.joint == j)
        assert 2 <= mine.sum() <= 10 + 1, (name, mine.sum())
        assert np.all(tt.torque[mine] == 0.0) and not tt.enable[mine].any()
        hb = frames[name]["t_ns"][frames[name]["arbitration_id"] == L.ID_CONTROLLER_STATUS]
        assert (hb > tt.t_ns[mine].max() + 200_000_000).any(), f"{name}: no heartbeat after"


@pytest.mark.slow
def test_arm6_at_1khz_on_three_buses_tracks_within_2_percent_of_the_sim(tmp_path):
    pytest.importorskip("pinocchio")
    base = read_config_file(ROOT / "config" / "examples" / "arm6-buses.yaml")
    r, _ = demo_tracks_sim(tmp_path, base, 4.0)
    assert len(r["joints"]) == 6
    frames = r["bus_recording"]["frames"]
    assert set(frames) == {"arm0", "arm1", "arm2"}
