"""The daemon: discovery and mapping, scans by time, setpoints resent until ACK, SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import frame_from, gpi, heartbeat  # noqa: F401 - shared helpers, re-exported

from gcs.daemon.runner import Daemon, DaemonConfig, enu_z_to_relative_alt, load_gcs_log
from gcs.daemon.scans import ScanGatherer
from gcs.daemon.setpoints import Setpoint, SetpointSender
from gcs.daemon.stdout_lines import Listening, parse_line
from gcs.daemon.vehicles import VehicleRegistry
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame
from gcs.link import Link, bound_address, encode_bearing_scan, open_link
from gcs.mission import Mission
from gcs.mission_file import load_mission

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


# ---- registry ------------------------------------------------------------------------------------
def test_discovery_maps_sysids_and_rejects_unknown(mission: Mission) -> None:
    reg = VehicleRegistry(mission)
    ev = reg.handle(frame_from(heartbeat(), 3, 1), 0.0)
    assert ev is not None and ev.kind == "discovered"
    assert ev.vehicle.index == 2 and ev.vehicle.name == mission.uavs[2].name and ev.vehicle.guided
    assert reg.handle(frame_from(heartbeat(), 77, 1), 0.0) is None
    assert reg.rejected["unknown_system"] == 1
    assert 77 not in reg.by_sysid
    # the sensor component and another ground station do not make a vehicle
    reg.handle(frame_from(heartbeat(mav_type=mav.MAV_TYPE_ONBOARD_CONTROLLER), 4, 191), 0.0)
    reg.handle(frame_from(heartbeat(mav_type=mav.MAV_TYPE_GCS), 1, 1), 0.0)
    assert set(reg.by_sysid) == {3}
    # telemetry of an unknown system is rejected too
    fr = LocalFrame(mission.origin)
    reg.handle(frame_from(gpi(fr, 0.0, (0, 0, 100), 0.0, 30.0), 77, 1), 0.0)
    assert reg.rejected["unknown_system"] == 2
    # a mode change is an event
    ev = reg.handle(frame_from(heartbeat(custom_mode=12), 3, 1), 1.0)
    assert ev is not None and ev.kind == "mode" and ev.old_mode == 15 and not ev.vehicle.guided


def test_telemetry_to_mission_frame_and_interpolation(mission: Mission) -> None:
    reg = VehicleRegistry(mission)
    fr = LocalFrame(mission.origin)
    reg.handle(frame_from(heartbeat(), 1, 1), 0.0)
    p0, p1 = np.array([1000.0, 6000.0, 500.0]), np.array([1030.0, 6000.0, 500.0])
    reg.handle(frame_from(gpi(fr, 10.0, p0, 0.0, 30.0), 1, 1), 0.0)
    reg.handle(frame_from(gpi(fr, 11.0, p1, 0.2, 32.0), 1, 1), 0.0)
    v = reg.by_sysid[1]
    s = v.state_at(10.5)
    assert s is not None
    np.testing.assert_allclose(s.position_m, 0.5 * (p0 + p1), atol=0.02)
    assert s.heading_rad == pytest.approx(0.1, abs=1e-3)
    assert s.speed_mps == pytest.approx(31.0, abs=0.02)
    exact = v.state_at(10.0)
    assert exact is not None
    np.testing.assert_allclose(exact.position_m, p0, atol=0.02)
    assert v.state_at(9.0) is None  # before the history
    assert v.state_at(13.0) is None  # too far past the newest sample


# ---- scans ---------------------------------------------------------------------------------------
def _scan_msgs(sysid: int, t_s: float, seq: int, n: int) -> list[Any]:
    az = np.linspace(0.5, 1.5, n)
    msgs = encode_bearing_scan(
        mav, int(round(t_s * 1e6)), seq, az, az * 0 - 0.1, az * 0 + 0.02, az * 0 + 0.02
    )
    return [frame_from(m, sysid, 191) for m in msgs]


def test_scans_are_gathered_by_scan_time(mission: Mission) -> None:
    reg = VehicleRegistry(mission, lost_after_s=5.0, future_s=60.0)
    fr = LocalFrame(mission.origin)
    p = np.asarray(mission.uavs[0].position_m)
    for sysid in (1, 2):  # heard at the same wall time with the same clock: synchronised
        reg.handle(frame_from(heartbeat(), sysid, 1), 0.0)
        reg.handle(frame_from(gpi(fr, 2.0, p, 0.0, 30.0), sysid, 1), 0.0)
    g = ScanGatherer(reg, timeout_s=0.5)
    # start-up: for 0.5 s after the first discovery every mission UAV is waited for
    assert g.expected(0.1) == {0, 1, 2, 3}
    assert g.expected(1.0) == {0, 1}
    w = 1.0  # wall clock after the start-up window
    for m in _scan_msgs(1, 3.0, 1, 2):
        g.add(m, w + 0.1)
    assert g.ready(w + 0.1) is None  # system 2 has not reported t = 3 yet
    for m in _scan_msgs(2, 6.0, 2, 1):  # system 2's NEXT scan arrives first
        g.add(m, w + 0.15)
    assert g.ready(w + 0.15) is None
    for m in _scan_msgs(2, 3.0, 1, 0):  # its empty scan of t = 3
        g.add(m, w + 0.2)
    b = g.ready(w + 0.2)
    assert b is not None and b.time_s == pytest.approx(1.0) and set(b.scans) == {0, 1}
    assert b.scans[0].n == 2 and b.scans[1].count == 0
    assert g.ready(w + 0.2) is None  # t = 6 still waits for system 1 ...
    b6 = g.ready(w + 0.15 + 0.5)  # ... until the timeout
    assert b6 is not None and b6.time_s == pytest.approx(4.0) and set(b6.scans) == {1}
    assert g.counters["incomplete_step"] == 1
    for m in _scan_msgs(1, 6.0, 2, 1):  # too late now
        g.add(m, w + 0.7)
    assert g.counters["late_scan"] == 1


def test_scan_after_a_silence_is_dated_by_the_fleet_clock(mission: Mission) -> None:
    """A vehicle back from a silence may send its first scan before its first position: the scan
    is checked against the fleet's clock too, not only the vehicle's own old telemetry (the soak's
    uav2 was silent 600-900 s). Far beyond both, a scan is still refused as from the future."""
    fr = LocalFrame(mission.origin)
    reg = VehicleRegistry(mission, lost_after_s=5.0)
    p = np.asarray(mission.uavs[0].position_m)
    w = 0.0
    for sysid in (1, 2):
        reg.handle(frame_from(heartbeat(), sysid, 1), w)
        reg.handle(frame_from(gpi(fr, 600.0, p, 0.0, 30.0), sysid, 1), w)
    for k, t in enumerate(np.arange(603.0, 900.5, 3.0)):  # only uav1 is heard meanwhile
        w = 10.0 + 0.01 * k
        reg.handle(frame_from(heartbeat(), 1, 1), w)
        reg.handle(frame_from(gpi(fr, float(t), p, 0.0, 30.0), 1, 1), w)
    reg.handle(frame_from(heartbeat(), 2, 1), w)  # uav2 is back ...
    g = ScanGatherer(reg, timeout_s=0.5)
    for m in _scan_msgs(2, 900.0, 7, 2):  # ... and its scan comes before its position
        assert g.check(m, w) is None
    for m in _scan_msgs(2, 900.0 + reg.future_s + 5.0, 8, 1):
        assert g.check(m, w) == "future"


# ---- setpoints with fake vehicles ----------------------------------------------------------------
class FakeVehicle:
    """A vehicle that answers the guided commands, optionally ignoring the first few."""

    def __init__(self, sysid: int, port: int, ignore_heading: int = 0) -> None:
        self.sysid = sysid
        self.link: Link = open_link(f"udpout:127.0.0.1:{port}", sysid, 1)
        self.ignore_heading = ignore_heading
        self.mode = 15
        self.received: list[Any] = []

    def send_state(self, fr: LocalFrame, t_s: float, enu: Any, seq: int) -> None:
        self.link.send(heartbeat(self.mode))
        self.link.send(gpi(fr, t_s, enu, 0.0, 30.0))
        for m in encode_bearing_scan(
            mav, int(round(t_s * 1e6)), seq, [1.0], [-0.1], [0.02], [0.02]
        ):
            self.link.send_as(m, self.sysid, 191)

    def serve(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for m in self.link.recv(0.01):
                if m.get_type() != "COMMAND_INT":
                    continue
                self.received.append(m)
                c = int(m.command)
                if c == mav.MAV_CMD_GUIDED_CHANGE_HEADING and self.ignore_heading > 0:
                    self.ignore_heading -= 1
                    continue
                ok = self.mode == 15
                res = mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_FAILED
                self.link.send(mav.MAVLink_command_ack_message(c, res, 0, 0, 255, 190))

    def commands(self, command: int) -> list[Any]:
        return [m for m in self.received if int(m.command) == command]


def test_setpoints_sent_resent_until_ack_and_after_mode_change(mission: Mission) -> None:
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    port = bound_address(link)[1]
    daemon = Daemon(mission, DaemonConfig(mavlink_url="udpin", resend_s=0.2, max_tries=6), link)
    fr = LocalFrame(mission.origin)
    vehicles = [
        FakeVehicle(int(u.sysid), port, ignore_heading=2 if i == 0 else 0)
        for i, u in enumerate(mission.uavs)
    ]
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            daemon.poll_once(0.01)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    try:
        for v, u in zip(vehicles, mission.uavs, strict=True):
            v.send_state(fr, 0.0, u.position_m, 0)
        servers = [threading.Thread(target=v.serve, args=(1.5,)) for v in vehicles]
        for s in servers:
            s.start()
        for s in servers:
            s.join()
        assert len(daemon.log) == 1
        hd = mav.MAV_CMD_GUIDED_CHANGE_HEADING
        # vehicle 1 ignored two headings: the daemon sent it three times; the others once
        assert len(vehicles[0].commands(hd)) == 3
        for v in vehicles[1:]:
            assert len(v.commands(hd)) == 1
            assert len(v.commands(mav.MAV_CMD_GUIDED_CHANGE_SPEED)) == 1
            assert len(v.commands(mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE)) == 1
        assert daemon.setpoints.pending() == 0
        for v, u in zip(vehicles, mission.uavs, strict=True):
            h = v.commands(hd)[0]
            # the wind-aware guidance (the default) commands the course over ground it planned
            assert 0.0 <= h.param2 < 360.0 and h.param1 == mav.HEADING_TYPE_COURSE_OVER_GROUND
            assert h.param3 > 1.0  # a lateral acceleration limit, never 0
            sp = v.commands(mav.MAV_CMD_GUIDED_CHANGE_SPEED)[0]
            assert u.speed_min_mps <= sp.param2 <= u.speed_max_mps
            alt = v.commands(mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE)[0]
            assert alt.param3 == 0.0 and alt.frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
            want = enu_z_to_relative_alt(fr, np.asarray(u.position_m), u.position_m[2])
            assert alt.z == pytest.approx(want, abs=0.01)
        # vehicle 2 leaves GUIDED: not commanded at the next step; back in GUIDED: resent
        v2 = vehicles[1]
        v2.mode = 12
        v2.received.clear()
        for v, u in zip(vehicles, mission.uavs, strict=True):
            v.send_state(fr, 3.0, np.asarray(u.position_m) + [90.0, 0, 0], 1)
        v2.serve(0.5)
        assert len(daemon.log) == 2
        assert not v2.received
        assert not daemon.log.rows["active"][-1][1]
        v2.mode = 15
        v2.link.send(heartbeat(15))
        v2.serve(0.5)
        assert len(v2.commands(hd)) == 1
        assert daemon.setpoints.counters["resent_after_mode"] == 1
    finally:
        stop.set()
        th.join(2.0)
        for v in vehicles:
            v.link.close()
        link.close()


def test_setpoint_sender_gives_up_and_handles_refusals() -> None:
    sent: list[Any] = []

    class FakeLink:
        def send(self, msg: Any) -> bool:
            sent.append(msg)
            return True

    sp = SetpointSender(FakeLink(), resend_s=0.3, max_tries=3)  # type: ignore[arg-type]
    sp.send(7, Setpoint(10.0, 30.0, 500.0), now=0.0)
    assert len(sent) == 3
    sp.poll(0.1)
    assert len(sent) == 3  # not due yet
    sp.poll(0.31)
    assert len(sent) == 6
    ack = frame_from(
        mav.MAVLink_command_ack_message(
            mav.MAV_CMD_GUIDED_CHANGE_SPEED, mav.MAV_RESULT_FAILED, 0, 0, 255, 190
        ),
        7,
        1,
    )
    assert sp.on_ack(ack) == mav.MAV_RESULT_FAILED
    assert sp.counters["failed"] == 1
    sp.poll(0.62)
    sp.poll(0.93)
    assert sp.counters["gave_up"] == 2  # heading and altitude, after 3 tries each
    assert sp.pending() == 0


def test_sigterm_exits_zero_within_2s(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "run",
            "--mission",
            str(MISSION),
            "--mavlink",
            "udpin:127.0.0.1:0",
            "--out",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        said = parse_line(line)
        assert isinstance(said, Listening) and said.host == "127.0.0.1" and said.port > 0, line
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=2.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert rc == 0
    assert (tmp_path / "flight.tlog").exists()
    arrays, meta = load_gcs_log(tmp_path / "gcs_log.npz")
    assert arrays["time_s"].shape == (0,)
    assert meta["mission"] == "paper-4uav"


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this OS")
def test_cpu_option_pins_the_daemon(tmp_path: Path) -> None:
    """--cpu N: the running daemon may use CPU N only."""
    cpu = max(os.sched_getaffinity(0))
    cmd = [sys.executable, "-m", "gcs.cli", "run", "--mission", str(MISSION)]
    cmd += ["--mavlink", "udpin:127.0.0.1:0", "--out", str(tmp_path), "--cpu", str(cpu)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        assert isinstance(parse_line(proc.stdout.readline()), Listening)
        assert os.sched_getaffinity(proc.pid) == {cpu}
        proc.send_signal(signal.SIGTERM)
        # the exit's speed is test_sigterm_exits_zero_within_2s's to judge; pinned to one CPU
        # that other processes share, the clean exit can take longer than 2 s of wall time
        assert proc.wait(timeout=30.0) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_cpu_option_refuses_a_cpu_it_may_not_use(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from gcs.cli import main

    rc = main(["run", "--mission", str(MISSION), "--mavlink", "udpin:127.0.0.1:0", "--cpu", "4096"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--cpu 4096" in err
    assert "expected one of" in err or "not supported" in err


def test_stdout_lines_round_trip_and_refuse_other_text() -> None:
    from gcs.daemon.stdout_lines import Progress, listening_line, progress_line

    assert parse_line(listening_line("127.0.0.1", 14550) + "\n") == Listening("127.0.0.1", 14550)
    assert parse_line(progress_line(12.0, 4)) == Progress(12.0, 4)
    assert progress_line(12.0, 4) == "progress 12.000 4"
    for other in ("", "listening", "listening nowhere", "progress x 1", "progress 1.0", "hello"):
        assert parse_line(other) is None, other
