"""Hostile input through the daemon's receive path: signing end to end over UDP, bad frames and
bad values dropped and counted by reason, and a hypothesis fuzz of the handler.

Every message the daemon decodes goes through ``Daemon.dispatch`` and is counted exactly once,
either in ``received[type]`` or in ``rejected[reason]``; frames the link refuses are counted by the
link. The fuzz asserts both and that the daemon keeps flying the fleet afterwards.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import frame_from, gpi, heartbeat, wait_for

from gcs.cli import main as gcs_main
from gcs.daemon.runner import Daemon, DaemonConfig
from gcs.dialect import MAVLink
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame
from gcs.link import bound_address, encode_bearing_scan, open_link
from gcs.link.signing import KeyFileError, parse_signing_key, read_signing_key
from gcs.mission import Mission
from gcs.mission_file import load_mission
from sim_vehicles.cli import main as sim_main
from sim_vehicles.fleet import EmulatedFleet, FleetConfig

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"
KEY = bytes(range(1, 33))
LINK_REJECTS = ("malformed", "bad_crc", "unknown_id", "unsigned", "bad_signature")


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


# ---- helpers -------------------------------------------------------------------------------------
def pack(msg: Any, sysid: int, compid: int, key: bytes | None = None) -> bytes:
    m = MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return bytes(msg.pack(m))


def parsed(msg: Any, sysid: int, compid: int) -> Any:
    return frame_from(msg, sysid, compid)


def bearing(t_s: float, seq: int, index: int = 0, count: int = 1, **kw: float) -> Any:
    v = {"az": 1.0, "el": -0.1, "saz": 0.02, "sel": 0.02} | kw
    return mav.MAVLink_bearing_report_message(
        int(round(t_s * 1e6)), seq, index, count, v["az"], v["el"], v["saz"], v["sel"]
    )


class Bench:
    """A daemon (no sockets used) and a fleet of four well-behaved vehicles fed by hand."""

    def __init__(self, mission: Mission) -> None:
        link = open_link("udpin:127.0.0.1:0", 255, 190)
        self.mission = mission
        # the bench flies its vehicles' clocks far faster than the wall clock the daemon maps them
        # to (it answers no TIMESYNC), so the consensus "future" margin is widened from one step
        # to 60 s here; the one-step refusal itself is tested in test_clocks.py
        cfg = DaemonConfig(mavlink_url="udpin", scan_timeout_s=0.05, future_s=60.0)
        self.daemon = Daemon(mission, cfg, link)
        self.frame = LocalFrame(mission.origin)
        self.t = 0.0
        self.seq = 0

    @property
    def wall(self) -> float:
        return time.perf_counter()  # the daemon's own clock (Daemon.step reads it too)

    def feed(self, msg: Any, sysid: int, compid: int = 1) -> str | None:
        return self.daemon.dispatch(parsed(msg, sysid, compid), self.wall)

    def fly_step(self, strict: bool = True) -> int:
        """Valid heartbeats, telemetry and scans of every UAV at self.t; returns steps run."""
        before = len(self.daemon.log)
        for i, u in enumerate(self.mission.uavs):
            p = np.asarray(u.position_m, float) + [30.0 * self.t, 0.0, 0.0]
            got = [self.feed(heartbeat(), u.sysid), self.feed(gpi(self.frame, self.t, p), u.sysid)]
            for m in encode_bearing_scan(
                mav, int(round(self.t * 1e6)), self.seq, [0.3 + i], [-0.05], [0.02], [0.02]
            ):
                got.append(self.feed(m, u.sysid, 191))
            assert not strict or got == [None] * len(got), got
        self.seq += 1
        self.daemon.advance(self.wall)
        self.t += self.mission.params.dt_s
        return len(self.daemon.log) - before

    def totals(self) -> tuple[int, int, int]:
        d = self.daemon
        link = sum(d.link.counters[k] for k in LINK_REJECTS)
        return sum(d.received.values()), sum(d.registry.rejected.values()), link


# ---- key files -----------------------------------------------------------------------------------
def test_key_file_parsing(tmp_path: Path) -> None:
    good = tmp_path / "k.hex"
    good.write_text(KEY.hex().upper() + "\n")
    assert read_signing_key(good) == KEY
    for text in ("", "abc", KEY.hex()[:-1], KEY.hex() + "00", "zz" * 32):
        with pytest.raises(KeyFileError):
            parse_signing_key(text)
    with pytest.raises(KeyFileError):
        read_signing_key(tmp_path / "missing")


def test_bad_key_file_exits_2_everywhere(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.hex"
    bad.write_text("not a key\n")
    common = ["--mission", str(MISSION)]
    rc = gcs_main(["run", *common, "--mavlink", "udpin:127.0.0.1:0", "--signing-key", str(bad)])
    assert rc == 2
    assert capsys.readouterr().err.count("64 hex characters") == 1
    rc = gcs_main(["demo", *common, "--out", str(tmp_path / "d"), "--signing-key", str(bad)])
    assert rc == 2
    rc = sim_main([*common, "--gcs", "udpout:127.0.0.1:9", "--signing-key", str(tmp_path / "no")])
    assert rc == 2
    assert sim_main([*common, "--gcs", "udpout:127.0.0.1:9", "--fail", "uav9@10"]) == 2
    assert sim_main([*common, "--gcs", "udpout:127.0.0.1:9", "--loss", "1.5"]) == 2


# ---- signing end to end over UDP -----------------------------------------------------------------
def _forged_future(frame: bytes) -> bytes:
    """A signed-looking frame: same header/payload/CRC, timestamp near 2^47, garbage signature."""
    ts = 1 << 47
    return frame[:-12] + struct.pack("<IH", ts & 0xFFFFFFFF, ts >> 32) + b"\x00" * 6


def test_signed_fleet_refuses_strangers_and_the_forged_timestamp(mission: Mission) -> None:
    full = load_mission(MISSION, include_truth=True)
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    port = bound_address(link)[1]
    link.close()
    daemon = Daemon(
        mission,
        DaemonConfig(mavlink_url=f"udpin:127.0.0.1:{port}", signing_key=KEY, duration_s=90.0),
    )
    fleet = EmulatedFleet(
        full,
        FleetConfig(
            gcs_url=f"udpout:127.0.0.1:{port}",
            speedup=20.0,
            duration_s=90.0,
            signing_key=KEY,
            lockstep=True,
        ),
    )
    th_d = threading.Thread(target=daemon.run, daemon=True)
    th_f = threading.Thread(target=fleet.run, daemon=True)
    th_d.start()
    th_f.start()
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fr = LocalFrame(mission.origin)
    try:
        deadline = time.monotonic() + 10
        while len(daemon.log) < 8 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(daemon.log) >= 8
        picture = {s: v.samples[-1].position_m.copy() for s, v in daemon.registry.by_sysid.items()}
        # an unsigned stranger: a new system, a fake vehicle 1, fake reports and a fake command
        far = np.array([50_000.0, 50_000.0, 800.0])
        t_now = daemon.log.rows["time_s"][-1]
        fakes = [
            pack(heartbeat(), 9, 1),
            pack(heartbeat(12), 1, 1),  # would take uav1 out of GUIDED
            pack(gpi(fr, t_now + 1.0, far), 1, 1),
            pack(bearing(t_now + 3.0, 999), 1, 191),
            pack(bearing(t_now + 3.0, 999), 7, 191),
            pack(
                mav.MAVLink_command_int_message(1, 1, 0, 43002, 0, 0, 0, 90, 1, 0, 0, 0, 0),
                255,
                190,
            ),
        ]
        wrong_key = [
            pack(heartbeat(), 2, 1, key=bytes(32)),
            pack(gpi(fr, t_now, far), 2, 1, key=bytes(32)),
        ]
        forged = _forged_future(pack(heartbeat(), 1, 1, key=KEY))
        for f in fakes:
            stranger.sendto(f, ("127.0.0.1", port))
        for f in wrong_key:
            stranger.sendto(f, ("127.0.0.1", port))
        stranger.sendto(forged, ("127.0.0.1", port))
        # the vehicles refuse an unsigned COMMAND_INT aimed at them too
        v1 = fleet.vehicles[0]
        v1_addr = v1.link.conn.port.getsockname()
        cmd = mav.MAVLink_command_int_message(1, 1, 0, 43002, 0, 0, 1, 90.0, 1, 0, 0, 0, 0)
        stranger.sendto(pack(cmd, 255, 190), v1_addr)
        stranger.sendto(_forged_future(pack(cmd, 255, 190, key=KEY)), v1_addr)
        steps_at_attack = len(daemon.log)
        c = daemon.link.counters
        # every hostile frame counted (they are handled in order, so all were seen by then)
        wait_for(
            lambda: (
                c["unsigned"] >= len(fakes)
                and c["bad_signature"] >= len(wrong_key) + 1
                and v1.link.counters["unsigned"] >= 1
                and v1.link.counters["bad_signature"] >= 1
            ),
            10.0,
            "the stranger's frames to be refused",
        )
        assert c["unsigned"] == len(fakes)
        assert c["bad_signature"] == len(wrong_key) + 1
        assert set(daemon.registry.by_sysid) == {1, 2, 3, 4}
        assert daemon.registry.by_sysid[1].guided  # the fake LOITER heartbeat changed nothing
        for s, p in picture.items():  # nobody was moved 50 km
            assert np.linalg.norm(daemon.registry.by_sysid[s].samples[-1].position_m - p) < 2000
        assert v1.link.counters["unsigned"] == 1 and v1.link.counters["bad_signature"] == 1
        th_f.join(15)
        th_d.join(15)
        assert not th_d.is_alive()
        # after the forged future timestamp, vehicle 1 was still heard and flown to the end
        active = np.asarray(daemon.log.rows["active"])
        assert len(daemon.log) > steps_at_attack + 10
        assert active[steps_at_attack:, 0].all()
        # mission time: the fleet clock mapped from the vehicles' clocks (within ms)
        assert daemon.log.rows["time_s"][-1] == pytest.approx(90.0, abs=0.05)
        assert daemon.rejections()["unsigned"] == len(fakes)
        assert fleet.link_counters()["unsigned"] == 1
    finally:
        stranger.close()
        fleet.stop()
        daemon.stop()
        th_f.join(5)
        th_d.join(5)
        fleet.close()


def test_signed_demo_flies(tmp_path: Path) -> None:
    from gcs.link import open_tlog
    from gcs.tools.demo import run_demo

    key = tmp_path / "key.hex"
    key.write_text(os.urandom(32).hex() + "\n")
    summary = run_demo(
        str(MISSION),
        tmp_path / "demo",
        duration_s=45.0,
        speedup=50.0,
        signing_key=str(key),
        show_progress=False,
    )
    assert summary["steps_daemon"] == summary["steps_truth"] == 16
    link = summary["daemon"]["link"]
    assert link["unsigned"] == 0 and link["bad_signature"] == 0 and link["rx_frames"] > 1000
    assert summary["daemon"]["received"]["BEARING_REPORT"] > 0
    # everything in the tlog, in and out, carries a signature
    raw = (tmp_path / "demo" / "flight.tlog").read_bytes()
    conn = open_tlog(tmp_path / "demo" / "flight.tlog")
    n = 0
    while (m := conn.recv_match(blocking=False)) is not None:
        buf = m.get_msgbuf()
        assert buf[0] == 0xFD and buf[2] & 1, m.get_type()
        n += 1
    conn.close()
    assert n > 1000 and len(raw) > 0


# ---- bad values, one by one ----------------------------------------------------------------------
def test_each_bad_input_is_dropped_and_counted_by_reason(mission: Mission) -> None:
    b = Bench(mission)
    for _ in range(4):
        b.fly_step()
    d = b.daemon
    steps = len(d.log)
    assert steps >= 3
    fr = b.frame
    t_last = d.log.rows["time_s"][-1]
    newest = d.registry.by_sysid[1].samples[-1].time_s
    p = np.asarray(mission.uavs[0].position_m)
    cases: list[tuple[Any, int, int, str]] = [
        (heartbeat(), 42, 1, "unknown_system"),
        (gpi(fr, newest + 0.1, p), 42, 1, "unknown_system"),
        (bearing(t_last + 3, 5), 42, 191, "unknown_system"),
        (
            mav.MAVLink_global_position_int_message(
                int(newest * 1e3) + 50, 10**9, 0, 0, 0, 0, 0, 0, 0
            ),
            1,
            1,
            "invalid_value",
        ),
        (
            mav.MAVLink_global_position_int_message(
                int(newest * 1e3) + 50, 0, 2 * 10**9, 0, 0, 0, 0, 0, 0
            ),
            1,
            1,
            "invalid_value",
        ),
        (
            mav.MAVLink_global_position_int_message(int(newest * 1e3) + 50, 0, 0, 0, 0, 0, 0, 0, 0),
            1,
            1,
            "invalid_value",
        ),  # 6000 km away
        (_with(gpi(fr, newest + 0.05, p), hdg=40000), 1, 1, "invalid_value"),
        (gpi(fr, newest, p), 1, 1, "duplicate"),
        (gpi(fr, newest - 5.0, p), 1, 1, "stale"),  # (up to 2 s back: reordered, put in place)
        (gpi(fr, newest + 3600.0, p), 1, 1, "future"),
        (mav.MAVLink_vfr_hud_message(-5.0, 0, 0, 0, 0, 0), 1, 1, "invalid_value"),
        (mav.MAVLink_vfr_hud_message(math.nan, 0, 0, 0, 0, 0), 1, 1, "invalid_value"),
        (bearing(t_last + 3, 50, az=math.nan), 1, 191, "invalid_value"),
        (bearing(t_last + 3, 50, az=math.inf), 1, 191, "invalid_value"),
        (bearing(t_last + 3, 50, az=7.0), 1, 191, "invalid_value"),
        (bearing(t_last + 3, 50, az=-0.1), 1, 191, "invalid_value"),
        (bearing(t_last + 3, 50, el=2.0), 1, 191, "invalid_value"),
        (bearing(t_last + 3, 50, saz=0.0), 1, 191, "invalid_value"),
        (bearing(t_last + 3, 50, sel=-1.0), 1, 191, "invalid_value"),
        (bearing(t_last + 3, 50, index=3, count=2), 1, 191, "invalid_value"),
        (bearing(t_last, 51), 1, 191, "stale"),
        (bearing(max(t_last - 30, 0.0), 52), 1, 191, "stale"),
        (bearing(t_last + 10_000, 53), 1, 191, "future"),
    ]
    for msg, sysid, comp, reason in cases:
        assert b.feed(msg, sysid, comp) == reason, (msg, reason)
    # duplicated and reordered detections of one scan
    assert b.feed(bearing(t_last + 3, 60, index=1, count=2), 1, 191) is None
    assert b.feed(bearing(t_last + 3, 60, index=1, count=2), 1, 191) == "duplicate"
    assert b.feed(bearing(t_last + 3, 60, index=0, count=2), 1, 191) is None  # reordered: fine
    assert b.feed(bearing(t_last + 3, 60, index=0, count=2), 1, 191) == "duplicate"
    rej = d.registry.rejected
    want: dict[str, int] = {}
    for *_, reason in cases:
        want[reason] = want.get(reason, 0) + 1
    want["duplicate"] += 2
    assert dict(rej) == want
    # frames the link refuses
    good = pack(heartbeat(), 1, 1)
    assert (
        b.daemon.receive(os.urandom(40).replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00"), b.wall)
        == 0
    )
    assert b.daemon.receive(good[:-3], b.wall) == 0  # truncated
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    assert b.daemon.receive(bytes(bad_crc), b.wall) == 0
    unknown = bytearray(good)
    unknown[7:10] = (0x123456).to_bytes(3, "little")  # an id no dialect has
    assert b.daemon.receive(bytes(unknown), b.wall) == 0
    c = d.link.counters
    assert c["malformed"] >= 2 and c["bad_crc"] + c["unknown_id"] >= 2
    # nothing of this changed the picture: the fleet keeps flying, every UAV commanded
    for _ in range(3):
        b.fly_step()
    assert len(d.log) == steps + 3
    assert np.asarray(d.log.rows["active"][-1]).all()
    assert np.isfinite(np.asarray(d.log.rows["cmd_heading_rad"][-1])).all()
    assert d.events["step_error"] == 0


def _with(msg: Any, **fields: Any) -> Any:
    for k, v in fields.items():
        setattr(msg, k, v)
    return msg


# ---- fuzz ----------------------------------------------------------------------------------------
_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([0.0, -0.0, 1e-45, 6.2831855, 3.1415927, -1.5707964, 1e30]),
)
_SYSIDS = st.one_of(st.integers(1, 4), st.integers(0, 255))


@st.composite
def hostile_message(draw: Any) -> tuple[Any, int, int]:
    kind = draw(st.sampled_from(["hb", "gpi", "bearing", "ack", "hud", "cmd", "other"]))
    sysid = draw(_SYSIDS)
    comp = draw(st.sampled_from([1, 191, 0, 255]))
    u32 = st.integers(0, 2**32 - 1)
    i32 = st.integers(-(2**31), 2**31 - 1)
    i16 = st.integers(-(2**15), 2**15 - 1)
    msg: Any
    if kind == "hb":
        msg = mav.MAVLink_heartbeat_message(
            draw(st.integers(0, 40)),
            draw(st.integers(0, 20)),
            draw(st.integers(0, 255)),
            draw(u32),
            draw(st.integers(0, 8)),
            3,
        )
    elif kind == "gpi":
        msg = mav.MAVLink_global_position_int_message(
            draw(u32),
            draw(i32),
            draw(i32),
            draw(i32),
            draw(i32),
            draw(i16),
            draw(i16),
            draw(i16),
            draw(st.integers(0, 65535)),
        )
    elif kind == "bearing":
        msg = mav.MAVLink_bearing_report_message(
            draw(st.one_of(st.integers(0, 2**64 - 1), st.integers(0, 10**9))),
            draw(u32),
            draw(st.integers(0, 255)),
            draw(st.integers(0, 255)),
            draw(_FLOATS),
            draw(_FLOATS),
            draw(_FLOATS),
            draw(_FLOATS),
        )
    elif kind == "ack":
        msg = mav.MAVLink_command_ack_message(
            draw(st.integers(0, 65535)), draw(st.integers(0, 255)), 0, 0, 255, 190
        )
    elif kind == "hud":
        msg = mav.MAVLink_vfr_hud_message(draw(_FLOATS), draw(_FLOATS), 0, 0, draw(_FLOATS), 0)
    elif kind == "cmd":
        msg = mav.MAVLink_command_int_message(
            draw(st.integers(0, 255)),
            1,
            0,
            draw(st.integers(0, 65535)),
            0,
            0,
            draw(_FLOATS),
            draw(_FLOATS),
            draw(_FLOATS),
            draw(_FLOATS),
            0,
            0,
            draw(_FLOATS),
        )
    else:
        msg = mav.MAVLink_attitude_message(draw(u32), *(draw(_FLOATS) for _ in range(6)))
    return msg, sysid, comp


_BENCH: dict[str, Bench] = {}


def _bench(mission: Mission) -> Bench:
    if "b" not in _BENCH:
        b = Bench(mission)
        b.fly_step()
        b.daemon.advance(b.wall)
        _BENCH["b"] = b
    return _BENCH["b"]


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(msgs=st.lists(hostile_message(), min_size=1, max_size=20))
def test_fuzz_hostile_messages_are_taken_or_counted(mission: Mission, msgs: list[Any]) -> None:
    b = _bench(mission)
    for msg, sysid, comp in msgs:
        before = b.totals()
        b.daemon.dispatch(parsed(msg, sysid, comp), b.wall)
        after = b.totals()
        # exactly one of: taken (by type) or refused (by reason)
        assert (after[0] - before[0]) + (after[1] - before[1]) == 1
    b.daemon.advance(b.wall)
    assert b.daemon.events["step_error"] == 0


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    chunks=st.lists(
        st.one_of(
            st.binary(min_size=1, max_size=300),
            st.builds(lambda b: b"\xfd" + b, st.binary(max_size=60)),
            st.builds(lambda b: b"\xfe" + b, st.binary(max_size=40)),
        ),
        min_size=1,
        max_size=10,
    )
)
def test_fuzz_random_bytes_never_escape(mission: Mission, chunks: list[bytes]) -> None:
    b = _bench(mission)
    for data in chunks:
        before = b.totals()
        rx = b.daemon.link.counters["rx_frames"]
        b.daemon.receive(data, b.wall)
        after = b.totals()
        decoded = b.daemon.link.counters["rx_frames"] - rx
        # every datagram left a trace: a frame refused by the link, or decoded frames each
        # taken or refused by the daemon
        assert (after[2] - before[2]) + decoded >= 1
        assert (after[0] - before[0]) + (after[1] - before[1]) == decoded
    b.daemon.advance(b.wall)


def test_after_the_fuzz_the_daemon_still_flies(mission: Mission) -> None:
    b = _bench(mission)
    d = b.daemon
    # the fuzz may have moved the vehicles' clocks and modes (valid-looking telemetry and
    # heartbeats are taken): fly on from after anything it sent; within a few steps the fleet is
    # flown again
    newest = [v.samples[-1].time_s for v in d.registry.by_sysid.values() if v.samples]
    # (reports far ahead of the fleet's consensus are refused, so fly on from the newest taken)
    b.t = max([b.t, *newest]) + mission.params.dt_s
    last = d.gatherer.last_step_s
    tv = None if last is None else d.registry.clock.to_vehicle(int(mission.uavs[0].sysid), last)
    if tv is not None:
        b.t = max(b.t, tv + mission.params.dt_s)
    # next step on the 3 s grid; the clock map's ms-level error must not push it a whole step on
    b.t = math.ceil(b.t / 3.0 - 0.1) * 3.0
    before = len(d.log)
    for _ in range(4):
        b.fly_step(strict=False)
        d.advance(b.wall)
    assert len(d.log) >= before + 3
    assert np.asarray(d.log.rows["active"][-1]).all()
    assert d.events["step_error"] == 0


# ---- mission files broken as text ----------------------------------------------------------------
_MISSION_TEXT = MISSION.read_text()
_MISSION_LINES = _MISSION_TEXT.splitlines(keepends=True)


@st.composite
def broken_yaml(draw: Any) -> str:
    """The shipped mission's text with a few random edits: lines dropped, duplicated, swapped,
    re-indented, truncated, characters replaced or inserted (YAML punctuation favoured)."""
    lines = list(_MISSION_LINES)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["drop", "dup", "swap", "indent", "cut", "chars", "tail"]))
        i = draw(st.integers(0, len(lines) - 1))
        if op == "drop":
            del lines[i : i + draw(st.integers(1, 5))]
        elif op == "dup":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "indent":
            lines[i] = " " * draw(st.integers(0, 7)) + lines[i].lstrip(" ")
        elif op == "cut":
            lines[i] = lines[i][: draw(st.integers(0, max(0, len(lines[i]) - 1)))] + "\n"
        elif op == "chars":
            junk = draw(
                st.text(alphabet=":-[]{},#&*!|>'\"%@`\t0123456789.e-+ abc~\x00", max_size=6)
            )
            k = draw(st.integers(0, len(lines[i])))
            lines[i] = lines[i][:k] + junk + lines[i][k + draw(st.integers(0, 3)) :]
        else:
            del lines[i:]
        if not lines:
            break
    return "".join(lines)


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(text=broken_yaml(), include_truth=st.booleans())
def test_fuzz_broken_yaml_text_is_refused_cleanly(
    tmp_path_factory: pytest.TempPathFactory, text: str, include_truth: bool
) -> None:
    from gcs.mission_file import MissionError

    path = tmp_path_factory.mktemp("yaml") / "m.yaml"
    path.write_text(text)
    try:
        m = load_mission(path, include_truth=include_truth)
    except MissionError as exc:
        assert str(exc)  # a message for the operator, nothing else escapes
        return
    assert m.n_uavs >= m.n_targets * m.params.coverage_k  # what loads is a usable mission
