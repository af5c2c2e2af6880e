"""MAVLink 2 signing on the receive path: unsigned and badly signed frames are refused and
counted, and a forged frame with a future timestamp cannot lock a genuine vehicle out."""

from __future__ import annotations

import struct
import time

import pytest

from gcs.dialect import mavlink as dialect
from gcs.link.connection import Signing, open_link

KEY = bytes(range(32))
OTHER_KEY = bytes(32 - i for i in range(32))


def _now_ts() -> int:
    return int((time.time() - 1420070400) * 1e5)


def _sender(key: bytes | None, sysid: int = 7, ts: int | None = None) -> dialect.MAVLink:
    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 1
        mav.signing.timestamp = _now_ts() if ts is None else ts
    return mav


def _heartbeat(mav: dialect.MAVLink) -> bytes:
    msg = dialect.MAVLink_heartbeat_message(
        dialect.MAV_TYPE_FIXED_WING, dialect.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 15, 0, 3
    )
    return bytes(msg.pack(mav, force_mavlink1=False))


def _forge_future(frame: bytes, timestamp: int) -> bytes:
    """Same header, payload and CRC, a far-future timestamp, and a signature nobody computed."""
    return frame[:-12] + struct.pack("<IH", timestamp & 0xFFFFFFFF, timestamp >> 32) + b"\0" * 6


@pytest.fixture
def gcs_link():
    link = open_link("udpin:127.0.0.1:0", 255, 190, signing=Signing(KEY))
    yield link
    link.close()


def test_genuine_signed_frames_are_accepted(gcs_link) -> None:
    mav = _sender(KEY)
    got = gcs_link.feed(_heartbeat(mav) + _heartbeat(mav))
    assert [m.get_type() for m in got] == ["HEARTBEAT", "HEARTBEAT"]


def test_unsigned_and_badly_signed_frames_are_refused_and_counted_apart(gcs_link) -> None:
    assert gcs_link.feed(_heartbeat(_sender(None))) == []
    assert gcs_link.feed(_heartbeat(_sender(OTHER_KEY))) == []
    assert gcs_link.counters["unsigned"] == 1
    assert gcs_link.counters["bad_signature"] == 1
    assert gcs_link.counters["rx_frames"] == 0


def test_replayed_frame_is_refused(gcs_link) -> None:
    frame = _heartbeat(_sender(KEY))
    assert len(gcs_link.feed(frame)) == 1
    assert gcs_link.feed(frame) == []
    assert gcs_link.counters["bad_signature"] == 1


def test_forged_future_timestamp_cannot_lock_out_the_vehicle(gcs_link) -> None:
    vehicle = _sender(KEY)
    assert len(gcs_link.feed(_heartbeat(vehicle))) == 1
    forged = _forge_future(_heartbeat(vehicle), timestamp=(1 << 47))
    assert gcs_link.feed(forged) == []
    assert gcs_link.counters["bad_signature"] == 1
    # the genuine vehicle keeps getting through after the attack
    later = [gcs_link.feed(_heartbeat(vehicle)) for _ in range(5)]
    assert all(len(x) == 1 for x in later)


def test_stock_pymavlink_is_locked_out_by_the_same_forgery() -> None:
    """Why the check exists: the generated codec records the forged timestamp first."""
    stock = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    stock.signing.secret_key = KEY
    stock.signing.timestamp = _now_ts()
    vehicle = _sender(KEY)
    stock.decode(bytearray(_heartbeat(vehicle)))
    with pytest.raises(dialect.MAVError):
        stock.decode(bytearray(_forge_future(_heartbeat(vehicle), timestamp=(1 << 47))))
    with pytest.raises(dialect.MAVError):  # the genuine frame is now refused as "old"
        stock.decode(bytearray(_heartbeat(vehicle)))
