"""Command handling of one emulated vehicle, ArduPlane-like or PX4-like (no sockets, no clock).

:class:`Autopilot` is ArduPlane, :class:`PX4Autopilot` PX4 fixed-wing; :func:`make_autopilot`
picks one by name (``UavSpec.autopilot`` or ``standoff-sim --autopilot``). Both also answer
the parameter protocol (:mod:`sim_vehicles.parameters`, a realistic set per autopilot whose
airspeed limits are the ones the emulator enforces), the mission protocol (an empty mission,
:mod:`sim_vehicles.mission_protocol`), MAV_CMD_REQUEST_MESSAGE and
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (AUTOPILOT_VERSION), MAVLink FTP (no files:
:mod:`sim_vehicles.ftp` refuses at once), and make their own HEARTBEAT,
SYS_STATUS (sensor bits that raise no alarm: every present sensor healthy, the geofence bit
healthy and not enabled, as ArduPilot reports with FENCE_ENABLE 0), EXTENDED_SYS_STATE (in the
air) and AUTOPILOT_VERSION (:meth:`Autopilot.make`).

ArduPlane: what it mirrors (ArduPlane 4.7, ``GCS_Mavlink.cpp`` / ``mode_guided.cpp``, and what
SITL answers):

* Modes: GUIDED (15), LOITER (12), AUTO (10), RTL (11) through MAV_CMD_DO_SET_MODE (COMMAND_LONG
  or COMMAND_INT, param1 with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the custom mode) or the
  SET_MODE message. Another mode number: MAV_RESULT_FAILED. The emulated aircraft loiters in every
  mode but GUIDED (it has no mission and no home to return to); entering GUIDED it keeps
  circling until a heading arrives, as ArduPlane loiters at the GUIDED point.
* GUIDED slew commands, COMMAND_INT only (as COMMAND_LONG: MAV_RESULT_UNSUPPORTED):
  - MAV_CMD_GUIDED_CHANGE_HEADING (43002): FAILED outside GUIDED; DENIED for param2 outside
    [0, 360) or param1 not HEADING_TYPE_COURSE_OVER_GROUND / HEADING_TYPE_HEADING; else ACCEPTED
    (param3, the lateral acceleration limit, is accepted and ignored: the kinematics have their
    own turn-rate bound).
  - MAV_CMD_GUIDED_CHANGE_SPEED (43000): FAILED outside GUIDED; DENIED for a speed type other than
    SPEED_TYPE_AIRSPEED; FAILED for an airspeed outside AIRSPEED_MIN..AIRSPEED_MAX (parameters,
    at start the UAV's speed_min/speed_max); else ACCEPTED.
  - MAV_CMD_GUIDED_CHANGE_ALTITUDE (43001): FAILED outside GUIDED; DENIED for z = 0 or z = -1 or
    a frame other than GLOBAL / GLOBAL_RELATIVE_ALT / GLOBAL_TERRAIN_ALT (and the _INT twins);
    else ACCEPTED. The altitude is geodetic (AMSL, or above home = the mission origin; terrain
    is flat at the origin's height) and is turned into the local ENU z at the vehicle's
    position when it arrives.
  - Leaving GUIDED drops the heading and speed targets.
* MAV_CMD_REQUEST_MESSAGE: ACCEPTED and the message is sent, for the messages the emulator
  produces (see :data:`REQUESTABLE`); FAILED for any other id.
* Any other command: MAV_RESULT_UNSUPPORTED. Commands addressed to another system id, or to a
  component other than 0/1, are ignored without an answer (a udpin peer hears everything).

PX4 (fixed-wing, Guided Course mode; see :mod:`gcs.link.autopilots` for the encoding):

* Modes: ``custom_mode = main << 16 | sub << 24``; AUTO.GUIDED_COURSE (4.19), AUTO.LOITER
  (4.3), AUTO.RTL (4.5) and AUTO.MISSION (4.4) through MAV_CMD_DO_SET_MODE (param1 with
  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 main mode, param3 sub mode) or SET_MODE. Another
  mode: MAV_RESULT_TEMPORARILY_REJECTED (PX4's commander answers a refused transition so). It
  starts in Guided Course and loiters in every other mode.
* COMMAND_LONG and COMMAND_INT alike (PX4 takes both):
  - MAV_CMD_GUIDED_CHANGE_HEADING: DENIED for param1 other than HEADING_TYPE_COURSE_OVER_GROUND
    or param2 outside [0, 360); else ACCEPTED (course = heading: no wind).
  - MAV_CMD_DO_CHANGE_SPEED: DENIED for a speed type other than airspeed (0) or ground speed
    (1, the same without wind); param2 <= 0 flies FW_AIRSPD_TRIM; other speeds are clipped to
    FW_AIRSPD_MIN..FW_AIRSPD_MAX (PX4 constrains, it does not refuse); ACCEPTED.
  - MAV_CMD_DO_CHANGE_ALTITUDE: param1 AMSL, param2 the frame: DENIED for a frame other than
    MAV_FRAME_GLOBAL(_INT) or a non-finite altitude; else ACCEPTED.
  - Outside Guided Course the three answer TEMPORARILY_REJECTED (PX4 documents them for that
    mode only; the result it sends outside it is the emulator's choice, see docs).
  - ArduPlane's MAV_CMD_GUIDED_CHANGE_SPEED / _ALTITUDE: UNSUPPORTED.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame, compass_deg_to_paper
from gcs.link.autopilots import (
    ARDUPILOT,
    MAV_AUTOPILOT_OF,
    PX4,
    PX4_MODE_GUIDED_COURSE,
    check_autopilot,
    mode_name,
    px4_custom_mode,
)
from gcs.mission import GeodeticOrigin, UavSpec
from sim_vehicles import ftp
from sim_vehicles.airframe import Airframe
from sim_vehicles.mission_protocol import EmptyMission
from sim_vehicles.parameters import ParameterTable, ardupilot_parameters, px4_parameters

MAVLinkMessage = Any

MODE_AUTO = 10
MODE_RTL = 11
MODE_LOITER = 12
MODE_GUIDED = 15
MODE_NAMES = {m: mode_name(ARDUPILOT, m) for m in (MODE_AUTO, MODE_RTL, MODE_LOITER, MODE_GUIDED)}
"""The ArduPlane modes the emulator flies, named by pymavlink's mode mapping."""

GUIDED_COMMANDS = (
    mav.MAV_CMD_GUIDED_CHANGE_SPEED,
    mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
    mav.MAV_CMD_GUIDED_CHANGE_HEADING,
)

_ALT_FRAMES_AMSL = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)
_ALT_FRAMES_REL = (
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
)

REQUESTABLE = (
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mav.MAVLINK_MSG_ID_HEARTBEAT,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mav.MAVLINK_MSG_ID_ATTITUDE,
    mav.MAVLINK_MSG_ID_SYS_STATUS,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME,
    mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    mav.MAVLINK_MSG_ID_HOME_POSITION,
)


def relative_alt_to_enu_z(frame: LocalFrame, position_m: np.ndarray, alt_rel_m: float) -> float:
    """ENU z of the point at geodetic height ``origin.alt + alt_rel_m`` above ``position_m``'s
    ground point (the inverse of what the ground station does for CHANGE_ALTITUDE)."""
    lat, lon, _ = frame.to_geodetic(
        float(position_m[0]), float(position_m[1]), float(position_m[2])
    )
    return float(frame.to_enu(lat, lon, frame.origin.alt_m + alt_rel_m)[2])


PARAM_MESSAGES = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")

# SYS_STATUS sensor bits: what a real fixed-wing autopilot with GPS and an airspeed sensor has
_SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_AHRS
    | mav.MAV_SYS_STATUS_SENSOR_BATTERY
)
# healthy also: the geofence (not enabled, so never breached) and the pre-arm checks
_HEALTHY = _SENSORS | mav.MAV_SYS_STATUS_GEOFENCE | mav.MAV_SYS_STATUS_PREARM_CHECK


def _version(major: int, minor: int, patch: int) -> int:
    return (major << 24) | (minor << 16) | (patch << 8) | int(mav.FIRMWARE_VERSION_TYPE_OFFICIAL)


class Autopilot:
    """ArduPlane: command handling of UAV ``index`` of ``kinematics`` (state changes go to the
    kinematics), its parameters, its (empty) mission and the messages it makes.

    ``send_message(msg_id)`` is called back for MAV_CMD_REQUEST_MESSAGE (returns False when the
    message cannot be produced).
    """

    name = ARDUPILOT
    guided_mode = MODE_GUIDED
    guided_commands: tuple[int, ...] = GUIDED_COMMANDS
    flight_sw_version = _version(4, 7, 0)
    param_capability = int(
        mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    )

    def __init__(
        self,
        index: int,
        spec: UavSpec,
        kinematics: Airframe,
        origin: GeodeticOrigin,
        send_message: Callable[[int], bool] | None = None,
        mode: int | None = None,
    ) -> None:
        self.index = index
        self.spec = spec
        self.sysid = int(spec.sysid)
        self.kin = kinematics
        self.frame = LocalFrame(origin)
        self.mode = int(self.guided_mode if mode is None else mode)
        self.send_message = send_message
        self.mask = np.zeros(kinematics.n, dtype=bool)
        self.mask[index] = True
        self.accepted: dict[int, int] = dict.fromkeys(self.guided_commands, 0)  # per command
        self.acks: dict[int, int] = {}  # count per MAV_RESULT sent
        self.mode_changes = 0
        self._pending_request: int | None = None
        self.params = self._parameters()
        self.mission = EmptyMission()
        if not self.guided:
            self.kin.loiter(self.mask)

    def _parameters(self) -> ParameterTable:
        return ParameterTable(ardupilot_parameters(self.spec), bytewise=False)

    @property
    def guided(self) -> bool:
        """In the mode the ground station's setpoints steer (GUIDED / Guided Course)."""
        return self.mode == self.guided_mode

    @property
    def mode_name(self) -> str:
        return mode_name(self.name, self.mode)

    def speed_limits_mps(self) -> tuple[float, float]:
        """(min, max) airspeed the autopilot flies, from its parameters."""
        return self.params.get("AIRSPEED_MIN"), self.params.get("AIRSPEED_MAX")

    # ---- messages it makes ---------------------------------------------------------------------
    def _base_mode(self) -> int:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
        base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.guided:
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        return int(base)

    def make(self, msg_id: int) -> MAVLinkMessage | None:
        """HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE or AUTOPILOT_VERSION (else None)."""
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_FIXED_WING,
                MAV_AUTOPILOT_OF[self.name],
                self._base_mode(),
                self.mode,
                mav.MAV_STATE_ACTIVE,
                3,
            )
        if msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            return mav.MAVLink_sys_status_message(
                _SENSORS, _SENSORS, _HEALTHY, 200, 12600, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        if msg_id == mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return mav.MAVLink_extended_sys_state_message(
                mav.MAV_VTOL_STATE_UNDEFINED, mav.MAV_LANDED_STATE_IN_AIR
            )
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (
                mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | self.param_capability
            )
            uid2 = [0] * 18
            uid2[0] = self.sysid
            return mav.MAVLink_autopilot_version_message(
                caps,
                self.flight_sw_version,
                0,
                0,
                0,
                [0] * 8,
                [0] * 8,
                [0] * 8,
                0,
                0,
                self.sysid,
                uid2,
            )
        return None

    # ---- addressing ----------------------------------------------------------------------------
    def addressed_to_me(self, msg: MAVLinkMessage) -> bool:
        ts = int(getattr(msg, "target_system", 0) or 0)
        tc = int(getattr(msg, "target_component", 0) or 0)
        return ts == self.sysid and tc in (0, mav.MAV_COMP_ID_AUTOPILOT1)

    # ---- entry point ---------------------------------------------------------------------------
    def handle(self, msg: MAVLinkMessage) -> list[MAVLinkMessage]:
        """Process one received message; returns the replies (COMMAND_ACK, PARAM_VALUE,
        MISSION_COUNT / MISSION_ACK, FILE_TRANSFER_PROTOCOL NAKs) to send."""
        t = msg.get_type()
        if t == "SET_MODE":
            if int(msg.target_system) == self.sysid and (
                int(msg.base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            ):
                self.set_mode(int(msg.custom_mode))
            return []
        if t in PARAM_MESSAGES:
            return self.params.handle(msg) if self.addressed_to_me(msg) else []
        if t.startswith("MISSION_"):
            return self.mission.handle(msg) if self.addressed_to_me(msg) else []
        if t == "FILE_TRANSFER_PROTOCOL":
            if int(msg.target_system) != self.sysid:
                return []
            r = ftp.reply(msg)  # no files: NAK at once, so ground stations fall back fast
            return [] if r is None else [r]
        if t not in ("COMMAND_INT", "COMMAND_LONG") or not self.addressed_to_me(msg):
            return []
        cmd = int(msg.command)
        result = self._command(msg, cmd, is_int=(t == "COMMAND_INT"))
        self.acks[result] = self.acks.get(result, 0) + 1
        ack = mav.MAVLink_command_ack_message(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        out = [ack]
        if result == mav.MAV_RESULT_ACCEPTED:
            # the ACK goes first, then the message (send_message sends it itself)
            if cmd == mav.MAV_CMD_REQUEST_MESSAGE:
                self._pending_request = int(msg.param1)
            elif cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                self._pending_request = int(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        return out

    def after_reply(self) -> None:
        """Send a requested message once its ACK is out (called by the fleet after sending)."""
        req = self._pending_request
        if req is not None and self.send_message is not None:
            self._pending_request = None
            self.send_message(req)

    # ---- commands ------------------------------------------------------------------------------
    def _common_command(self, msg: MAVLinkMessage, cmd: int) -> int | None:
        """Result of the commands both autopilots answer alike (None: not one of them)."""
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            return int(
                mav.MAV_RESULT_ACCEPTED
                if int(msg.param1) in REQUESTABLE and self.send_message is not None
                else mav.MAV_RESULT_FAILED
            )
        if cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            ok = int(msg.param1) == 1 and self.send_message is not None
            return int(mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED)
        return None

    def _command(self, msg: MAVLinkMessage, cmd: int, is_int: bool) -> int:
        common = self._common_command(msg, cmd)
        if common is not None:
            return common
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            if not (int(msg.param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                return int(mav.MAV_RESULT_FAILED)
            return int(self.set_mode(int(msg.param2)))
        if cmd in GUIDED_COMMANDS:
            if not is_int:
                return int(mav.MAV_RESULT_UNSUPPORTED)
            if self.mode != MODE_GUIDED:
                return int(mav.MAV_RESULT_FAILED)
            if cmd == mav.MAV_CMD_GUIDED_CHANGE_HEADING:
                r = self._heading(msg)
            elif cmd == mav.MAV_CMD_GUIDED_CHANGE_SPEED:
                r = self._speed(msg)
            else:
                r = self._altitude(msg)
            if r == mav.MAV_RESULT_ACCEPTED:
                self.accepted[cmd] += 1
            return int(r)
        return int(mav.MAV_RESULT_UNSUPPORTED)

    modes: tuple[int, ...] = tuple(MODE_NAMES)
    refused_mode_result = int(mav.MAV_RESULT_FAILED)

    def set_mode(self, custom_mode: int) -> int:
        if custom_mode not in self.modes:
            return self.refused_mode_result
        if custom_mode != self.mode:
            self.mode_changes += 1
            if self.guided:
                # leaving GUIDED drops the heading and speed targets: circle where it is
                self.kin.loiter(self.mask)
            self.mode = custom_mode
            if not self.guided:
                self.kin.loiter(self.mask)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _heading(self, msg: MAVLinkMessage) -> int:
        hdg_deg = float(msg.param2)
        if not (math.isfinite(hdg_deg) and 0.0 <= hdg_deg < 360.0):
            return int(mav.MAV_RESULT_DENIED)
        if int(msg.param1) not in (mav.HEADING_TYPE_COURSE_OVER_GROUND, mav.HEADING_TYPE_HEADING):
            return int(mav.MAV_RESULT_DENIED)
        psi = float(compass_deg_to_paper(hdg_deg))
        self.kin.set_commands(psi, math.nan, math.nan, self.mask)  # also ends a loiter
        return int(mav.MAV_RESULT_ACCEPTED)

    def _speed(self, msg: MAVLinkMessage) -> int:
        if int(msg.param1) != mav.SPEED_TYPE_AIRSPEED:
            return int(mav.MAV_RESULT_DENIED)
        v = float(msg.param2)
        # compared in float32, the wire type, so that the envelope edges themselves are accepted
        lo, hi = (float(np.float32(x)) for x in self.speed_limits_mps())
        if not (math.isfinite(v) and lo <= v <= hi):
            return int(mav.MAV_RESULT_FAILED)
        self.kin.set_commands(math.nan, v, math.nan, self.mask)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _altitude(self, msg: MAVLinkMessage) -> int:
        z = float(msg.z)
        if not math.isfinite(z) or z in (0.0, -1.0):
            return int(mav.MAV_RESULT_DENIED)
        frame = int(msg.frame)
        if frame in _ALT_FRAMES_REL:
            rel = z
        elif frame in _ALT_FRAMES_AMSL:
            rel = z - self.frame.origin.alt_m
        else:
            return int(mav.MAV_RESULT_DENIED)
        z_enu = relative_alt_to_enu_z(self.frame, self.kin.position_m[self.index], rel)
        self.kin.set_commands(math.nan, math.nan, z_enu, self.mask)
        return int(mav.MAV_RESULT_ACCEPTED)


PX4_MODES = {
    m: mode_name(PX4, m)
    for m in (
        PX4_MODE_GUIDED_COURSE,
        px4_custom_mode(4, 3),  # AUTO.LOITER
        px4_custom_mode(4, 4),  # AUTO.MISSION
        px4_custom_mode(4, 5),  # AUTO.RTL
    )
}
PX4_COMMANDS = (
    mav.MAV_CMD_GUIDED_CHANGE_HEADING,
    mav.MAV_CMD_DO_CHANGE_SPEED,
    mav.MAV_CMD_DO_CHANGE_ALTITUDE,
)
_PX4_ALT_FRAMES = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)


class PX4Autopilot(Autopilot):
    """PX4 fixed-wing in Guided Course mode (see the module docstring for its rules)."""

    name = PX4
    guided_mode = PX4_MODE_GUIDED_COURSE
    guided_commands = PX4_COMMANDS
    flight_sw_version = _version(1, 18, 0)
    param_capability = int(
        mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    )
    modes = tuple(PX4_MODES)
    refused_mode_result = int(mav.MAV_RESULT_TEMPORARILY_REJECTED)

    def _parameters(self) -> ParameterTable:
        return ParameterTable(px4_parameters(self.spec), bytewise=True)

    def speed_limits_mps(self) -> tuple[float, float]:
        return self.params.get("FW_AIRSPD_MIN"), self.params.get("FW_AIRSPD_MAX")

    def _base_mode(self) -> int:
        # every mode it flies is an AUTO one (pymavlink's px4_map flags for AUTO modes)
        return int(
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | mav.MAV_MODE_FLAG_SAFETY_ARMED
            | mav.MAV_MODE_FLAG_AUTO_ENABLED
            | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
            | mav.MAV_MODE_FLAG_GUIDED_ENABLED
        )

    def _command(self, msg: MAVLinkMessage, cmd: int, is_int: bool) -> int:
        common = self._common_command(msg, cmd)
        if common is not None:
            return common
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            if not (int(msg.param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                return self.refused_mode_result
            main, sub = float(msg.param2), float(msg.param3)
            if not (math.isfinite(main) and math.isfinite(sub)):
                return int(mav.MAV_RESULT_DENIED)
            if not (0 <= main <= 255 and 0 <= sub <= 255):
                return int(mav.MAV_RESULT_DENIED)
            return int(self.set_mode(px4_custom_mode(int(main), int(sub))))
        if cmd not in PX4_COMMANDS:
            return int(mav.MAV_RESULT_UNSUPPORTED)
        if not self.guided:
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        if cmd == mav.MAV_CMD_GUIDED_CHANGE_HEADING:
            if int(msg.param1) != mav.HEADING_TYPE_COURSE_OVER_GROUND:
                return int(mav.MAV_RESULT_DENIED)
            r = self._heading(msg)
        elif cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            r = self._px4_speed(msg)
        else:
            r = self._px4_altitude(msg, is_int)
        if r == mav.MAV_RESULT_ACCEPTED:
            self.accepted[cmd] += 1
        return int(r)

    def _px4_speed(self, msg: MAVLinkMessage) -> int:
        if int(msg.param1) not in (0, 1):  # airspeed, ground speed
            return int(mav.MAV_RESULT_DENIED)
        v = float(msg.param2)
        if not math.isfinite(v):
            return int(mav.MAV_RESULT_DENIED)
        lo, hi = self.speed_limits_mps()
        v = self.params.get("FW_AIRSPD_TRIM") if v <= 0.0 else min(max(v, lo), hi)
        self.kin.set_commands(math.nan, v, math.nan, self.mask)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _px4_altitude(self, msg: MAVLinkMessage, is_int: bool) -> int:
        # COMMAND_LONG: param1 altitude, param2 frame; COMMAND_INT carries them the same way
        alt = float(msg.param1)
        frame = int(msg.param2) if math.isfinite(float(msg.param2)) else -1
        if not math.isfinite(alt) or frame not in _PX4_ALT_FRAMES:
            return int(mav.MAV_RESULT_DENIED)
        rel = alt - self.frame.origin.alt_m
        z_enu = relative_alt_to_enu_z(self.frame, self.kin.position_m[self.index], rel)
        self.kin.set_commands(math.nan, math.nan, z_enu, self.mask)
        return int(mav.MAV_RESULT_ACCEPTED)


def make_autopilot(
    autopilot: str,
    index: int,
    spec: UavSpec,
    kinematics: Airframe,
    origin: GeodeticOrigin,
    send_message: Callable[[int], bool] | None = None,
) -> Autopilot:
    """The emulated autopilot named ``autopilot`` (``ardupilot`` / ``px4``) for UAV ``index``."""
    cls = PX4Autopilot if check_autopilot(autopilot) == PX4 else Autopilot
    return cls(index, spec, kinematics, origin, send_message=send_message)
