"""Frames of a public MAVLink dialect that the standoff dialect does not decode.

The standoff dialect is ardupilotmega.xml plus BEARING_REPORT, so ArduPilot's own telemetry
decodes. A frame whose id no dialect defines is a rejection (``unknown_id``); a frame whose id
another public dialect defines (PX4's development.xml messages, a companion computer's
storm32 or ASLUAV message: anything in pymavlink's ``all`` dialect) is someone's ordinary
traffic that the ground station has no use for, and is counted as ``ignored``, not rejected.
"""

from __future__ import annotations

from functools import cache


@cache
def _public_ids() -> frozenset[int]:
    from pymavlink.dialects.v20 import all as everything  # large: loaded on first need

    return frozenset(int(i) for i in everything.mavlink_map)


def unknown_msg_id(msg_type: str) -> int | None:
    """Message id of an ``UNKNOWN_<id>`` message (pymavlink's name for undecoded frames)."""
    head, _, tail = msg_type.partition("_")
    return int(tail) if head == "UNKNOWN" and tail.isdigit() else None


def is_public(msg_id: int) -> bool:
    """``msg_id`` is defined by some public dialect pymavlink ships (``all.xml``)."""
    return int(msg_id) in _public_ids()


__all__ = ["is_public", "unknown_msg_id"]
