"""standoff-sim --sensors-only: emulated targets and sensors for stand-in ArduPlane autopilots.

The stand-in autopilots fly fixed straight lines on one shared boot clock (10x wall time) and
stream HEARTBEAT (fixed wing, custom mode) and GLOBAL_POSITION_INT / ATTITUDE at 4 Hz of that
clock, like an ArduPlane SITL's ``--out`` stream, both to the sensors-only endpoint and (in the
daemon tests) to the ground station, which they answer the way ArduPlane does.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import udp_port, wait_for

from gcs.daemon.runner import Daemon, DaemonConfig
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame, paper_to_compass, paper_to_compass_deg, wrap_pi
from gcs.link import Link, open_link
from gcs.link.codec import PLANE_MODE_GUIDED
from gcs.mission import Mission
from gcs.mission_file import load_mission
from sim_vehicles.sensors_only import SENSOR_COMPONENT, SensorsOnly, load_truth
from sim_vehicles.targets import TargetMotion

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"
MODE_AUTO = 10
BOOT0_MS = 100_000  # the stand-ins' time_boot_ms when the test starts
TICK_S = 0.25  # telemetry period on the autopilots' clock (4 Hz)
WALL_PER_TICK_S = 0.025  # 10x wall time
GUIDED_CMDS = {
    mav.MAV_CMD_GUIDED_CHANGE_HEADING,
    mav.MAV_CMD_GUIDED_CHANGE_SPEED,
    mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
}


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=True)


class FakePlane:
    """A stand-in ArduPlane: a straight line at 30 m/s east from its mission start position."""

    def __init__(
        self,
        mission: Mission,
        sysid: int,
        stream_urls: list[str],
        gcs_url: str | None = None,
        mode: int = PLANE_MODE_GUIDED,
        send_position: bool = True,
        boot_offset_ms: int = 0,
    ) -> None:
        self.sysid = sysid
        self.boot_offset_ms = boot_offset_ms  # its own boot clock: the shared one plus this
        self.frame = LocalFrame(mission.origin)
        spec = next((u for u in mission.uavs if int(u.sysid) == sysid), mission.uavs[0])
        self.p0 = np.asarray(spec.position_m, float)
        self.vel = np.array([30.0, 0.0, 0.0])
        self.mode = mode
        self.send_position = send_position
        self.streams: list[Link] = [open_link(u, sysid, 1) for u in stream_urls]
        self.gcs: Link | None = None if gcs_url is None else open_link(gcs_url, sysid, 1)
        self.commands: list[Any] = []  # COMMAND_INT / COMMAND_LONG from the GCS
        self.at_stream: list[Any] = []  # whatever arrived on the sensors-side stream

    def position(self, boot_ms: int) -> np.ndarray:
        return self.p0 + self.vel * ((boot_ms - BOOT0_MS) * 1e-3)

    def _links(self) -> list[Link]:
        return self.streams + ([] if self.gcs is None else [self.gcs])

    def send(self, boot_ms: int, heartbeat: bool) -> None:
        msgs: list[Any] = []
        own_ms = boot_ms + self.boot_offset_ms
        if heartbeat:
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
            msgs.append(
                mav.MAVLink_heartbeat_message(
                    mav.MAV_TYPE_FIXED_WING,
                    mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    base,
                    self.mode,
                    mav.MAV_STATE_ACTIVE,
                    3,
                )
            )
        if self.send_position:
            p = self.position(boot_ms)
            lat, lon, h = self.frame.to_geodetic(float(p[0]), float(p[1]), float(p[2]))
            hdg = int(round(float(paper_to_compass_deg(0.0)) * 100)) % 36000
            msgs.append(
                mav.MAVLink_global_position_int_message(
                    own_ms,
                    int(round(lat * 1e7)),
                    int(round(lon * 1e7)),
                    int(round(h * 1e3)),
                    int(round((h - self.frame.origin.alt_m) * 1e3)),
                    0,
                    3000,
                    0,
                    hdg,
                )
            )
            msgs.append(
                mav.MAVLink_attitude_message(
                    own_ms, 0.0, 0.0, float(wrap_pi(paper_to_compass(0.0))), 0.0, 0.0, 0.0
                )
            )
        for link in self._links():
            for m in msgs:
                link.send(m)

    def serve(self) -> None:
        """Answer the GCS as ArduPlane 4.7 does (guided slews only in GUIDED; DO_SET_MODE)."""
        for link in self.streams:
            self.at_stream.extend(link.recv(0.0))
        if self.gcs is None:
            return
        for m in self.gcs.recv(0.0):
            t = m.get_type()
            if t not in ("COMMAND_INT", "COMMAND_LONG") or int(m.target_system) != self.sysid:
                continue
            self.commands.append(m)
            c = int(m.command)
            if t == "COMMAND_LONG" and c == mav.MAV_CMD_DO_SET_MODE:
                self.mode = int(m.param2)
                res = mav.MAV_RESULT_ACCEPTED
            elif t == "COMMAND_INT" and c in GUIDED_CMDS:
                ok = self.mode == PLANE_MODE_GUIDED
                res = mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_FAILED
            else:
                res = mav.MAV_RESULT_UNSUPPORTED
            self.gcs.send(mav.MAVLink_command_ack_message(c, res, 0, 0, 255, 190))

    def guided_commands(self) -> list[Any]:
        return [
            m for m in self.commands if m.get_type() == "COMMAND_INT" and m.command in GUIDED_CMDS
        ]

    def set_mode_commands(self) -> list[Any]:
        return [
            m
            for m in self.commands
            if m.get_type() == "COMMAND_LONG" and m.command == mav.MAV_CMD_DO_SET_MODE
        ]

    def close(self) -> None:
        for link in self._links():
            link.close()


class Sky:
    """Runs the stand-ins' shared clock in a thread."""

    def __init__(self, planes: list[FakePlane], wall_per_tick_s: float = WALL_PER_TICK_S) -> None:
        self.planes = planes
        self.wall_per_tick_s = wall_per_tick_s
        self.boot_ms = BOOT0_MS
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        tick = 0
        next_wall = time.monotonic()
        while not self._stop.is_set():
            self.boot_ms = BOOT0_MS + int(round(tick * TICK_S * 1e3))
            for p in self.planes:
                p.send(self.boot_ms, heartbeat=tick % 4 == 0)
            next_wall += self.wall_per_tick_s
            while (left := next_wall - time.monotonic()) > 0 and not self._stop.is_set():
                for p in self.planes:
                    p.serve()
                time.sleep(min(left, 0.005))
            tick += 1

    def __enter__(self) -> Sky:
        self.thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self.thread.join(2.0)
        for p in self.planes:
            p.close()


def _start(target: Any) -> threading.Thread:
    th = threading.Thread(target=target, daemon=True)
    th.start()
    return th


# ---- sensors against a plain listener ------------------------------------------------------------
def test_bearing_reports_from_each_vehicles_sensor_match_the_geometry(
    mission: Mission, tmp_path: Path
) -> None:
    gcs = open_link("udpin:127.0.0.1:0", 255, 190)
    truth = tmp_path / "truth.npz"
    so = SensorsOnly(
        mission,
        ["udpin:127.0.0.1:0", "udpin:127.0.0.1:0"],
        f"udpout:127.0.0.1:{udp_port(gcs)}",
        seed=3,
        noise_sigma_rad=0.0,
        duration_s=15.0,
        truth_log=str(truth),
        request_after_s=0.2,
    )
    ep_a, ep_b = (f"udpout:127.0.0.1:{udp_port(ep)}" for ep in so.endpoints)
    planes = [
        FakePlane(mission, 1, [ep_a]),
        FakePlane(mission, 3, [ep_b], mode=MODE_AUTO),
        FakePlane(mission, 77, [ep_b]),  # not in the mission
        FakePlane(mission, 4, [ep_b], send_position=False),  # heartbeat only
    ]
    got: list[Any] = []
    try:
        th = _start(so.run)
        with Sky(planes):
            end = time.monotonic() + 10.0
            while th.is_alive() and time.monotonic() < end:
                got.extend(gcs.recv(0.05))
            th.join(1.0)
            assert not th.is_alive(), "sensors-only did not finish the 15 s mission"
            got.extend(gcs.messages(0.2))
            plane4_rx = list(planes[3].at_stream)
    finally:
        so.close()
        gcs.close()

    # only the sensors speak on this link: component 191, HEARTBEAT and BEARING_REPORT; nothing
    # of the autopilots (no GLOBAL_POSITION_INT, no component 1) and no truth
    assert got
    assert {(m.get_type(), m.get_srcComponent()) for m in got} <= {
        ("HEARTBEAT", SENSOR_COMPONENT),
        ("BEARING_REPORT", SENSOR_COMPONENT),
    }
    hb = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert {m.get_srcSystem() for m in hb} == {1, 3, 4}
    assert all(m.type == mav.MAV_TYPE_ONBOARD_CONTROLLER for m in hb)
    reports = [m for m in got if m.get_type() == "BEARING_REPORT"]
    assert {m.get_srcSystem() for m in reports} == {1, 3}
    assert so.counters["unknown_system"] > 0

    # scans at T0 + k dt on the autopilots' clock, the same times for both vehicles
    assert so.t0_ms is not None
    dt_us = int(round(mission.params.dt_s * 1e6))
    want_times = {so.t0_ms * 1000 + k * dt_us for k in range(6)}
    by_vehicle: dict[int, dict[int, list[Any]]] = defaultdict(lambda: defaultdict(list))
    for m in reports:
        by_vehicle[m.get_srcSystem()][int(m.time_usec)].append(m)
    for sysid in (1, 3):
        # each vehicle's stamps are the grid's instants on its own clock, through the arrival-time
        # offset estimate: within 10 ms of the grid (measured: 0-2.1 ms on a loaded machine),
        # one scan per grid instant, and at most the first one missed while the link starts
        stamps = sorted(by_vehicle[sysid])
        nearest = [min(want_times, key=lambda w, t=t: abs(w - t)) for t in stamps]
        assert all(abs(t - w) <= 10_000 for t, w in zip(stamps, nearest, strict=True)), stamps
        assert len(set(nearest)) == len(nearest) >= len(want_times) - 1, stamps

    # noise 0: every azimuth is the compass bearing from the stand-in's position to a target
    motion = TargetMotion(mission.truth or ())
    plane_of = {p.sysid: p for p in planes}
    checked = 0
    for sysid, scans in by_vehicle.items():
        for t_us, msgs in scans.items():
            assert len({m.scan_seq for m in msgs}) == 1
            count = msgs[0].count
            assert count <= mission.n_targets and len(msgs) == max(count, 1)
            pos = plane_of[sysid].position(t_us // 1000)
            tgt = motion.position((t_us - so.t0_ms * 1000) * 1e-6)
            d = tgt - pos
            want_az = np.asarray(paper_to_compass(np.arctan2(d[:, 1], d[:, 0])), float)
            want_el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
            for m in msgs if count else []:
                err = np.abs(np.asarray(wrap_pi(m.azimuth - want_az), float))
                n = int(np.argmin(err))
                assert err[n] < 2e-4, (sysid, t_us, m.azimuth, want_az)
                assert abs(m.elevation - want_el[n]) < 2e-4
                assert m.azimuth_std > 0.0
                checked += 1
    assert checked >= 10

    # the heartbeat-only vehicle was asked for its position on the endpoint it was heard on
    req = [m for m in plane4_rx if m.get_type() == "COMMAND_LONG"]
    assert req and req[0].command == mav.MAV_CMD_SET_MESSAGE_INTERVAL
    assert req[0].param1 == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT and req[0].param2 == 250000
    assert (req[0].get_srcSystem(), req[0].get_srcComponent()) == (4, SENSOR_COMPONENT)

    # the truth log: the positions used, the targets, the modes
    t = load_truth(truth)
    assert t["time_s"].tolist() == [3.0 * k for k in range(6)]
    assert t["uav_position_m"].shape == (6, 4, 3)
    # (the first step may be missed while the real-time link starts, as above)
    assert t["scanned"][1:, [0, 2]].all() and not t["scanned"][:, [1, 3]].any()
    for k in range(6):
        np.testing.assert_allclose(
            t["uav_position_m"][k, 0], planes[0].position(so.t0_ms + 3000 * k), atol=0.05
        )
    # (at the last step: the first may come before a vehicle's first HEARTBEAT, mode -1)
    assert t["mode"][-1, 2] == MODE_AUTO and t["mode"][-1, 0] == PLANE_MODE_GUIDED
    np.testing.assert_allclose(t["target_position_m"][5], motion.position(15.0))


# ---- the CLI -------------------------------------------------------------------------------------
def _sim(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sim_vehicles.cli", "--mission", str(MISSION), *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_vehicles_without_sensors_only_exits_2() -> None:
    p = _sim("--gcs", "udpout:127.0.0.1:14550", "--vehicles", "udpin:127.0.0.1:0")
    assert p.returncode == 2
    assert "--vehicles needs --sensors-only" in p.stderr
    p = _sim("--gcs", "udpout:127.0.0.1:14550", "--sensors-only")
    assert p.returncode == 2
    assert "--sensors-only needs --vehicles" in p.stderr


def test_cli_sensors_only_serves_a_stand_in(mission: Mission, tmp_path: Path) -> None:
    gcs = open_link("udpin:127.0.0.1:0", 255, 190)
    probe = open_link("udpin:127.0.0.1:0", 255, 190)  # reserve a free port for the endpoint
    ep_port = udp_port(probe)
    probe.close()
    truth = tmp_path / "truth.npz"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim_vehicles.cli",
            "--mission",
            str(MISSION),
            "--gcs",
            f"udpout:127.0.0.1:{udp_port(gcs)}",
            "--sensors-only",
            "--vehicles",
            f"udpin:127.0.0.1:{ep_port}",
            "--duration",
            "6",
            "--truth-log",
            str(truth),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    plane = FakePlane(mission, 2, [f"udpout:127.0.0.1:{ep_port}"])
    got: list[Any] = []
    try:
        assert proc.stderr is not None  # the emulator's status lines are its log (stderr)
        assert "sensors only" in proc.stderr.readline()
        with Sky([plane]):
            end = time.monotonic() + 10.0
            while proc.poll() is None and time.monotonic() < end:
                got.extend(gcs.recv(0.05))
        out, err = proc.communicate(timeout=5.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        gcs.close()
    assert proc.returncode == 0, err
    assert "done, 3 scans" in err
    scans = {m.time_usec for m in got if m.get_type() == "BEARING_REPORT"}
    assert len(scans) == 3 and {m.get_srcSystem() for m in got} == {2}
    assert load_truth(truth)["scanned"][:, 1].all()


# ---- against the daemon: GUIDED only, --engage ---------------------------------------------------
class Flight:
    """Daemon (in-process) + SensorsOnly + stand-in planes that also talk to the daemon."""

    def __init__(
        self,
        mission: Mission,
        modes: dict[int, int],
        engage: bool,
        out_dir: Path | None = None,
        boot_offsets_ms: dict[int, int] | None = None,
    ) -> None:
        gcs_mission = load_mission(MISSION, include_truth=False)
        link = open_link("udpin:127.0.0.1:0", 255, 190)
        self.daemon = Daemon(
            gcs_mission,
            DaemonConfig(
                mavlink_url="udpin",
                engage=engage,
                resend_s=0.2,
                max_tries=8,
                out_dir=None if out_dir is None else str(out_dir),
                checkpoint=False,
                mission_path=str(MISSION),
            ),
            link,
        )
        port = udp_port(link)
        truth = None if out_dir is None else out_dir / "truth.npz"
        self.so = SensorsOnly(
            mission,
            ["udpin:127.0.0.1:0"],
            f"udpout:127.0.0.1:{port}",
            seed=1,
            duration_s=60.0,
            truth_log=truth,
        )
        ep = f"udpout:127.0.0.1:{udp_port(self.so.endpoints[0])}"
        offs = boot_offsets_ms or {}
        self.planes = [
            FakePlane(
                mission,
                sysid,
                [ep],
                f"udpout:127.0.0.1:{port}",
                mode=mode,
                boot_offset_ms=offs.get(sysid, 0),
            )
            for sysid, mode in modes.items()
        ]
        self._stop = threading.Event()

    def _daemon_loop(self) -> None:
        while not self._stop.is_set():
            self.daemon.poll_once(0.01)

    def synced(self) -> bool:
        """The daemon has every plane's clock mapped onto the fleet clock."""
        clock = self.daemon.registry.clock
        return all(clock.delta(p.sysid) is not None for p in self.planes)

    def fly(
        self, seconds: float, until: Callable[[], bool] | None = None, sync_first: bool = False
    ) -> bool:
        """Fly ``seconds`` of wall time or, with ``until``, until it holds (``seconds`` is then
        the deadline); returns whether ``until`` held. With ``sync_first`` the sensors start
        scanning only once the daemon has mapped every plane's clock (so the first step has
        every scan)."""
        threads = [_start(self._daemon_loop)]
        if not sync_first:
            threads.append(_start(self.so.run))
        held = until is None
        try:
            with Sky(self.planes):
                if sync_first:
                    wait_for(self.synced, 20.0, "the daemon to map both planes' clocks")
                    threads.append(_start(self.so.run))
                end = time.monotonic() + seconds
                while time.monotonic() < end and not held:
                    time.sleep(0.05)
                    held = until is not None and until()
                if until is None:
                    time.sleep(max(0.0, end - time.monotonic()))
        finally:
            self.so.stop()
            self._stop.set()
            for th in threads:
                th.join(2.0)
            self.so.close()
            self.daemon.save()
            self.daemon.link.close()
        return held


@pytest.fixture()
def flight_factory(mission: Mission) -> Iterator[Any]:
    made: list[Flight] = []

    def make(modes: dict[int, int], engage: bool, **kw: Any) -> Flight:
        f = Flight(mission, modes, engage, **kw)
        made.append(f)
        return f

    yield make


def test_daemon_commands_only_the_guided_vehicle(flight_factory: Any) -> None:
    f = flight_factory({1: PLANE_MODE_GUIDED, 2: MODE_AUTO}, engage=False)
    f.fly(3.0)
    guided, auto = f.planes
    assert len(f.daemon.log) >= 3, f.daemon.counters()
    # the daemon fused the scans of both sensors (the AUTO vehicle's bearings count too)
    assert max(f.daemon.log.rows["n_scans"]) == 2
    active = np.asarray(f.daemon.log.rows["active"])
    assert active[-1].tolist() == [True, False, False, False]
    got = {int(m.command) for m in guided.guided_commands()}
    assert got == GUIDED_CMDS
    assert all(m.target_system == 1 and m.target_component == 1 for m in guided.commands)
    assert not auto.commands  # neither a guided command nor a mode change without --engage
    assert not guided.set_mode_commands()


def test_daemon_engage_switches_every_vehicle_to_guided(flight_factory: Any) -> None:
    f = flight_factory({1: MODE_AUTO, 2: MODE_AUTO}, engage=True)
    f.fly(3.5)
    for p in f.planes:
        sm = p.set_mode_commands()
        assert sm, f"system {p.sysid} got no DO_SET_MODE"
        assert sm[0].param1 == mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert sm[0].param2 == PLANE_MODE_GUIDED and sm[0].target_component == 1
        assert p.mode == PLANE_MODE_GUIDED
        assert {int(m.command) for m in p.guided_commands()} == GUIDED_CMDS
        # ... and the guided commands came after the switch
        first_guided = p.commands.index(p.guided_commands()[0])
        assert p.commands.index(sm[0]) < first_guided
    assert np.asarray(f.daemon.log.rows["active"])[-1].tolist()[:2] == [True, True]


def test_mission_without_truth_is_refused() -> None:
    gcs_only = load_mission(MISSION, include_truth=False)
    with pytest.raises(ValueError, match="truth"):
        SensorsOnly(gcs_only, ["udpin:127.0.0.1:0"], "udpout:127.0.0.1:14550")


def test_commands_are_routed_to_the_autopilot_not_the_sensor(flight_factory: Any) -> None:
    f = flight_factory({1: PLANE_MODE_GUIDED}, engage=False)
    f.fly(2.0)
    assert len(f.daemon.log) >= 2
    assert f.so.counters["commands_at_sensor"] == 0


def test_independent_boot_clocks_scan_at_the_same_instant(mission: Mission, tmp_path: Path) -> None:
    """Two autopilots booted an hour apart (at real time): each vehicle's scan k is stamped on
    its own clock at the same instant (main stamped both with the first vehicle's clock, so the
    second one's scans were an hour off its telemetry and never drawn)."""
    gcs = open_link("udpin:127.0.0.1:0", 255, 190)
    truth = tmp_path / "truth.npz"
    so = SensorsOnly(
        mission,
        ["udpin:127.0.0.1:0"],
        f"udpout:127.0.0.1:{udp_port(gcs)}",
        seed=3,
        noise_sigma_rad=0.0,
        duration_s=6.0,
        truth_log=str(truth),
    )
    ep = f"udpout:127.0.0.1:{udp_port(so.endpoints[0])}"
    planes = [FakePlane(mission, 1, [ep]), FakePlane(mission, 2, [ep], boot_offset_ms=3_600_000)]
    try:
        th = _start(so.run)
        with Sky(planes, wall_per_tick_s=TICK_S):  # real time
            deadline = time.monotonic() + 40.0
            while th.is_alive() and time.monotonic() < deadline:
                gcs.recv(0.05)
            so.stop()
            th.join(5.0)
    finally:
        so.close()
        gcs.close()
    tr = load_truth(truth)
    st = np.asarray(tr["scan_time_usec"])[:, :2]
    scanned = np.asarray(tr["scanned"])[:, :2].all(axis=1)
    assert scanned.sum() >= 2, tr["scanned"]
    diff_s = (st[scanned, 1] - st[scanned, 0]) * 1e-6
    np.testing.assert_allclose(diff_s, 3600.0, atol=0.03)
    # the same instant: both planes fly x = x0 + 30 t on the shared time
    x = np.asarray(tr["uav_position_m"])[scanned, :2, 0]
    x0 = np.array([u.position_m[0] for u in mission.uavs[:2]])
    np.testing.assert_allclose((x - x0)[:, 1], (x - x0)[:, 0], atol=30.0 * 0.03)


def test_sensors_only_run_is_scored_against_its_truth_log(
    flight_factory: Any, tmp_path: Path
) -> None:
    """Two autopilots an hour apart: the daemon steps with both scans, its log and the
    sensors-only truth log share the scans' stamps, and score_run scores the folder (main: the
    truth log started at 0 and the daemon's log at the autopilots' boot time).

    The sensors start once the daemon has mapped both planes' clocks, and the flight lasts until
    the tracker has an estimate (after at least 5 steps). The old one-in-five failure: the
    sensors started with the planes, and when the plane an hour ahead had its first scan in
    before its clock was mapped, that scan was refused, the first step ran on one scan, and in
    this 60 s flight the tracker then never confirmed a track (in good runs it does at t = 51 s;
    seen the same at c94d78b: first step on 1 scan -> no estimate in 21 steps)."""
    from gcs.tools.scoring import score_run

    f = flight_factory(
        {1: PLANE_MODE_GUIDED, 2: PLANE_MODE_GUIDED},
        engage=False,
        out_dir=tmp_path,
        boot_offsets_ms={2: 3_600_000},
    )

    def estimated() -> bool:
        rows = f.daemon.log.rows
        est = list(rows["estimate_m"])
        return len(f.daemon.log) >= 5 and any(np.isfinite(np.asarray(e)).all(-1).any() for e in est)

    held = f.fly(40.0, until=estimated, sync_first=True)
    rows = f.daemon.log.rows
    seen = [
        (round(float(t), 1), int(k), bool(np.isfinite(np.asarray(e)).all(-1).any()))
        for t, k, e in zip(rows["time_s"], rows["n_scans"], rows["estimate_m"], strict=True)
    ]
    assert held, f"no estimate after 5 steps within 40 s: (t, scans, estimated) {seen}"
    n = np.asarray(f.daemon.log.rows["n_scans"])
    assert len(n) >= 5 and (n[1:] == 2).all(), n
    row = score_run(tmp_path)  # the mission path the daemon recorded
    assert row["steps_daemon"] == len(n)
    assert row["complete_share"] >= 0.8
    # scored on one time base: distances and an estimation error exist (in this short flight of
    # two stand-in planes the tracker confirms target 2 only; target 1's fixes are refused)
    assert math.isfinite(row["asd_m"]) and row["steps_truth"] == row["steps_daemon"]
    assert any(e is not None and math.isfinite(e) for e in row["armse_m"]), row["armse_m"]
