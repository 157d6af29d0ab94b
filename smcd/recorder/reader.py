"""Read an smcd recording back, including one whose writer was killed mid-run.

The file is read front to back with the mcap stream reader (what ``NonSeekingReader`` uses),
never through the summary section, so a file without summary or footer reads the same way.
Reading stops at the first record that is cut off or fails its CRC; everything before it is
returned and `Recovery` says how much that was and why reading stopped.
"""

from __future__ import annotations

import json
import logging
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import (
    Attachment,
    Channel,
    DataEnd,
    Footer,
    Message,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import StreamReader

from ..errors import SmcdError
from . import schemas as sc

logger = logging.getLogger(__name__)

try:
    from zstandard import ZstdError as _ZstdError
except ImportError:  # pragma: no cover - zstandard comes with mcap
    _ZstdError = McapError  # type: ignore[assignment,misc]

#: What a cut-off or corrupt tail raises inside the mcap reader: EndOfFile (an McapError),
#: struct.error on a short fixed field, ValueError (CRC mismatch, bad UTF-8), ZstdError, and
#: RuntimeError from lz4 on a truncated frame.
_TAIL_ERRORS = (McapError, struct.error, ValueError, EOFError, _ZstdError, RuntimeError)


class RecordingReadError(SmcdError):
    """The file is not an MCAP recording at all (bad magic, unreadable header)."""


@dataclass
class Recovery:
    """How much of a recording was readable."""

    messages: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    data_end_present: bool = False
    summary_present: bool = False  # a Statistics record, written only by a clean close
    footer_present: bool = False
    bytes_total: int = 0
    error: str | None = None  # why reading stopped early, None if the file was complete

    @property
    def complete(self) -> bool:
        """True when the file ends with a footer and nothing was cut off."""
        return self.footer_present and self.error is None

    @property
    def duration_s(self) -> float:
        if self.first_log_time_ns is None or self.last_log_time_ns is None:
            return 0.0
        return (self.last_log_time_ns - self.first_log_time_ns) / 1e9

    def describe(self) -> str:
        if self.complete:
            return f"complete: {self.messages} messages, {self.duration_s:.3f} s"
        return (
            f"truncated: recovered {self.messages} messages, {self.duration_s:.3f} s "
            f"(no {'summary' if not self.summary_present else 'footer'}; stopped: {self.error})"
        )


class RecordingReader:
    """Iterate the messages of a recording in file order, stopping at a damaged tail.

    After iterating, `recovery` holds the counts; `schemas`, `channels`, `metadata` and
    `attachments` hold what was seen. One pass only (the source may be a pipe).
    """

    def __init__(self, source: str | os.PathLike[str] | IO[bytes]) -> None:
        self._owns = isinstance(source, (str, os.PathLike))
        self._stream: IO[bytes] = (open(source, "rb")  # noqa: SIM115 (closed in close())
                                   if isinstance(source, (str, os.PathLike)) else source)
        self.recovery = Recovery()
        try:
            self.recovery.bytes_total = os.fstat(self._stream.fileno()).st_size
        except (OSError, AttributeError, ValueError):
            self.recovery.bytes_total = 0
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, Attachment] = {}
        self._spent = False

    def close(self) -> None:
        if self._owns:
            self._stream.close()

    def __enter__(self) -> RecordingReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def messages(self) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """Yield (schema, channel, message) for every message that was written whole."""
        if self._spent:
            raise RuntimeError("a RecordingReader can be iterated once")
        self._spent = True
        rec = self.recovery
        records = StreamReader(self._stream, validate_crcs=True).records
        first = True
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except _TAIL_ERRORS as err:
                if first:
                    raise RecordingReadError(f"not a readable MCAP file: {err}") from err
                rec.error = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
                logger.warning("recording cut off after %d messages: %s", rec.messages, rec.error)
                break
            first = False
            if isinstance(record, Message):
                channel = self.channels.get(record.channel_id)
                if channel is None:
                    rec.error = f"message on unknown channel {record.channel_id}"
                    break
                rec.messages += 1
                t = record.log_time
                if rec.first_log_time_ns is None or t < rec.first_log_time_ns:
                    rec.first_log_time_ns = t
                if rec.last_log_time_ns is None or t > rec.last_log_time_ns:
                    rec.last_log_time_ns = t
                yield self.schemas.get(channel.schema_id), channel, record
            elif isinstance(record, Schema):
                self.schemas[record.id] = record
            elif isinstance(record, Channel):
                self.channels[record.id] = record
            elif isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment):
                self.attachments[record.name] = record
            elif isinstance(record, DataEnd):
                rec.data_end_present = True
            elif isinstance(record, Statistics):
                rec.summary_present = True
            elif isinstance(record, Footer):
                rec.footer_present = True


# -- typed arrays for reports ---------------------------------------------------------------
FRAME_DTYPE = np.dtype(
    [
        ("t_ns", np.int64),
        ("tx", np.bool_),
        ("arbitration_id", np.uint32),
        ("is_extended_id", np.bool_),
        ("is_remote_frame", np.bool_),
        ("is_error_frame", np.bool_),
        ("is_fd", np.bool_),
        ("bitrate_switch", np.bool_),
        ("error_state_indicator", np.bool_),
        ("dlc", np.uint8),
        ("data", np.uint8, (64,)),
    ]
)


@dataclass
class JointStates:
    """foxglove.JointStates as arrays: `t_ns` (N,), others (N, joints), NaN where absent."""

    names: tuple[str, ...]
    t_ns: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass
class ControllerTrace:
    """smcd.Controller as arrays: `t_ns`, `cycle` (N,), `state` (N,) str, each array (N, joints)."""

    joint_names: tuple[str, ...]
    t_ns: np.ndarray
    cycle: np.ndarray
    state: np.ndarray
    arrays: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name]


@dataclass(frozen=True)
class LogEntry:
    t_ns: int
    level: int
    message: str
    name: str
    file: str
    line: int


@dataclass
class Recording:
    """Everything recovered from one file, as numpy arrays per channel."""

    recovery: Recovery
    frames: dict[str, np.ndarray] = field(default_factory=dict)  # bus -> FRAME_DTYPE array
    joint_states: JointStates | None = None
    controller: ControllerTrace | None = None
    logs: list[LogEntry] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    topics: dict[str, tuple[str, str]] = field(default_factory=dict)  # topic -> (schema, enc)
    counts: dict[str, int] = field(default_factory=dict)  # topic -> messages


def _frame_row(d: dict[str, Any], t_ns: int) -> tuple[Any, ...]:
    data = np.zeros(64, np.uint8)
    payload = d["data"]
    data[: len(payload)] = payload
    return (
        t_ns,
        d["direction"] == "tx",
        d["arbitration_id"],
        d["is_extended_id"],
        d["is_remote_frame"],
        d["is_error_frame"],
        d["is_fd"],
        d["bitrate_switch"],
        d.get("error_state_indicator", False),
        d["dlc"],
        data,
    )


def _floats(values: list[Any]) -> list[float]:
    return [np.nan if v is None else v for v in values]


def read_recording(source: str | os.PathLike[str] | IO[bytes]) -> Recording:
    """Read a recording (complete or cut off) into per-channel numpy arrays."""
    frames: dict[str, list[tuple[Any, ...]]] = {}
    js_t: list[int] = []
    js_rows: list[tuple[list[float], list[float], list[float]]] = []
    js_names: tuple[str, ...] = ()
    ct_t: list[int] = []
    ct_cycle: list[int] = []
    ct_state: list[str] = []
    ct_rows: dict[str, list[list[float]]] = {name: [] for name in sc.CONTROLLER_ARRAYS}
    ct_names: tuple[str, ...] = ()
    logs: list[LogEntry] = []
    topics: dict[str, tuple[str, str]] = {}
    counts: dict[str, int] = {}
    with RecordingReader(source) as reader:
        for schema, channel, message in reader.messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if topic not in topics:
                topics[topic] = (schema.name if schema else "", channel.message_encoding)
            if channel.message_encoding != sc.MESSAGE_ENCODING or schema is None:
                continue
            name = schema.name
            d = json.loads(message.data)
            if name == sc.FRAME_SCHEMA_NAME:
                bus = channel.metadata.get("bus", d["bus"])
                frames.setdefault(bus, []).append(_frame_row(d, message.log_time))
            elif name == sc.JOINT_STATES_SCHEMA_NAME:
                joints = d["joints"]
                names = tuple(j["name"] for j in joints)
                if not js_names:
                    js_names = names
                if names != js_names:
                    logger.warning("joint names changed at %d; skipped", message.log_time)
                    continue
                js_t.append(message.log_time)
                js_rows.append(
                    (
                        [j.get("position", np.nan) for j in joints],
                        [j.get("velocity", np.nan) for j in joints],
                        [j.get("effort", np.nan) for j in joints],
                    )
                )
            elif name == sc.CONTROLLER_SCHEMA_NAME:
                if not ct_names:
                    ct_names = tuple(d.get("joint_names", ()))
                ct_t.append(message.log_time)
                ct_cycle.append(d["cycle"])
                ct_state.append(d["state"])
                for key in sc.CONTROLLER_ARRAYS:
                    ct_rows[key].append(_floats(d[key]))
            elif name == sc.LOG_SCHEMA_NAME:
                logs.append(
                    LogEntry(
                        message.log_time,
                        d["level"],
                        d["message"],
                        d["name"],
                        d["file"],
                        d["line"],
                    )
                )
        recording = Recording(
            recovery=reader.recovery,
            metadata=reader.metadata,
            attachments={k: a.data for k, a in reader.attachments.items()},
            topics=topics,
            counts=counts,
            logs=logs,
        )
    recording.frames = {bus: np.array(rows, dtype=FRAME_DTYPE) for bus, rows in frames.items()}
    if js_t:
        arr = np.array(js_rows, dtype=np.float64)  # (N, 3, joints)
        recording.joint_states = JointStates(
            js_names, np.array(js_t, np.int64), arr[:, 0], arr[:, 1], arr[:, 2]
        )
    if ct_t:
        recording.controller = ControllerTrace(
            ct_names,
            np.array(ct_t, np.int64),
            np.array(ct_cycle, np.int64),
            np.array(ct_state),
            {k: np.array(v, np.float64) for k, v in ct_rows.items()},
        )
    return recording
