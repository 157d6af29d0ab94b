"""The codec's own frame type; the bus module converts to and from `can.Message`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True, slots=True)
class Frame:
    """One CAN frame as the codec sees it (field names follow python-can's `Message`).

    `is_remote_frame` is needed for ODrive's RTR-requested messages; it defaults to False.
    `bus` is the index of the bus the frame is on, in the arm's bus list (`bus` first, then
    `buses`): a profile of one bus leaves it 0, the bus group (`group.py`) sets it, and the
    bus set sends each frame on its bus and tags what it receives. An FD frame goes out with
    bit-rate switching.
    """

    arbitration_id: int
    data: bytes
    is_extended_id: bool = False
    is_fd: bool = False
    is_remote_frame: bool = False
    bus: int = 0


class FrameShape(NamedTuple):
    """What the bus-load calculation needs to know about a frame."""

    payload_len: int
    extended: bool = False
    fd: bool = False
