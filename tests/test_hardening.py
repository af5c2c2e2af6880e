"""Hardening of the link, the daemon and the emulator against strangers and restarts (issue 14):
a signing timestamp that follows the wall clock and survives a restart, the restart handshake,
nothing logged or routed before CRC and signature, bounded per-sender state, rate-limited mode
changes, vehicles that obey only their signed ground station."""

from __future__ import annotations

import os
import socket
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.daemon.runner import Daemon, DaemonConfig
from gcs.dialect import MAVLink
from gcs.dialect import mavlink as mav
from gcs.link import Signing, bound_address, open_link
from gcs.link.connection import Link
from gcs.mission import Mission
from gcs.mission_file import load_mission

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"
KEY = bytes(range(3, 35))


def wall_timestamp() -> int:
    """MAVLink 2 signing time now: 10 us units since 2015-01-01 00:00 UTC."""
    return int((time.time() - 1_420_070_400) * 100_000)


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


def _hb(mode: int = 15, mav_type: int = mav.MAV_TYPE_FIXED_WING) -> Any:
    return mav.MAVLink_heartbeat_message(
        mav_type, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 4, 3
    )


def _stock(sysid: int, compid: int, key: bytes | None, ts: int | None = None) -> MAVLink:
    """A plain pymavlink codec (a peer that keeps its own signing clock, as stock MAVLink does)."""
    m = MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.timestamp = wall_timestamp() if ts is None else ts
    return m


def _recv_until(link: Link, want: int, timeout_s: float = 3.0) -> list[Any]:
    got: list[Any] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < want and time.monotonic() < deadline:
        got.extend(link.recv(0.05))
    return got


def _signature_ts(frame: bytes) -> int:
    lo, hi = struct.unpack("<IH", frame[-12:-6])
    return lo + (hi << 32)


# ---- signing clock -------------------------------------------------------------------------------
def test_signing_timestamp_follows_the_wall_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    """A long-running side whose clock fell behind was refused by a restarted peer (issue 14.1):
    the timestamp now follows the wall clock, so a peer started later takes its stream."""
    vehicle = open_link("udpout:127.0.0.1:9", 1, 1, signing=Signing(KEY))
    real = time.time
    monkeypatch.setattr(time, "time", lambda: real() + 120.0)  # the fleet has flown 2 minutes
    gcs = open_link("udpin:127.0.0.1:0", 255, 190, signing=Signing(KEY))  # restarted now
    sent: list[bytes] = []
    vehicle.conn.write = sent.append  # the frame as it would leave
    try:
        assert vehicle.send(_hb())
        got = gcs.feed(sent[0], ("127.0.0.1", 9))
        assert [m.get_type() for m in got] == ["HEARTBEAT"], gcs.counters
        assert gcs.counters["bad_signature"] == 0
    finally:
        vehicle.close()
        gcs.close()


def test_signing_timestamp_is_reserved_across_a_restart(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Started again with a wall clock that went back an hour, a side never reuses a timestamp."""
    state = tmp_path / "signing-timestamp.json"
    a = open_link("udpin:127.0.0.1:0", 255, 190, signing=Signing(KEY, state_path=str(state)))
    first = int(a.mav.stamp_outgoing())
    a.close()
    assert state.exists()
    real = time.time
    monkeypatch.setattr(time, "time", lambda: real() - 3600.0)
    b = open_link("udpin:127.0.0.1:0", 255, 190, signing=Signing(KEY, state_path=str(state)))
    try:
        assert int(b.mav.signing.timestamp) > first
        assert int(b.mav.stamp_outgoing()) > first
    finally:
        b.close()


def test_restart_handshake_brings_a_lagging_peer_in_and_replays_stay_out() -> None:
    """A peer whose signing clock lags 10 minutes (stock pymavlink, an autopilot without a clock)
    is refused by a side that just started, answered with one signed TIMESYNC, moves its clock up
    and is taken from its next frame; its old frame replayed stays refused."""
    gcs = open_link("udpin:127.0.0.1:0", 255, 190, signing=Signing(KEY))
    peer_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer_sock.bind(("127.0.0.1", 0))
    peer_sock.settimeout(2.0)
    peer = _stock(1, 1, KEY, ts=wall_timestamp() - 600 * 100_000)
    try:
        old = bytes(_hb().pack(peer))
        peer_sock.sendto(old, bound_address(gcs))
        assert _recv_until(gcs, 1, 0.5) == []
        assert gcs.counters["stale_stream"] == 1 and gcs.counters["challenges"] == 1
        data, _ = peer_sock.recvfrom(65535)
        answer = peer.parse_buffer(data)
        assert answer and answer[0].get_type() == "TIMESYNC"  # verified, clock moved up
        assert peer.signing.timestamp >= wall_timestamp() - 100_000
        peer_sock.sendto(bytes(_hb().pack(peer)), bound_address(gcs))
        got = _recv_until(gcs, 1)
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        peer_sock.sendto(old, bound_address(gcs))  # the replay
        assert _recv_until(gcs, 1, 0.3) == []
        assert gcs.counters["rx_frames"] == 1
    finally:
        peer_sock.close()
        gcs.close()


def test_frames_signed_before_a_restart_are_not_taken_by_the_restarted_side() -> None:
    """MAVLink's one-minute window would take a frame recorded just before a restart once more;
    a restarted side takes no new stream older than its own start."""
    peer = _stock(1, 1, KEY)
    recorded = bytes(_hb(mode=12).pack(peer))
    time.sleep(0.01)
    gcs = open_link("udpin:127.0.0.1:0", 255, 190, signing=Signing(KEY))
    try:
        assert gcs.feed(recorded, ("127.0.0.1", 9)) == []
        assert gcs.counters["bad_signature"] == 1 and gcs.counters["stale_stream"] == 1
        assert gcs.peers == {}
    finally:
        gcs.close()


# ---- nothing before CRC and signature --------------------------------------------------------
def _unknown_id_frame(signed: bool) -> bytes:
    base = bytearray(_hb().pack(_stock(1, 1, KEY if signed else None)))
    base[7:10] = (0x123456).to_bytes(3, "little")  # an id no dialect has; CRC now garbage
    if signed:
        base[-6:] = os.urandom(6)
    return bytes(base)


@pytest.mark.parametrize("signed", [True, False])
def test_unknown_ids_never_reach_the_tlog_or_the_routes(tmp_path: Path, signed: bool) -> None:
    tlog = tmp_path / "flight.tlog"
    gcs = open_link("udpin:127.0.0.1:0", 255, 190, signing=Signing(KEY), tlog=tlog)
    try:
        frame = _unknown_id_frame(signed)
        for i in range(2000):
            gcs.feed(frame, ("127.0.0.1", 10000 + i))
        gcs.write_tlog(None)
        assert tlog.stat().st_size == 0
        assert gcs.component_peers == {} and gcs.peers == {}
        want = "bad_signature" if signed else "unsigned"
        assert gcs.counters[want] == 2000 and gcs.counters["rx_frames"] == 0
    finally:
        gcs.close()


def test_unknown_ids_on_an_unsigned_link_are_counted_not_logged(tmp_path: Path) -> None:
    tlog = tmp_path / "flight.tlog"
    gcs = open_link("udpin:127.0.0.1:0", 255, 190, tlog=tlog)
    try:
        for _ in range(100):
            gcs.feed(_unknown_id_frame(False), ("127.0.0.1", 9))
        gcs.feed(bytes(_hb().pack(_stock(1, 1, None))), ("127.0.0.1", 9))
        gcs.write_tlog(None)
        assert gcs.counters["unknown_id"] == 100
        assert tlog.stat().st_size == 8 + len(bytes(_hb().pack(_stock(1, 1, None))))
    finally:
        gcs.close()


# ---- per-sender state --------------------------------------------------------------------------
def test_junk_from_many_addresses_leaves_no_per_sender_state() -> None:
    gcs = open_link("udpin:127.0.0.1:0", 255, 190)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(200)]
    try:
        for s in socks:
            s.sendto(b"\x00junk" * 5, bound_address(gcs))
        deadline = time.monotonic() + 3.0
        while gcs.counters["malformed"] < 200 and time.monotonic() < deadline:
            gcs.recv(0.05)
        assert gcs.counters["malformed"] >= 200
        assert len(gcs.conn.clients) == 0 and len(gcs.conn.clients_last_alive) == 0
        assert gcs.component_peers == {}
    finally:
        for s in socks:
            s.close()
        gcs.close()


class _CountingPort:
    """Stands in for the listening socket's sendto (counts datagrams by address)."""

    def __init__(self, real: Any) -> None:
        self.real = real
        self.sent: list[tuple[str, int]] = []

    def sendto(self, buf: bytes, addr: tuple[str, int]) -> int:
        self.sent.append(addr)
        return len(buf)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real, name)


def test_forged_systems_get_no_route_and_heartbeats_go_only_to_discovered_vehicles(
    mission: Mission,
) -> None:
    """64,256 forged (sysid, compid) pairs turned the 1 Hz GCS heartbeat into ~57,000 datagrams
    a second (issue 14.3); routes now exist only for the mission's systems, a bounded number of
    components each, and the heartbeat goes to discovered vehicles only."""
    from gcs.link.connection import MAX_COMPONENTS_PER_SYSTEM, ROUTE_TTL_S

    link = open_link("udpin:127.0.0.1:0", 255, 190)
    d = Daemon(mission, DaemonConfig(mavlink_url="udpin"), link)
    port = _CountingPort(link.conn.port)
    link.conn.port = port
    try:
        now = time.perf_counter()
        n = 0
        for sysid in range(1, 255):
            for compid in [1, *range(2, 256, 4)]:
                d.receive(bytes(_hb().pack(_stock(sysid, compid, None))), now, ("127.0.0.2", n))
                n += 1
        assert set(s for s, _ in link.component_peers) <= {1, 2, 3, 4}
        assert len(link.component_peers) <= 4 * MAX_COMPONENTS_PER_SYSTEM
        port.sent.clear()
        assert link.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        assert len(port.sent) == 4  # the four vehicles (their autopilots), once each
        assert set(port.sent) == {link.peers[s] for s in (1, 2, 3, 4)}
        # only discovered vehicles: forget vehicle 4, and it gets no heartbeat
        del d.registry.by_sysid[4]
        port.sent.clear()
        link.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        assert link.peers[4] not in port.sent and len(port.sent) == 3
        # and routes expire
        assert link.expire_routes(time.monotonic() + ROUTE_TTL_S + 1.0) > 0
        assert link.component_peers == {} and link.peers == {}
    finally:
        link.conn.port = port.real
        d.link.close()


# ---- mode changes ------------------------------------------------------------------------------
def test_forged_mode_toggles_are_acted_on_once_per_second(mission: Mission) -> None:
    """20,000 forged heartbeats toggling a vehicle's mode made 30,099 commands (issue 14.4)."""
    from test_hostile_link import Bench

    b = Bench(mission)
    for _ in range(3):
        b.fly_step()
    d = b.daemon
    tx0 = d.link.counters["tx_frames"] + d.link.counters["no_route"]
    t0 = time.perf_counter()
    lines: list[str] = []
    d.info = lambda text, *a, **kw: lines.append(text)  # type: ignore[method-assign]
    for i in range(2000):
        b.feed(_hb(mode=12 if i % 2 == 0 else 15), 1)
        d.advance(b.wall)
    elapsed = time.perf_counter() - t0
    out = d.link.counters["tx_frames"] + d.link.counters["no_route"] - tx0
    acted = int(elapsed / d.cfg.mode_event_min_s) + 2 + 3  # + the burst taken at once
    assert d.events["mode_changes_suppressed"] >= 2000 - 2 * acted
    assert d.setpoints.counters["resent_after_mode"] <= acted
    assert len(lines) <= acted + 1, lines[:5]
    # heartbeats, resends of the few commands and their retries only
    assert out <= 3 * 5 * acted + 2 * (int(elapsed) + 2), out
    d.link.close()


# ---- emulated vehicles obey only their ground station -----------------------------------------
def _parsed(msg: Any, sysid: int, compid: int, key: bytes | None = None) -> Any:
    got = MAVLink(None).parse_buffer(bytes(msg.pack(_stock(sysid, compid, key))))
    assert got
    return got[0]


def test_emulated_vehicles_obey_only_their_ground_station() -> None:
    from sim_vehicles.autopilot import MODE_GUIDED, MODE_LOITER
    from sim_vehicles.fleet import EmulatedFleet, FleetConfig

    full = load_mission(MISSION, include_truth=True)
    fleet = EmulatedFleet(full, FleetConfig(gcs_url="udpout:127.0.0.1:9"))
    try:
        v = fleet.vehicles[0]
        loiter = mav.MAVLink_command_long_message(
            v.sysid, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, MODE_LOITER, 0, 0, 0, 0, 0
        )
        set_mode = mav.MAVLink_set_mode_message(v.sysid, 1, MODE_LOITER)
        for stranger in (42, 254, 1):
            fleet._handle(v, _parsed(loiter, stranger, 190), time.monotonic())
            fleet._handle(v, _parsed(set_mode, stranger, 190), time.monotonic())
            fleet._handle(v, _parsed(_hb(mav_type=mav.MAV_TYPE_GCS), stranger, 190), 0.0)
        assert v.autopilot.mode == MODE_GUIDED and v.gcs_last_hb_wall is None
        assert fleet.counters["foreign_commands"] == 9
        fleet._handle(v, _parsed(loiter, 255, 190), time.monotonic())
        assert v.autopilot.mode == MODE_LOITER
    finally:
        fleet.close()


def test_signed_emulated_vehicles_obey_only_signed_commands() -> None:
    from sim_vehicles.autopilot import MODE_GUIDED, MODE_LOITER
    from sim_vehicles.fleet import EmulatedFleet, FleetConfig

    full = load_mission(MISSION, include_truth=True)
    fleet = EmulatedFleet(full, FleetConfig(gcs_url="udpout:127.0.0.1:9", signing_key=KEY))
    try:
        v = fleet.vehicles[0]
        loiter = mav.MAVLink_command_long_message(
            v.sysid, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, MODE_LOITER, 0, 0, 0, 0, 0
        )
        fleet._handle(v, _parsed(loiter, 255, 190), time.monotonic())  # decoded, unsigned
        assert v.autopilot.mode == MODE_GUIDED and fleet.counters["unsigned_commands"] == 1
        signed = v.link.feed(bytes(loiter.pack(_stock(255, 190, KEY))))
        assert len(signed) == 1
        fleet._handle(v, signed[0], time.monotonic())
        assert v.autopilot.mode == MODE_LOITER
    finally:
        fleet.close()


def test_tlog_rotates_by_size(tmp_path: Path) -> None:
    tlog = tmp_path / "flight.tlog"
    gcs = open_link("udpin:127.0.0.1:0", 255, 190, tlog=tlog, tlog_max_bytes=4000)
    gcs.tlog_keep = 3
    try:
        frame = bytes(_hb().pack(_stock(1, 1, None)))
        for _ in range(1000):
            gcs.feed(frame, ("127.0.0.1", 9))
        gcs.write_tlog(None)
        sizes = sorted(p.stat().st_size for p in tmp_path.glob("flight*.tlog"))
        names = sorted(p.name for p in tmp_path.glob("flight*.tlog"))
        assert names == ["flight.1.tlog", "flight.2.tlog", "flight.3.tlog", "flight.tlog"]
        assert max(sizes) <= 4000
        assert gcs.counters["tlog_rotations"] > 3
        assert np.all(np.array(sizes[1:]) > 3000)  # full files but the newest
    finally:
        gcs.close()


def test_a_stranger_cannot_replay_the_ground_station_to_a_restarted_signed_vehicle() -> None:
    """Issue 14.8 on a signed link: a stranger without the key who recorded the ground station's
    signed DO_SET_MODE LOITER replays it to a vehicle that just restarted. MAVLink's one-minute
    window for new streams would take it; a vehicle takes no stream signed before it started."""
    from sim_vehicles.autopilot import MODE_GUIDED, MODE_LOITER
    from sim_vehicles.fleet import EmulatedFleet, FleetConfig

    full = load_mission(MISSION, include_truth=True)
    loiter = mav.MAVLink_command_long_message(
        1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, MODE_LOITER, 0, 0, 0, 0, 0
    )
    recorded = bytes(loiter.pack(_stock(255, 190, KEY)))  # signed by the genuine GCS, earlier
    time.sleep(0.01)
    fleet = EmulatedFleet(full, FleetConfig(gcs_url="udpout:127.0.0.1:9", signing_key=KEY))
    try:
        v = fleet.vehicles[0]
        for msg in v.link.feed(recorded):
            fleet._handle(v, msg, time.monotonic())
        assert v.autopilot.mode == MODE_GUIDED
        assert v.link.counters["bad_signature"] == 1
        # a stranger's own frames: unsigned, or signed with another key, are refused as before
        for key in (None, bytes(32)):
            for msg in v.link.feed(bytes(loiter.pack(_stock(255, 190, key)))):
                fleet._handle(v, msg, time.monotonic())
        assert v.autopilot.mode == MODE_GUIDED
    finally:
        fleet.close()
