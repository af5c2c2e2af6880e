"""Signed restarts (issue 14.1): a daemon started again after the fleet has flown for minutes of
wall time resumes within 3 steps of hearing the vehicles, and an emulator started again is heard
by a long-running daemon. Wall time is what matters: MAVLink signing timestamps count wall time
whatever the emulator's speedup, so the tests move ``time.time`` on to stand for the minutes of
fleet uptime instead of waiting for them (the processes' version is ``bench/soak.py --kill-at``).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest

from gcs.daemon.runner import Daemon, DaemonConfig
from gcs.link import Signing, bound_address, open_link
from gcs.mission import Mission
from gcs.mission_file import load_mission
from sim_vehicles.fleet import EmulatedFleet, FleetConfig

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"
KEY = bytes(range(7, 39))


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


class _Loop:
    """Drives a daemon's poll loop in a thread; :meth:`kill` stops it like ``kill -9`` would
    (no log flushed, no checkpoint removed; only the socket is closed)."""

    def __init__(self, daemon: Daemon) -> None:
        self.daemon = daemon
        self.halt = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.halt.is_set() and not self.daemon.finished:
            self.daemon.poll_once(0.01)

    def kill(self) -> None:
        self.halt.set()
        self.thread.join(5)
        self.daemon.link.close()


def _wait(cond: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return bool(cond())


def _fleet(port: int, duration_s: float) -> tuple[EmulatedFleet, threading.Thread]:
    full = load_mission(MISSION, include_truth=True)
    fleet = EmulatedFleet(
        full,
        FleetConfig(
            gcs_url=f"udpout:127.0.0.1:{port}",
            speedup=20.0,
            duration_s=duration_s,
            signing_key=KEY,
            lockstep=True,
        ),
    )
    th = threading.Thread(target=fleet.run, daemon=True)
    th.start()
    return fleet, th


@pytest.mark.parametrize("jump_s", [600.0, -30.0], ids=["uptime_10_min", "clock_back_30_s"])
def test_signed_daemon_restarted_after_minutes_of_fleet_uptime_resumes(
    tmp_path: Path, mission: Mission, monkeypatch: pytest.MonkeyPatch, jump_s: float
) -> None:
    """``uptime_10_min``: the wall clock is 10 minutes on at the restart (the fleet has flown
    that long). ``clock_back_30_s``: the ground station's clock stepped back 30 s: the daemon
    starts at its reserved timestamp, ahead of the vehicles, refuses their streams as older than
    its start, and the TIMESYNC handshake brings them in."""
    real = time.time
    offset = [0.0]
    monkeypatch.setattr(time, "time", lambda: real() + offset[0])
    out = tmp_path / "gcs"
    probe = open_link("udpin:127.0.0.1:0", 255, 190)
    port = bound_address(probe)[1]
    probe.close()
    cfg = DaemonConfig(mavlink_url=f"udpin:127.0.0.1:{port}", out_dir=str(out), signing_key=KEY)
    d1 = Daemon(mission, cfg)  # its own link: the signing timestamp reserved in OUT
    loop1 = _Loop(d1)
    fleet, th_f = _fleet(port, 300.0)
    d2: Daemon | None = None
    try:
        assert _wait(lambda: len(d1.log) >= 6, 20), d1.counters()
        loop1.kill()
        offset[0] = jump_s
        d2 = Daemon(mission, cfg)  # the same arguments: same port, same folder, same key
        assert d2.restart is not None
        t_heard_wall: list[float] = []
        th_d = threading.Thread(target=d2.run, daemon=True)
        th_d.start()
        heard = _wait(lambda: d2.restart is not None and "first_heard_s" in d2.restart, 10)
        t_heard_wall.append(time.monotonic())
        assert heard, d2.link.counters
        assert _wait(lambda: d2.restart is not None and d2.restart["first_step_s"] is not None, 15)
        r = d2.restart
        assert r is not None
        dt = mission.params.dt_s
        assert r["first_step_s"] - r["first_heard_s"] <= 3 * dt + 1e-6, r
        # and it flies on, commanding the fleet
        steps = len(d2.log)
        assert _wait(lambda: len(d2.log) >= steps + 3, 15)
        assert d2.setpoints.counters["accepted"] > 0
        c = d2.link.counters
        assert c["bad_signature"] <= c["stale_stream"]
        if jump_s < 0:
            assert c["stale_stream"] > 0 and 0 < c["challenges"] <= 20, c
    finally:
        fleet.stop()
        th_f.join(10)
        fleet.close()
        if d2 is not None:
            d2.stop()
            time.sleep(0.2)
            d2.link.close()


def test_restarted_signed_emulator_is_heard_by_a_long_running_daemon(
    mission: Mission, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The other way round: the daemon has run for minutes, the emulator is started again; the
    daemon takes the new vehicles' frames and the vehicles take the daemon's heartbeats."""
    real = time.time
    offset = [0.0]
    monkeypatch.setattr(time, "time", lambda: real() + offset[0])
    link = open_link("udpin:127.0.0.1:0", 255, 190, signing=Signing(KEY))
    port = bound_address(link)[1]
    d = Daemon(mission, DaemonConfig(mavlink_url="udpin", signing_key=KEY), link)
    loop = _Loop(d)
    fleet, th_f = _fleet(port, 300.0)
    fleet2: EmulatedFleet | None = None
    th_f2: threading.Thread | None = None
    try:
        assert _wait(lambda: len(d.log) >= 3, 20)
        fleet.stop()
        th_f.join(10)
        fleet.close()
        offset[0] = 600.0
        rx0 = d.link.counters["rx_frames"]
        fleet2, th_f2 = _fleet(port, 300.0)
        assert _wait(lambda: d.link.counters["rx_frames"] > rx0 + 200, 10), d.link.counters
        assert _wait(lambda: all(v.gcs_last_hb_wall is not None for v in fleet2.vehicles), 10)
        assert fleet2.link_counters()["rx_frames"] > 0
    finally:
        if fleet2 is not None and th_f2 is not None:
            fleet2.stop()
            th_f2.join(10)
            fleet2.close()
        loop.kill()
