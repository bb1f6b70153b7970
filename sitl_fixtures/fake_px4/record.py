"""The wire record: every MAVLink message that crossed the fake's socket, with monotonic times.

Tests query it ("the setpoints received while in OFFBOARD", "the capture's position"). It is a
bounded ring buffer, safe to read from any thread while the autopilot writes it.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Iterable

Ned = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One message on the wire. ``accepted`` is False for frames dropped by the signing check."""

    t_s: float  # time.monotonic() when it left or was handled
    direction: str  # "in" (to the vehicle) or "out" (from it)
    msg_type: str  # pymavlink type name, e.g. "SET_POSITION_TARGET_LOCAL_NED"
    fields: dict[str, Any]
    src_system: int
    src_component: int
    signed: bool  # carried a signature (incoming: a valid one)
    vehicle_mode: str  # the fake's mode at that moment
    armed: bool
    accepted: bool = True


@dataclass(frozen=True, slots=True)
class CommandRecord:
    """A COMMAND_LONG/COMMAND_INT addressed to the fake, with the result it answered."""

    t_s: float
    command: int  # MAV_CMD id
    name: str  # e.g. "MAV_CMD_COMPONENT_ARM_DISARM"
    params: tuple[float, ...]  # param1..param7 (COMMAND_INT: x, y as sent, z)
    frame: str  # "COMMAND_LONG" or "COMMAND_INT"
    src_system: int
    src_component: int
    target_component: int
    result: int  # MAV_RESULT
    result_name: str  # e.g. "MAV_RESULT_ACCEPTED"
    vehicle_mode: str  # mode when the command arrived
    armed: bool
    detail: str = ""  # the STATUSTEXT sent with a refusal


@dataclass(frozen=True, slots=True)
class CaptureRecord:
    """A photo the fake took: the vehicle and gimbal at that moment, and what it reported."""

    t_s: float
    camera: str  # "trigger" or "mavlink"
    image_index: int
    position_ned_m: Ned
    yaw_deg: float
    gimbal_pitch_deg: float
    gimbal_yaw_deg: float  # relative to the vehicle heading
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    relative_alt_m: float
    attitude_q: tuple[float, float, float, float]  # camera orientation in NED (w, x, y, z)
    file_url: str
    time_boot_ms: int
    estimate_ned_m: Ned | None = None  # the position estimate the geotag carries (truth + hover wander)


@dataclass(slots=True)
class WireRecord:
    """Bounded, thread-safe record of messages, commands and captures."""

    size: int = 200_000
    _messages: deque = field(init=False)
    _commands: deque = field(init=False)
    _captures: list = field(init=False, default_factory=list)
    _lock: threading.Lock = field(init=False, default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self._messages = deque(maxlen=self.size)
        self._commands = deque(maxlen=self.size)

    # -- writing (the autopilot thread) --
    def add_message(self, msg: RecordedMessage) -> None:
        with self._lock:
            self._messages.append(msg)

    def add_command(self, cmd: CommandRecord) -> None:
        with self._lock:
            self._commands.append(cmd)

    def add_capture(self, cap: CaptureRecord) -> None:
        with self._lock:
            self._captures.append(cap)

    # -- reading (tests) --
    def messages(
        self,
        msg_type: str | Iterable[str] | None = None,
        direction: str | None = None,
        since_s: float | None = None,
    ) -> list[RecordedMessage]:
        """Messages, oldest first, filtered by type name(s), direction and monotonic start time."""
        types = {msg_type} if isinstance(msg_type, str) else (set(msg_type) if msg_type is not None else None)
        with self._lock:
            snapshot = list(self._messages)
        return [
            m
            for m in snapshot
            if (types is None or m.msg_type in types)
            and (direction is None or m.direction == direction)
            and (since_s is None or m.t_s >= since_s)
        ]

    def setpoints_in_offboard(self, since_s: float | None = None) -> list[RecordedMessage]:
        """SET_POSITION_TARGET_LOCAL_NED received (and accepted) while the vehicle was in OFFBOARD."""
        return [
            m
            for m in self.messages("SET_POSITION_TARGET_LOCAL_NED", "in", since_s)
            if m.accepted and m.vehicle_mode == "OFFBOARD"
        ]

    def commands(self, command: int | None = None, since_s: float | None = None) -> list[CommandRecord]:
        """Commands addressed to the fake with the result it answered, oldest first."""
        with self._lock:
            snapshot = list(self._commands)
        return [c for c in snapshot if (command is None or c.command == command) and (since_s is None or c.t_s >= since_s)]

    def captures(self) -> list[CaptureRecord]:
        """Photos taken, oldest first."""
        with self._lock:
            return list(self._captures)

    def statustexts(self) -> list[str]:
        """Texts of the STATUSTEXT messages sent, chunks joined."""
        texts: list[str] = []
        open_chunks: dict[int, int] = {}  # id -> index in texts
        for m in self.messages("STATUSTEXT", "out"):
            text, text_id = m.fields["text"], m.fields.get("id", 0)
            if text_id and text_id in open_chunks and m.fields.get("chunk_seq", 0) > 0:
                texts[open_chunks[text_id]] += text
            else:
                if text_id:
                    open_chunks[text_id] = len(texts)
                texts.append(text)
        return texts

    def clear(self) -> None:
        with self._lock:
            self._messages.clear()
            self._commands.clear()
            self._captures.clear()
