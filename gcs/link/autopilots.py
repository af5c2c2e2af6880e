"""The two autopilots the ground station flies, told apart by ``HEARTBEAT.autopilot``.

Each autopilot has its own guided mode, its own custom-mode encoding and its own setpoint
commands; this module holds both profiles as pure functions (no sockets). Mode names come from
pymavlink's own mode mappings (``mavutil.mode_mapping_bynumber`` for ArduPilot,
``mavutil.interpret_px4_mode`` for PX4), never from a hand table, plus the one PX4 mode pymavlink
2.4.50 does not know yet (Guided Course, below).

ArduPilot (ArduPlane, ``MAV_AUTOPILOT_ARDUPILOTMEGA``)
    Guided mode: GUIDED, custom mode 15, entered with MAV_CMD_DO_SET_MODE (param1
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the mode number). Setpoints: the three COMMAND_INT
    slew commands MAV_CMD_GUIDED_CHANGE_HEADING / _SPEED / _ALTITUDE (see :mod:`gcs.link.codec`
    for ArduPlane's rules), altitude above home (MAV_FRAME_GLOBAL_RELATIVE_ALT).

PX4 (fixed-wing, ``MAV_AUTOPILOT_PX4``)
    PX4 packs its mode into ``custom_mode`` as the bytes of ``union px4_custom_mode``
    (``px4_custom_mode.h``: ``uint16 reserved; uint8 main_mode; uint8 sub_mode``, little endian),
    i.e. ``custom_mode = main_mode << 16 | sub_mode << 24``. Guided mode: *Guided Course*
    (PX4-Autopilot pull request 27156, "feat(navigator): add course hold mode"), an AUTO sub mode:
    main mode AUTO (4), sub mode AUTO_GUIDED_COURSE (19, after the eight EXTERNAL1..8 sub modes
    11..18; QGroundControl pull request 14902 re-synced its copy of PX4 v1.18's
    ``px4_custom_mode.h`` to exactly these values; MAVROS lists it as the AUTO sub mode
    "AUTO.GUIDED_COURSE";
    inside PX4 the mode is ``vehicle_status_s::NAVIGATION_STATE_GUIDED_COURSE``, nav state 7),
    entered with MAV_CMD_DO_SET_MODE (param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2
    the main mode, param3 the sub mode). In that mode PX4 takes (PX4 guide, "Guided Course Mode
    (Fixed-Wing)"):

    * MAV_CMD_GUIDED_CHANGE_HEADING with param1 HEADING_TYPE_COURSE_OVER_GROUND (0) and param2
      the course in degrees clockwise from north (the command moved from ardupilotmega.xml to
      common.xml in mavlink pull request 2493, after pull request 2487 first proposed a separate
      MAV_CMD_DO_CHANGE_COURSE);
    * MAV_CMD_DO_CHANGE_SPEED, param2 the equivalent airspeed in m/s (<= 0: back to cruise);
    * MAV_CMD_DO_CHANGE_ALTITUDE, param1 the altitude **AMSL** in m (param2 the frame,
      MAV_FRAME_GLOBAL = 0).

    All three go as COMMAND_LONG (none carries a position).
"""

from __future__ import annotations

import math
import os
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # as gcs.link.connection: before mavutil is imported

from pymavlink import mavutil  # noqa: E402

from gcs.dialect import mavlink as mav  # noqa: E402
from gcs.link.codec import (  # noqa: E402
    cmd_change_altitude,
    cmd_change_heading,
    cmd_change_speed,
    command_long,
    wrap_heading_deg,
)

MAVLinkMessage = Any

from gcs.mission import ARDUPILOT, AUTOPILOTS, PX4  # noqa: E402  (names as mission files give)

MAV_AUTOPILOT_OF = {
    ARDUPILOT: int(mav.MAV_AUTOPILOT_ARDUPILOTMEGA),
    PX4: int(mav.MAV_AUTOPILOT_PX4),
}
"""HEARTBEAT.autopilot of each autopilot."""

_NAME_OF = {v: k for k, v in MAV_AUTOPILOT_OF.items()}

# ---- ArduPlane ------------------------------------------------------------------------------
_PLANE_MODES: dict[int, str] = dict(mavutil.mode_mapping_bynumber(mav.MAV_TYPE_FIXED_WING) or {})
PLANE_MODE_GUIDED = next(n for n, name in _PLANE_MODES.items() if name == "GUIDED")

# ---- PX4 ------------------------------------------------------------------------------------
PX4_MAIN_MODE_AUTO = int(mavutil.PX4_CUSTOM_MAIN_MODE_AUTO)
PX4_SUB_MODE_AUTO_LOITER = int(mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER)
PX4_SUB_MODE_AUTO_GUIDED_COURSE = 19
"""AUTO sub mode of PX4's Guided Course mode (not in pymavlink 2.4.50's tables)."""


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """HEARTBEAT.custom_mode of PX4 main/sub mode (``px4_custom_mode.h`` byte layout)."""
    if not (0 <= main_mode <= 255 and 0 <= sub_mode <= 255):
        raise ValueError(f"PX4 main/sub modes are bytes, got {main_mode}/{sub_mode}")
    return (int(main_mode) << 16) | (int(sub_mode) << 24)


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    """(main mode, sub mode) of a PX4 ``custom_mode``."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


PX4_MODE_GUIDED_COURSE = px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_GUIDED_COURSE)
PX4_MODE_LOITER = px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER)


# ---- profiles -------------------------------------------------------------------------------
def autopilot_name(mav_autopilot: int | None) -> str | None:
    """``ardupilot`` / ``px4`` for a HEARTBEAT.autopilot value (None: neither)."""
    if mav_autopilot is None:
        return None
    return _NAME_OF.get(int(mav_autopilot))


def check_autopilot(name: str) -> str:
    """``name`` if it is a known autopilot, else ValueError naming the choices."""
    if name not in AUTOPILOTS:
        raise ValueError(f"unknown autopilot {name!r}, expected one of: {', '.join(AUTOPILOTS)}")
    return name


def guided_mode(autopilot: str) -> int:
    """``custom_mode`` of the mode the ground station commands ``autopilot`` in."""
    return PX4_MODE_GUIDED_COURSE if check_autopilot(autopilot) == PX4 else PLANE_MODE_GUIDED


def is_guided(autopilot: str | None, custom_mode: int | None) -> bool:
    """The vehicle is in the mode our setpoints steer (unknown autopilot: ArduPilot's rules)."""
    if custom_mode is None:
        return False
    if autopilot == PX4:
        return int(custom_mode) == PX4_MODE_GUIDED_COURSE
    return int(custom_mode) == PLANE_MODE_GUIDED


def mode_name(autopilot: str | None, custom_mode: int | None, mav_type: int | None = None) -> str:
    """Human name of a mode, from pymavlink's mappings (``unknown`` when never heard)."""
    if custom_mode is None:
        return "unknown"
    cm = int(custom_mode)
    if autopilot == PX4:
        if cm == PX4_MODE_GUIDED_COURSE:
            return "GUIDED_COURSE"
        name = str(mavutil.interpret_px4_mode(0, cm))
        if name == "UNKNOWN":
            main, sub = px4_main_sub(cm)
            return f"PX4 mode {main}.{sub}"
        return name
    table = mavutil.mode_mapping_bynumber(mav.MAV_TYPE_FIXED_WING if mav_type is None else mav_type)
    found = None if table is None else table.get(cm)
    return str(found) if found is not None else f"mode {cm}"


def cmd_engage(autopilot: str, target_system: int, target_component: int = 1) -> MAVLinkMessage:
    """MAV_CMD_DO_SET_MODE into ``autopilot``'s guided mode (COMMAND_LONG)."""
    flag = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if check_autopilot(autopilot) == PX4:
        main, sub = px4_main_sub(PX4_MODE_GUIDED_COURSE)
        params: tuple[float, ...] = (flag, main, sub)
    else:
        params = (flag, PLANE_MODE_GUIDED)
    return command_long(target_system, target_component, mav.MAV_CMD_DO_SET_MODE, params)


def setpoint_commands(
    autopilot: str,
    target_system: int,
    target_component: int,
    heading_deg: float,
    airspeed_mps: float,
    altitude_rel_m: float,
    altitude_amsl_m: float,
    course: bool = False,
) -> tuple[tuple[int, MAVLinkMessage], ...]:
    """(command id, message) of one setpoint, heading first, for ``autopilot``.

    ``heading_deg`` is compass degrees (clockwise from north): with ``course`` a course over
    ground (ArduPlane: HEADING_TYPE_COURSE_OVER_GROUND, param1 = 0), else a heading (ArduPlane:
    HEADING_TYPE_HEADING); PX4's guided course mode takes only a course. ``altitude_rel_m`` is
    above home (what ArduPlane is sent), ``altitude_amsl_m`` above mean sea level (what PX4 is
    sent).
    """
    if check_autopilot(autopilot) == PX4:
        for k, v in (("heading_deg", heading_deg), ("airspeed_mps", airspeed_mps)):
            if not math.isfinite(v):
                raise ValueError(f"{k} must be finite, got {v}")
        if not math.isfinite(altitude_amsl_m):
            raise ValueError(f"altitude_amsl_m must be finite, got {altitude_amsl_m}")
        if airspeed_mps <= 0.0:
            raise ValueError("airspeed must be > 0 (PX4 takes <= 0 as 'back to cruise')")
        ts, tc = target_system, target_component
        return (
            (
                int(mav.MAV_CMD_GUIDED_CHANGE_HEADING),
                command_long(
                    ts,
                    tc,
                    mav.MAV_CMD_GUIDED_CHANGE_HEADING,
                    (mav.HEADING_TYPE_COURSE_OVER_GROUND, wrap_heading_deg(heading_deg)),
                ),
            ),
            (
                int(mav.MAV_CMD_DO_CHANGE_SPEED),
                command_long(ts, tc, mav.MAV_CMD_DO_CHANGE_SPEED, (0.0, airspeed_mps, -1.0)),
            ),
            (
                int(mav.MAV_CMD_DO_CHANGE_ALTITUDE),
                command_long(
                    ts, tc, mav.MAV_CMD_DO_CHANGE_ALTITUDE, (altitude_amsl_m, mav.MAV_FRAME_GLOBAL)
                ),
            ),
        )
    return (
        (
            int(mav.MAV_CMD_GUIDED_CHANGE_HEADING),
            cmd_change_heading(
                target_system,
                target_component,
                heading_deg,
                heading_type=int(
                    mav.HEADING_TYPE_COURSE_OVER_GROUND if course else mav.HEADING_TYPE_HEADING
                ),
            ),
        ),
        (
            int(mav.MAV_CMD_GUIDED_CHANGE_SPEED),
            cmd_change_speed(target_system, target_component, airspeed_mps),
        ),
        (
            int(mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE),
            cmd_change_altitude(target_system, target_component, altitude_rel_m),
        ),
    )


__all__ = [
    "ARDUPILOT",
    "AUTOPILOTS",
    "MAV_AUTOPILOT_OF",
    "PLANE_MODE_GUIDED",
    "PX4",
    "PX4_MODE_GUIDED_COURSE",
    "PX4_MODE_LOITER",
    "autopilot_name",
    "check_autopilot",
    "cmd_engage",
    "guided_mode",
    "is_guided",
    "mode_name",
    "px4_custom_mode",
    "px4_main_sub",
    "setpoint_commands",
]
