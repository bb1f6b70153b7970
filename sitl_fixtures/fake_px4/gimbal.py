"""PX4's own gimbal manager (gimbal protocol v2 on component 1, MNT_MODE_IN=4, SPEC 12) and the
simulated gimbal it drives."""

from __future__ import annotations

import math
from typing import Any

from .common import ACCEPTED, DENIED, M, After, CommandOutcome, Src, pint
from .model import euler_to_quaternion, quaternion_to_euler, step_toward, wrap_deg

GIMBAL_DEVICE_ID = 1  # a non-MAVLink gimbal driven by PX4's own manager
GIMBAL_CAPS = (
    M.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
    | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK
    | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
    | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW
    | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK
)


def gimbal_output_deg(pitch_deg: float, yaw_deg: float, range_pitch_deg: float, range_yaw_deg: float) -> tuple[float, float]:
    """The angles PX4's gimbal output reaches for a commanded (pitch, yaw): a pitch beyond +-90
    comes over the top (yaw turned 180), yaw wraps to [-180, 180), and each is clamped to half its
    MNT_RANGE_* (gimbal/output.cpp: +-45 deg of pitch by default). Measured on a SITL: -60 -> -45,
    -120 -> -45 with yaw -180, yaw 200 -> -160, -350 -> 10."""
    if pitch_deg < -90.0 or pitch_deg > 90.0:
        pitch_deg = math.copysign(180.0, pitch_deg) - pitch_deg
        yaw_deg += 180.0
    half_p, half_y = range_pitch_deg / 2.0, range_yaw_deg / 2.0
    return max(-half_p, min(half_p, pitch_deg)), max(-half_y, min(half_y, wrap_deg(yaw_deg)))


class Gimbal:
    """Gimbal manager and device (mixin of ``FakePX4``)."""

    HANDLERS = {
        "GIMBAL_MANAGER_SET_PITCHYAW": "_on_gimbal_set_pitchyaw",
        "GIMBAL_MANAGER_SET_ATTITUDE": "_on_gimbal_set_attitude",
    }
    STREAMS = {
        "GIMBAL_MANAGER_STATUS": "_gimbal_manager_status",
        "GIMBAL_DEVICE_ATTITUDE_STATUS": "_gimbal_device_attitude_status",
    }
    MESSAGES = {
        "GIMBAL_MANAGER_INFORMATION": "_gimbal_manager_information",
        "GIMBAL_DEVICE_INFORMATION": "_gimbal_device_information",
    }
    COMMANDS = {
        M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: "_cmd_gimbal_configure",
        M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: "_cmd_gimbal_pitchyaw",
    }

    def _reset_gimbal(self) -> None:
        self._gimbal_pitch = 0.0
        self._gimbal_yaw = 0.0
        self._gimbal_target = (0.0, 0.0)  # (pitch, yaw relative) or yaw earth when locked
        self._gimbal_yaw_lock = False
        self._gimbal_primary = (0, 0)
        self._gimbal_secondary = (0, 0)

    # ------------------------------------------------------------------ control
    def _cmd_gimbal_configure(self, p: tuple[float, ...], src: Src, now: float, after: After) -> CommandOutcome:
        def choose(current: tuple[int, int], sysid: float, compid: float) -> tuple[int, int]:
            code = pint(sysid)
            if code == -1:
                return current
            if code == -2:
                return src
            if code == -3:
                return (0, 0) if current == src else current
            return (max(code, 0), max(pint(compid), 0))

        self._gimbal_primary = choose(self._gimbal_primary, p[0], p[1])
        self._gimbal_secondary = choose(self._gimbal_secondary, p[2], p[3])
        return ACCEPTED, ""

    def _cmd_gimbal_pitchyaw(self, p: tuple[float, ...], src: Src, now: float, after: After) -> CommandOutcome:
        return self._gimbal_pitchyaw(p[0], p[1], pint(p[4]), src, now)

    def _on_gimbal_set_pitchyaw(self, msg: Any, now: float) -> None:
        if self._addressed(msg.target_system, msg.target_component) != "autopilot":
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        result, text = self._gimbal_pitchyaw(math.degrees(msg.pitch), math.degrees(msg.yaw), msg.flags, src, now)
        if result != ACCEPTED and text:
            self._statustext(M.MAV_SEVERITY_WARNING, text, now)

    def _on_gimbal_set_attitude(self, msg: Any, now: float) -> None:
        if self._addressed(msg.target_system, msg.target_component) != "autopilot":
            return
        if not all(math.isfinite(v) for v in msg.q):
            return
        _, pitch, yaw = quaternion_to_euler(tuple(msg.q))
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        result, text = self._gimbal_pitchyaw(pitch, yaw, msg.flags, src, now)
        if result != ACCEPTED and text:
            self._statustext(M.MAV_SEVERITY_WARNING, text, now)

    def _gimbal_pitchyaw(self, pitch_deg: float, yaw_deg: float, flags: int, src: Src, now: float) -> CommandOutcome:
        if self._gimbal_primary != (0, 0) and src not in (self._gimbal_primary, self._gimbal_secondary):
            return DENIED, "Gimbal: not in control"
        pitch = self._gimbal_target[0] if not math.isfinite(pitch_deg) else pitch_deg
        lock = bool(flags & (M.GIMBAL_MANAGER_FLAGS_YAW_LOCK | M.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME))
        yaw = self._gimbal_target[1] if not math.isfinite(yaw_deg) else yaw_deg
        # PX4 accepts any angle and its output clamps it (gimbal_output_deg); nothing is refused
        self._gimbal_target = (pitch, yaw)
        self._gimbal_yaw_lock = lock
        return ACCEPTED, ""

    def _step_gimbal(self, dt: float) -> None:
        if self._gimbal_stuck:
            return
        pitch_t, yaw_t = self._gimbal_target
        if self._gimbal_yaw_lock:
            yaw_t = yaw_t - self._yaw
        pitch_t, yaw_t = gimbal_output_deg(pitch_t, yaw_t, self._p("MNT_RANGE_PITCH"), self._p("MNT_RANGE_YAW"))
        rate = self.config.gimbal_rate_deg_s
        self._gimbal_pitch = step_toward(self._gimbal_pitch, pitch_t, rate, dt)
        self._gimbal_yaw = step_toward(self._gimbal_yaw, yaw_t, rate, dt)

    # ------------------------------------------------------------------ messages
    def _gimbal_manager_status(self, now: float) -> Any:
        flags = M.GIMBAL_MANAGER_FLAGS_ROLL_LOCK | M.GIMBAL_MANAGER_FLAGS_PITCH_LOCK | (
            M.GIMBAL_MANAGER_FLAGS_YAW_LOCK if self._gimbal_yaw_lock else 0)
        return self._mav.gimbal_manager_status_encode(
            self._time_boot_ms(now), flags, GIMBAL_DEVICE_ID, *self._gimbal_primary, *self._gimbal_secondary
        )

    def _gimbal_device_attitude_status(self, now: float) -> Any:
        q = euler_to_quaternion(0.0, self._gimbal_pitch, self._gimbal_yaw)
        flags = M.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | M.GIMBAL_DEVICE_FLAGS_PITCH_LOCK | M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
        return self._mav.gimbal_device_attitude_status_encode(
            0, 0, self._time_boot_ms(now), flags, list(q), 0.0, 0.0, 0.0, 0, math.radians(self._yaw), 0.0, GIMBAL_DEVICE_ID
        )

    def _gimbal_limits_rad(self) -> list[float]:
        """What PX4 v1.16 puts in the "radian" limit fields: +-MNT_RANGE_PITCH and +-MNT_RANGE_YAW
        in degrees (input_mavlink.cpp; a SITL reported pitch_min = -90.0), although its output
        only reaches half of each range."""
        p, y = self._p("MNT_RANGE_PITCH"), self._p("MNT_RANGE_YAW")
        return [0.0, 0.0, -p, p, -y, y]

    def _gimbal_manager_information(self, now: float) -> Any:
        return self._mav.gimbal_manager_information_encode(self._time_boot_ms(now), GIMBAL_CAPS, GIMBAL_DEVICE_ID, *self._gimbal_limits_rad())

    def _gimbal_device_information(self, now: float) -> Any:
        return self._mav.gimbal_device_information_encode(
            self._time_boot_ms(now), b"PX4", b"fake gimbal", b"", 0x01100000, 0, 0, GIMBAL_CAPS & 0xFFFF, 0,
            *self._gimbal_limits_rad(), GIMBAL_DEVICE_ID, 0,
        )
