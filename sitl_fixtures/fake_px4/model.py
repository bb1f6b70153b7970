"""The vehicle and gimbal model (pure functions): limited-speed, limited-acceleration tracking.

Positions are PX4 local NED metres about the estimator's origin; the ground is flat at
``ground_z_m`` (home's z; larger z is lower). Yaw is heading from north in degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
EARTH_RADIUS_M = 6_371_000.0  # CONSTANTS_RADIUS_OF_EARTH (PX4 src/lib/geo/geo.h)


@dataclass(frozen=True, slots=True)
class Limits:
    """Speed and acceleration limits of the position controller."""

    max_speed_m_s: float
    max_climb_m_s: float
    max_descent_m_s: float
    max_accel_m_s2: float
    max_yaw_rate_deg_s: float


@dataclass(frozen=True, slots=True)
class Target:
    """What the controller tracks: per axis a position or a velocity (None = keep zero velocity)."""

    position: tuple[float | None, float | None, float | None]
    velocity: tuple[float | None, float | None, float | None] = (None, None, None)
    yaw_deg: float | None = None
    yaw_rate_deg_s: float | None = None
    climb_limit_m_s: float | None = None  # tighter vertical limits for takeoff and landing
    descent_limit_m_s: float | None = None


POSITION_GAIN_PER_S = 2.0
WANDER_DAMPING = 0.7
YAW_GAIN_PER_S = 3.0


def wrap_deg(angle: float) -> float:
    """Wrap an angle to [-180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0


def _approach_speed(distance_m: float, max_speed: float, accel: float) -> float:
    """Speed toward a point that can still stop there: min(v_max, k*d, sqrt(2*a*d))."""
    return min(max_speed, POSITION_GAIN_PER_S * distance_m, math.sqrt(2.0 * accel * distance_m))


def desired_velocity(pos: Vec3, target: Target, limits: Limits) -> Vec3:
    """The velocity the position controller asks for, within the speed limits."""
    vx, vy, vz = target.velocity
    px, py, pz = target.position
    # horizontal: a position target on both axes is tracked as a vector (straight line)
    if px is not None and py is not None:
        ex, ey = px - pos[0], py - pos[1]
        dist = math.hypot(ex, ey)
        speed = _approach_speed(dist, limits.max_speed_m_s, limits.max_accel_m_s2)
        dvx, dvy = (ex / dist * speed, ey / dist * speed) if dist > 1e-9 else (0.0, 0.0)
    else:
        dvx = _axis(pos[0], px, vx, limits.max_speed_m_s, limits.max_accel_m_s2)
        dvy = _axis(pos[1], py, vy, limits.max_speed_m_s, limits.max_accel_m_s2)
    h = math.hypot(dvx, dvy)
    if h > limits.max_speed_m_s:
        dvx, dvy = dvx / h * limits.max_speed_m_s, dvy / h * limits.max_speed_m_s
    climb = min(limits.max_climb_m_s, target.climb_limit_m_s or math.inf)
    descent = min(limits.max_descent_m_s, target.descent_limit_m_s or math.inf)
    dvz = _axis(pos[2], pz, vz, max(climb, descent), limits.max_accel_m_s2)
    dvz = max(-climb, min(descent, dvz))
    return (dvx, dvy, dvz)


def _axis(p: float, target_p: float | None, target_v: float | None, vmax: float, accel: float) -> float:
    if target_p is not None:
        e = target_p - p
        return math.copysign(_approach_speed(abs(e), vmax, accel), e)
    if target_v is not None:
        return max(-vmax, min(vmax, target_v))
    return 0.0


def step_translation(pos: Vec3, vel: Vec3, target: Target, limits: Limits, dt_s: float, ground_z_m: float = 0.0) -> tuple[Vec3, Vec3]:
    """One control step: velocity moves toward the desired one at most max_accel*dt, then integrates.

    The ground (z >= ground_z_m) stops any descent.
    """
    want = desired_velocity(pos, target, limits)
    dv = tuple(w - v for w, v in zip(want, vel))
    norm = math.sqrt(sum(d * d for d in dv))
    max_dv = limits.max_accel_m_s2 * dt_s
    if norm > max_dv:
        dv = tuple(d / norm * max_dv for d in dv)
    new_vel = tuple(v + d for v, d in zip(vel, dv))
    new_pos = tuple(p + v * dt_s for p, v in zip(pos, new_vel))
    if new_pos[2] >= ground_z_m:
        new_pos = (new_pos[0], new_pos[1], ground_z_m)
        new_vel = (new_vel[0], new_vel[1], min(new_vel[2], 0.0))
    return new_pos, new_vel  # type: ignore[return-value]


def step_wander(offset_m: float, rate_m_s: float, std_m: float, period_s: float, dt_s: float, gauss: float) -> tuple[float, float]:
    """One step of a noise-driven damped oscillator x'' + 2 zeta w x' + w^2 x = sigma xi (w = 2 pi /
    period, zeta = 0.7), whose stationary standard deviation is ``std_m`` (sigma^2 = 4 zeta w^3 std^2)
    and that of its rate w * std_m. ``gauss`` is a standard normal draw. Returns (offset, rate)."""
    if std_m <= 0.0:
        return 0.0, 0.0
    w = 2.0 * math.pi / period_s
    sigma = math.sqrt(4.0 * WANDER_DAMPING * w**3) * std_m
    accel = -2.0 * WANDER_DAMPING * w * rate_m_s - w * w * offset_m + sigma * gauss / math.sqrt(dt_s)
    rate = rate_m_s + accel * dt_s
    return offset_m + rate * dt_s, rate


def point_in_polygon(point: tuple[float, float], polygon: list[tuple[float, float]]) -> bool:
    """Whether (x, y) is inside a simple polygon (even-odd ray casting; the edge counts as inside
    only by floating-point chance)."""
    x, y = point
    inside = False
    n = len(polygon)
    for i in range(n):
        (x1, y1), (x2, y2) = polygon[i], polygon[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def step_yaw(yaw_deg: float, target: Target, limits: Limits, dt_s: float) -> tuple[float, float]:
    """Yaw toward the target heading (or at the target rate) within the yaw-rate limit -> (yaw, rate)."""
    if target.yaw_deg is not None:
        rate = YAW_GAIN_PER_S * wrap_deg(target.yaw_deg - yaw_deg)
    elif target.yaw_rate_deg_s is not None:
        rate = target.yaw_rate_deg_s
    else:
        rate = 0.0
    rate = max(-limits.max_yaw_rate_deg_s, min(limits.max_yaw_rate_deg_s, rate))
    return wrap_deg(yaw_deg + rate * dt_s), rate


def step_toward(value: float, target: float, rate_per_s: float, dt_s: float) -> float:
    """Move ``value`` toward ``target`` at ``rate_per_s`` (inf: jump)."""
    step = rate_per_s * dt_s
    if abs(target - value) <= step:
        return target
    return value + math.copysign(step, target - value)


def ned_to_global(ned: Vec3, home_lat_deg: float, home_lon_deg: float, home_alt_m: float) -> tuple[float, float, float]:
    """Local NED -> (lat_deg, lon_deg, alt_m AMSL), flat-earth around home (as PX4's map_projection)."""
    lat = home_lat_deg + math.degrees(ned[0] / EARTH_RADIUS_M)
    lon = home_lon_deg + math.degrees(ned[1] / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))))
    return lat, lon, home_alt_m - ned[2]


def global_to_ned(lat_deg: float, lon_deg: float, alt_m: float, ref_lat_deg: float, ref_lon_deg: float, ref_alt_m: float) -> Vec3:
    """(lat, lon, alt AMSL) -> local NED about a reference, the inverse of ``ned_to_global``."""
    north = math.radians(lat_deg - ref_lat_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - ref_lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(ref_lat_deg))
    return north, east, ref_alt_m - alt_m


def euler_to_quaternion(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles -> quaternion (w, x, y, z), the MAVLink convention."""
    r, p, y = (math.radians(a) / 2.0 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """Quaternion (w, x, y, z) -> ZYX Euler (roll, pitch, yaw) in degrees."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)
