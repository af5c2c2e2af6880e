"""Codec: ScanAssembler, command builders, validators, and the never-raising receive path."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.dialect import MAVLink, mavlink
from gcs.link import open_link
from gcs.link.codec import (
    DEFAULT_HEADING_ACCEL_MSS,
    PLANE_MODE_GUIDED,
    ScanAssembler,
    cmd_change_altitude,
    cmd_change_heading,
    cmd_change_speed,
    cmd_request_message,
    cmd_set_message_interval,
    cmd_set_mode,
    decode_global_position_int,
    encode_bearing_scan,
    finite,
    nonfinite_fields,
    wrap_compass_rad,
    wrap_heading_deg,
)


def _scan(seq: int, n: int, sysid: int = 1, t: int = 1000) -> list:
    tx = MAVLink(None, srcSystem=sysid, srcComponent=1)
    msgs = encode_bearing_scan(
        tx, t, seq, np.linspace(0.1, 3.0, n), np.full(n, 0.1), np.full(n, 0.01), np.full(n, 0.02)
    )
    rx = MAVLink(None)
    # decode so header fields (source ids) are set, as after a real link
    return [rx.decode(bytearray(m.pack(tx))) for m in msgs]


# -- encode ------------------------------------------------------------------------------------
def test_encode_empty_scan_is_one_count_zero_message() -> None:
    (m,) = encode_bearing_scan(None, 5, 9, [], [], [], [])
    assert (m.count, m.index, m.scan_seq, m.time_usec) == (0, 0, 9, 5)


def test_encode_wraps_azimuth_and_validates() -> None:
    msgs = encode_bearing_scan(
        None, 0, 2**32 + 3, [-0.1, 2 * math.pi, 2 * math.pi - 1e-9], [0, 0, 0], [0.1] * 3, [0.1] * 3
    )
    assert msgs[0].scan_seq == 3
    az = [m.azimuth for m in msgs]
    assert az[0] == pytest.approx(2 * math.pi - 0.1) and az[1] == 0.0 and az[2] == 0.0
    assert np.all(np.float32(wrap_compass_rad(az)) < np.float32(2 * math.pi))
    with pytest.raises(ValueError, match="must have the same length"):
        encode_bearing_scan(None, 0, 0, [0.1], [0.1, 0.2], [0.1], [0.1])
    with pytest.raises(ValueError, match="non-finite azimuth"):
        encode_bearing_scan(None, 0, 0, [math.nan], [0.1], [0.1], [0.1])
    with pytest.raises(ValueError, match="standard deviations must be > 0"):
        encode_bearing_scan(None, 0, 0, [0.1], [0.1], [0.0], [0.1])
    with pytest.raises(ValueError, match="at most 255 detections, got 256"):
        encode_bearing_scan(None, 0, 0, *([np.zeros(256) + 0.1] * 4))


# -- assembler ---------------------------------------------------------------------------------
def test_assembler_shuffled_complete_scan() -> None:
    msgs = _scan(7, 5)
    random.Random(1).shuffle(msgs)
    asm = ScanAssembler()
    out = [s for m in msgs for s in asm.add(m, 0.0)]
    assert len(out) == 1
    s = out[0]
    assert s.complete and s.count == 5 and s.indices == (0, 1, 2, 3, 4)
    assert (s.sysid, s.compid, s.scan_seq, s.time_usec) == (1, 1, 7, 1000)
    np.testing.assert_allclose(s.azimuth_compass_rad, np.linspace(0.1, 3.0, 5), atol=1e-6)
    assert asm.pending() == 0 and asm.counters["complete"] == 1


def test_assembler_duplicates_ignored_and_counted() -> None:
    msgs = _scan(1, 3)
    asm = ScanAssembler()
    out = []
    for m in [msgs[0], msgs[0], msgs[1], msgs[2], msgs[2], msgs[1]]:
        out += asm.add(m, 0.0)
    assert len(out) == 1 and out[0].complete and out[0].n == 3
    assert asm.counters["duplicate"] == 3  # one before completion, two after


def test_assembler_missing_detection_timeout_gives_partial() -> None:
    msgs = _scan(2, 4)
    asm = ScanAssembler(timeout_s=0.5)
    out = []
    for m in (msgs[0], msgs[3]):
        out += asm.add(m, 10.0)
    assert out == [] and asm.pending() == 1
    assert asm.poll(10.2) == []
    (s,) = asm.poll(10.6)
    assert not s.complete and s.indices == (0, 3) and s.count == 4
    assert asm.counters["partial"] == 1 and asm.counters["missing_detections"] == 2
    assert asm.add(msgs[1], 10.7) == [] and asm.counters["late"] == 1


def test_assembler_newer_scan_flushes_partial_and_sources_are_separate() -> None:
    a1, a2 = _scan(1, 3, sysid=1), _scan(2, 2, sysid=1)
    b1 = _scan(1, 2, sysid=2)
    asm = ScanAssembler(timeout_s=5.0)
    assert asm.add(a1[0], 0.0) == []
    assert asm.add(b1[0], 0.0) == []  # another vehicle: does not evict sysid 1's scan
    out = asm.add(a2[0], 0.1)  # newer scan of sysid 1: scan 1 goes out partial
    assert [(s.sysid, s.scan_seq, s.complete, s.n) for s in out] == [(1, 1, False, 1)]
    out = asm.add(a2[1], 0.1) + asm.add(b1[1], 0.1)
    assert [(s.sysid, s.scan_seq, s.complete) for s in out] == [(1, 2, True), (2, 1, True)]
    assert asm.add(a1[1], 0.2) == [] and asm.counters["late"] == 1


def test_assembler_max_open_tolerates_reordering_and_seq_wrap() -> None:
    last, first = _scan(2**32 - 1, 2), _scan(0, 1)  # 0 is newer than 2^32-1
    asm = ScanAssembler(max_open=2)
    out = asm.add(last[0], 0.0) + asm.add(first[0], 0.0) + asm.add(last[1], 0.0)
    assert [(s.scan_seq, s.complete) for s in out] == [(0, True), (2**32 - 1, True)]
    # with one slot, an old scan arriving after a newer one is late, not a new open scan
    asm1 = ScanAssembler(max_open=1)
    asm1.add(_scan(5, 2)[0], 0.0)
    assert asm1.add(_scan(4, 2)[0], 0.0) == [] and asm1.counters["late"] == 1


def test_assembler_empty_scans() -> None:
    asm = ScanAssembler()
    (e,) = asm.add(_scan(3, 0)[0], 0.0)
    assert e.complete and e.count == 0 and e.n == 0 and e.azimuth_compass_rad.shape == (0,)
    assert asm.add(_scan(3, 0)[0], 0.0) == [] and asm.counters["duplicate"] == 1
    assert asm.counters["empty"] == 1


def test_assembler_inconsistent_bad_index_nonfinite() -> None:
    asm = ScanAssembler()
    m0 = _scan(1, 2)[0]
    assert asm.add(m0, 0.0) == []
    other = _scan(1, 3)[1]  # same seq, different count
    assert asm.add(other, 0.0) == [] and asm.counters["inconsistent"] == 1
    bad = mavlink.MAVLink_bearing_report_message(1000, 9, 5, 2, 0.1, 0.1, 0.1, 0.1)
    bad._header = m0._header
    assert asm.add(bad, 0.0) == [] and asm.counters["bad_index"] == 1
    nan = mavlink.MAVLink_bearing_report_message(1000, 1, 1, 2, math.nan, 0.1, 0.1, 0.1)
    nan._header = m0._header
    (s,) = asm.add(nan, 0.0)
    assert s.complete and s.indices == (0,) and asm.counters["non_finite"] == 1
    assert asm.add(mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3), 0.0) == []


def test_assembler_flush() -> None:
    asm = ScanAssembler()
    asm.add(_scan(1, 2)[0], 0.0)
    (s,) = asm.flush()
    assert not s.complete and asm.pending() == 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 6), min_size=1, max_size=6), st.randoms(use_true_random=False))
def test_assembler_random_order_each_scan_emitted_once(sizes: list[int], rnd) -> None:  # noqa: ANN001
    msgs = [m for seq, n in enumerate(sizes) for m in _scan(seq, n)]
    msgs += rnd.sample(msgs, k=len(msgs) // 3)  # duplicates
    rnd.shuffle(msgs)
    asm = ScanAssembler(max_open=len(sizes) + 1)
    out = [s for m in msgs for s in asm.add(m, 0.0)] + asm.flush()
    assert sorted(s.scan_seq for s in out) == list(range(len(sizes)))
    assert all(s.complete and s.n == sizes[s.scan_seq] for s in out)


# -- telemetry ---------------------------------------------------------------------------------
def test_decode_global_position_int() -> None:
    m = mavlink.MAVLink_global_position_int_message(
        1234, 473977420, 85455940, 505000, 100250, -150, 250, 30, 27050
    )
    p = decode_global_position_int(m)
    assert p.time_boot_ms == 1234
    assert p.lat_deg == pytest.approx(47.397742) and p.lon_deg == pytest.approx(8.545594)
    assert p.alt_m == pytest.approx(505.0) and p.relative_alt_m == pytest.approx(100.25)
    assert (p.vn_mps, p.ve_mps, p.vd_mps) == pytest.approx((-1.5, 2.5, 0.3))
    assert p.hdg_deg == pytest.approx(270.5)
    m.hdg = 65535
    assert math.isnan(decode_global_position_int(m).hdg_deg)


# -- commands ----------------------------------------------------------------------------------
def _round_trip(msg):  # noqa: ANN001, ANN202
    tx = MAVLink(None, srcSystem=255, srcComponent=190)
    return MAVLink(None).decode(bytearray(msg.pack(tx)))


def test_change_heading() -> None:
    m = _round_trip(cmd_change_heading(3, 1, -90.0))
    assert m.get_type() == "COMMAND_INT" and m.command == 43002
    assert m.command == mavlink.MAV_CMD_GUIDED_CHANGE_HEADING
    assert (m.target_system, m.target_component) == (3, 1)
    assert m.param1 == mavlink.HEADING_TYPE_HEADING == 1
    assert m.param2 == pytest.approx(270.0)
    assert m.param3 == pytest.approx(DEFAULT_HEADING_ACCEL_MSS, rel=1e-6) and m.param3 > 0.05
    assert wrap_heading_deg(360.0) == 0.0 and wrap_heading_deg(-1e-9) == 0.0
    assert wrap_heading_deg(720.5) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="accel_limit_mss must be > 0"):
        cmd_change_heading(3, 1, 10.0, accel_limit_mss=0.0)
    with pytest.raises(ValueError, match="heading_deg must be finite"):
        cmd_change_heading(3, 1, math.nan)


def test_change_speed() -> None:
    m = _round_trip(cmd_change_speed(3, 1, 22.5))
    assert m.command == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED == 43000
    assert m.param1 == mavlink.SPEED_TYPE_AIRSPEED == 0
    assert (m.param2, m.param3) == (22.5, 0.0)
    with pytest.raises(ValueError, match="airspeed_mps must be finite"):
        cmd_change_speed(3, 1, math.inf)


def test_change_altitude() -> None:
    m = _round_trip(cmd_change_altitude(3, 1, 120.0))
    assert m.command == mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE == 43001
    assert m.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert m.z == 120.0 and m.param3 == 0.0
    for bad, why in (
        (0.0, "exactly 0 m or -1 m"),
        (-1.0, "exactly 0 m or -1 m"),
        (math.nan, "finite"),
    ):
        with pytest.raises(ValueError, match=why):
            cmd_change_altitude(3, 1, bad)
    with pytest.raises(ValueError, match="in frame 1"):
        cmd_change_altitude(3, 1, 100.0, frame=mavlink.MAV_FRAME_LOCAL_NED)


def test_set_mode_request_and_interval() -> None:
    m = _round_trip(cmd_set_mode(3, 1))
    assert m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE
    assert m.param1 == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and m.param2 == 15
    assert PLANE_MODE_GUIDED == 15
    r = _round_trip(cmd_request_message(3, 1, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert r.command == mavlink.MAV_CMD_REQUEST_MESSAGE and r.param1 == 148
    i = _round_trip(cmd_set_message_interval(3, 1, 33, 0.1))
    assert i.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and i.param2 == pytest.approx(1e5)


def test_finite_validator() -> None:
    ok = cmd_change_speed(1, 1, 20.0)
    assert finite(ok) and nonfinite_fields(ok) == ()
    m = mavlink.MAVLink_command_int_message(1, 1, 0, 43001, 0, 0, 0, math.nan, 0, 0, 0, 0, math.inf)
    assert nonfinite_fields(m) == ("param2", "z") and not finite(m)
    q = mavlink.MAVLink_attitude_quaternion_message(0, 1.0, math.nan, 0, 0, 0, 0, 0)
    assert nonfinite_fields(q) == ("q2",)


# -- receive path never raises -----------------------------------------------------------------
@pytest.fixture(scope="module")
def rx_link():  # noqa: ANN201
    with open_link("udpin:127.0.0.1:0", 255, 190) as link:
        yield link


def _valid_frame() -> bytes:
    tx = MAVLink(None, srcSystem=9, srcComponent=1)
    return bytes(encode_bearing_scan(None, 1, 1, [0.3], [0.0], [0.01], [0.01])[0].pack(tx))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_never_raise_and_are_counted(rx_link, data: bytes) -> None:  # noqa: ANN001
    before = dict(rx_link.counters)
    out = rx_link.feed(data, ("127.0.0.1", 1))
    bad = sum(
        rx_link.counters[k] - before[k]
        for k in ("bad_crc", "malformed", "unknown_id", "bad_signature")
    )
    assert isinstance(out, list)
    if data and not out:
        assert bad >= 1  # nothing decoded from non-empty garbage: it was counted
    # the parser is clean after every datagram: a valid frame right after decodes
    assert [m.get_type() for m in rx_link.feed(_valid_frame())] == ["BEARING_REPORT"]


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.binary(max_size=300))
def test_valid_frame_inside_garbage_datagram_survives(rx_link, pre: bytes, post: bytes) -> None:  # noqa: ANN001
    frame = _valid_frame()
    out = rx_link.feed(pre + frame + post)
    if 0xFD not in pre and 0xFE not in pre:
        assert any(m.get_type() == "BEARING_REPORT" and m.get_srcSystem() == 9 for m in out)


def test_corrupted_frames_are_classified(rx_link) -> None:  # noqa: ANN001
    before = dict(rx_link.counters)
    f = bytearray(_valid_frame())
    f[-1] ^= 0xFF  # CRC byte
    assert rx_link.feed(bytes(f)) == []
    assert rx_link.counters["bad_crc"] == before["bad_crc"] + 1
    tx = MAVLink(None, srcSystem=9, srcComponent=1)
    raw = bytearray(mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(tx))
    raw[7:10] = (4_000_000).to_bytes(3, "little")  # unknown id (CRC then cannot be checked)
    assert rx_link.feed(bytes(raw)) == []
    assert rx_link.counters["unknown_id"] == before["unknown_id"] + 1
    assert rx_link.feed(_valid_frame()[:15]) == []  # truncated datagram
    assert rx_link.counters["malformed"] > before["malformed"]


def test_random_datagrams_over_real_socket_never_raise() -> None:
    import socket

    rnd = random.Random(7)
    with open_link("udpin:127.0.0.1:0", 255, 190) as link:
        addr = link.conn.port.getsockname()
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for _ in range(200):
                s.sendto(rnd.randbytes(rnd.randint(1, 400)), addr)
            s.sendto(_valid_frame(), addr)
            got = []
            for _ in range(40):
                got += link.recv(0.05)
                if got:
                    break
        finally:
            s.close()
        assert any(m.get_type() == "BEARING_REPORT" for m in got)
        assert (
            link.counters["malformed"] + link.counters["bad_crc"] + link.counters["unknown_id"] > 0
        )


def test_global_position_int_encode_decode_round_trip() -> None:
    from gcs.link.codec import decode_global_position_int, encode_global_position_int

    msg = encode_global_position_int(
        12345, 47.3977419, 8.5455939, 988.4, 500.2, 29.5, -3.25, 0.5, 359.996
    )
    g = decode_global_position_int(msg)
    assert (g.time_boot_ms, round(g.lat_deg, 7), round(g.lon_deg, 7)) == (
        12345,
        47.3977419,
        8.5455939,
    )
    assert abs(g.alt_m - 988.4) < 1e-3 and abs(g.relative_alt_m - 500.2) < 1e-3
    assert (g.vn_mps, g.ve_mps, g.vd_mps) == (29.5, -3.25, 0.5)
    assert g.hdg_deg == 0.0  # 359.996 rounds to 36000 cdeg, wrapped into [0, 36000)
    fast = decode_global_position_int(encode_global_position_int(0, 0, 0, 0, 0, 400.0, 0, 0, 0))
    assert fast.vn_mps == 327.67  # clipped to int16 cm/s, not wrapped
    unknown = encode_global_position_int(0, 0, 0, 0, 0, 0, 0, 0, float("nan"))
    assert unknown.hdg == 65535 and math.isnan(decode_global_position_int(unknown).hdg_deg)
