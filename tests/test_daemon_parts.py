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
