"""CiA 402 device control and the shipped EDS (pure part, no canopen needed but for the EDS
parse, which uses canopen when it is installed).

Statusword patterns and controlword commands are the tables of CiA 402-2 / IEC 61800-7-201
as printed in Maxon EPOS4 Firmware Specification, "Device Control" (see docs/protocol.md);
they are written out here again as bit strings, not taken from the module.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from smcd.protocol.cia402 import EDS_PATH, Command, DriveStateMachine, Scaling, State402
from smcd.protocol.cia402 import state as s

S = State402

# statusword bit 6..0 as printed ("x" = don't care): state -> pattern
TABLE = {
    S.NOT_READY_TO_SWITCH_ON: "x0xx0000",
    S.SWITCH_ON_DISABLED: "x1xx0000",
    S.READY_TO_SWITCH_ON: "x01x0001",
    S.SWITCHED_ON: "x01x0011",
    S.OPERATION_ENABLED: "x01x0111",
    S.QUICK_STOP_ACTIVE: "x00x0111",
    S.FAULT_REACTION_ACTIVE: "x0xx1111",
    S.FAULT: "x0xx1000",
}


def _matches(sw: int, pattern: str) -> bool:
    bits = pattern[::-1]  # bit 0 first
    return all(c == "x" or int(c) == (sw >> i) & 1 for i, c in enumerate(bits))


@given(st.integers(0, 0xFFFF))
def test_decode_statusword_follows_the_table(sw):
    got = s.decode_statusword(sw)
    want = [state for state, pat in TABLE.items() if _matches(sw, pat)]
    assert len(want) <= 1
    assert got == (want[0] if want else None)


@pytest.mark.parametrize("state", list(S))
def test_statusword_encodes_its_state(state):
    for warning in (False, True):
        sw = s.statusword(state, warning)
        assert s.decode_statusword(sw) == state
        assert bool(sw & 0x80) == warning and sw & 0x200


@pytest.mark.parametrize(
    "cw, cmd",
    [
        (0x06, Command.SHUTDOWN), (0x0E, Command.SHUTDOWN),  # 0xx110
        (0x07, Command.SWITCH_ON),  # 00111
        (0x0F, Command.ENABLE_OPERATION),  # 01111
        (0x00, Command.DISABLE_VOLTAGE), (0x0D, Command.DISABLE_VOLTAGE),  # 0xx0x
        (0x02, Command.QUICK_STOP), (0x0B, Command.QUICK_STOP),  # 0x01x
        (0x80, None), (0x8F, None),
    ],
)
def test_controlword_commands(cw, cmd):
    assert s.command_of(cw) == cmd


def test_enable_sequence_and_back():
    sm = DriveStateMachine()
    assert sm.state == S.SWITCH_ON_DISABLED
    assert sm.controlword(0x0F) == S.SWITCH_ON_DISABLED  # enable from SOD is not a transition
    assert [sm.controlword(cw) for cw in (0x06, 0x07, 0x0F)] == [
        S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED]
    assert sm.torque_enabled
    assert sm.controlword(0x07) == S.SWITCHED_ON  # 5: disable operation
    assert sm.controlword(0x0F) == S.OPERATION_ENABLED
    assert sm.controlword(0x02) == S.QUICK_STOP_ACTIVE  # 11
    assert not sm.torque_enabled
    assert sm.controlword(0x00) == S.SWITCH_ON_DISABLED  # 12


def test_fault_and_reset_on_the_rising_edge_only():
    sm = DriveStateMachine()
    for cw in (0x06, 0x07, 0x0F):
        sm.controlword(cw)
    assert sm.fault(0x1000) and not sm.fault(0x2000)
    assert sm.state == S.FAULT and sm.error_code == 0x1000 and not sm.torque_enabled
    assert sm.controlword(0x0F) == S.FAULT  # commands are ignored in FAULT
    sm2 = DriveStateMachine()
    sm2.fault(0x8100)
    sm2._last_cw = 0x80
    assert sm2.controlword(0x80) == S.FAULT  # bit 7 held high: no edge
    assert sm2.controlword(0x00) == S.FAULT
    assert sm2.controlword(0x80) == S.SWITCH_ON_DISABLED and sm2.error_code == 0


def test_scaling():
    sc = Scaling(4096, 1, 9, 1, 500, -1)
    assert sc.increments(2 * math.pi) == -4096 * 9
    assert sc.position(sc.increments(1.0)) == pytest.approx(1.0, abs=1 / sc.increments_per_rad)
    # 4.5 N·m at the joint through 9:1 = 0.5 N·m at the motor = 1000 ‰ of 0.5 N·m, sign flipped
    assert sc.torque_permille(4.5) == -1000
    assert sc.joint_torque(-1000) == pytest.approx(4.5)
    assert sc.max_torque() == pytest.approx(32.767 * 0.5 * 9)  # 32767 ‰ of 0.5 N·m, x 9
    with pytest.raises(ValueError):
        Scaling(0)


def test_eds_has_the_objects_with_access_and_mapping():
    canopen = pytest.importorskip("canopen")
    od = canopen.import_od(str(EDS_PATH), 5)
    want = {
        0x6040: ("rww", True), 0x6041: ("ro", True), 0x6060: ("rww", True),
        0x6061: ("ro", True), 0x6064: ("ro", True), 0x606C: ("ro", True),
        0x6071: ("rww", True), 0x6076: ("rw", False), 0x6077: ("ro", True),
        0x1017: ("rw", False), 0x1006: ("rw", False), 0x1001: ("ro", True),
        0x603F: ("ro", True), 0x6502: ("ro", False),
    }
    for index, (access, mappable) in want.items():
        assert (od[index].access_type, od[index].pdo_mappable) == (access, mappable), hex(index)
    assert od[0x1016][1].access_type == "rw"
    assert od[0x1400][1].default == 0x205 and od[0x1400][2].default == 1
    assert od[0x1800][1].default == 0x185 and od[0x1801][1].default == 0x285
    # the EDS's default mapping is the profile's layout table (what the master writes)
    from smcd.protocol.cia402.profile import RPDO1, TPDO1, TPDO2

    bits = {"H": 16, "h": 16, "i": 32}
    for index, layout in ((0x1600, RPDO1), (0x1A00, TPDO1), (0x1A01, TPDO2)):
        assert od[index][0].default == len(layout.objects)
        for sub, (obj, code) in enumerate(layout.objects, 1):
            assert od[index][sub].default == obj << 16 | bits[code], (hex(index), sub)
    assert od[0x1600][1].default == 0x60400010 and od[0x1600][2].default == 0x60710010
    assert od[0x1A00][1].default == 0x60640020 and od[0x1A00][2].default == 0x606C0020
    assert od[0x1A01][1].default == 0x60410010 and od[0x1A01][2].default == 0x60770010
    assert od[0x6502].default & (1 << 9)  # cyclic synchronous torque
    assert od[0x1000].default & 0xFFFF == 402
    assert od[0x608F][1].default > 0 and od[0x6091][2].default > 0


def test_without_canopen_the_glue_says_which_extra(monkeypatch):
    import sys

    from smcd.drives.cia402 import Cia402Drive, Cia402Master
    from smcd.errors import MissingExtra

    monkeypatch.setitem(sys.modules, "canopen", None)  # import canopen -> ImportError
    with pytest.raises(MissingExtra, match=r"smcd\[cia402\]"):
        Cia402Drive(None, 1)
    with pytest.raises(MissingExtra, match=r"smcd\[cia402\]"):
        Cia402Master(None, [1])


def test_new_protocol_modules_are_pure():
    """smcd.protocol.mit and smcd.protocol.cia402 import nothing of the project outside
    smcd.protocol, and neither canopen nor a bus, clock, log or thread module."""
    import subprocess
    import sys

    code = (
        "import sys; before = set(sys.modules); import smcd.protocol.mit, smcd.protocol.cia402; "
        "print('\\n'.join(sorted(set(sys.modules) - before)))"
    )
    new = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    smcd_mods = [m for m in new if m == "smcd" or m.startswith("smcd.")]
    assert all(m == "smcd" or m.startswith("smcd.protocol") for m in smcd_mods), smcd_mods
    for banned in ("canopen", "can", "cantools", "numpy", "logging", "time", "socket",
                   "threading"):
        assert banned not in new, banned


# -- the profile's cyclic frames, worked out by hand -----------------------------------------
# CiA 301 predefined connection set: SYNC 0x080, EMCY 0x080 + id, TPDO1 0x180 + id, RPDO1
# 0x200 + id, TPDO2 0x280 + id, heartbeat 0x700 + id; PDO data little endian in mapping order.
# The scaling of joint 0: 4096 increments per motor revolution, 9:1 gear, 0.5 N m rated.


def _pair():
    from smcd.protocol import JointMapping, make_controller, make_drive

    opts = {"encoder_increments": 4096, "rated_torque_mnm": 500}
    maps = [JointMapping(9.0, 1), JointMapping(1.0, -1)]
    return make_controller("cia402", [2, 5], maps, **opts), make_drive("cia402", [2, 5], maps,
                                                                        **opts)


def test_rpdo1_bytes_by_hand():
    from smcd.protocol import Frame

    ctrl, drive = _pair()
    # 4.5 N m at the joint / 9 = 0.5 N m at the motor = 1000 per mille of 0.5 N m = 0x03E8;
    # controlword enable operation 0x000F first
    assert ctrl.encode_torque(0, 4.5) == Frame(0x202, bytes.fromhex("0f00e803"))
    # joint 1 turns the other way: -(-2.0) / 1 = 2.0 N m = 4000 per mille = 0x0FA0
    assert ctrl.encode_torque(1, -2.0) == Frame(0x205, bytes.fromhex("0f00a00f"))
    # disabled: controlword 0x0006 (shutdown), torque 0
    assert ctrl.encode_torque(0, 4.5, enable=False) == Frame(0x202, bytes.fromhex("06000000"))
    msg = drive.decode(Frame(0x202, bytes.fromhex("0f00e803")))
    assert (msg.joint, msg.torque, msg.enable) == (0, pytest.approx(4.5), True)
    assert ctrl.trigger_frames(1) == (Frame(0x080, b""),)
    assert ctrl.heartbeat_frame(0, 0) == Frame(0x77F, b"\x05")  # master id 127, OPERATIONAL


def test_tpdo_and_emcy_bytes_by_hand():
    from smcd.protocol import DriveState, Frame, JointState, StatusBits

    ctrl, drive = _pair()
    # increments per joint radian: 4096 * 9 / 2 pi = 5867.09; 0.5 rad -> 2933.54 -> 2934 =
    # 0x00000B76; -1.25 rad/s -> -7333.86 -> -7334 = 0xFFFFE35A
    tpdo1 = Frame(0x182, bytes.fromhex("760b00005ae3ffff"))
    assert drive.encode_feedback(0, 0.5, -1.25) == tpdo1
    # statusword OPERATION ENABLED: 0x27 (bits 0, 1, 2, 5) | 0x10 voltage enabled | 0x200
    # remote = 0x0237; torque actual 0
    tpdo2 = Frame(0x282, bytes.fromhex("37020000"))
    assert drive.encode_status(0, DriveState.ENABLED) == tpdo2
    assert ctrl.decode(tpdo2) == (0, DriveState.ENABLED, 0, 0x0237)
    st = ctrl.decode(tpdo1)
    assert type(st) is JointState and st.status == StatusBits.ENABLED
    assert st.position == pytest.approx(2934 / (4096 * 9 / (2 * math.pi)), rel=1e-12)
    assert st.velocity == pytest.approx(-7334 / (4096 * 9 / (2 * math.pi)), rel=1e-12)
    # EMCY: error code 0x2310 (continuous over-current), error register 0x01, 5 zero bytes
    emcy = Frame(0x082, bytes.fromhex("1023010000000000"))
    assert drive.encode_emcy(0, 0x2310, 1) == emcy
    assert ctrl.decode(emcy) == (0, DriveState.FAULT, 0x2310, 1)
    # the statusword keeps the fault until a TPDO2 without the fault bit (0x0008) says reset
    fault_sw = Frame(0x282, bytes.fromhex("08020000"))
    assert ctrl.decode(fault_sw).state == DriveState.FAULT
    assert ctrl.decode(Frame(0x282, bytes.fromhex("40020000"))) == (
        0, DriveState.DISABLED, 0, 0x0240)  # SWITCH ON DISABLED: 0x40 | remote
    # heartbeat: OPERATIONAL keeps the state, PRE-OPERATIONAL (0x7F) is a disabled drive
    assert ctrl.decode(Frame(0x702, b"\x05")).state == DriveState.DISABLED
    assert ctrl.decode(Frame(0x702, b"\x7f")) == (0, DriveState.DISABLED, 0, 0x7F)


def test_wrong_frames_are_rejected_with_a_reason():
    from smcd.protocol import DecodeError, Frame, RejectReason

    ctrl, _ = _pair()
    for frame, reason in (
        (Frame(0x182, bytes(7)), RejectReason.WRONG_DLC),
        (Frame(0x183, bytes(8)), RejectReason.UNKNOWN_ID),  # node 3 is no joint
        (Frame(0x282, bytes.fromhex("ff7f0000")), RejectReason.OUT_OF_RANGE),  # no state
        (Frame(0x702, b"\x01"), RejectReason.OUT_OF_RANGE),  # no NMT state
        (Frame(0x582, bytes(8)), RejectReason.UNHANDLED),  # an SDO answer after start-up
        (Frame(0x182, bytes(8), is_extended_id=True), RejectReason.WRONG_FORMAT),
    ):
        with pytest.raises(DecodeError) as err:
            ctrl.decode(frame)
        assert err.value.reason == reason, frame
    # one TPDO1 per SYNC: a second one in the same cycle has a second sender
    ctrl.trigger_frames(1)
    ctrl.decode(Frame(0x182, bytes(8)))
    with pytest.raises(DecodeError) as err:
        ctrl.decode(Frame(0x182, bytes(8)))
    assert err.value.reason == RejectReason.SECOND_SOURCE
