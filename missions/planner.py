"""Pure path planning: the polyline to a target and the setpoint moving along it.

The path from where the setpoint is now to a target: climb (or descend) to the transit height,
transit horizontally to above/below the approach waypoint, go to the approach waypoint (the
target pushed ``approach_distance_m`` further out along the surface normal), then approach
along the normal. The streamed setpoint moves along it at no more than the envelope's maximum
speed and waits when it is more than ``lead_m`` ahead of the vehicle, so PX4 never sees a far
jump.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from missions.target import VehicleTarget

Ned = tuple[float, float, float]

_MIN_LEG_M = 1e-6


@dataclass(frozen=True, slots=True)
class Path:
    """A polyline with its arc length; ``approach_start_m``: where the approach leg begins."""

    waypoints: tuple[Ned, ...]
    approach_start_m: float
    cumulative_m: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        total, cumulative = 0.0, [0.0]
        for a, b in zip(self.waypoints, self.waypoints[1:]):
            total += math.dist(a, b)
            cumulative.append(total)
        object.__setattr__(self, "cumulative_m", tuple(cumulative))

    @property
    def length_m(self) -> float:
        return self.cumulative_m[-1]

    def point_at(self, s_m: float) -> Ned:
        """The point ``s_m`` along the path (clamped to its ends)."""
        if s_m <= 0.0:
            return self.waypoints[0]
        for i in range(1, len(self.waypoints)):
            if s_m <= self.cumulative_m[i]:
                a, b = self.waypoints[i - 1], self.waypoints[i]
                f = (s_m - self.cumulative_m[i - 1]) / (self.cumulative_m[i] - self.cumulative_m[i - 1])
                return (a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, a[2] + (b[2] - a[2]) * f)
        return self.waypoints[-1]


def _dedup(points: Sequence[Ned]) -> tuple[Ned, ...]:
    out = [points[0]]
    for p in points[1:]:
        if math.dist(p, out[-1]) > _MIN_LEG_M:
            out.append(p)
    return tuple(out)


def plan_path(start: Sequence[float], target: VehicleTarget, transit_altitude_m: float, approach_distance_m: float,
              home_down_m: float = 0.0) -> Path:
    """Transit at ``transit_altitude_m`` above home (whose local down is ``home_down_m``), then
    approach along the surface normal."""
    start_ned: Ned = (float(start[0]), float(start[1]), float(start[2]))
    goal = target.position_ned_m
    n = target.surface_normal_ned
    approach = (goal[0] + n[0] * approach_distance_m, goal[1] + n[1] * approach_distance_m, goal[2] + n[2] * approach_distance_m)
    transit_down = home_down_m - transit_altitude_m
    before_approach = _dedup(
        [start_ned, (start_ned[0], start_ned[1], transit_down), (approach[0], approach[1], transit_down), approach]
    )
    prefix = Path(before_approach, 0.0).length_m
    return Path(_dedup([*before_approach, goal]), prefix)


def advance(
    path: Path, s_m: float, vehicle_ned_m: Sequence[float], dt_s: float, max_speed_m_s: float, lead_m: float
) -> float:
    """The next arc length of the setpoint: at most ``max_speed_m_s * dt_s`` further, and only
    while the vehicle is within ``lead_m`` of the current setpoint."""
    if math.dist(path.point_at(s_m), vehicle_ned_m) > lead_m:
        return s_m
    return min(path.length_m, s_m + max_speed_m_s * max(0.0, dt_s))
