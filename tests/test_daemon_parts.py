"""The daemon's parts on their own: the engage state machine, the assembler's and registry's
refusals returned as values, a ready bucket saying whether it was complete."""

from __future__ import annotations

from pathlib import Path

import pytest
from support import frame_from, heartbeat

from gcs.daemon.engage import MAX_TRIES, RETRY_S, Engager, EngageState
from gcs.daemon.scans import ScanGatherer
from gcs.daemon.vehicles import VehicleRegistry, VehicleState
from gcs.dialect import mavlink as mav
from gcs.link.codec import ScanAssembler
from gcs.mission import Mission
from gcs.mission_file import load_mission

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper-4uav.yaml"
GUIDED, LOITER = 15, 12


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


def _vehicle(sysid: int, mode: int) -> VehicleState:
    return VehicleState(sysid, sysid - 1, f"uav{sysid}", custom_mode=mode, autopilot="ardupilot")


def test_engage_state_machine() -> None:
    e = Engager()
    found = _vehicle(1, GUIDED)
    out = _vehicle(2, LOITER)
    orders = e.orders([found, out], 0.0)
    assert [(o.sysid, o.attempt, o.mode) for o in orders] == [(2, 1, "GUIDED")]
    assert e.state(1) is EngageState.ENGAGED and e.state(2) is EngageState.TRYING
    assert e.orders([found, out], RETRY_S * 0.5) == []  # not before the retry period
    t = RETRY_S
    for k in range(2, MAX_TRIES + 1):
        (o,) = e.orders([out], t)
        assert o.attempt == k
        t += RETRY_S
    assert e.state(2) is EngageState.GAVE_UP and e.orders([out], t + 100.0) == []
    # reported guided at last: engaged; the operator taking it out later is left alone
    out.custom_mode = GUIDED
    assert e.orders([out], t) == [] and e.state(2) is EngageState.ENGAGED
    out.custom_mode = LOITER
    found.custom_mode = LOITER
    assert e.orders([found, out], t + 10.0) == []
    # PX4 gets its Guided Course
    px4 = VehicleState(3, 2, "uav3", custom_mode=0, autopilot="px4")
    (o,) = e.orders([px4], 0.0)
    assert o.mode == "GUIDED_COURSE" and o.autopilot == "px4"


def test_assembler_says_why_it_refuses() -> None:
    asm = ScanAssembler(timeout_s=5.0, max_open=2)
    row = (1.0, -0.1, 0.02, 0.02)
    assert asm.offer_detection((1, 191), 7, 1000, 0, 2, row, 0.0).refused is None
    assert asm.offer_detection((1, 191), 7, 1000, 0, 2, row, 0.0).refused == "duplicate"
    assert asm.offer_detection((1, 191), 7, 2000, 1, 2, row, 0.0).refused == "inconsistent"
    done = asm.offer_detection((1, 191), 7, 1000, 1, 2, row, 0.0)
    assert done.refused is None and len(done.scans) == 1 and done.scans[0].complete
    assert asm.offer_detection((1, 191), 7, 1000, 1, 2, row, 0.0).refused == "duplicate"
    assert asm.offer_detection((1, 191), 8, 1000, 3, 2, row, 0.0).refused == "bad_index"
    assert asm.counters["duplicate"] == 2 and asm.counters["inconsistent"] == 1


def test_registry_returns_its_verdict(mission: Mission) -> None:
    reg = VehicleRegistry(mission)
    assert reg.handle(frame_from(heartbeat(), 77, 1), 0.0, True).refused == "unknown_system"
    gpi_early = frame_from(mav.MAVLink_vfr_hud_message(30.0, 25.0, 90, 50, 600.0, 0.0), 2, 1)
    assert reg.handle(gpi_early, 0.0, True).refused == "undiscovered"
    t = reg.handle(frame_from(heartbeat(), 2, 1), 0.0, True)
    assert t.refused is None and t.event is not None and t.event.kind == "discovered"
    ask = reg.handle(frame_from(mav.MAVLink_timesync_message(0, 42), 2, 1), 0.1, True)
    assert ask.refused is None and ask.time_request == 42
    bad = mav.MAVLink_vfr_hud_message(-1.0, 25.0, 90, 50, 600.0, 0.0)
    assert reg.handle(frame_from(bad, 2, 1), 0.2, True).refused == "invalid_value"
    assert reg.rejected == {"unknown_system": 1, "invalid_value": 1}
    assert reg.ignored == {"undiscovered": 1}


def test_ready_bucket_says_whether_it_was_complete(mission: Mission) -> None:
    from gcs.daemon.scans import Bucket

    reg = VehicleRegistry(mission)
    reg.handle(frame_from(heartbeat(), 1, 1), 0.0)  # uav1 online; at start-up all 4 awaited
    g = ScanGatherer(reg, timeout_s=0.5)
    row = (1.0, -0.1, 0.02, 0.02)
    (scan,) = ScanAssembler().offer_detection((1, 191), 0, 1000, 0, 1, row, 0.0).scans
    b = Bucket(10.0, 0.0, 0.0, scans={0: scan})
    g.buckets[0] = b
    assert g.ready(0.1) is None  # uav2..4 still awaited (start-up), not timed out
    got = g.ready(0.6)  # past start-up: only uav1 is online and its scan is there
    assert got is b and got.covered and got.complete
    b2 = Bucket(13.0, 0.7, 0.7)
    g.buckets[1] = b2
    assert g.ready(0.8) is None
    got2 = g.ready(1.3)  # timed out without uav1's scan
    assert got2 is b2 and not got2.covered and not got2.complete
    assert g.counters["incomplete_step"] == 1


def test_position_sample_agrees_with_decode_global_position_int(mission: Mission) -> None:
    """The registry reads GLOBAL_POSITION_INT's fields straight off the message: the sample it
    keeps is the one decode_global_position_int's values give, heading known or not (65535)."""
    import math

    import numpy as np

    from gcs.frames import LocalFrame, compass_deg_to_paper
    from gcs.link.codec import decode_global_position_int

    frame = LocalFrame(mission.origin)
    rng = np.random.default_rng(7)
    lat0, lon0 = int(mission.origin.lat_deg * 1e7), int(mission.origin.lon_deg * 1e7)
    for k in range(40):
        reg = VehicleRegistry(mission)
        reg.handle(frame_from(heartbeat(), 1, 1), 0.0)
        hdg = 65535 if k % 4 == 0 else int(rng.integers(0, 36000))
        vx, vy, vz = (int(v) for v in rng.integers(-3000, 3000, 3))
        msg = mav.MAVLink_global_position_int_message(
            1000 + k,
            lat0 + int(rng.integers(-50000, 50000)),
            lon0 + int(rng.integers(-50000, 50000)),
            int(rng.integers(0, 900000)),
            int(rng.integers(0, 500000)),
            vx,
            vy,
            vz,
            hdg,
        )
        assert reg.handle(frame_from(msg, 1, 1), 0.1 + k, True).refused is None
        s = reg.by_sysid[1].samples[-1]
        g = decode_global_position_int(msg)
        x, y, z = frame.to_enu(g.lat_deg, g.lon_deg, g.alt_m)
        psi = (
            math.atan2(g.vn_mps, g.ve_mps)
            if math.isnan(g.hdg_deg)
            else float(compass_deg_to_paper(g.hdg_deg))
        )
        assert s.time_s == g.time_boot_ms * 1e-3
        assert s.position_m.tolist() == [x, y, z]
        assert s.heading_rad == psi
        assert s.speed_mps == math.hypot(g.vn_mps, g.ve_mps)
        assert s.ground_velocity_mps == (g.ve_mps, g.vn_mps)
        assert s.climb_rate_mps == -g.vd_mps
    reg = VehicleRegistry(mission)
    reg.handle(frame_from(heartbeat(), 1, 1), 0.0)
    bad = mav.MAVLink_global_position_int_message(5, lat0, lon0, 1000, 0, 0, 0, 0, 36000)
    assert reg.handle(frame_from(bad, 1, 1), 0.1, True).refused == "invalid_value"  # 360 deg


def test_setpoints_match_the_per_uav_formulas(mission: Mission) -> None:
    """InputBuilder.setpoints (Python floats, min/max) gives exactly what the per-UAV numpy
    formulas give: float(a[i]), np.clip on the UAV's speed limits, enu_z_to_relative_alt, the
    planned course when there is one."""
    import numpy as np

    from gcs.daemon.inputs import InputBuilder, StepPlan, enu_z_to_relative_alt
    from gcs.frames import LocalFrame, paper_to_compass_deg
    from gcs.types import FleetState, GuidanceCommands, StepInput, StepOutput

    frame = LocalFrame(mission.origin)
    reg = VehicleRegistry(mission)
    for s in (1, 2, 3, 4):
        reg.handle(frame_from(heartbeat(), s, 1), 0.0)
    reg.by_sysid[2].home_amsl_m = 123.5
    ib = InputBuilder(mission, reg, frame)
    rng = np.random.default_rng(3)
    n = mission.n_uavs
    lo = np.array([u.speed_min_mps for u in mission.uavs])
    hi = np.array([u.speed_max_mps for u in mission.uavs])
    for k in range(30):
        pos = rng.normal(0.0, 3000.0, (n, 3))
        fleet = FleetState(
            0.0, pos, np.zeros(n), np.full(n, 20.0), np.ones(n, bool), None, None, None
        )
        heading = rng.uniform(-np.pi, np.pi, n)
        speed = rng.uniform(lo.min() - 5.0, hi.max() + 5.0, n)  # some clipped, both ways
        alt = rng.uniform(50.0, 900.0, n)
        if k % 5 == 0:
            heading[1] = np.nan  # not commanded
        course = None if k % 2 else np.where(rng.random(n) < 0.5, np.nan, heading + 0.1)
        case = np.ones(n, int)
        cmd = GuidanceCommands(heading, speed, alt, case, course)
        plan = StepPlan(StepInput(time_s=0.0, fleet=fleet, scans=()), [0, 1, 2, 3])
        out = StepOutput.__new__(StepOutput)
        object.__setattr__(out, "commands", cmd)
        got = ib.setpoints(plan, out)
        want = []
        for i in plan.commanded:
            h, v, z = float(heading[i]), float(speed[i]), float(alt[i])
            if not (np.isfinite(h) and np.isfinite(v) and np.isfinite(z)):
                continue
            home = reg.by_sysid[i + 1].home_amsl_m
            rel = enu_z_to_relative_alt(frame, pos[i], z, home)
            c = None if course is None else float(course[i])
            steer = c is not None and np.isfinite(c)
            want.append(
                (
                    i + 1,
                    float(paper_to_compass_deg(c if steer else h)),
                    float(np.clip(v, lo[i], hi[i])),
                    rel,
                    rel + (frame.origin.alt_m if home is None else home),
                    steer,
                )
            )
        assert [
            (s, p.heading_deg, p.airspeed_mps, p.altitude_rel_m, p.altitude_amsl_m, p.course)
            for s, p in got
        ] == want
