"""The daemon's loop turns and garbage collection (issue 16): with one datagram a turn a step's
turn holds only its last report's datagram, every datagram is read and a step runs in the turn
of its last report (none delayed), and its commands are those of the one turn that reads
everything at once (the default); the kernel's receive stamps are on the ground clock; the
collector runs after steps, never inside one."""

from __future__ import annotations

import gc
import time
from pathlib import Path

import numpy as np
import pytest
from support import gcs_link, gpi, heartbeat, udp_port

from gcs.daemon.gc_policy import IdleCollector
from gcs.daemon.runner import Daemon, DaemonConfig
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame
from gcs.link import Link, encode_bearing_scan, open_link
from gcs.mission import Mission
from gcs.mission_file import load_mission

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


def _queue_fleet(mission: Mission, port: int) -> tuple[list[Link], int]:
    """Every UAV's heartbeat, position and one-detection scan at t = 0, one datagram each,
    queued on the daemon's socket before it reads anything; returns the links and the frames."""
    fr = LocalFrame(mission.origin)
    links, frames = [], 0
    for u in mission.uavs:
        sysid = int(u.sysid)
        ln = open_link(f"udpout:127.0.0.1:{port}", sysid, 1)
        links.append(ln)
        ln.send(heartbeat(15))
        ln.send(gpi(fr, 0.0, u.position_m, 0.0, 30.0))
        frames += 2
    for ln, u in zip(links, mission.uavs, strict=True):  # the scans after all the telemetry
        for m in encode_bearing_scan(mav, 0, 0, [1.0], [-0.1], [0.02], [0.02]):
            ln.send_as(m, int(u.sysid), 191)
            frames += 1
    return links, frames


def _fly_one_step(
    mission: Mission, turn_datagrams: int | None
) -> tuple[Daemon, list[int], int, list[Link]]:
    """A daemon (real loopback link) over the queued fleet until its first step; returns it,
    the frames read by each turn, and the frames sent."""
    link = gcs_link()
    cfg = DaemonConfig(mavlink_url="udpin", checkpoint=False, turn_datagrams=turn_datagrams)
    daemon = Daemon(mission, cfg, link)
    vehicles, sent = _queue_fleet(mission, udp_port(link))
    per_turn: list[int] = []
    deadline = time.monotonic() + 10.0
    while len(daemon.log) == 0 and time.monotonic() < deadline:
        before = link.counters["rx_frames"]
        daemon.poll_once(0.05)
        if link.counters["rx_frames"] > before:
            per_turn.append(link.counters["rx_frames"] - before)
    assert len(daemon.log) == 1, "no step within 10 s"
    return daemon, per_turn, sent, vehicles


def _close(daemon: Daemon, vehicles: list[Link]) -> None:
    for v in vehicles:
        v.close()
    daemon.link.close()


def test_each_datagram_is_a_turn_and_the_step_runs_in_its_last_reports_turn(
    mission: Mission,
) -> None:
    d1, turns1, sent, v1 = _fly_one_step(mission, 1)
    dall, turns_all, sent_all, v2 = _fly_one_step(mission, None)
    try:
        # one datagram (one frame) per turn; the step ran in the turn that read the last report,
        # with every frame sent read by then (no report left for a later turn)
        assert turns1 == [1] * sent, turns1
        assert int(d1.log.rows["turn_msgs"][0]) == 1
        assert d1.link.counters["rx_frames"] == sent
        # the last report waited in the socket while the datagrams before it were handled:
        # the kernel's receive stamp says how long (logged beside the latency, not in it)
        q1 = float(d1.log.rows["rx_queue_ms"][0])
        assert 0.0 < q1 < 1000.0
        # reading everything at once: the step's turn held every frame (the old turn)
        assert sum(turns_all) == sent_all == sent
        assert int(dall.log.rows["turn_msgs"][0]) == turns_all[-1]
        assert turns_all[-1] > 1
        # the same input and commands either way (the fleet clock from arrival times moves by
        # the microseconds between the turns' ticks: far below a setpoint's float32)
        for key in ("cmd_heading_rad", "cmd_speed_mps", "cmd_altitude_m"):
            a = np.asarray(d1.log.rows[key][0], float)
            b = np.asarray(dall.log.rows[key][0], float)
            assert np.isfinite(a).all()
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-4)
        assert d1.log.rows["active"][0].all() and dall.log.rows["active"][0].all()
    finally:
        _close(d1, v1)
        _close(dall, v2)


def test_kernel_receive_stamps_are_on_the_ground_clock() -> None:
    from gcs.link.ground_clock import LiveClock

    link = gcs_link()
    clock = LiveClock()
    link.clock = clock
    assert link.enable_rx_stamps()
    v = open_link(f"udpout:127.0.0.1:{udp_port(link)}", 1, 1)
    try:
        before = clock.read()
        v.send(heartbeat(15))
        got: list = []
        deadline = time.monotonic() + 5.0
        while not got and time.monotonic() < deadline:
            got = link.recv(0.05)
        assert got, "no datagram within 5 s"
        # sent after `before`, read before the turn's tick
        assert before - 0.001 <= link.last_rx_kernel <= clock.now() + 0.001
        assert link.recv(0.0) == [] and np.isnan(link.last_rx_kernel)  # nothing read: NaN
    finally:
        v.close()
        link.close()


def test_collector_runs_after_steps_and_idles_without_them() -> None:
    was = gc.isenabled()
    c = IdleCollector(gen1_every=3, gen2_every=5, idle_count=100, idle_s=1.0)
    c.after_step(0.0)  # inactive until started: nothing collected
    assert not c.counters.get("gen0")
    c.start()
    try:
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        for k in range(1, 11):
            c.after_step(float(k))
        assert tuple(c.counters.get(f"gen{g}") for g in range(3)) == (5, 3, 2)
        junk = [[i] for i in range(500)]  # allocations pile up between steps ...
        c.idle(10.5)  # ... within idle_s of the last step: left for the next step
        assert c.counters["gen0"] == 5
        c.idle(11.5)  # no step for idle_s: collected
        assert c.counters["gen0"] == 6 and gc.get_count()[0] < 100
        del junk
    finally:
        c.stop()
    assert gc.isenabled() == was and gc.get_freeze_count() == 0


def test_a_running_daemon_collects_only_after_its_steps(mission: Mission) -> None:
    """With gc_policy "idle" no automatic collection runs during the loop: every collection
    is one of the collector's, one per turn that stepped (or an idle one)."""
    link = gcs_link()
    daemon = Daemon(
        mission, DaemonConfig(mavlink_url="udpin", checkpoint=False, gc_policy="idle"), link
    )
    seen: list[int] = []

    def cb(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            seen.append(int(info["generation"]))

    vehicles, _ = _queue_fleet(mission, udp_port(link))
    daemon.collector.start()
    gc.callbacks.append(cb)
    try:
        deadline = time.monotonic() + 10.0
        while len(daemon.log) == 0 and time.monotonic() < deadline:
            daemon.poll_once(0.05)
        assert len(daemon.log) == 1
        assert daemon.collector.counters["gen0"] == 1  # right after the step's turn
        assert len(seen) == 1  # and none of Python's own
    finally:
        gc.callbacks.remove(cb)
        daemon.collector.stop()
        _close(daemon, vehicles)
    assert daemon.counters()["gc"]["policy"] == "idle"


def test_set_realtime_says_why_or_takes_the_fifo_scheduler() -> None:
    """``standoff-gcs run --rt-priority P`` (gcs.daemon.cli.set_realtime): a priority out of
    range is refused with the range; a valid one either puts the process under SCHED_FIFO at
    that priority or says why the system refused (run in a child: this process keeps its own
    scheduler)."""
    import os
    import subprocess
    import sys

    from gcs.daemon.cli import set_realtime

    if not hasattr(os, "sched_setscheduler"):
        assert set_realtime(1) == "real-time scheduling is not supported on this system"
        return
    assert "out of range, expected 1..99" in str(set_realtime(0))
    assert "out of range" in str(set_realtime(100))
    code = (
        "import os; from gcs.daemon.cli import set_realtime; why = set_realtime(3); "
        "print(why if why else (os.sched_getscheduler(0) == os.SCHED_FIFO, "
        "os.sched_getparam(0).sched_priority))"
    )
    got = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    ).stdout.strip()
    assert got == "(True, 3)" or got.startswith("the system refused it"), got
