"""The standoff dialect: XML <-> generated module, round trip, and decoding over real UDP."""

from __future__ import annotations

import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from gcs.dialect import BEARING_REPORT_ID, MAVGEN_ARGS, MAVLink, mavlink, xml_path
from gcs.link import bound_address, open_link, open_tlog
from gcs.link.codec import encode_bearing_scan
from gcs.link.connection import mavutil  # imported after MAVLINK20=1 is set

DIALECT_DIR = Path(mavlink.__file__).parent


def _xml_message(name: str) -> ET.Element:
    root = ET.parse(xml_path()).getroot()
    for m in root.iter("message"):
        if m.get("name") == name:
            return m
    raise AssertionError(f"{name} not in {xml_path()}")


def test_message_id_in_xml_and_module() -> None:
    m = _xml_message("BEARING_REPORT")
    assert int(m.get("id", "-1")) == BEARING_REPORT_ID == 1001000
    assert mavlink.MAVLINK_MSG_ID_BEARING_REPORT == BEARING_REPORT_ID
    assert mavlink.mavlink_map[BEARING_REPORT_ID] is mavlink.MAVLink_bearing_report_message
    fields = [f.get("name") for f in m.iter("field")]
    assert fields == mavlink.MAVLink_bearing_report_message.fieldnames
    # outside every public range (largest public allocation ends at 60099) and 24-bit
    assert 60099 < BEARING_REPORT_ID < (1 << 24)


def test_includes_ship_next_to_the_xml() -> None:
    for name in (
        "standoff.xml",
        "ardupilotmega.xml",
        "common.xml",
        "standard.xml",
        "minimal.xml",
        "uAvionix.xml",
        "icarous.xml",
        "loweheiser.xml",
        "cubepilot.xml",
        "csAirLink.xml",
    ):
        assert (DIALECT_DIR / name).is_file(), name


def test_checked_in_module_matches_regeneration(tmp_path: Path) -> None:
    out = tmp_path / "standoff_dialect.py"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pymavlink.tools.mavgen",
            *MAVGEN_ARGS,
            f"--output={out}",
            str(xml_path()),
        ],
        check=True,
        capture_output=True,
    )
    regenerated = out.read_text()
    checked_in = (DIALECT_DIR / "standoff_dialect.py").read_text()
    assert regenerated == checked_in, "regenerate gcs/dialect/standoff_dialect.py (see README)"


def test_common_messages_present_with_stock_crc_extras() -> None:
    from pymavlink.dialects.v20 import common as stock

    for msg_id, cls in stock.mavlink_map.items():
        assert mavlink.mavlink_map[msg_id].crc_extra == cls.crc_extra, cls.msgname


def test_encode_decode_round_trip() -> None:
    tx = MAVLink(None, srcSystem=12, srcComponent=1)
    rx = MAVLink(None)
    rx.robust_parsing = True
    msgs = encode_bearing_scan(
        tx, 123_456_789, 42, [0.5, 6.0], [0.1, -0.2], [0.01, 0.02], [0.03, 0.04]
    )
    buf = b"".join(m.pack(tx) for m in msgs)
    out = rx.parse_buffer(buf)
    assert out is not None and len(out) == 2
    for m_in, m_out in zip(msgs, out, strict=True):
        assert m_out.get_type() == "BEARING_REPORT"
        assert m_out.get_srcSystem() == 12
        assert (m_out.time_usec, m_out.scan_seq, m_out.index, m_out.count) == (
            123_456_789,
            42,
            m_in.index,
            2,
        )
        assert m_out.azimuth == pytest.approx(m_in.azimuth, abs=1e-6)
        assert m_out.elevation_std == pytest.approx(m_in.elevation_std, abs=1e-7)


def _wait(link, pred, timeout_s: float = 3.0) -> list:  # noqa: ANN001
    got: list = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not pred(got):
        got.extend(link.recv(0.05))
    return got


def test_end_to_end_udp_decodes_every_bearing_report(tmp_path: Path) -> None:
    """A plain pymavlink udpout sender -> gcs.link udpin receiver; the MAVLINK20 pitfall."""
    tlog = tmp_path / "rx.tlog"
    with open_link("udpin:127.0.0.1:0", 255, 190, tlog=tlog) as gcs:
        host, port = bound_address(gcs)
        sender = mavutil.mavlink_connection(
            f"udpout:{host}:{port}", source_system=7, source_component=1
        )
        try:
            sender.mav.heartbeat_send(
                mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0
            )
            sent = []
            for seq in range(20):
                scan = encode_bearing_scan(
                    None,
                    1000 * seq,
                    seq,
                    [0.1 * seq] * (seq % 4),
                    [0.05] * (seq % 4),
                    [0.01] * (seq % 4),
                    [0.02] * (seq % 4),
                )
                for m in scan:
                    sender.mav.send(m)
                    sent.append((m.scan_seq, m.index, m.count))
            got = _wait(
                gcs, lambda g: sum(m.get_type() == "BEARING_REPORT" for m in g) >= len(sent)
            )
            # the GCS can answer the vehicle at the address it spoke from
            assert gcs.peers[7][1] == sender.port.getsockname()[1]
            assert gcs.send(mavlink.MAVLink_command_long_message(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            reply = sender.recv_match(type="COMMAND_LONG", blocking=True, timeout=2)
            assert reply is not None and reply.command == 400
        finally:
            sender.close()
    reports = [m for m in got if m.get_type() == "BEARING_REPORT"]
    assert sorted((m.scan_seq, m.index, m.count) for m in reports) == sorted(sent)
    assert all(m.get_srcSystem() == 7 for m in reports)
    assert gcs.counters["unknown_id"] == 0 and gcs.counters["malformed"] == 0
    assert any(m.get_type() == "HEARTBEAT" for m in got)

    # the tlog holds every frame in and out and reads back through mavutil with the dialect
    log = open_tlog(tlog)
    types = []
    while (m := log.recv_match()) is not None:
        types.append(m.get_type())
    log.close()
    assert types.count("BEARING_REPORT") == len(sent)
    assert types.count("HEARTBEAT") == 1 and types.count("COMMAND_LONG") == 1
    log = open_tlog(tlog)
    first = log.recv_match(type="BEARING_REPORT")
    log.close()
    assert first is not None and first.get_msgId() == BEARING_REPORT_ID


def test_stock_mavutil_connection_would_not_decode_it() -> None:
    """Why open_link installs its own codec: mavutil's stock dialect lacks BEARING_REPORT."""
    rx = mavutil.mavlink_connection("udpin:127.0.0.1:0")
    port = rx.port.getsockname()[1]
    tx = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=3)
    try:
        tx.mav.send(encode_bearing_scan(None, 1, 1, [0.2], [0.0], [0.01], [0.01])[0])
        m = rx.recv_match(blocking=True, timeout=2)
        assert m is not None and m.get_type() == f"UNKNOWN_{BEARING_REPORT_ID}"
    finally:
        rx.close()
        tx.close()


def test_fleet_routing_by_system_id() -> None:
    """udpin: a command to system X goes only to X's socket; unknown X is counted."""
    with open_link("udpin:127.0.0.1:0", 255, 190) as gcs:
        host, port = bound_address(gcs)
        vehicles = {sysid: open_link(f"udpout:{host}:{port}", sysid, 1) for sysid in (1, 2, 3)}
        try:
            for sysid, v in vehicles.items():
                v.send(
                    mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0, 3
                    )
                )
                assert sysid in {m.get_srcSystem() for m in _wait(gcs, lambda g: bool(g))}
            assert set(gcs.peers) == {1, 2, 3}
            assert gcs.send(mavlink.MAVLink_command_long_message(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            got2 = _wait(vehicles[2], lambda g: bool(g), 2.0)
            assert [m.target_system for m in got2] == [2]
            assert vehicles[1].recv(0.2) == [] and vehicles[3].recv(0.05) == []
            assert not gcs.send(
                mavlink.MAVLink_command_long_message(9, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            )
            assert gcs.counters["no_route"] == 1
            # broadcast (no target) reaches everyone
            assert gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            for v in vehicles.values():
                assert _wait(v, lambda g: bool(g), 2.0)
        finally:
            for v in vehicles.values():
                v.close()


def test_send_as_uses_own_ids_and_sequence() -> None:
    with open_link("udpin:127.0.0.1:0", 255, 190) as gcs:
        host, port = bound_address(gcs)
        with open_link(f"udpout:{host}:{port}", 1, 1) as host_link:
            hb = mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)
            host_link.send(hb)
            host_link.send_as(hb, 5, 100)
            host_link.send_as(hb, 5, 100)
            got = _wait(gcs, lambda g: len(g) >= 3)
    ids = [(m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) for m in got]
    assert ids == [(1, 1, 0), (5, 100, 0), (5, 100, 1)]
    assert gcs.peers[5] == gcs.peers[1]


def test_signing_accepts_signed_and_rejects_unsigned() -> None:
    from gcs.link import Signing

    key = bytes(range(32))
    with open_link("udpin:127.0.0.1:0", 255, 190, signing=Signing(key)) as gcs:
        host, port = bound_address(gcs)
        with (
            open_link(f"udpout:{host}:{port}", 4, 1, signing=Signing(key)) as good,
            open_link(f"udpout:{host}:{port}", 5, 1) as bad,
        ):
            hb = mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)
            bad.send(hb)
            good.send(hb)
            got = _wait(gcs, lambda g: bool(g))
            time.sleep(0.05)
            got += gcs.recv(0.05)
    assert [m.get_srcSystem() for m in got] == [4]
    assert got[0].get_signed()
    assert gcs.counters["unsigned"] == 1  # counted apart from bad signatures
