"""Guided setpoints to each vehicle: three commands per autopilot, resent until acknowledged.

What the three commands are depends on the vehicle's autopilot (:mod:`gcs.link.autopilots`):
ArduPlane gets the COMMAND_INTs MAV_CMD_GUIDED_CHANGE_HEADING, _SPEED and _ALTITUDE (altitude
above home), PX4 the COMMAND_LONGs MAV_CMD_GUIDED_CHANGE_HEADING (course), MAV_CMD_DO_CHANGE_SPEED
and MAV_CMD_DO_CHANGE_ALTITUDE (altitude AMSL). Per vehicle and command at most one command
is outstanding: a new setpoint replaces the previous one. An outstanding command is resent every
``resend_s`` (wall) until a COMMAND_ACK with that command id comes back from that system, for at
most ``max_tries`` sends. ACCEPTED settles it; FAILED, DENIED and UNSUPPORTED settle it as
refused (counted by result, not resent: FAILED means "not in GUIDED" and is handled by resending
after the mode change); IN_PROGRESS / TEMPORARILY_REJECTED keep it outstanding.

A vehicle's three commands leave in one datagram (:meth:`gcs.link.Link.send_batch`: one
``sendto``, each frame with its own sequence number and signature; resends go one by one).

ArduPlane builders come from :mod:`gcs.link.codec` (heading param3 = the lateral acceleration
limit, not 0; altitude param3 = 0, ArduPilot issue 33846).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gcs.dialect import mavlink as mav
from gcs.link import Link
from gcs.link.autopilots import ARDUPILOT, setpoint_commands

MAVLinkMessage = Any

AUTOPILOT_COMPONENT = int(mav.MAV_COMP_ID_AUTOPILOT1)
_REFUSED = {
    mav.MAV_RESULT_FAILED: "failed",
    mav.MAV_RESULT_DENIED: "denied",
    mav.MAV_RESULT_UNSUPPORTED: "unsupported",
}


@dataclass(frozen=True)
class Setpoint:
    """One vehicle's setpoint in MAVLink terms."""

    heading_deg: float  # compass, [0, 360)
    airspeed_mps: float
    altitude_rel_m: float  # above home (MAV_FRAME_GLOBAL_RELATIVE_ALT)
    altitude_amsl_m: float = math.nan  # above mean sea level (PX4); NaN: home taken at 0 m
    course: bool = False  # heading_deg is a course over ground (gcs.pipeline.wind)


@dataclass
class Outstanding:
    msg: MAVLinkMessage
    first_sent: float
    last_sent: float
    tries: int


class SetpointSender:
    """Sends setpoints on ``link`` and tracks their COMMAND_ACKs.

    ``autopilot_of(sysid)`` names a vehicle's autopilot (``ardupilot`` / ``px4``; None or no
    callback: ArduPilot).
    """

    def __init__(
        self,
        link: Link,
        resend_s: float = 0.3,
        max_tries: int = 5,
        autopilot_of: Callable[[int], str | None] | None = None,
    ) -> None:
        self.link = link
        self.autopilot_of = autopilot_of
        self.resend_s = float(resend_s)
        self.max_tries = int(max_tries)
        self.outstanding: dict[tuple[int, int], Outstanding] = {}
        self.last: dict[int, Setpoint] = {}
        self.last_result: dict[tuple[int, int], int] = {}
        self.counters: Counter[str] = Counter()

    def send(self, sysid: int, sp: Setpoint, now: float) -> None:
        """Send the three commands of ``sp`` to ``sysid`` (replacing outstanding ones)."""
        self.last[sysid] = sp
        autopilot = (None if self.autopilot_of is None else self.autopilot_of(sysid)) or ARDUPILOT
        amsl = sp.altitude_rel_m if math.isnan(sp.altitude_amsl_m) else sp.altitude_amsl_m
        msgs = setpoint_commands(
            autopilot,
            sysid,
            AUTOPILOT_COMPONENT,
            sp.heading_deg,
            sp.airspeed_mps,
            sp.altitude_rel_m,
            amsl,
            course=sp.course,
        )
        out = self.outstanding
        for cmd, msg in msgs:
            out[(sysid, cmd)] = Outstanding(msg, now, now, 1)
        self.counters["sent"] += len(msgs)
        send_batch = getattr(self.link, "send_batch", None)
        if send_batch is None:
            for _, msg in msgs:
                self._write(msg)
            return
        # the vehicle's commands in one datagram (gcs.link.Link.send_batch)
        self.counters["send_failed"] += send_batch([m for _, m in msgs]).count(False)

    def resend_last(self, sysid: int, now: float) -> bool:
        """Send ``sysid``'s last setpoint again (after a mode change back to GUIDED)."""
        sp = self.last.get(sysid)
        if sp is None:
            return False
        self.counters["resent_after_mode"] += 1
        self.send(sysid, sp, now)
        return True

    def cancel(self, sysid: int) -> None:
        """Stop resending to ``sysid`` (it left GUIDED or was lost)."""
        for key in [k for k in self.outstanding if k[0] == sysid]:
            del self.outstanding[key]

    def on_ack(self, msg: MAVLinkMessage) -> int | None:
        """Handle a COMMAND_ACK; returns its result when it settled an outstanding command."""
        key = (int(msg.get_srcSystem()), int(msg.command))
        if key not in self.outstanding:
            self.counters["ack_unmatched"] += 1
            return None
        result = int(msg.result)
        if result in (mav.MAV_RESULT_IN_PROGRESS, mav.MAV_RESULT_TEMPORARILY_REJECTED):
            return None
        del self.outstanding[key]
        self.last_result[key] = result
        if result == mav.MAV_RESULT_ACCEPTED:
            self.counters["accepted"] += 1
        else:
            self.counters[_REFUSED.get(result, f"result_{result}")] += 1
        return result

    def poll(self, now: float) -> None:
        """Resend what is due; give up after ``max_tries`` sends."""
        for key, out in list(self.outstanding.items()):
            if now - out.last_sent < self.resend_s:
                continue
            if out.tries >= self.max_tries:
                del self.outstanding[key]
                self.counters["gave_up"] += 1
                continue
            out.tries += 1
            out.last_sent = now
            self._write(out.msg)
            self.counters["resent"] += 1

    def next_due(self, now: float) -> float:
        """Seconds until the next resend is due (inf: none outstanding)."""
        if not self.outstanding:
            return math.inf
        return max(0.0, min(o.last_sent + self.resend_s for o in self.outstanding.values()) - now)

    def pending(self, sysid: int | None = None) -> int:
        return sum(1 for k in self.outstanding if sysid is None or k[0] == sysid)

    def _write(self, msg: MAVLinkMessage) -> None:
        if not self.link.send(msg):
            self.counters["send_failed"] += 1
