"""Link loss: the emulator's --loss and --fail, the daemon marking vehicles lost, degraded
coverage said in health, rejoining, and the fleet loitering while the GCS is silent."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import gcs_link, udp_port, wait_for

from gcs.daemon.feed import daemon_health
from gcs.daemon.runner import Daemon, DaemonConfig
from gcs.mission import Mission
from gcs.mission_file import load_mission
from gcs.types import StepInput, StepOutput
from sim_vehicles.fleet import EmulatedFleet, Failure, FleetConfig, parse_failure

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def full() -> Mission:
    return load_mission(MISSION, include_truth=True)


def test_parse_failure(full: Mission) -> None:
    assert parse_failure("uav2@600-900", full) == Failure(1, 600.0, 900.0)
    assert parse_failure("3@12.5", full) == Failure(2, 12.5, math.inf)
    f = parse_failure("uav1@10-20", full)
    assert not f.active(9.9) and f.active(10.0) and f.active(19.9) and not f.active(20.0)
    for bad, why in (
        ("uav9@1", "no vehicle 'uav9' in the mission"),
        ("uav1", "expected ID@T0 or ID@T0-T1"),
        ("uav1@", "expected ID@T0 or ID@T0-T1"),
        ("uav1@x", "times must be numbers of seconds"),
        ("uav1@20-10", "expected 0 <= T0 < T1"),
        ("@3", "expected ID@T0 or ID@T0-T1"),
        ("uav1@-5", "times must be numbers of seconds"),
    ):
        with pytest.raises(ValueError, match=why):
            parse_failure(bad, full)


class Flight:
    """Daemon and emulator in threads of this process, over loopback UDP."""

    def __init__(self, full: Mission, duration: float, fleet_kw: Any, daemon_kw: Any) -> None:
        link = gcs_link()  # a port from the OS, the bound socket handed to the daemon
        port = udp_port(link)
        gcs_m = load_mission(MISSION, include_truth=False)
        self.daemon = Daemon(
            gcs_m, DaemonConfig(mavlink_url="udpin", duration_s=duration, **daemon_kw), link
        )
        self.fleet = EmulatedFleet(
            full,
            FleetConfig(gcs_url=f"udpout:127.0.0.1:{port}", duration_s=duration, **fleet_kw),
        )
        self.health: list[tuple[float, dict[str, Any]]] = []

        def listen(inp: StepInput, out: StepOutput) -> None:
            self.health.append((inp.time_s, daemon_health(self.daemon)))

        self.daemon.step_listeners.append(listen)
        self.td = threading.Thread(target=self.daemon.run, daemon=True)
        self.tf = threading.Thread(target=self.fleet.run, daemon=True)

    def fly(self, timeout: float = 30.0) -> None:
        self.td.start()
        self.tf.start()
        try:
            self.tf.join(timeout)
            self.td.join(5.0)
            assert not self.tf.is_alive() and not self.td.is_alive()
        finally:
            self.fleet.stop()
            self.daemon.stop()
            self.tf.join(5)
            self.td.join(5)
            self.fleet.close()


def test_loss_drops_the_fraction_each_way_and_the_daemon_keeps_flying(full: Mission) -> None:
    f = Flight(
        full,
        60.0,
        {"speedup": 30.0, "loss": 0.2, "seed": 3, "lockstep": True},
        {"scan_timeout_s": 0.15, "resend_s": 0.1},
    )
    f.fly()
    c = f.fleet.counters
    tx = c["lost_tx"] / (c["lost_tx"] + f.fleet.link_counters()["tx_frames"])
    rx = c["lost_rx"] / f.fleet.link_counters()["rx_frames"]
    assert 0.15 < tx < 0.25, tx
    assert 0.12 < rx < 0.28, rx
    log = f.daemon.log
    assert len(log) >= 19  # 21 steps flown; at most a couple lost to whole-scan loss
    active = np.asarray(log.rows["active"])
    # with 20% loss each way a UAV can miss the telemetry a step needs now and then: over the
    # last 5 steps every UAV is flown in at least 4 and every step flies at least 3 of the 4
    assert (active[-5:].sum(axis=0) >= 4).all() and (active[-5:].sum(axis=1) >= 3).all(), active
    rej = {k: n for k, n in f.daemon.rejections().items() if n}
    # loss is not a rejection, except that a vehicle whose first HEARTBEAT was lost is heard as
    # `undiscovered` until its next one (1 s of its frames, about 20, each of 4 vehicles)
    und = rej.pop("undiscovered", 0)
    assert not rej and und <= 4 * 25, (rej, und)


def test_failed_vehicle_is_lost_coverage_degrades_and_it_rejoins(full: Mission) -> None:
    f = Flight(
        full,
        150.0,
        {"speedup": 20.0, "failures": (Failure(1, 30.0, 90.0),), "gcs_timeout_s": 1.5},
        {"lost_after_s": 0.3, "scan_timeout_s": 0.2},
    )
    f.fly()
    d = f.daemon
    t = np.asarray(d.log.rows["time_s"])
    active = np.asarray(d.log.rows["active"])
    assign = np.asarray(d.log.rows["assignment"])
    silent = (t > 33.0) & (t < 89.5)  # mission time is the mapped fleet clock: within ms of sim
    assert (~active[silent, 1]).all()
    assert (assign[silent, 1] == -1).all()
    # three UAVs for N*K = 4 slots: target1 (first in mission order) gets K = 2 followers and
    # the one left over joins the nearest covered target, target1 again; target2 is uncovered
    assert (assign[silent][:, [0, 2, 3]] == 0).all()
    back = t > 96.0
    assert active[back, 1].all() and (assign[back, 1] >= 0).all()
    assert d.events["lost"] == 1 and d.events["rejoined"] == 1, (dict(d.events), t[-5:])
    h_silent = [h for ts, h in f.health if 36.0 <= ts <= 87.0]
    assert h_silent and all(h["degraded"] for h in h_silent)
    assert all(h["uncovered_targets"] == ["target2"] for h in h_silent)
    assert not f.health[-1][1]["degraded"] and f.health[-1][1]["uncovered_targets"] == []
    # the silent vehicle heard nothing: its GCS failsafe made it loiter, and it resumed
    v2 = f.fleet.vehicles[1]
    assert v2.failsafe_events == 1 and not v2.failsafe
    assert f.fleet.counters["silent_tx"] > 0 and f.fleet.counters["silent_rx"] > 0


def test_fleet_loiters_while_the_gcs_is_silent_and_resumes(full: Mission) -> None:
    """End to end: the daemon stops polling (a frozen GCS) for longer than the failsafe time."""
    link = gcs_link()
    port = udp_port(link)
    gcs_m = load_mission(MISSION, include_truth=False)
    daemon = Daemon(gcs_m, DaemonConfig(mavlink_url="udpin", heartbeat_s=0.2), link)
    fleet = EmulatedFleet(
        full,
        FleetConfig(
            gcs_url=f"udpout:127.0.0.1:{port}", speedup=10.0, duration_s=150.0, gcs_timeout_s=0.8
        ),
    )
    paused = threading.Event()
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            if paused.is_set():
                time.sleep(0.01)
                continue
            daemon.poll_once(0.01)

    td = threading.Thread(target=loop, daemon=True)
    tf = threading.Thread(target=fleet.run, daemon=True)
    td.start()
    tf.start()
    k = fleet.world.kinematics
    try:
        deadline = time.monotonic() + 10
        while len(daemon.log) < 5 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(daemon.log) >= 5 and not k.loitering.any()
        paused.set()  # the GCS goes silent
        wait_for(
            lambda: all(v.failsafe for v in fleet.vehicles) and k.loitering.all(),
            10.0,
            "every vehicle in GCS failsafe, loitering",
        )
        n_paused = len(daemon.log)
        paused.clear()  # and comes back
        deadline = time.monotonic() + 5

        def resumed() -> bool:
            # the backlog's setpoints end the loiter before the next GCS heartbeat clears the
            # failsafe flag, so wait for both (bounded)
            return (
                not k.loitering.any()
                and not any(v.failsafe for v in fleet.vehicles)
                and len(daemon.log) >= n_paused + 3
            )

        while not resumed() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not any(v.failsafe for v in fleet.vehicles)
        assert not k.loitering.any()
        assert all(v.failsafe_events == 1 for v in fleet.vehicles)
    finally:
        fleet.stop()
        stop.set()
        tf.join(5)
        td.join(5)
        fleet.close()
        daemon.link.close()
