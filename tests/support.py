"""Helpers shared by the tests: waiting on a condition with a deadline (never sleep, then
assert), MAVLink frames as a vehicle sends them, and a daemon on a port from the OS (its bound
socket handed over, never a port probed, closed and bound again)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, TypeVar

from gcs.dialect import MAVLink
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame
from gcs.link import Link, bound_address, open_link
from gcs.link.codec import encode_enu_state

T = TypeVar("T")


def wait_for(cond: Callable[[], T], timeout_s: float, what: str = "", step_s: float = 0.02) -> T:
    """Poll ``cond`` until it returns something truthy and return that; past ``timeout_s`` wall
    seconds, fail the test saying what was awaited (and the last value seen)."""
    end = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() >= end:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what or cond!r}")
        time.sleep(step_s)


# ---- frames ----------------------------------------------------------------------------------
def frame_from(msg: Any, sysid: int, compid: int) -> Any:
    """``msg`` as received from (sysid, compid): packed and parsed back."""
    buf = msg.pack(MAVLink(None, srcSystem=sysid, srcComponent=compid))
    got = MAVLink(None).parse_buffer(buf)
    assert got
    return got[0]


def heartbeat(custom_mode: int = 15, mav_type: int = mav.MAV_TYPE_FIXED_WING) -> Any:
    """An ArduPlane autopilot's HEARTBEAT (custom mode 15: GUIDED)."""
    return mav.MAVLink_heartbeat_message(
        mav_type,
        mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        custom_mode,
        mav.MAV_STATE_ACTIVE,
        3,
    )


def gpi(frame: LocalFrame, t_s: float, enu: Any, psi: float = 0.0, speed: float = 30.0) -> Any:
    """GLOBAL_POSITION_INT at boot time ``t_s`` of a vehicle at ENU ``enu`` of ``frame``."""
    return encode_enu_state(frame, int(round(t_s * 1e3)), enu, psi, speed)


# ---- a daemon on a port from the OS --------------------------------------------------------
def gcs_link() -> Link:
    """A ground station's listening link on a port the OS chose (hand it to the Daemon)."""
    return open_link("udpin:127.0.0.1:0", 255, 190)


def udp_port(link: Link) -> int:
    return int(bound_address(link)[1])


__all__ = ["frame_from", "gcs_link", "gpi", "heartbeat", "udp_port", "wait_for"]
