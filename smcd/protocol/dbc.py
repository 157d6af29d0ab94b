"""Render the DBC description of the native profile (the shipped `smcd.dbc` is its output).

Regenerate after a layout change with:  python -m smcd.protocol.dbc > smcd/protocol/smcd.dbc
A unit test fails if the shipped file and this renderer disagree.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

from . import smcd_layout as L


class _Sig(NamedTuple):
    name: str
    start: int
    length: int
    signed: bool
    scale: str
    lo: str
    hi: str
    unit: str
    comment: str


def _u(name: str, start: int, length: int, comment: str, lo: int = 0, hi: int | None = None):
    hi = (1 << length) - 1 if hi is None else hi
    return _Sig(name, start, length, False, "1", str(lo), str(hi), "", comment)


_CTR = "rolling counter, +1 (mod 16) per frame of this id"
_CRC = (
    "CRC-8/SAE-J1850 (0x1D, init 0xFF, xorout 0xFF) over arbitration id (2 bytes LE) + bytes before"
)

_FEEDBACK_CRC = (
    "CRC-8/SAE-J1850 (0x1D, init 0xFF, xorout 0xFF) over arbitration id (2 bytes LE), the "
    "Cycle of the SMCD_Sync it answers (4 bytes LE, not sent) + bytes before"
)

_FEEDBACK = (
    _Sig(
        "Position", 0, 32, True, "0.000001", "-2147.483648", "2147.483647", "rad", "joint position"
    ),
    _Sig("Velocity", 32, 16, True, "0.001", "-32.768", "32.767", "rad/s", "joint velocity"),
    _u("Status", 48, 4, "bit0 ENABLED, bit1 FAULT, bit2 TORQUE_LIMITED, bit3 WARNING"),
    _u("Counter", 52, 4, _CTR),
    _u("CRC", 56, 8, _FEEDBACK_CRC),
)
_TORQUE = (
    _Sig("Torque", 0, 16, True, "0.01", "-327.68", "327.67", "Nm", "joint torque command"),
    _u("Enable", 16, 1, "1: apply torque, 0: drive output off"),
    _u("Mode", 17, 2, "0 TORQUE, 1 DAMPING (drive-side safe damping)", 0, 1),
    _u("Counter", 20, 4, _CTR),
    _u("CRC", 24, 8, _CRC),
)
_DRIVE_STATUS = (
    _u("FaultBits", 0, 16, "FaultBits: see docs/protocol.md"),
    _u("State", 16, 8, "0 DISABLED, 1 ENABLED, 2 FAULT, 3 BUSY", 0, 3),
    _u("Counter", 24, 4, _CTR),
    _u("CRC", 32, 8, _CRC),
)
_SYNC = (
    _u("Cycle", 0, 32, "control cycle counter, wraps at 2^32"),
    _u("CRC", 32, 8, _CRC),
)
_REQUEST = (
    _u("Request", 0, 8, "1 ARM, 2 DISARM, 3 FAULT_RESET", 1, 3),
    _u("NodeMask", 8, 16, "bit n addresses node id n"),
    _u("Counter", 24, 4, _CTR),
    _u("CRC", 32, 8, _CRC),
)
_CONTROLLER_STATUS = (
    _u("State", 0, 8, "0 INIT, 1 READY, 2 RUNNING, 3 FAULT, 4 STOPPED"),
    _u("FaultCode", 8, 16, "daemon fault code (0: none)"),
    _u("Counter", 24, 4, _CTR),
    _u("CRC", 32, 8, _CRC),
)


def messages(node_ids: Iterable[int] = range(L.MAX_NODES)):
    """(frame id, name, dlc, sender, comment, signals) for every native message."""
    out = [
        (
            L.ID_REQUEST,
            "SMCD_Request",
            L.REQUEST.size,
            "Controller",
            "fault-reset / arm request",
            _REQUEST,
        ),
        (L.ID_SYNC, "SMCD_Sync", L.SYNC.size, "Controller", "cycle start", _SYNC),
    ]
    for n in node_ids:
        out.append(
            (
                L.drive_status_id(n),
                f"SMCD_DriveStatus_N{n:02d}",
                L.DRIVE_STATUS.size,
                f"Drive{n:02d}",
                "drive status / emergency",
                _DRIVE_STATUS,
            )
        )
    for n in node_ids:
        out.append(
            (
                L.feedback_id(n),
                f"SMCD_Feedback_N{n:02d}",
                L.FEEDBACK.size,
                f"Drive{n:02d}",
                "joint feedback, sampled at SYNC",
                _FEEDBACK,
            )
        )
    for n in node_ids:
        out.append(
            (
                L.torque_id(n),
                f"SMCD_Torque_N{n:02d}",
                L.TORQUE.size,
                "Controller",
                "joint torque command",
                _TORQUE,
            )
        )
    out.append(
        (
            L.ID_CONTROLLER_STATUS,
            "SMCD_ControllerStatus",
            L.CONTROLLER_STATUS.size,
            "Controller",
            "controller heartbeat / status",
            _CONTROLLER_STATUS,
        )
    )
    return out


def render_dbc(node_ids: Iterable[int] = range(L.MAX_NODES)) -> str:
    node_ids = tuple(node_ids)
    lines = ['VERSION "smcd native profile 1"', "", "NS_ :", "", "BS_:", ""]
    nodes = ["Controller", *(f"Drive{n:02d}" for n in node_ids)]
    lines += ["BU_: " + " ".join(nodes), ""]
    comments = []
    for fid, name, dlc, sender, comment, sigs in messages(node_ids):
        lines.append(f"BO_ {fid} {name}: {dlc} {sender}")
        for s in sigs:
            sign = "-" if s.signed else "+"
            lines.append(
                f" SG_ {s.name} : {s.start}|{s.length}@1{sign} ({s.scale},0) "
                f'[{s.lo}|{s.hi}] "{s.unit}" Vector__XXX'
            )
            comments.append(f'CM_ SG_ {fid} {s.name} "{s.comment}";')
        lines.append("")
        comments.insert(0, f'CM_ BO_ {fid} "{comment}";')
    lines += comments
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(render_dbc(), end="")
