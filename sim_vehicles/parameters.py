"""The MAVLink parameter protocol of one emulated vehicle (no sockets).

PARAM_REQUEST_LIST answers every parameter (one PARAM_VALUE each, ``param_index`` 0..n-1, in
name order); PARAM_REQUEST_READ answers one, by index (``param_index >= 0``) or by name;
PARAM_SET of a known name stores the value and answers its PARAM_VALUE (a NaN or infinite value
leaves it unchanged and answers the value kept). Unknown names and indices get no answer, as on
ArduPilot and PX4.

Encoding of integer parameters in the float ``param_value`` follows the autopilot's
AUTOPILOT_VERSION capability bit: ArduPilot casts (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
``3`` travels as ``3.0``), PX4 copies the bytes (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
the int32's four bytes are the float's).

The sets (:func:`ardupilot_parameters`, :func:`px4_parameters`) are the parameters of the real
firmware that matter to a ground station and to this mission: system id, GCS failsafe, and the
envelope the emulated vehicle actually flies (airspeed limits in m/s from ``UavSpec``, the bank
limit of the mission's turn rate at cruise speed, climb and sink limits). Names are ArduPlane
4.7's (``MAV_SYSID``, not the older ``SYSID_THISMAV``) and PX4 1.18's.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from gcs.dialect import mavlink as mav
from gcs.mission import UavSpec

MAVLinkMessage = Any

GRAVITY_MSS = 9.80665
REAL32 = int(mav.MAV_PARAM_TYPE_REAL32)
INT8 = int(mav.MAV_PARAM_TYPE_INT8)
INT16 = int(mav.MAV_PARAM_TYPE_INT16)
INT32 = int(mav.MAV_PARAM_TYPE_INT32)
_INT_TYPES = (INT8, INT16, INT32, int(mav.MAV_PARAM_TYPE_UINT8), int(mav.MAV_PARAM_TYPE_UINT16))


@dataclass
class Param:
    name: str
    value: float
    ptype: int


def bank_limit_deg(spec: UavSpec) -> float:
    """Bank angle (deg) of the mission's fastest turn at cruise speed (coordinated turn)."""
    w = max(abs(spec.turn_rate_min_radps), abs(spec.turn_rate_max_radps))
    return math.degrees(math.atan(spec.speed_mps * w / GRAVITY_MSS))


def ardupilot_parameters(spec: UavSpec) -> list[Param]:
    """ArduPlane 4.7 parameters of ``spec`` (airspeeds in m/s, angles in deg)."""
    return [
        Param("MAV_SYSID", spec.sysid, INT16),
        Param("MAV_GCS_SYSID", 255, INT16),
        Param("FORMAT_VERSION", 13, INT16),
        Param("AIRSPEED_MIN", spec.speed_min_mps, REAL32),
        Param("AIRSPEED_MAX", spec.speed_max_mps, REAL32),
        Param("AIRSPEED_CRUISE", spec.speed_mps, REAL32),
        Param("ARSPD_USE", 1, INT8),
        Param("ROLL_LIMIT_DEG", round(bank_limit_deg(spec), 1), REAL32),
        Param("PTCH_LIM_MAX_DEG", 20.0, REAL32),
        Param("PTCH_LIM_MIN_DEG", -25.0, REAL32),
        Param("TECS_CLMB_MAX", spec.climb_rate_max_mps, REAL32),
        Param("TECS_SINK_MAX", spec.climb_rate_max_mps, REAL32),
        Param("FS_GCS_ENABL", 1, INT8),
        Param("FS_LONG_TIMEOUT", 5.0, REAL32),
        Param("FS_SHORT_TIMEOUT", 1.5, REAL32),
        Param("FENCE_ENABLE", 0, INT8),
        Param("RTL_ALTITUDE", round(spec.position_m[2], 1), REAL32),
        Param("WP_LOITER_RAD", 60, INT16),
        Param("Q_ENABLE", 0, INT8),
    ]


def px4_parameters(spec: UavSpec) -> list[Param]:
    """PX4 1.18 fixed-wing parameters of ``spec`` (airspeeds in m/s, angles in deg)."""
    return [
        Param("MAV_SYS_ID", spec.sysid, INT32),
        Param("MAV_COMP_ID", 1, INT32),
        Param("MAV_TYPE", int(mav.MAV_TYPE_FIXED_WING), INT32),
        Param("SYS_AUTOSTART", 17000, INT32),
        Param("FW_AIRSPD_MIN", spec.speed_min_mps, REAL32),
        Param("FW_AIRSPD_MAX", spec.speed_max_mps, REAL32),
        Param("FW_AIRSPD_TRIM", spec.speed_mps, REAL32),
        Param("FW_R_LIM", round(bank_limit_deg(spec), 1), REAL32),
        Param("FW_P_LIM_MAX", 20.0, REAL32),
        Param("FW_P_LIM_MIN", -25.0, REAL32),
        Param("FW_T_CLMB_MAX", spec.climb_rate_max_mps, REAL32),
        Param("FW_T_SINK_MAX", spec.climb_rate_max_mps, REAL32),
        Param("NAV_DLL_ACT", 0, INT32),
        Param("COM_DL_LOSS_T", 10, INT32),
        Param("GF_ACTION", 0, INT32),
        Param("NAV_LOITER_RAD", 80.0, REAL32),
        Param("RTL_RETURN_ALT", round(spec.position_m[2], 1), REAL32),
    ]


def _int_as_float_bytes(v: int) -> float:
    return float(struct.unpack("<f", struct.pack("<i", int(v)))[0])


def _float_bytes_as_int(f: float) -> int:
    return int(struct.unpack("<i", struct.pack("<f", float(f)))[0])


class ParameterTable:
    """Parameters of one vehicle and the replies of the parameter protocol."""

    def __init__(self, params: Iterable[Param], bytewise: bool = False) -> None:
        self.params = sorted(params, key=lambda p: p.name)
        self.by_name = {p.name: p for p in self.params}
        self.bytewise = bool(bytewise)
        self.sets = 0  # PARAM_SETs applied

    def __len__(self) -> int:
        return len(self.params)

    def get(self, name: str) -> float:
        return float(self.by_name[name].value)

    def _wire(self, p: Param) -> float:
        if p.ptype in _INT_TYPES:
            return _int_as_float_bytes(int(p.value)) if self.bytewise else float(int(p.value))
        return float(p.value)

    def value_message(self, p: Param) -> MAVLinkMessage:
        i = self.params.index(p)
        return mav.MAVLink_param_value_message(
            p.name.encode("ascii"), self._wire(p), p.ptype, len(self.params), i
        )

    def handle(self, msg: MAVLinkMessage) -> list[MAVLinkMessage]:
        """Replies to a PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET (else [])."""
        t = msg.get_type()
        if t == "PARAM_REQUEST_LIST":
            return [self.value_message(p) for p in self.params]
        if t == "PARAM_REQUEST_READ":
            idx = int(msg.param_index)
            if idx >= 0:
                return [self.value_message(self.params[idx])] if idx < len(self.params) else []
            p = self.by_name.get(_name(msg.param_id))
            return [] if p is None else [self.value_message(p)]
        if t == "PARAM_SET":
            p = self.by_name.get(_name(msg.param_id))
            if p is None:
                return []
            raw = float(msg.param_value)
            if p.ptype in _INT_TYPES:
                if self.bytewise:
                    p.value = _float_bytes_as_int(raw)
                    self.sets += 1
                elif math.isfinite(raw):
                    p.value = int(round(raw))
                    self.sets += 1
            elif math.isfinite(raw):
                p.value = raw
                self.sets += 1
            return [self.value_message(p)]
        return []


def _name(param_id: Any) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return str(param_id).rstrip("\x00")


__all__ = [
    "Param",
    "ParameterTable",
    "ardupilot_parameters",
    "bank_limit_deg",
    "px4_parameters",
]
