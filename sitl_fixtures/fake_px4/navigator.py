"""PX4's navigator and position controller, as far as the fake flies: the target of each mode
(offboard setpoint, takeoff, hold, land, RTL), one physics step of the vehicle, landed
detection, auto-disarm, and the progress of the auto modes."""

from __future__ import annotations

import math

from .model import Limits, Target, step_translation, step_yaw


class Navigator:
    """Mode targets and the vehicle's motion (mixin of ``FakePX4``)."""

    def _limits(self) -> Limits:
        return Limits(
            max_speed_m_s=self._p("MPC_XY_VEL_MAX"),
            max_climb_m_s=self._p("MPC_Z_VEL_MAX_UP"),
            max_descent_m_s=self._p("MPC_Z_VEL_MAX_DN"),
            max_accel_m_s2=self._p("MPC_ACC_HOR_MAX"),
            max_yaw_rate_deg_s=self._p("MPC_YAWRAUTO_MAX"),
        )

    def _controller_target(self) -> Target:
        mode = self._mode()
        if mode == "OFFBOARD" and self._setpoint is not None:
            return self._setpoint
        if mode == "TAKEOFF":
            x, y, _ = self._hold_target.position
            return Target((x, y, -self._takeoff_alt_m), yaw_deg=self._hold_target.yaw_deg, climb_limit_m_s=self._p("MPC_TKO_SPEED"))
        if mode == "LAND" or (mode == "RTL" and self._rtl_phase == "land"):
            x, y = (0.0, 0.0) if mode == "RTL" else self._hold_target.position[:2]
            land = self._p("MPC_LAND_SPEED")
            return Target((x, y, None), (None, None, land), yaw_deg=self._hold_target.yaw_deg, descent_limit_m_s=land)
        if mode == "RTL":
            x, y = self._hold_target.position[:2] if self._rtl_phase == "climb" else (0.0, 0.0)
            return Target((x, y, -self._rtl_alt_m), yaw_deg=self._hold_target.yaw_deg)
        return self._hold_target

    def _step_vehicle(self, now: float, dt: float) -> None:
        limits = self._limits()
        if self._armed:
            target = self._controller_target()
            pos, vel = step_translation(self._pos, self._vel, target, limits, dt)
            if self._landed and pos[2] >= 0.0:  # on the ground and not climbing: stay put
                pos, vel = self._pos, (0.0, 0.0, 0.0)
            else:
                self._yaw, self._yaw_rate = step_yaw(self._yaw, target, limits, dt)
            self._pos, self._vel = pos, vel
            self._battery = max(0.0, self._battery - self.config.battery_drain_per_s * dt)
        else:
            self._yaw_rate = 0.0
            if self._pos[2] < 0.0:  # disarmed in the air: it falls
                vz = self._vel[2] + 9.81 * dt
                self._pos = (self._pos[0], self._pos[1], min(self._pos[2] + vz * dt, 0.0))
                self._vel = (0.0, 0.0, vz if self._pos[2] < 0.0 else 0.0)
            else:
                self._vel = (0.0, 0.0, 0.0)
        landed = self._pos[2] >= -0.02 and self._vel[2] >= -0.05
        if landed and not self._landed:
            self._landed_since = now
            self._hold_target = Target((self._pos[0], self._pos[1], 0.0), yaw_deg=self._yaw)
        self._landed = landed
        if self._armed and not landed:
            self._has_flown = True
        self._progress_auto_modes(now)
        if self._armed and self._landed:
            if self._has_flown and now - self._landed_since >= self._p("COM_DISARM_LAND"):
                self._disarm(now, True, "auto disarm (landed)")
            elif not self._has_flown and now - self._armed_at >= self._p("COM_DISARM_PRFLT"):
                self._disarm(now, True, "auto disarm (no takeoff)")

    def _progress_auto_modes(self, now: float) -> None:
        mode = self._mode()
        if not self._armed:
            return
        if mode == "TAKEOFF" and abs(self._pos[2] + self._takeoff_alt_m) < 0.1 and not self._landed:
            self._set_user_mode("HOLD", now)  # PX4 switches to Hold (Loiter) when takeoff completes
        elif mode == "RTL" and self._rtl_phase == "climb" and abs(self._pos[2] + self._rtl_alt_m) < 0.2:
            self._rtl_phase = "return"
        elif mode == "RTL" and self._rtl_phase == "return" and math.hypot(self._pos[0], self._pos[1]) < 0.3:
            self._rtl_phase = "land"
