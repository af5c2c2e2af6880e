"""The emulated fleet (standoff-sim) against a gcs.link udpin listener on a free loopback port."""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import wait_for

from gcs.dialect import mavlink as mav
from gcs.link import Link, ScanAssembler, bound_address, open_link
from gcs.link.codec import (
    PLANE_MODE_GUIDED,
    cmd_change_altitude,
    cmd_change_heading,
    cmd_change_speed,
    cmd_request_message,
    cmd_set_mode,
    command_int,
    gcs_heartbeat,
)
from gcs.mission import Mission
from gcs.mission_file import load_mission
from gcs.types import GuidanceCommands
from sim_vehicles.autopilot import MODE_LOITER
from sim_vehicles.fleet import EmulatedFleet, FleetConfig, SlicedWorld, load_truth
from sim_vehicles.world import World

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=True)


class Harness:
    def __init__(self, mission: Mission, **cfg: Any) -> None:
        self.link: Link = open_link("udpin:127.0.0.1:0", 255, 190)
        port = bound_address(self.link)[1]
        self.fleet = EmulatedFleet(mission, FleetConfig(gcs_url=f"udpout:127.0.0.1:{port}", **cfg))
        self.thread = threading.Thread(target=self.fleet.run, daemon=True)
        self.inbox: list[Any] = []
        self.unread: list[Any] = []

    def start(self) -> Harness:
        self.thread.start()
        return self

    def collect(self, seconds: float) -> list[Any]:
        out = list(self.link.messages(seconds))
        self.inbox.extend(out)
        return out

    def wait_for(self, pred: Any, timeout_s: float = 3.0) -> Any:
        """The first message not yet looked at that satisfies ``pred`` (None: timeout)."""
        end = time.monotonic() + timeout_s
        while True:
            while self.unread:
                m = self.unread.pop(0)
                if pred(m):
                    return m
            if time.monotonic() >= end:
                return None
            got = self.link.recv(0.05)
            self.inbox.extend(got)
            self.unread.extend(got)

    def ack(self, sysid: int, command: int, timeout_s: float = 3.0) -> int | None:
        m = self.wait_for(
            lambda m: (
                m.get_type() == "COMMAND_ACK"
                and m.get_srcSystem() == sysid
                and int(m.command) == command
            ),
            timeout_s,
        )
        return None if m is None else int(m.result)

    def close(self) -> None:
        self.fleet.stop()
        self.thread.join(5.0)
        self.fleet.close()
        self.link.close()


@pytest.fixture()
def harness(mission: Mission) -> Iterator[Harness]:
    h = Harness(mission, speedup=20.0, seed=1)
    try:
        yield h.start()
    finally:
        h.close()


def test_sliced_world_matches_world_advance(mission: Mission) -> None:
    a = World(mission, seed=5)
    b = SlicedWorld(mission, seed=5)
    cmds = GuidanceCommands(
        heading_rad=np.array([1.0, -2.0, 0.5, 3.0]),
        speed_mps=np.array([45.0, 25.0, 50.0, 30.0]),
        altitude_m=np.array([600.0, 700.0, 1000.0, 1200.0]),
        case=np.zeros(4, np.int64),
    )
    for _ in range(4):
        sa, sb = a.observe(), b.observe()
        for x, y in zip(sa.scans, sb.scans, strict=True):
            # the same noise draws (the random streams stay aligned) at the same positions
            np.testing.assert_allclose(x.azimuth_rad, y.azimuth_rad, rtol=0, atol=1e-12)
        a.advance(cmds)
        b.kinematics.set_commands(cmds.heading_rad, cmds.speed_mps, cmds.altitude_m)
        b.begin_step()
        for _ in range(12):
            b.advance_slice(0.25)
        b.end_step()
        # one closed-form step against twelve: the same path up to the order of float additions
        np.testing.assert_allclose(a.kinematics.position_m, b.kinematics.position_m, atol=1e-9)
        np.testing.assert_array_equal(a.incursion_during_step, b.incursion_during_step)
        assert a.time_s == b.time_s


def test_heartbeats_telemetry_rate_and_bearing_reports(harness: Harness, mission: Mission) -> None:
    msgs = harness.collect(2.0)  # ~40 s of simulated time
    want = {int(u.sysid) for u in mission.uavs}
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
    assert {m.get_srcSystem() for m in hb} == want
    for m in hb:
        assert m.type == mav.MAV_TYPE_FIXED_WING
        assert m.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert m.custom_mode == PLANE_MODE_GUIDED
        assert m.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    # 1 Hz of simulated time
    per_sys: defaultdict[int, int] = defaultdict(int)
    for m in hb:
        per_sys[m.get_srcSystem()] += 1
    gpi: dict[int, list[int]] = defaultdict(list)
    for m in msgs:
        if m.get_type() == "GLOBAL_POSITION_INT":
            gpi[m.get_srcSystem()].append(int(m.time_boot_ms))
    assert set(gpi) == want
    for sysid, t_ms in gpi.items():
        t = np.asarray(t_ms)
        span_s = (t[-1] - t[0]) / 1e3
        assert span_s > 10.0
        assert (len(t) - 1) / span_s >= 4.0 - 1e-9  # >= 4 Hz of simulated time
        assert np.all(np.diff(t) <= 250)
        assert abs(per_sys[sysid] - span_s) <= 2.0
    for name in ("ATTITUDE", "SYS_STATUS", "SYSTEM_TIME"):
        assert {m.get_srcSystem() for m in msgs if m.get_type() == name} == want
    # bearing reports: from the sensor component, one scan per step, decodable
    asm = ScanAssembler(timeout_s=5.0, max_open=4)
    scans = []
    for m in msgs:
        if m.get_type() == "BEARING_REPORT":
            assert m.get_srcComponent() == mav.MAV_COMP_ID_ONBOARD_COMPUTER
            scans.extend(asm.add(m, 0.0))
    assert {s.sysid for s in scans} == want
    assert all(s.complete for s in scans)
    assert all(s.time_usec % 3_000_000 == 0 for s in scans)
    assert any(s.count > 0 for s in scans)
    for s in scans:
        assert np.all((s.azimuth_compass_rad >= 0) & (s.azimuth_compass_rad < 2 * math.pi))


def test_command_ack_rules(harness: Harness, mission: Mission) -> None:
    link = harness.link
    assert harness.wait_for(lambda m: m.get_srcSystem() == 1 and m.get_type() == "HEARTBEAT")
    assert harness.wait_for(lambda m: m.get_srcSystem() == 2 and m.get_type() == "HEARTBEAT")
    r = mav
    vmax = mission.uavs[0].speed_max_mps
    link.send(cmd_change_heading(1, 1, 45.0))
    assert harness.ack(1, r.MAV_CMD_GUIDED_CHANGE_HEADING) == r.MAV_RESULT_ACCEPTED
    for bad in (360.0, 400.0, -1.0):
        link.send(command_int(1, 1, r.MAV_CMD_GUIDED_CHANGE_HEADING, params=(1, bad, 9.8, 0)))
        assert harness.ack(1, r.MAV_CMD_GUIDED_CHANGE_HEADING) == r.MAV_RESULT_DENIED, bad
    link.send(cmd_change_speed(1, 1, vmax + 1.0))
    assert harness.ack(1, r.MAV_CMD_GUIDED_CHANGE_SPEED) == r.MAV_RESULT_FAILED
    link.send(
        command_int(1, 1, r.MAV_CMD_GUIDED_CHANGE_SPEED, params=(r.SPEED_TYPE_GROUNDSPEED, 30))
    )
    assert harness.ack(1, r.MAV_CMD_GUIDED_CHANGE_SPEED) == r.MAV_RESULT_DENIED
    link.send(cmd_change_speed(1, 1, vmax))
    assert harness.ack(1, r.MAV_CMD_GUIDED_CHANGE_SPEED) == r.MAV_RESULT_ACCEPTED
    link.send(cmd_change_altitude(1, 1, 600.0))
    assert harness.ack(1, r.MAV_CMD_GUIDED_CHANGE_ALTITUDE) == r.MAV_RESULT_ACCEPTED
    k = harness.fleet.world.kinematics
    # 600 m above home, as local ENU z at the UAV (the earth's curvature: a few m lower)
    from gcs.frames import LocalFrame
    from sim_vehicles.autopilot import relative_alt_to_enu_z

    want_z = relative_alt_to_enu_z(LocalFrame(mission.origin), k.position_m[0], 600.0)
    assert abs(k.cmd_altitude_m[0] - want_z) < 0.5
    assert 590.0 < want_z <= 600.0
    # a command for system 2 delivered to system 1's socket is ignored (no ACK, no effect)
    before = float(k.cmd_heading_rad[0])
    msg = cmd_change_heading(2, 1, 270.0)
    buf = bytes(msg.pack(link.mav))
    link.conn.port.sendto(buf, link.peers[1])
    assert harness.ack(1, r.MAV_CMD_GUIDED_CHANGE_HEADING, timeout_s=0.5) is None
    assert float(k.cmd_heading_rad[0]) == before
    # outside GUIDED: FAILED; leaving GUIDED makes it loiter
    link.send(cmd_set_mode(1, 1, MODE_LOITER))
    assert harness.ack(1, r.MAV_CMD_DO_SET_MODE) == r.MAV_RESULT_ACCEPTED
    hb = harness.wait_for(
        lambda m: m.get_srcSystem() == 1 and m.get_type() == "HEARTBEAT" and m.custom_mode == 12
    )
    assert hb is not None
    assert k.loitering[0]
    link.send(cmd_change_heading(1, 1, 45.0))
    assert harness.ack(1, r.MAV_CMD_GUIDED_CHANGE_HEADING) == r.MAV_RESULT_FAILED
    link.send(cmd_set_mode(1, 1, 99))
    assert harness.ack(1, r.MAV_CMD_DO_SET_MODE) == r.MAV_RESULT_FAILED
    link.send(cmd_set_mode(1, 1, PLANE_MODE_GUIDED))
    assert harness.ack(1, r.MAV_CMD_DO_SET_MODE) == r.MAV_RESULT_ACCEPTED
    link.send(cmd_change_heading(1, 1, 45.0))
    assert harness.ack(1, r.MAV_CMD_GUIDED_CHANGE_HEADING) == r.MAV_RESULT_ACCEPTED
    assert not k.loitering[0]
    # REQUEST_MESSAGE: ACK then the message
    link.send(cmd_request_message(2, 1, r.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert harness.ack(2, r.MAV_CMD_REQUEST_MESSAGE) == r.MAV_RESULT_ACCEPTED
    assert harness.wait_for(
        lambda m: m.get_srcSystem() == 2 and m.get_type() == "AUTOPILOT_VERSION"
    )
    link.send(cmd_request_message(2, 1, 12345))
    assert harness.ack(2, r.MAV_CMD_REQUEST_MESSAGE) == r.MAV_RESULT_FAILED


def test_gcs_failsafe_loiters_and_resumes_with_commands(mission: Mission) -> None:
    """ArduPlane's GCS failsafe: a vehicle that never heard a GCS does not loiter however long
    it goes on; one that heard a HEARTBEAT and then none for ``gcs_timeout_s`` (wall time)
    loiters, and only the one then commanded resumes. Every wait is on a condition with a
    deadline: the failsafe's clock is the wall's, so a loaded machine must only slow the test."""
    h = Harness(mission, speedup=20.0, seed=1, gcs_timeout_s=1.0).start()
    try:
        assert h.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 4)
        fleet = h.fleet
        k = fleet.world.kinematics
        # no GCS heard yet: no failsafe after twice its timeout, with the fleet stepping
        t0 = fleet.world.time_s
        h.collect(2.0)
        wait_for(lambda: fleet.world.time_s > t0, 30.0, "the fleet's clock to advance")
        assert not k.loitering.any()
        assert all(v.failsafe_events == 0 for v in fleet.vehicles)
        h.link.send(gcs_heartbeat())  # to every vehicle, then silence: failsafe
        wait_for(
            lambda: all(v.gcs_last_hb_wall is not None for v in fleet.vehicles),
            30.0, "every vehicle to hear the GCS",
        )  # fmt: skip
        wait_for(
            lambda: k.loitering.all() and all(v.failsafe for v in fleet.vehicles),
            30.0, "every vehicle's GCS failsafe",
        )  # fmt: skip
        assert all(v.failsafe_events == 1 for v in fleet.vehicles)
        h.link.send(gcs_heartbeat())
        h.link.send(cmd_change_heading(3, 1, 10.0))
        assert h.ack(3, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 30.0) == mav.MAV_RESULT_ACCEPTED
        assert not k.loitering[2]  # the commanded one flies its heading again
        assert k.loitering[[0, 1, 3]].all()  # the others loiter until commanded
    finally:
        h.close()


def test_standoff_sim_cli_writes_truth_log(tmp_path: Path, mission: Mission) -> None:
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    port = bound_address(link)[1]
    truth = tmp_path / "truth.npz"
    try:
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "sim_vehicles.cli",
                "--mission",
                str(MISSION),
                "--gcs",
                f"udpout:127.0.0.1:{port}",
                "--speedup",
                "0",
                "--duration",
                "30",
                "--seed",
                "2",
                "--truth-log",
                str(truth),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 0, proc.stderr
        got = list(link.messages(0.2))
    finally:
        link.close()
    assert got
    t = load_truth(truth)
    assert t["time_s"].tolist() == [3.0 * k for k in range(11)]
    assert t["uav_position_m"].shape == (11, 4, 3)
    assert t["target_position_m"].shape == (11, 2, 3)
    assert t["detected"].shape == (11, 4, 2)
    assert t["hard_incursion"].shape == (11, 4)
    # the truth never goes on the link: no message carries a target position
    assert not any(m.get_type() not in _LINK_TYPES for m in got)


_LINK_TYPES = {
    "HEARTBEAT",
    "GLOBAL_POSITION_INT",
    "VFR_HUD",
    "WIND",
    "ATTITUDE",
    "SYS_STATUS",
    "SYSTEM_TIME",
    "HOME_POSITION",  # the vehicle's home: where it booted, not truth
    "TIMESYNC",  # answers to the GCS's clock requests
    "EXTENDED_SYS_STATE",
    "BEARING_REPORT",
}
