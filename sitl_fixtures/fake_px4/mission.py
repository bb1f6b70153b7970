"""The MAVLink mission protocol, for the geofence (MAV_MISSION_TYPE_FENCE: inclusion polygons)
and, answered empty, the plain mission and rally point lists.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT per item (re-requested when an item does not come)
-> MISSION_ITEM_INT -> MISSION_ACK. Download: MISSION_REQUEST_LIST -> MISSION_COUNT ->
MISSION_REQUEST_INT -> MISSION_ITEM_INT -> the client's MISSION_ACK. A plain mission or rally
list always downloads as MISSION_COUNT 0, so a ground station's connect-time download
(QGroundControl asks for all three) completes; an upload of a non-empty mission is
MAV_MISSION_UNSUPPORTED (the fake flies no missions). The breach check is in ``navigator``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

from .common import M
from .model import global_to_ned, point_in_polygon

log = logging.getLogger(__name__)

FENCE = M.MAV_MISSION_TYPE_FENCE
INCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
REQUEST_RETRY_S = 0.5  # PX4's mavlink_mission re-requests a missing item after a timeout
REQUEST_TRIES = 5


@dataclass(slots=True)
class _Upload:
    """A fence upload in progress: who sends it, how many items, what came so far."""

    src: tuple[int, int]
    count: int
    items: list[Any] = field(default_factory=list)
    requested_at: float = 0.0
    tries: int = 0


class Mission:
    """Mission protocol: the geofence (mixin of ``FakePX4``)."""

    HANDLERS = {
        "MISSION_COUNT": "_on_mission_count",
        "MISSION_ITEM_INT": "_on_mission_item_int",
        "MISSION_REQUEST_LIST": "_on_mission_request_list",
        "MISSION_REQUEST_INT": "_on_mission_request_int",
        "MISSION_REQUEST": "_on_mission_request_int",  # the deprecated form; answered with the _INT item
        "MISSION_CLEAR_ALL": "_on_mission_clear_all",
        "MISSION_ACK": "_on_mission_ack",
    }

    def _reset_mission(self) -> None:
        """A boot keeps the fence (PX4 stores it in its dataman); only a transfer is dropped."""
        if not hasattr(self, "_fence_items"):
            self._fence_items: list[Any] = []
            self._fence_polygons: list[list[tuple[float, float]]] = []
        self._fence_upload: _Upload | None = None

    def _fence_polygons_ned(self) -> list[list[tuple[float, float]]]:
        """The inclusion polygons in local (north, east) metres about the EKF origin."""
        return self._fence_polygons

    # ------------------------------------------------------------------ upload
    def _on_mission_count(self, msg: Any, now: float) -> None:
        if self._addressed(msg.target_system, msg.target_component) != "autopilot":
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type != FENCE:
            result = M.MAV_MISSION_ACCEPTED if msg.count == 0 else M.MAV_MISSION_UNSUPPORTED
            self._send(self._mav.mission_ack_encode(*src, result, msg.mission_type), now)
            return
        if msg.count == 0:
            self._set_fence([], now)
            self._send(self._mav.mission_ack_encode(*src, M.MAV_MISSION_ACCEPTED, FENCE), now)
            return
        self._fence_upload = _Upload(src, msg.count)
        self._request_fence_item(now)

    def _request_fence_item(self, now: float) -> None:
        up = self._fence_upload
        assert up is not None
        up.requested_at, up.tries = now, up.tries + 1
        self._send(self._mav.mission_request_int_encode(*up.src, len(up.items), FENCE), now)

    def _on_mission_item_int(self, msg: Any, now: float) -> None:
        up = self._fence_upload
        if up is None or msg.mission_type != FENCE or self._addressed(msg.target_system, msg.target_component) != "autopilot":
            return
        if msg.seq != len(up.items):
            return  # a duplicate or out of order: the pending request stands
        error = None
        if msg.command != INCLUSION:
            error = M.MAV_MISSION_UNSUPPORTED  # only inclusion polygons are modelled
        elif msg.frame not in GLOBAL_FRAMES:
            error = M.MAV_MISSION_UNSUPPORTED_FRAME
        elif round(msg.param1) < 3:
            error = M.MAV_MISSION_INVALID_PARAM1  # a polygon needs at least 3 vertices
        if error is not None:
            self._fence_upload = None
            self._send(self._mav.mission_ack_encode(*up.src, error, FENCE), now)
            return
        up.items.append(msg)
        up.tries = 0
        if len(up.items) < up.count:
            self._request_fence_item(now)
            return
        self._fence_upload = None
        polygons = self._polygons_of(up.items)
        if polygons is None:
            self._send(self._mav.mission_ack_encode(*up.src, M.MAV_MISSION_INVALID_SEQUENCE, FENCE), now)
            return
        self._set_fence(up.items, now, polygons)
        self._send(self._mav.mission_ack_encode(*up.src, M.MAV_MISSION_ACCEPTED, FENCE), now)

    def _polygons_of(self, items: list[Any]) -> list[list[tuple[float, float]]] | None:
        """Group vertices into polygons by their param1 (vertex count); None when inconsistent."""
        lat0, lon0, alt0 = self._origin()
        polygons: list[list[tuple[float, float]]] = []
        i = 0
        while i < len(items):
            n = round(items[i].param1)
            group = items[i : i + n]
            if len(group) != n or any(round(v.param1) != n for v in group):
                return None
            polygons.append([global_to_ned(v.x * 1e-7, v.y * 1e-7, alt0, lat0, lon0, alt0)[:2] for v in group])
            i += n
        return polygons

    def _set_fence(self, items: list[Any], now: float, polygons: list[list[tuple[float, float]]] | None = None) -> None:
        self._fence_items = list(items)
        self._fence_polygons = polygons if polygons is not None else []
        if not self._fence_polygons:
            return
        self._statustext(M.MAV_SEVERITY_INFO, "Geofence imported", now)
        hx, hy, _ = self._home_ned
        if not any(point_in_polygon((hx, hy), poly) for poly in self._fence_polygons):
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Geofence invalid, doesn't contain Home position", now)

    def _retry_mission_requests(self, now: float) -> None:
        up = self._fence_upload
        if up is None or now - up.requested_at < REQUEST_RETRY_S:
            return
        if up.tries >= REQUEST_TRIES:
            self._fence_upload = None
            self._send(self._mav.mission_ack_encode(*up.src, M.MAV_MISSION_OPERATION_CANCELLED, FENCE), now)
            return
        self._request_fence_item(now)

    def _on_mission_clear_all(self, msg: Any, now: float) -> None:
        if self._addressed(msg.target_system, msg.target_component) != "autopilot":
            return
        if msg.mission_type in (FENCE, M.MAV_MISSION_TYPE_ALL):
            self._set_fence([], now)
        self._send(self._mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_ACCEPTED, msg.mission_type), now)

    # ------------------------------------------------------------------ download
    def _on_mission_request_list(self, msg: Any, now: float) -> None:
        if self._addressed(msg.target_system, msg.target_component) != "autopilot":
            return
        count = len(self._fence_items) if msg.mission_type == FENCE else 0
        self._send(self._mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), count, msg.mission_type), now)

    def _on_mission_request_int(self, msg: Any, now: float) -> None:
        if self._addressed(msg.target_system, msg.target_component) != "autopilot":
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.mission_type != FENCE or not 0 <= msg.seq < len(self._fence_items):
            self._send(self._mav.mission_ack_encode(*src, M.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type), now)
            return
        v = self._fence_items[msg.seq]
        self._send(self._mav.mission_item_int_encode(
            *src, msg.seq, v.frame, v.command, 0, 1, v.param1, v.param2, v.param3, v.param4, v.x, v.y, v.z, FENCE), now)

    def _on_mission_ack(self, msg: Any, now: float) -> None:
        """The client's ACK that ends a download; nothing to do."""
