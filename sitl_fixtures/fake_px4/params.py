"""PX4's parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ (by name or index) and
PARAM_SET, each answered with PARAM_VALUE; INT32 values travel bytewise in the float field
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), as PX4 sends them."""

from __future__ import annotations

import struct
from typing import Any

from .common import M

OFFBOARD_LOSS_ACTIONS = {"hold": 5, "land": 4, "rtl": 3}  # COM_OBL_RC_ACT values


def int32_as_float(value: int) -> float:
    """An INT32 parameter's bytes read as the float PARAM_VALUE/PARAM_SET carries."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def float_as_int32(value: float) -> int:
    """The INT32 whose bytes a PARAM_VALUE/PARAM_SET float field carries."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


class Params:
    """The parameter table and its protocol (mixin of ``FakePX4``)."""

    HANDLERS = {
        "PARAM_REQUEST_LIST": "_on_param_request_list",
        "PARAM_REQUEST_READ": "_on_param_request_read",
        "PARAM_SET": "_on_param_set",
    }

    def _default_params(self) -> dict[str, tuple[float, int]]:
        cfg, f, i = self.config, M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32
        return {
            "COM_OF_LOSS_T": (cfg.com_of_loss_t_s, f),
            "COM_OBL_RC_ACT": (OFFBOARD_LOSS_ACTIONS[cfg.offboard_loss_action], i),
            "COM_DISARM_LAND": (cfg.disarm_land_s, f),
            "COM_DISARM_PRFLT": (cfg.disarm_preflight_s, f),
            "MIS_TAKEOFF_ALT": (cfg.takeoff_alt_m, f),
            "RTL_RETURN_ALT": (cfg.rtl_return_alt_m, f),
            "MPC_XY_VEL_MAX": (cfg.max_speed_m_s, f),
            "MPC_Z_VEL_MAX_UP": (cfg.max_climb_m_s, f),
            "MPC_Z_VEL_MAX_DN": (cfg.max_descent_m_s, f),
            "MPC_ACC_HOR_MAX": (cfg.max_accel_m_s2, f),
            "MPC_YAWRAUTO_MAX": (cfg.max_yaw_rate_deg_s, f),
            "MPC_TKO_SPEED": (cfg.takeoff_speed_m_s, f),
            "MPC_LAND_SPEED": (cfg.land_speed_m_s, f),
            "BAT_LOW_THR": (cfg.battery_low_fraction, f),
            "BAT_CRIT_THR": (cfg.battery_critical_fraction, f),
            "MNT_MODE_IN": (4, i),
            "MNT_MODE_OUT": (0, i),
            "TRIG_MODE": (1 if cfg.camera == "trigger" else 0, i),
            "TRIG_INTERFACE": (3, i),
            "MAV_SYS_ID": (cfg.sysid, i),
            "SYS_AUTOSTART": (10040, i),
            "SYS_HITL": (0, i),
            "CAL_GYRO0_ID": (1310988, i),
            "CAL_ACC0_ID": (1310988, i),
            "CAL_MAG0_ID": (197388, i),
        }

    def _p(self, name: str) -> float:
        return self._params[name][0]

    def _on_param_request_list(self, msg: Any, now: float) -> None:
        if self._addressed(msg.target_system, msg.target_component) != "autopilot":
            return
        for index, name in enumerate(self._params):
            self._send_param(name, index, now)

    def _on_param_request_read(self, msg: Any, now: float) -> None:
        if self._addressed(msg.target_system, msg.target_component) != "autopilot":
            return
        names = list(self._params)
        name = msg.param_id if msg.param_index < 0 else (names[msg.param_index] if msg.param_index < len(names) else None)
        if name not in self._params:
            self._statustext(M.MAV_SEVERITY_WARNING, f"[pm] unknown param: {msg.param_id}", now)
            return
        self._send_param(name, names.index(name), now)

    def _on_param_set(self, msg: Any, now: float) -> None:
        if self._addressed(msg.target_system, msg.target_component) != "autopilot":
            return
        name = msg.param_id
        if name not in self._params:
            self._statustext(M.MAV_SEVERITY_WARNING, f"[pm] unknown param: {name}", now)
            return
        _, ptype = self._params[name]
        value = msg.param_value
        if ptype == M.MAV_PARAM_TYPE_INT32:  # PX4 encodes integers bytewise in the float field
            value = float_as_int32(value)
        self._params[name] = (value, ptype)
        self._send_param(name, list(self._params).index(name), now)

    def _send_param(self, name: str, index: int, now: float) -> None:
        value, ptype = self._params[name]
        wire = int32_as_float(int(value)) if ptype == M.MAV_PARAM_TYPE_INT32 else float(value)
        self._send(self._mav.param_value_encode(name.encode(), wire, ptype, len(self._params), index), now)
