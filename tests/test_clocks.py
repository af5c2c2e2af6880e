"""Each vehicle's own clock: offsets hours apart, drift, latency, reboots, forged future times.

The daemon is driven by hand (no sockets used) with a fake ground clock ``g``; every vehicle
stamps its frames in its own boot clock ``tau_i = off_i + t (1 + drift_i)``, and answers the
daemon's TIMESYNC requests with that clock after a (jittered) link latency.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import frame_from, heartbeat

from gcs.daemon.clock import FleetClock
from gcs.daemon.runner import Daemon, DaemonConfig, enu_z_to_relative_alt
from gcs.daemon.vehicles import VehicleRegistry
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame
from gcs.link import encode_bearing_scan, open_link
from gcs.link.codec import encode_enu_state
from gcs.mission import Mission
from gcs.mission_file import load_mission

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


def parsed(msg: Any, sysid: int, compid: int) -> Any:
    return frame_from(msg, sysid, compid)


class Fleet:
    """A daemon and hand-fed vehicles with their own clocks on a fake ground clock."""

    def __init__(
        self,
        mission: Mission,
        offsets_s: list[float],
        drift_ppm: list[float] | None = None,
        latency_s: tuple[float, float] = (0.0, 0.0),
        timesync: bool = True,
        seed: int = 0,
        duration_s: float | None = None,
    ) -> None:
        self.mission = mission
        link = open_link("udpin:127.0.0.1:0", 255, 190)
        cfg = DaemonConfig(mavlink_url="udpin", scan_timeout_s=0.5, duration_s=duration_s)
        self.daemon = Daemon(mission, cfg, link)
        self.frame = LocalFrame(mission.origin)
        self.off = list(offsets_s)
        self.drift = [0.0] * len(offsets_s) if drift_ppm is None else list(drift_ppm)
        self.lat = latency_s
        self.timesync = timesync
        self.rng = np.random.default_rng(seed)
        self.t = 0.0  # true time (= ground clock g here: the vehicles run at real time)
        self.g0 = time.perf_counter()  # the daemon reads perf_counter for 'online' too
        self.seq = 0
        self.sent_requests: list[int] = []
        orig_send = link.send

        def send(msg: Any) -> bool:
            if msg.get_type() == "TIMESYNC" and int(msg.tc1) == 0:
                self.sent_requests.append(int(msg.ts1))
            return orig_send(msg)

        link.send = send  # type: ignore[method-assign]

    def tau(self, i: int, t: float | None = None) -> float:
        t = self.t if t is None else t
        return self.off[i] + t * (1.0 + self.drift[i] * 1e-6)

    @property
    def g(self) -> float:
        return self.g0 + self.t

    def latency(self) -> float:
        lo, hi = self.lat
        return float(self.rng.uniform(lo, hi)) if hi > 0 else 0.0

    def feed(self, msg: Any, sysid: int, compid: int = 1, g: float | None = None) -> str | None:
        return self.daemon.dispatch(parsed(msg, sysid, compid), self.g if g is None else g)

    def position(self, i: int) -> Any:
        u = self.mission.uavs[i]
        return np.asarray(u.position_m, float) + [30.0 * self.t, 0.0, 0.0]

    def telemetry(self, i: int) -> str | None:
        sysid = int(self.mission.uavs[i].sysid)
        self.feed(heartbeat(), sysid)
        m = encode_enu_state(self.frame, int(round(self.tau(i) * 1e3)), self.position(i), 0.0, 30.0)
        return self.feed(m, sysid, g=self.g + self.latency())

    def answer_timesync(self) -> None:
        if not self.timesync:
            return
        for ts1 in self.sent_requests:
            for i, u in enumerate(self.mission.uavs):
                up, down = self.latency(), self.latency()
                t_reply = ts1 * 1e-9 - self.g0 + up
                tc1 = int(round(self.tau(i, t_reply) * 1e9))
                g_recv = ts1 * 1e-9 + up + down
                self.feed(mav.MAVLink_timesync_message(tc1, ts1), int(u.sysid), g=g_recv)
        self.sent_requests.clear()

    def scan(self, i: int, g: float | None = None) -> list[str | None]:
        sysid = int(self.mission.uavs[i].sysid)
        out = []
        for m in encode_bearing_scan(
            mav, int(round(self.tau(i) * 1e6)), self.seq, [0.3 + i], [-0.05], [0.02], [0.02]
        ):
            out.append(self.feed(m, sysid, 191, g=self.g + self.latency() if g is None else g))
        return out

    def run(self, seconds: float, scans: bool = True, skip: set[int] | None = None) -> None:
        """Advance true time in 0.25 s slices: telemetry every slice, scans every dt."""
        dt = self.mission.params.dt_s
        end = self.t + seconds
        while self.t < end - 1e-9:
            for i in range(len(self.off)):
                self.telemetry(i)
            self.daemon.advance(self.g)
            self.answer_timesync()
            k = self.t / dt
            if scans and abs(k - round(k)) < 1e-9:
                for i in range(len(self.off)):
                    if skip is None or i not in skip:
                        self.scan(i)
                self.seq += 1
            self.daemon.advance(self.g + 0.01)
            self.t = round(self.t + 0.25, 6)
            self.daemon.advance(self.g)


def test_single_vehicle_far_future_is_refused(mission: Mission) -> None:
    """One vehicle: one forged position 1e5 s ahead used to be taken (no other vehicle to
    compare with) and froze every later report as stale; now it is refused as future."""
    reg = VehicleRegistry(mission)
    fr = LocalFrame(mission.origin)
    p = np.asarray(mission.uavs[0].position_m)
    reg.handle(parsed(heartbeat(), 1, 1), 0.0)
    for k in range(8):
        m = encode_enu_state(fr, 100_000 + 250 * k, p, 0.0, 30.0)
        assert reg.handle(parsed(m, 1, 1), 0.25 * k) is None
    forged = encode_enu_state(fr, 100_000 + int(1e8), p, 0.0, 30.0)
    reg.handle(parsed(forged, 1, 1), 2.0)
    assert reg.rejected["future"] == 1
    m = encode_enu_state(fr, 100_000 + 250 * 8, p, 0.0, 30.0)
    reg.last_rejected = None
    assert reg.handle(parsed(m, 1, 1), 2.0) is None and reg.last_rejected is None
    assert reg.by_sysid[1].samples[-1].time_s == pytest.approx(102.0)


def test_forged_future_positions_and_empty_scans_do_not_move_the_step_clock(
    mission: Mission,
) -> None:
    """80 forged positions each 50 s ahead of the last, plus empty scans far ahead, used to move
    the step clock past the mission; now all are refused and the fleet steps on."""
    f = Fleet(mission, [0.0, 5.0, 3600.0, 7200.0])
    f.run(12.0)
    d = f.daemon
    steps = len(d.log)
    assert steps >= 3
    for k in range(80):  # from each vehicle in turn, each 50 s ahead of the last
        i = k % 4
        t_ms = int((f.tau(i) + 50.0 * (k + 1)) * 1e3)
        f.feed(encode_enu_state(f.frame, t_ms, f.position(i), 0.0, 30.0), i + 1)
    for k in range(3):
        t_us = int((f.tau(k) + 4000 + k) * 1e6)
        for m in encode_bearing_scan(mav, t_us, 900 + k, [], [], [], []):
            assert f.feed(m, k + 1, 191) == "future"
    assert d.registry.rejected["future"] >= 80
    f.run(12.0)
    assert len(d.log) >= steps + 3
    assert d.log.rows["time_s"][-1] < 30.0
    assert all(d.log.rows["complete"][-3:])


@pytest.mark.parametrize(
    ("offsets", "drift", "latency", "timesync"),
    [
        ([0.0, 5.0, 3600.0, 7200.0], None, (0.0, 0.0), True),
        ([0.0, 5.0, 3600.0, 7200.0], [50.0, -50.0, 20.0, -20.0], (0.0, 0.2), True),
        ([0.0, 0.3, 3600.7, 12.1], [50.0, -50.0, 20.0, -20.0], (0.0, 0.2), False),
    ],
)
def test_clocks_hours_apart_with_drift_and_latency_step_complete(
    mission: Mission,
    offsets: list[float],
    drift: list[float] | None,
    latency: tuple[float, float],
    timesync: bool,
) -> None:
    """Boot clocks hours apart (main grouped scans by exact time_usec: every step held one
    scan), drifting, behind a jittered link: every step after the first has all four scans, the
    steps are dt apart on the mission clock (t = 0 at the first step), and each vehicle's state
    is its own telemetry at the step."""
    f = Fleet(mission, offsets, drift, latency, timesync)
    f.run(120.0)
    d = f.daemon
    t = np.asarray(d.log.rows["time_s"])
    n = np.asarray(d.log.rows["n_scans"])
    assert t[0] == 0.0 and len(t) >= 35
    assert (n[2:] == 4).all(), n
    np.testing.assert_allclose(np.diff(t[2:]), mission.params.dt_s, atol=0.05)
    # the fleet state at a step is each vehicle at the same true instant (x = 30 t)
    pos = np.asarray(d.log.rows["fleet_position_m"][-1])
    x0 = np.array([u.position_m[0] for u in mission.uavs])
    dx = pos[:, 0] - x0
    assert np.ptp(dx) < 30.0 * 0.05  # within 50 ms of one another
    st = d.clock_status(f.g)
    assert set(st) == {u.name for u in mission.uavs}
    assert all(s["sync"] in ("good", "arrival") for s in st.values())
    assert all(s["source"] == ("timesync" if timesync else "arrival") for s in st.values())


def test_late_scan_joins_its_step_while_it_is_open(mission: Mission) -> None:
    f = Fleet(mission, [0.0, 5.0, 3600.0, 7200.0])
    f.run(9.0)
    d = f.daemon
    steps = len(d.log)
    # step at a new dt: three vehicles report now, the fourth 0.3 s later (still open)
    f.t = round(f.t / mission.params.dt_s) * mission.params.dt_s
    for i in range(4):
        f.telemetry(i)
    for i in range(3):
        f.scan(i)
    d.advance(f.g + 0.1)
    assert len(d.log) == steps  # waits for the fourth
    f.scan(3, g=f.g + 0.3)
    d.advance(f.g + 0.3)
    assert len(d.log) == steps + 1 and d.log.rows["n_scans"][-1] == 4
    assert bool(d.log.rows["complete"][-1])
    # once the step ran, the same scan again is late
    assert f.scan(3, g=f.g + 0.4) == ["stale"]


def test_emulator_restart_is_followed(mission: Mission) -> None:
    """Every vehicle's clock goes back (the emulator restarted): main kept the last step's time
    and refused every report as stale until the new clocks caught up; now the fleet clock is
    carried on and the steps go on at once."""
    f = Fleet(mission, [600.0, 605.0, 610.0, 615.0])
    f.run(30.0)
    d = f.daemon
    steps = len(d.log)
    t_last = d.log.rows["time_s"][-1]
    f.off = [-f.t + x for x in (1.0, 2.0, 3.0, 4.0)]  # restart: the clocks read ~0 again
    f.run(15.0)
    assert d.registry.events["clock_reset"] == 4
    assert len(d.log) >= steps + 3
    t = np.asarray(d.log.rows["time_s"])
    assert (np.diff(t) > 0).all() and t[-1] > t_last
    assert all(d.log.rows["complete"][-2:])


def test_fleet_clock_unit_offsets_and_reset() -> None:
    c = FleetClock(dt_s=1.0)
    # two vehicles 7200 s apart, heard at 4 Hz at real time
    for k in range(40):
        g = 10.0 + 0.25 * k
        assert c.observe(1, 100.0 + 0.25 * k, g + 0.01) is None
        assert c.observe(2, 7300.0 + 0.25 * k, g + 0.02) is None
    assert c.to_fleet(2, 7310.0) == pytest.approx(c.to_fleet(1, 110.0), abs=0.02)
    f_before = c.now(20.0)
    assert f_before is not None
    # a single forged old stamp is stale, not a reboot
    assert c.observe(1, 5.0, 20.0) == "stale"
    assert c.events.get("clock_reset", 0) == 0
    # both reboot: after RESET_CONFIRM stamps each the fleet clock goes on from where it was
    for k in range(3):
        c.observe(1, 1.0 + 0.25 * k, 21.0 + 0.25 * k)
    for k in range(3):
        c.observe(2, 2.0 + 0.25 * k, 21.0 + 0.25 * k)
    assert c.events["clock_reset"] == 2
    f_after = c.now(21.5)
    assert f_after is not None and f_after >= f_before
    assert math.isfinite(f_after)


def test_guided_altitude_is_relative_to_each_vehicles_own_home(mission: Mission) -> None:
    """HOME_POSITION is read per vehicle: a vehicle whose home is 40 m above the mission origin
    is commanded 40 m less above home than one whose home is the origin (main: the origin for
    every vehicle)."""
    f = Fleet(mission, [0.0, 5.0, 3600.0, 7200.0])
    o = mission.origin
    home = mav.MAVLink_home_position_message(
        int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)),
        int(round((o.alt_m + 40.0) * 1e3)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0,
    )  # fmt: skip
    f.run(1.0)
    assert f.feed(home, 2) is None
    v2 = f.daemon.registry.by_sysid[2]
    assert v2.home_amsl_m == pytest.approx(o.alt_m + 40.0, abs=1e-3)
    sent: list[Any] = []
    orig = f.daemon.setpoints.send

    def spy(sysid: int, sp: Any, now: float) -> Any:
        sent.append((sysid, sp))
        return orig(sysid, sp, now)

    f.daemon.setpoints.send = spy  # type: ignore[method-assign]
    f.run(6.0)
    alt = {s: sp.altitude_rel_m for s, sp in sent}  # the last step's, per system
    rows = f.daemon.log.rows
    want = {}
    for i in (0, 1):
        pos, z = rows["fleet_position_m"][-1][i], rows["cmd_altitude_m"][-1][i]
        want[i + 1] = enu_z_to_relative_alt(f.frame, pos, z)  # above the origin
    assert alt[1] == pytest.approx(want[1], abs=0.01)
    assert alt[2] == pytest.approx(want[2] - 40.0, abs=0.01)  # above its own home


def test_restarted_emulator_is_flown_again_at_once(mission: Mission) -> None:
    """A real emulator restarted against a running daemon (main: no step until the new fleet's
    clock passed the old one's, and the assembler then refused the restarted scan_seq): the
    daemon follows the fleet clock reset and steps again within a few seconds."""
    import threading

    from gcs.link import bound_address
    from sim_vehicles.fleet import EmulatedFleet, FleetConfig

    m = load_mission(MISSION, include_truth=True)
    d = Daemon(m, DaemonConfig(mavlink_url="udpin:127.0.0.1:0"))
    port = bound_address(d.link)[1]
    th = threading.Thread(target=d.run, daemon=True)
    th.start()

    def fly(duration_s: float) -> None:
        cfg = FleetConfig(gcs_url=f"udpout:127.0.0.1:{port}", speedup=10.0, duration_s=duration_s)
        fleet = EmulatedFleet(m, cfg)
        try:
            fleet.run()
        finally:
            fleet.close()

    try:
        fly(45.0)
        steps = len(d.log)
        assert steps >= 10
        again = threading.Thread(target=fly, args=(30.0,), daemon=True)
        t0 = time.monotonic()
        again.start()
        while len(d.log) < steps + 3 and time.monotonic() - t0 < 10.0:
            time.sleep(0.05)
        assert len(d.log) >= steps + 3, (len(d.log), steps, dict(d.registry.rejected))
        assert d.registry.events["clock_reset"] == 4
        t = np.asarray(d.log.rows["time_s"])
        assert (np.diff(t) > 0).all()
        again.join(10.0)
    finally:
        d.stop()
        th.join(5.0)


def test_a_vehicle_that_cannot_be_synchronised_is_named_at_once(
    mission: Mission, caplog: pytest.LogCaptureFixture
) -> None:
    """uav3 answers TIMESYNC with readings seconds apart (a broken clock): its sync is poor and
    a warning names it within a few seconds; the others stay good."""
    f = Fleet(mission, [0.0, 5.0, 3600.0, 7200.0])
    orig = f.tau

    def tau(i: int, t: float | None = None) -> float:
        jitter = float(f.rng.uniform(-2.0, 2.0)) if i == 2 and t is not None else 0.0
        return orig(i, t) + jitter  # t given: a TIMESYNC answer

    f.tau = tau  # type: ignore[method-assign]
    with caplog.at_level("WARNING", logger="gcs.daemon.runner"):
        f.run(10.0)
    named = [r.getMessage() for r in caplog.records if "cannot be synchronised" in r.getMessage()]
    assert len(named) == 1 and "uav3 (system 3)" in named[0], named
    st = f.daemon.clock_status(f.g)
    assert st["uav3"]["sync"] == "poor"
    assert {st[u]["sync"] for u in ("uav1", "uav2", "uav4")} == {"good"}


def test_duration_counts_mission_time_not_the_autopilots_uptime(mission: Mission) -> None:
    """Autopilots up for an hour: ``duration_s`` 30 ends after the step at mission time 30 (main
    compared it with the autopilots' boot clock and stopped at the first step)."""
    f = Fleet(mission, [3600.0, 3605.0, 7200.0, 3700.0], duration_s=30.0)
    f.run(45.0)
    d = f.daemon
    assert d.finished
    t = np.asarray(d.log.rows["time_s"])
    assert t[0] == 0.0 and t[-1] == pytest.approx(30.0, abs=0.05) and len(t) == 11


def test_clock_unsynced_problem_ends_when_the_clock_syncs_again(
    mission: Mission, caplog: pytest.LogCaptureFixture
) -> None:
    """uav3's TIMESYNC answers are seconds apart for 10 s, then good again: clock_unsynced opens
    once (warning) and, once the good readings are the most of the window, closes once (info);
    it used to stay open for ever."""
    import logging

    f = Fleet(mission, [0.0, 5.0, 3600.0, 7200.0])
    orig = f.tau
    broken = {"on": True}

    def tau(i: int, t: float | None = None) -> float:
        bad = broken["on"] and i == 2 and t is not None
        return orig(i, t) + (float(f.rng.uniform(-2.0, 2.0)) if bad else 0.0)

    f.tau = tau  # type: ignore[method-assign]
    with caplog.at_level(logging.INFO, logger="gcs.daemon.runner"):
        f.run(10.0)
        assert f.daemon.problems.subjects("clock_unsynced") == ["uav3"]
        broken["on"] = False
        f.run(30.0)
    assert f.daemon.problems.subjects("clock_unsynced") == []
    said = [
        (r.levelname, r.getMessage())
        for r in caplog.records
        if getattr(r, "code", None) == "clock_unsynced"
    ]
    assert [lv for lv, _ in said] == ["WARNING", "INFO"], said
    assert "synchronised" in said[1][1] and "uav3" in said[1][1]
    assert f.daemon.clock_status(f.g)["uav3"]["sync"] == "good"


def test_a_vehicles_own_timesync_request_is_answered(mission: Mission) -> None:
    """A vehicle asking for the ground station's time (TIMESYNC tc1 = 0, ts1 = its clock) gets
    the MAVLink answer: tc1 = the ground time in ns, ts1 echoed, to that vehicle only; a burst
    is answered at most every 50 ms, and a system the mission does not know gets nothing."""
    from gcs.daemon.runner import TIME_ANSWER_MIN_S
    from gcs.link.ground_clock import ReplayClock
    from gcs.tools.replay import RecordingLink

    clock = ReplayClock(unix_offset_us=0)
    link = RecordingLink()
    targets: list[int | None] = []
    orig = link.send_to

    def send_to(msg: Any, target_system: int) -> bool:
        targets.append(target_system)
        return orig(msg, target_system)

    link.send_to = send_to  # type: ignore[method-assign]
    d = Daemon(mission, DaemonConfig(mavlink_url="test"), link, clock=clock)  # type: ignore[arg-type]
    now = clock.set_stamp(123_456_000)
    d.dispatch(parsed(heartbeat(), 2, 1), now)

    def answers() -> list[Any]:
        return [m for m in link.sent if m.get_type() == "TIMESYNC" and int(m.tc1) != 0]

    ts1 = 987_654_321_000
    assert d.dispatch(parsed(mav.MAVLink_timesync_message(0, ts1), 2, 1), now) is None
    (a,) = answers()
    assert int(a.ts1) == ts1 and int(a.tc1) == 123_456_000_000 and targets == [2]
    # a burst: the next request 10 ms later is not answered, one 50 ms later is
    now2 = clock.set_stamp(123_466_000)
    d.dispatch(parsed(mav.MAVLink_timesync_message(0, ts1 + 1), 2, 1), now2)
    assert len(answers()) == 1 and d.events["timesync_requests_unanswered"] == 1
    now3 = clock.set_stamp(123_456_000 + int(TIME_ANSWER_MIN_S * 1e6))
    d.dispatch(parsed(mav.MAVLink_timesync_message(0, ts1 + 2), 2, 1), now3)
    assert [int(m.ts1) for m in answers()] == [ts1, ts1 + 2]
    # a stranger asking is refused, not answered; the request is no clock reading of ours
    assert d.dispatch(parsed(mav.MAVLink_timesync_message(0, ts1), 77, 1), now3) == (
        "unknown_system"
    )
    assert len(answers()) == 2 and d.registry.rejected.get("stale", 0) == 0
