"""The MAVLink mission protocol of one emulated vehicle: it holds no mission (no sockets).

The emulated aircraft fly GUIDED (ArduPlane) or Guided Course (PX4) only, so every mission list
(mission, fence, rally) is empty and stays so:

* MISSION_REQUEST_LIST -> MISSION_COUNT 0 (of the requested ``mission_type``);
* an upload (MISSION_COUNT from the ground station) of 0 items, and MISSION_CLEAR_ALL ->
  MISSION_ACK MAV_MISSION_ACCEPTED (the list is, and stays, empty);
* an upload of n > 0 items -> MISSION_ACK MAV_MISSION_DENIED at once (nothing is requested;
  a ground station reports the upload refused instead of timing out);
* MISSION_REQUEST / MISSION_REQUEST_INT of any item -> MISSION_ACK MAV_MISSION_INVALID_SEQUENCE;
* MISSION_ACK, MISSION_SET_CURRENT and the rest: no answer.

Every answer is addressed to the system and component that asked.
"""

from __future__ import annotations

from typing import Any

from gcs.dialect import mavlink as mav

MAVLinkMessage = Any

MESSAGES = (
    "MISSION_REQUEST_LIST",
    "MISSION_COUNT",
    "MISSION_CLEAR_ALL",
    "MISSION_REQUEST",
    "MISSION_REQUEST_INT",
)


class EmptyMission:
    """Answers of a vehicle with no mission; ``counters`` counts the requests by type."""

    def __init__(self) -> None:
        self.counters: dict[str, int] = {}

    def handle(self, msg: MAVLinkMessage) -> list[MAVLinkMessage]:
        t = msg.get_type()
        if t not in MESSAGES:
            return []
        self.counters[t] = self.counters.get(t, 0) + 1
        to = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        mtype = int(getattr(msg, "mission_type", mav.MAV_MISSION_TYPE_MISSION) or 0)
        if t == "MISSION_REQUEST_LIST":
            return [mav.MAVLink_mission_count_message(to[0], to[1], 0, mtype)]
        if t == "MISSION_CLEAR_ALL" or (t == "MISSION_COUNT" and int(msg.count) == 0):
            result = mav.MAV_MISSION_ACCEPTED
        elif t == "MISSION_COUNT":
            result = mav.MAV_MISSION_DENIED
        else:
            result = mav.MAV_MISSION_INVALID_SEQUENCE
        return [mav.MAVLink_mission_ack_message(to[0], to[1], result, mtype)]


__all__ = ["MESSAGES", "EmptyMission"]
