"""Profile registry and factories taking plain parameters (not a config object)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from . import smcd_layout
from .odrive import MAX_NODE_ID as ODRIVE_MAX_NODE_ID
from .odrive import OdriveController, OdriveDrive
from .profile import ControllerProfile, DriveProfile, JointMapping
from .smcd_native import SmcdController, SmcdDrive


class ProfileEntry(NamedTuple):
    controller: type
    drive: type
    uses_mappings: bool
    max_node_id: int


PROFILES: Mapping[str, ProfileEntry] = {
    "smcd": ProfileEntry(SmcdController, SmcdDrive, False, smcd_layout.NODE_MASK),
    "odrive": ProfileEntry(OdriveController, OdriveDrive, True, ODRIVE_MAX_NODE_ID),
}


def _entry(name: str) -> ProfileEntry:
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(
            f"unknown profile {name!r}; known: {', '.join(sorted(PROFILES))}"
        ) from None


def make_controller(
    name: str,
    node_ids: Sequence[int],
    mappings: Sequence[JointMapping] | None = None,
    **options: Any,
) -> ControllerProfile:
    """Controller role of profile `name`. `options` are the profile's keyword parameters
    (smcd: max_counter_delta, heartbeat_hz, status_hz, answer_window; odrive: firmware,
    feedback, heartbeat_hz, answer_window). `mappings` is only meaningful for profiles that
    convert to motor space."""
    entry = _entry(name)
    if entry.uses_mappings:
        return entry.controller(node_ids, mappings, **options)
    _reject_mappings(name, mappings)
    return entry.controller(node_ids, **options)


def make_drive(
    name: str,
    node_ids: Sequence[int],
    mappings: Sequence[JointMapping] | None = None,
    **options: Any,
) -> DriveProfile:
    """Drive (emulator) role of profile `name` (smcd: max_counter_delta; odrive: firmware)."""
    entry = _entry(name)
    if entry.uses_mappings:
        return entry.drive(node_ids, mappings, **options)
    _reject_mappings(name, mappings)
    return entry.drive(node_ids, **options)


def _reject_mappings(name: str, mappings: Sequence[JointMapping] | None) -> None:
    if mappings is not None and any(m != JointMapping() for m in mappings):
        raise ValueError(f"profile {name!r} is joint-space on the wire: no joint mappings")
