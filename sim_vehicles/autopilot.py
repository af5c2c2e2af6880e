"""ArduPlane-like command handling of one emulated vehicle (no sockets, no clock of its own).

What it mirrors (ArduPlane 4.7, ``GCS_Mavlink.cpp`` / ``mode_guided.cpp``, and what SITL answers):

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
    SPEED_TYPE_AIRSPEED; FAILED for an airspeed outside AIRSPEED_MIN..AIRSPEED_MAX (the UAV's
    speed_min/speed_max); else ACCEPTED.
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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame, compass_deg_to_paper
from gcs.mission import GeodeticOrigin, UavSpec
from sim_vehicles.airframe import Airframe

MAVLinkMessage = Any

MODE_AUTO = 10
MODE_RTL = 11
MODE_LOITER = 12
MODE_GUIDED = 15
MODE_NAMES = {MODE_AUTO: "AUTO", MODE_RTL: "RTL", MODE_LOITER: "LOITER", MODE_GUIDED: "GUIDED"}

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


class Autopilot:
    """Command handling of UAV ``index`` of ``kinematics``; state changes go to the kinematics.

    ``send_message(msg_id)`` is called back for MAV_CMD_REQUEST_MESSAGE (returns False when the
    message cannot be produced).
    """

    def __init__(
        self,
        index: int,
        spec: UavSpec,
        kinematics: Airframe,
        origin: GeodeticOrigin,
        send_message: Callable[[int], bool] | None = None,
        mode: int = MODE_GUIDED,
    ) -> None:
        self.index = index
        self.spec = spec
        self.sysid = int(spec.sysid)
        self.kin = kinematics
        self.frame = LocalFrame(origin)
        self.mode = int(mode)
        self.send_message = send_message
        self.mask = np.zeros(kinematics.n, dtype=bool)
        self.mask[index] = True
        self.accepted: dict[int, int] = dict.fromkeys(GUIDED_COMMANDS, 0)  # count per command
        self.acks: dict[int, int] = {}  # count per MAV_RESULT sent
        self.mode_changes = 0
        self._pending_request: int | None = None
        if self.mode != MODE_GUIDED:
            self.kin.loiter(self.mask)

    # ---- addressing ----------------------------------------------------------------------------
    def addressed_to_me(self, msg: MAVLinkMessage) -> bool:
        ts = int(getattr(msg, "target_system", 0) or 0)
        tc = int(getattr(msg, "target_component", 0) or 0)
        return ts == self.sysid and tc in (0, mav.MAV_COMP_ID_AUTOPILOT1)

    # ---- entry point ---------------------------------------------------------------------------
    def handle(self, msg: MAVLinkMessage) -> list[MAVLinkMessage]:
        """Process one received message; returns the replies (COMMAND_ACKs) to send."""
        t = msg.get_type()
        if t == "SET_MODE":
            if int(msg.target_system) == self.sysid and (
                int(msg.base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            ):
                self.set_mode(int(msg.custom_mode))
            return []
        if t not in ("COMMAND_INT", "COMMAND_LONG") or not self.addressed_to_me(msg):
            return []
        cmd = int(msg.command)
        result = self._command(msg, cmd, is_int=(t == "COMMAND_INT"))
        self.acks[result] = self.acks.get(result, 0) + 1
        ack = mav.MAVLink_command_ack_message(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        out = [ack]
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE and result == mav.MAV_RESULT_ACCEPTED:
            # the ACK goes first, then the message (send_message sends it itself)
            self._pending_request = int(msg.param1)
        return out

    def after_reply(self) -> None:
        """Send a requested message once its ACK is out (called by the fleet after sending)."""
        req = self._pending_request
        if req is not None and self.send_message is not None:
            self._pending_request = None
            self.send_message(req)

    # ---- commands ------------------------------------------------------------------------------
    def _command(self, msg: MAVLinkMessage, cmd: int, is_int: bool) -> int:
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            if not (int(msg.param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                return int(mav.MAV_RESULT_FAILED)
            return int(self.set_mode(int(msg.param2)))
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            return int(
                mav.MAV_RESULT_ACCEPTED
                if int(msg.param1) in REQUESTABLE and self.send_message is not None
                else mav.MAV_RESULT_FAILED
            )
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

    def set_mode(self, custom_mode: int) -> int:
        if custom_mode not in MODE_NAMES:
            return int(mav.MAV_RESULT_FAILED)
        if custom_mode != self.mode:
            self.mode_changes += 1
            if self.mode == MODE_GUIDED:
                # leaving GUIDED drops the heading and speed targets: circle where it is
                self.kin.loiter(self.mask)
            self.mode = custom_mode
            if custom_mode != MODE_GUIDED:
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
        lo = float(np.float32(self.spec.speed_min_mps))
        hi = float(np.float32(self.spec.speed_max_mps))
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
