"""What every capability module of the fake PX4 shares: the MAVLink dialect, result codes, and
the declarations a capability makes (message handlers, streams, one-shot messages, commands).

Each capability is a mixin class of ``FakePX4`` (one per protocol, like MAVSDK's plugins). It
declares, as class attributes naming its own methods:

- ``HANDLERS``: incoming message type -> ``method(msg, now)``;
- ``STREAMS``: streamed message name -> ``method(now) -> message`` (rates in ``telemetry``);
- ``MESSAGES``: message name sent once on MAV_CMD_REQUEST_MESSAGE -> ``method(now) -> message``;
- ``COMMANDS``: MAV_CMD id -> ``method(params, src, now, after) -> (MAV_RESULT, text)`` for
  commands addressed to the autopilot (``after`` collects sends that follow the ACK).

``FakePX4`` merges the declarations of all its bases (``collect``).
"""

from __future__ import annotations

import math
import os
from typing import Any, Callable

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

M = mavlink
ACCEPTED = M.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = M.MAV_RESULT_DENIED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
FAILED = M.MAV_RESULT_FAILED

Src = tuple[int, int]  # (sysid, compid) of a sender
After = list[Callable[[], None]]
CommandOutcome = tuple[int, str]  # (MAV_RESULT, STATUSTEXT or "")


def pint(value: float) -> int:
    """A command parameter as an integer; NaN (\"unset\" in MAVLink) and inf read as 0."""
    return int(round(value)) if math.isfinite(value) else 0


def collect(cls: type, attr: str) -> dict[Any, Callable[..., Any]]:
    """Merge the ``attr`` declarations (key -> method name) of ``cls``'s bases into key -> function."""
    merged: dict[Any, Callable[..., Any]] = {}
    for base in reversed(cls.__mro__):
        for key, name in base.__dict__.get(attr, {}).items():
            merged[key] = getattr(cls, name)
    return merged
