"""One arm on several buses: the bus group's roles keep each bus's drives apart (the same node
id on two buses is two drives), the bus set carries frames over python-can's real virtual
interface tagged with their bus, the config names buses and checks each, and the native
profile's CAN FD layout."""

from __future__ import annotations

import can
import pytest

from smcd.bus import BusSet, CanBus, open_buses
from smcd.config import factory
from smcd.config.loader import build_config
from smcd.errors import ConfigError, InitError
from smcd.protocol import DecodeError, Frame, JointState, RejectReason, Sync, TorqueCommand
from smcd.protocol import smcd_layout as L
from smcd.protocol.group import BusGroupController, BusGroupDrive
from smcd.protocol.registry import make_controller, make_drive

# joints 0, 2 on bus 0 and joint 1 on bus 1; node 1 on both buses
LAYOUT = (((1, 2), (0, 2)), ((1,), (1,)))


def group(layout=LAYOUT):
    ctrl = BusGroupController([make_controller("smcd", ids) for ids, _ in layout],
                              [js for _, js in layout], ["left", "right"])
    drive = BusGroupDrive([make_drive("smcd", ids) for ids, _ in layout],
                          [js for _, js in layout], ["left", "right"])
    return ctrl, drive


def start_cycle(ctrl, drive, k):
    frames = ctrl.trigger_frames(k)
    assert [f.bus for f in frames] == [0, 1]  # one SYNC per bus
    got = [drive.decode(f) for f in frames]
    assert got == [None, Sync(k)]  # the cycle starts when the last bus has its SYNC


def test_the_same_node_id_on_two_buses_is_two_joints():
    ctrl, drive = group()
    start_cycle(ctrl, drive, 1)
    f0, f1 = drive.encode_feedback(0, 0.25, 0.0), drive.encode_feedback(1, -0.5, 0.0)
    # the same id and layout on both buses (node 1), told apart by the bus only
    assert f0.arbitration_id == f1.arbitration_id == L.feedback_id(1)
    assert (f0.bus, f1.bus) == (0, 1)
    s0, s1 = ctrl.decode(f0), ctrl.decode(f1)
    assert isinstance(s0, JointState) and (s0.joint, s0.position) == (0, 0.25)
    assert (s1.joint, s1.position) == (1, -0.5)


def test_a_frame_is_never_taken_for_a_joint_on_another_bus():
    """Every feedback frame decodes to its own joint, and only on its own bus: moved to the
    other bus it is that bus's drive's (node 1) or no drive's at all (node 2 is on bus 0
    only), and then rejected as an unknown id, never a joint's."""
    ctrl, drive = group()
    start_cycle(ctrl, drive, 1)
    for joint in range(3):
        f = drive.encode_feedback(joint, 0.125 * joint, 0.0)
        assert ctrl.decode(f).joint == joint
    moved = Frame(L.feedback_id(2), drive.encode_feedback(2, 0.0, 0.0).data, bus=1)
    with pytest.raises(DecodeError) as err:
        ctrl.decode(moved)
    assert err.value.reason == RejectReason.UNKNOWN_ID and "right" in str(err.value)
    with pytest.raises(DecodeError) as err:
        ctrl.decode(Frame(L.feedback_id(1), bytes(8), bus=7))
    assert err.value.reason == RejectReason.UNKNOWN_ID


def test_torques_go_to_each_joints_bus_and_decode_there():
    ctrl, drive = group()
    frames = ctrl.encode_torques([1.0, 2.0, 3.0])
    assert sorted((f.bus, f.arbitration_id) for f in frames) == [
        (0, L.torque_id(1)), (0, L.torque_id(2)), (1, L.torque_id(1))]
    cmds = [drive.decode(f) for f in frames]
    assert all(isinstance(c, TorqueCommand) for c in cmds)
    assert sorted((c.joint, c.torque) for c in cmds) == [(0, 1.0), (1, 2.0), (2, 3.0)]


def test_a_retry_round_is_answered_once():
    ctrl, drive = group()
    start_cycle(ctrl, drive, 5)
    again = ctrl.retry_frames(5)
    assert [drive.decode(f) for f in again] == [None, Sync(5)]
    start_cycle(ctrl, drive, 6)


def test_sequences_and_heartbeats_cover_every_bus():
    ctrl, _ = group()
    for step in ctrl.enable_sequence():
        assert {f.bus for f in step.frames} == {0, 1}
    hb = ctrl.heartbeat_frame(1, 0)
    assert isinstance(hb, tuple) and [f.bus for f in hb] == [0, 1]
    assert len(ctrl.cycle_frames()) == 1 + 3 + 3 + 1  # two SYNCs, 3 feedback, 3 torques


def test_the_group_refuses_a_joint_twice_or_missing():
    with pytest.raises(ValueError, match="once each"):
        BusGroupController([make_controller("smcd", [1]), make_controller("smcd", [1])],
                           [(0,), (0,)])


def test_bus_set_over_python_can_virtual_buses_tags_each_frame_with_its_bus():
    """Two python-can virtual channels, a daemon-side bus set on both and a drive-side one:
    what the drive sends on channel b arrives tagged with bus b, on the dispatching thread;
    sends go to the frame's bus."""
    ctrl, drive = group()
    ours = open_buses([_virtual("t-a"), _virtual("t-b")], [None, None], ["left", "right"])
    theirs = BusSet([CanBus(can.Bus(interface="virtual", channel=c, receive_own_messages=False),
                            name=n) for c, n in (("t-a", "left"), ("t-b", "right"))])
    got: list[Frame] = []
    try:
        assert isinstance(ours, BusSet)
        ours.subscribe(None, lambda f, ts: got.append(f))
        theirs.subscribe(None, lambda f, ts: got.append(f))
        for f in ctrl.trigger_frames(1):
            assert ours.send(f)
        for _ in range(2):
            assert theirs.poll(2.0)
        assert [(f.bus, drive.decode(f)) for f in got] == [(0, None), (1, Sync(1))]
        got.clear()
        for j in range(3):
            theirs.send(drive.encode_feedback(j, 0.5 * j, 0.0))
        while len(got) < 3 and ours.poll(2.0):
            pass
        assert sorted(ctrl.decode(f).joint for f in got) == [0, 1, 2]
        assert ours.parts[1].rx == 1 and ours.parts[0].rx == 2 and ours.rx == 3
        assert ours.receiver_alive
    finally:
        ours.close()
        theirs.close()


def _virtual(channel):
    return build_config({"bus": {"interface": "virtual", "channel": channel}}).bus


def test_open_buses_names_the_bus_that_failed():
    bad = build_config({"bus": {"interface": "socketcan", "channel": "nosuch9"}}).bus
    with pytest.raises(InitError, match=r"^bus second: bus unavailable"):
        open_buses([_virtual("t-c"), bad], [None, None], ["first", "second"])


THREE = {"bus": {"interface": "virtual", "channel": "c0", "joints": [
    {"node_id": 1}, {"node_id": 1, "bus": "c1"}]}, "buses": [{"interface": "virtual",
                                                              "channel": "c1"}]}


def test_bus_parts_and_the_profile_follow_the_config():
    cfg = build_config(THREE)
    parts = factory.bus_parts(cfg)
    assert [(p.name, p.key, p.joints) for p in parts] == [("c0", "bus", (0,)),
                                                           ("c1", "buses[0]", (1,))]
    assert isinstance(factory.controller_profile(cfg), BusGroupController)
    loads = factory.bus_loads(cfg)
    assert [p.name for p, _ in loads] == ["c0", "c1"]
    assert loads[0][1].load == pytest.approx(loads[1][1].load)  # one joint on each
    assert factory.bus_joints(cfg) == {"c0": (0,), "c1": (1,)}


def _with(**over):
    import copy

    data = copy.deepcopy(THREE)
    for path, value in over.items():
        *head, last = path.split("__")
        d = data
        for k in head:
            d = d[int(k)] if k.isdigit() else d[k]
        d[int(last) if last.isdigit() else last] = value
    return data


@pytest.mark.parametrize("over,key,text", [
    ({"buses__0__channel": "c0"}, "buses[0].name", "names two buses"),
    ({"bus__joints__1__bus": "c9"}, "bus.joints[1].bus", "names no bus"),
    ({"buses__0__profile": "odrive"}, "buses[0].profile", "every bus speaks"),
    ({"bus__joints__1__bus": None, "bus__joints__1__node_id": 2}, "buses[0]",
     "no joint is on bus c1"),
    ({"bus__profile": "cia402", "buses__0__profile": "cia402"}, "buses", "runs on one bus"),
    ({"buses__0__data_bitrate": 5_000_000, "buses__0__interface": "socketcand"},
     "buses[0].data_bitrate", "does not pass socketcand"),
    ({"buses__0__data_bitrate": 5_000_000, "bus__profile": "odrive",
      "buses__0__profile": "odrive"}, "buses[0].data_bitrate", "no CAN FD layout"),
    ({"buses__0__bitrate": 125_000}, "buses[0].max_load", "bus c1: bus load"),
])
def test_config_checks_name_the_bus(over, key, text):
    with pytest.raises(ConfigError) as err:
        build_config(_with(**over))
    assert err.value.path == key and text in err.value.reason, err.value


def test_the_same_node_id_twice_on_one_bus_is_refused():
    data = _with(bus__joints__1__bus=None, buses=[])
    data["bus"]["joints"][1]["node_id"] = 1
    with pytest.raises(ConfigError, match="node ids on bus c0 must be unique"):
        build_config(data)


def test_native_fd_layout_frames_are_fd_and_a_classical_frame_is_refused():
    cfg = build_config(_with(buses__0__data_bitrate=5_000_000))
    ctrl, drive = factory.controller_profile(cfg), factory.drive_profile(cfg)
    assert [f.is_fd for f in ctrl.trigger_frames(1)] == [False, True]  # bus 0 is classical
    assert [f.is_fd for f in ctrl.encode_torques([0.5, 0.5])] == [False, True]
    drive.decode(ctrl.trigger_frames(1)[0])
    drive.decode(ctrl.trigger_frames(1)[1])
    fb = drive.encode_feedback(1, 0.5, 0.25)
    assert fb.is_fd and fb.bus == 1 and len(fb.data) == 8  # 8 bytes: a valid FD length
    assert ctrl.decode(fb).position == 0.5
    classical = Frame(fb.arbitration_id, fb.data, bus=1)
    with pytest.raises(DecodeError) as err:
        ctrl.decode(classical)
    assert err.value.reason == RejectReason.WRONG_FORMAT
    (_, classical_load), (_, fd_load) = factory.bus_loads(cfg)
    assert fd_load.load < classical_load.load  # the same frames, data phase at 5 Mbit/s


def test_a_bus_error_and_send_failures_name_their_bus():
    from smcd.bus import CAN_ERR_BUSOFF

    parts = [CanBus(can.Bus(interface="virtual", channel=f"t-e{k}"), name=n)
             for k, n in enumerate(("left", "right"))]
    buses = BusSet(parts)
    seen = []
    buses.on_bus_error = lambda kind, name: seen.append((kind, name))
    try:
        parts[1].notify(can.Message(is_error_frame=True, arbitration_id=CAN_ERR_BUSOFF))
        assert seen == [("bus-off", "right")] and buses.bus_off == 1
        parts[1].bus.shutdown()  # its sends fail from now on; the other bus's go on
        for _ in range(3):
            assert not buses.send(Frame(0x123, b"\x01", bus=1))
            assert buses.send(Frame(0x123, b"\x01", bus=0))
        assert buses.consecutive_tx_failures == 3 and buses.tx_failing == "right"
    finally:
        parts[0].bus.shutdown()


@pytest.mark.parametrize("profile", ["odrive", "mit"])
def test_the_group_keeps_buses_apart_for_the_streaming_profiles(profile):
    """ODrive and MIT actuators on two buses, node 1 on both: feedback and torques map to
    their own joint (the group asks nothing of a profile but its interface)."""
    ctrl = BusGroupController([make_controller(profile, [1]), make_controller(profile, [1])],
                              [(0,), (1,)])
    drive = BusGroupDrive([make_drive(profile, [1]), make_drive(profile, [1])], [(0,), (1,)])
    assert ctrl.trigger == "stream"
    for f in ctrl.trigger_frames(1):
        drive.decode(f)
    for joint, q in ((0, 0.25), (1, -0.5)):
        f = drive.encode_feedback(joint, q, 0.0)
        assert f.bus == joint
        s = ctrl.decode(f)
        assert s.joint == joint and s.position == pytest.approx(q, abs=1e-3)
    for f, tau in zip(ctrl.encode_torques([1.0, -2.0]), (1.0, -2.0)):
        cmd = drive.decode(f)
        assert isinstance(cmd, TorqueCommand) and cmd.joint == f.bus
        assert cmd.torque == pytest.approx(tau, abs=0.05)


def test_a_joint_outside_the_arm_is_an_encode_error():
    from smcd.protocol import EncodeError

    ctrl, _ = group()
    for joint in (-1, 3, "1"):
        with pytest.raises(EncodeError, match="not one of the arm's 3"):
            ctrl.encode_torque(joint, 0.0)
