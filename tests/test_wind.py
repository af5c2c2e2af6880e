"""Wind: the mission's wind section, the emulated air mass, telemetry in wind, the pipeline's
wind estimate and the wind-aware guidance."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from support import frame_from

from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame
from gcs.link import bound_address, open_link
from gcs.link.codec import encode_enu_state
from gcs.mission import GustSpec, Mission, WindSpec, with_wind
from gcs.mission_file import MissionError, load_mission, parse_mission
from gcs.pipeline.case_guidance import CaseGuidance, _crab
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.wind import WindEstimator
from gcs.threats import ThreatMap
from gcs.types import FleetState, GuidanceCommands
from sim_vehicles.fleet import EmulatedFleet, FleetConfig, SlicedWorld
from sim_vehicles.wind import WindField
from sim_vehicles.world import World

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def doc() -> dict[str, Any]:
    data = yaml.safe_load(MISSION.read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=True)


def _with(doc: dict[str, Any], wind: Any) -> dict[str, Any]:
    d = copy.deepcopy(doc)
    d["wind"] = wind
    return d


# ---- the mission file ----------------------------------------------------------------------------
def test_wind_section_speed_direction_and_gusts(doc: dict[str, Any]) -> None:
    m = parse_mission(_with(doc, {"speed_mps": 10, "from_deg": 0}))
    # from the north: the air moves south
    np.testing.assert_allclose(m.wind.velocity_mps, (0.0, -10.0), atol=1e-12)
    m = parse_mission(_with(doc, {"speed_kmh": 36, "from_deg": 90}))
    np.testing.assert_allclose(m.wind.velocity_mps, (-10.0, 0.0), atol=1e-12)
    assert m.wind.from_deg == pytest.approx(90.0) and m.wind.speed_mps == pytest.approx(10.0)
    assert m.wind.gusts is None
    m = parse_mission(_with(doc, {"speed_mps": 5, "gusts": {"intensity_mps": 2}}))
    assert m.wind.gusts == GustSpec(2.0, 10.0)
    assert parse_mission(doc).wind == WindSpec()  # still air by default


@pytest.mark.parametrize(
    ("wind", "key", "text"),
    [
        ({"speed_mps": 5, "speed_kmh": 18}, "wind.speed_mps", "one of the two"),
        ({"speed_mps": -1}, "wind.speed_mps", ">= 0"),
        ({"speed_mps": 61}, "wind.speed_mps", "<= 60"),
        ({"gusts": {"tau_s": 3}}, "wind.gusts.intensity_mps", "missing"),
        ({"gusts": {"intensity_mps": 1, "tau_s": 0}}, "wind.gusts.tau_s", "> 0"),
        ({"speed": 5}, "wind.speed", "unknown key"),
    ],
)
def test_wind_section_errors(doc: dict[str, Any], wind: Any, key: str, text: str) -> None:
    with pytest.raises(MissionError) as err:
        parse_mission(_with(doc, wind), file="m.yaml")
    assert err.value.key == key and text in str(err.value), str(err.value)


def test_command_line_overrides_keep_the_rest(mission: Mission) -> None:
    m = with_wind(mission, 12.0, 270.0)
    np.testing.assert_allclose(m.wind.velocity_mps, (12.0, 0.0), atol=1e-12)
    m2 = with_wind(m, None, 180.0, wind_aware=False)  # direction only: the speed stays
    np.testing.assert_allclose(m2.wind.velocity_mps, (0.0, 12.0), atol=1e-12)
    assert not m2.params.wind_aware and m.params.wind_aware
    with pytest.raises(ValueError, match="--wind-mps"):
        with_wind(mission, -3.0)


# ---- the air mass and the world ------------------------------------------------------------------
def test_gusts_have_their_intensity_and_do_not_depend_on_slicing() -> None:
    spec = WindSpec((3.0, -1.0), GustSpec(2.0, 5.0))
    a, b = WindField(spec, 3, seed=7), WindField(spec, 3, seed=7)
    da = a.drift(0.0, 0.05, 2000)[-1]  # one call of 100 s
    db = np.zeros((3, 2))
    t = 0.0
    for n in (7, 13, 1, 979, 1000):  # the same 100 s in other slices
        db += b.drift(t, 0.05, n)[-1]
        t += n * 0.05
    np.testing.assert_allclose(da, db, atol=1e-9)
    c = WindField(spec, 200, seed=1)
    g = np.array([c.velocity(t) - spec.velocity_mps for t in np.arange(0.0, 200.0, 5.0)])
    assert np.std(g) == pytest.approx(2.0, rel=0.1)  # stationary sigma
    assert not np.allclose(WindField(spec, 3, seed=8).velocity(0.0), b.velocity(100.0))


def test_world_flies_through_the_wind(mission: Mission) -> None:
    wind = WindSpec.from_speed(10.0, 0.0)  # from the north
    still, windy = World(mission, seed=3), World(mission, seed=3, wind=wind)
    cmds = GuidanceCommands(
        heading_rad=np.array([0.0, 1.0, 2.0, -1.0]),
        speed_mps=np.full(4, 30.0),
        altitude_m=np.full(4, 800.0),
        case=np.zeros(4, np.int64),
    )
    for _ in range(5):
        still.observe()
        windy.observe()
        still.advance(cmds)
        windy.advance(cmds)
    # the same flight through the air, carried 15 s x 10 m/s south
    drift = windy.uav_position_m - still.uav_position_m
    np.testing.assert_allclose(drift[:, :2], np.tile([0.0, -150.0], (4, 1)), atol=1e-6)
    np.testing.assert_allclose(windy.uav_heading_rad, still.uav_heading_rad)
    np.testing.assert_allclose(windy.uav_speed_mps, still.uav_speed_mps)
    air = still.kinematics.velocity_mps[:, :2]
    fs = windy.fleet_state()
    assert fs.ground_velocity_mps is not None
    np.testing.assert_allclose(fs.ground_velocity_mps, air + [0.0, -10.0], atol=1e-9)


def test_sliced_world_sees_the_same_gusts(mission: Mission) -> None:
    wind = WindSpec((4.0, 2.0), GustSpec(3.0, 4.0))
    a, b = World(mission, seed=5, wind=wind), SlicedWorld(mission, seed=5, wind=wind)
    cmds = GuidanceCommands(
        heading_rad=np.array([1.0, -2.0, 0.5, 3.0]),
        speed_mps=np.array([45.0, 25.0, 50.0, 30.0]),
        altitude_m=np.array([600.0, 700.0, 1000.0, 1200.0]),
        case=np.zeros(4, np.int64),
    )
    for _ in range(3):
        a.observe()
        b.observe()
        a.advance(cmds)
        b.kinematics.set_commands(cmds.heading_rad, cmds.speed_mps, cmds.altitude_m)
        b.begin_step()
        for _ in range(12):
            b.advance_slice(0.25)
        b.end_step()
    np.testing.assert_allclose(a.uav_position_m, b.uav_position_m, atol=1e-6)
    np.testing.assert_allclose(a.wind_mps, b.wind_mps)


def _parse(msg: Any) -> Any:
    return frame_from(msg, 1, 1)


def test_telemetry_in_wind_is_what_an_autopilot_reports(mission: Mission) -> None:
    m = with_wind(mission, 10.0, 90.0)  # from the east: the air moves west
    gcs = open_link("udpin:127.0.0.1:0", 255, 190)  # a port from the OS
    url = f"udpout:127.0.0.1:{bound_address(gcs)[1]}"
    fleet = EmulatedFleet(m, FleetConfig(gcs_url=url, seed=1))
    try:
        k = fleet.world.kinematics
        v0 = fleet.vehicles[0]
        gpi = _parse(fleet._make(v0, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT))
        psi, va = float(k.heading_rad[0]), float(k.speed_mps[0])
        # vx north, vy east: ground velocity; hdg: the heading
        assert gpi.vx == round(100 * va * math.sin(psi))
        assert gpi.vy == round(100 * (va * math.cos(psi) - 10.0))
        assert gpi.hdg == round(100 * ((90.0 - math.degrees(psi)) % 360.0)) % 36000
        hud = _parse(fleet._make(v0, mav.MAVLINK_MSG_ID_VFR_HUD))
        assert hud.airspeed == pytest.approx(va)
        ground = math.hypot(va * math.sin(psi), va * math.cos(psi) - 10.0)
        assert hud.groundspeed == pytest.approx(ground, abs=1e-4)
        w = _parse(fleet._make(v0, mav.MAVLINK_MSG_ID_WIND))
        assert w.direction == pytest.approx(90.0) and w.speed == pytest.approx(10.0)
    finally:
        fleet.close()
    px4 = EmulatedFleet(m, FleetConfig(gcs_url=url, seed=1, autopilot="px4"))
    try:
        assert px4._make(px4.vehicles[0], mav.MAVLINK_MSG_ID_WIND) is None  # ArduPilot's only
    finally:
        px4.close()
        gcs.close()


def test_daemon_registry_keeps_ground_velocity_and_wind(mission: Mission) -> None:
    from gcs.daemon.vehicles import VehicleRegistry

    reg = VehicleRegistry(mission)
    fr = LocalFrame(mission.origin)
    hb = mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_FIXED_WING,
        mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        15,
        mav.MAV_STATE_ACTIVE,
        3,
    )
    reg.handle(_parse(hb), 0.0)
    reg.handle(_parse(mav.MAVLink_vfr_hud_message(30.0, 25.0, 90, 50, 600.0, 0.0)), 0.0)
    for t, vg in ((10.0, (20.0, -5.0)), (11.0, (22.0, -7.0))):
        enu = (1000.0 + 20 * (t - 10), 6000.0, 500.0)
        reg.handle(_parse(encode_enu_state(fr, int(t * 1e3), enu, 0.0, 30.0, 0.0, vg)), 0.0)
    reg.handle(_parse(mav.MAVLink_wind_message(180.0, 8.0, 0.0)), 0.0)  # from the south
    v = reg.by_sysid[1]
    s = v.state_at(10.5)
    assert s is not None and s.speed_mps == pytest.approx(30.0)
    assert s.ground_velocity_mps is not None
    np.testing.assert_allclose(s.ground_velocity_mps, (21.0, -6.0), atol=0.011)
    assert v.wind_mps is not None
    np.testing.assert_allclose(v.wind_mps, (0.0, 8.0), atol=1e-9)
    bad = mav.MAVLink_wind_message(float("nan"), 8.0, 0.0)
    reg.handle(_parse(bad), 0.0)
    assert reg.rejected["invalid_value"] == 1


def test_daemon_passes_the_climb_rate_to_the_wind_estimate(mission: Mission) -> None:
    # GLOBAL_POSITION_INT vz reaches the pipeline's FleetState, so the wind estimate takes the
    # horizontal airspeed in a climb (VFR_HUD's airspeed is the 3-D one)
    from gcs.daemon.inputs import InputBuilder
    from gcs.daemon.scans import Bucket
    from gcs.daemon.vehicles import VehicleRegistry

    reg = VehicleRegistry(mission)
    fr = LocalFrame(mission.origin)
    hb = mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_FIXED_WING,
        mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        15,
        mav.MAV_STATE_ACTIVE,
        3,
    )
    w = np.array([3.0, -4.0])
    v_true, vz = 40.0, 8.0
    v_h = math.sqrt(v_true**2 - vz**2)
    vg = (v_h + w[0], w[1])  # heading east in the wind
    reg.handle(_parse(hb), 0.0)
    reg.handle(_parse(mav.MAVLink_vfr_hud_message(v_true, 39.0, 90, 50, 600.0, vz)), 0.0)
    for t in (10.0, 11.0):
        enu = (1000.0 + vg[0] * (t - 10), 6000.0 + vg[1] * (t - 10), 500.0 + vz * (t - 10))
        msg = encode_enu_state(fr, int(t * 1e3), enu, 0.0, 40.0, vz, vg)
        reg.handle(_parse(msg), 0.0)
    s = reg.by_sysid[1].state_at(10.5)
    assert s is not None and s.climb_rate_mps == pytest.approx(vz, abs=0.011)
    delta = reg.clock.delta(1)
    assert delta is not None
    plan = InputBuilder(mission, reg, fr).build(Bucket(10.5 - delta, 0.0, 0.0), 0.0, 0.0)
    fleet = plan.input.fleet
    assert fleet.climb_rate_mps is not None
    assert fleet.climb_rate_mps[0] == pytest.approx(vz, abs=0.011)
    assert np.all(np.isnan(fleet.climb_rate_mps[1:]))  # the UAVs not heard
    est = WindEstimator(mission.n_uavs)
    st = est.update(est.start(), fleet, np.isfinite(fleet.speed_mps))
    np.testing.assert_allclose(st.wind_mps[0], w, atol=0.05)  # (cm/s telemetry)


# ---- the estimate --------------------------------------------------------------------------------
def _fleet(t: float, psi: Any, va: Any, vg: Any, reported: Any = None) -> FleetState:
    n = len(psi)
    return FleetState(
        time_s=t,
        position_m=np.zeros((n, 3)),
        heading_rad=np.asarray(psi, float),
        speed_mps=np.asarray(va, float),
        active=np.ones(n, bool),
        ground_velocity_mps=None if vg is None else np.asarray(vg, float),
        reported_wind_mps=None if reported is None else np.asarray(reported, float),
    )


def test_wind_estimate_from_the_wind_triangle_and_the_wind_message() -> None:
    est = WindEstimator(3, tau_s=10.0)
    st = est.start()
    assert np.all(st.estimate() == 0.0)  # nothing heard: still air
    psi, va = [0.0, math.pi / 2, 2.0], [30.0, 40.0, 25.0]
    w = np.array([6.0, -8.0])
    vg = np.stack([np.multiply(va, np.cos(psi)), np.multiply(va, np.sin(psi))], -1) + w
    st = est.update(st, _fleet(0.0, psi, va, vg), np.ones(3, bool))
    np.testing.assert_allclose(st.estimate(), np.tile(w, (3, 1)), atol=1e-12)
    # the autopilot's own report wins where sent; the filter follows it with its time constant
    rep = np.array([[np.nan, np.nan], [0.0, 0.0], [np.nan, np.nan]])
    st = est.update(st, _fleet(10.0, psi, va, vg, rep), np.ones(3, bool))
    e = st.estimate()
    np.testing.assert_allclose(e[[0, 2]], np.tile(w, (2, 1)), atol=1e-12)
    np.testing.assert_allclose(e[1], w * math.exp(-1.0), atol=1e-12)
    # a UAV never heard takes the fleet's mean; an inactive one keeps its estimate
    st2 = est.update(est.start(), _fleet(0.0, psi, va, vg), np.array([True, False, True]))
    np.testing.assert_allclose(st2.estimate()[1], w, atol=1e-12)
    assert np.isnan(st2.wind_mps[1]).all()


# ---- the guidance --------------------------------------------------------------------------------
def test_crab_makes_good_the_course() -> None:
    chi = np.array([0.0, 1.0, -2.5])
    v = np.array([30.0, 25.0, 40.0])
    wind = np.array([[0.0, 10.0], [-7.0, 3.0], [5.0, 5.0]])
    psi = _crab(chi, v, wind)
    ground = np.stack([v * np.cos(psi), v * np.sin(psi)], -1) + wind
    np.testing.assert_allclose(np.arctan2(ground[:, 1], ground[:, 0]), chi, atol=1e-12)


def test_wind_aware_guidance_heads_into_the_crosswind() -> None:
    g = CaseGuidance(dt_s=3.0, alpha=1.0, g_th=1.1, r_th_m=300.0, k_v=0.5, k_r=0.05)
    from gcs.pipeline.case_guidance import UavLimits

    lim = UavLimits(
        np.array([20.0]),
        np.array([50.0]),
        np.array([-3.0]),
        np.array([3.0]),
        np.radians([-20.0]),
        np.radians([20.0]),
    )
    empty = ThreatMap.from_mission(_no_threats())
    args = (
        np.array([[0.0, 0.0, 800.0]]),
        np.array([0.0]),
        np.array([30.0]),
        lim,
        np.array([[5000.0, 0.0]]),  # a dummy far east: Case 3, course east
        np.array([[0.0, 0.0]]),
        empty,
    )
    still = g(*args)
    assert still.heading_rad[0] == pytest.approx(0.0, abs=1e-9)
    windy = g(*args, wind_mps=np.array([[0.0, 10.0]]))  # the air moves north
    assert windy.heading_rad[0] == pytest.approx(-math.asin(10.0 / 30.0), abs=0.02)
    none = g(*args, wind_mps=np.zeros((1, 2)))
    assert none.heading_rad[0] == still.heading_rad[0]


def _no_threats() -> Mission:
    m = load_mission(MISSION, include_truth=True)
    from dataclasses import replace

    return replace(m, hard_threats=(), soft_threats=())


def test_pipeline_estimates_the_wind_and_can_ignore_it(mission: Mission) -> None:
    m = with_wind(mission, 12.0, 45.0)
    for aware in (True, False):
        mm = with_wind(m, wind_aware=aware)
        world, pipe = World(mm, seed=2), Pipeline(mm)
        out = None
        for _ in range(3):
            out = pipe.step(world.observe())
            world.advance(out.commands)
        assert out is not None and out.wind_mps is not None
        np.testing.assert_allclose(out.wind_mps, world.wind_mps, atol=1e-6)
    # awareness changes the commands (the same world, the same estimate)
    a = Pipeline(with_wind(m, wind_aware=True)).step(World(m, seed=2).observe())
    b = Pipeline(with_wind(m, wind_aware=False)).step(World(m, seed=2).observe())
    assert not np.allclose(a.commands.heading_rad, b.commands.heading_rad)


def test_evaluate_takes_the_wind_overrides_and_reports_the_estimate_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from gcs.cli import main

    base = ["evaluate", "--mission", str(MISSION), "--runs", "1", "--steps", "4", "--quiet"]
    base += ["--noise-deg", "1", "--alpha", "1", "--workers", "1"]
    out = tmp_path / "w.json"
    wind = ["--wind-mps", "10", "--wind-from-deg", "90"]
    assert main([*base, *wind, "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert (data["wind_mps"], data["wind_from_deg"], data["wind_aware"]) == (10.0, 90.0, True)
    for row in data["rows"]:
        assert row["wind_error_rms_mps"] == pytest.approx(0.0, abs=1e-6)  # exact telemetry
    assert "wind 10 m/s from 90 deg" in capsys.readouterr().out
    assert main([*base, *wind, "--wind-aware", "off", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["wind_aware"] is False
    assert "wind-awareness off" in capsys.readouterr().out
    assert main([*base, "--wind-mps", "-2"]) == 2
    assert "--wind-mps" in capsys.readouterr().err


def test_health_feed_and_watch_show_the_estimated_wind(mission: Mission) -> None:
    from gcs.feed.schema import health_payload
    from gcs.feed.watch import FeedView

    m = with_wind(mission, 10.0, 225.0)  # from the south-west
    world, pipe = World(m, seed=2), Pipeline(m)
    inp = world.observe()
    out = pipe.step(inp)
    h = health_payload(m, out, inp.fleet)
    assert h["wind"]["speed_mps"] == pytest.approx(10.0, abs=0.01)
    assert h["wind"]["from_deg"] == pytest.approx(225.0, abs=0.1)
    assert set(h["wind"]["uavs"]) == {u.name for u in m.uavs}
    view = FeedView()
    assert view.apply(h)
    assert view.wind_text() == "wind 10.0 m/s from 225°"
    assert "wind 10.0 m/s from 225°" in str(view.render().renderables[0])
    still = Pipeline(mission).step(World(mission, seed=2).observe())
    h0 = health_payload(mission, still, inp.fleet)
    assert h0["wind"]["speed_mps"] == 0.0


# ---- course over ground ------------------------------------------------------------------------
def test_setpoints_command_a_course_over_ground_where_planned() -> None:
    from gcs.link.autopilots import setpoint_commands

    for course, want in ((True, mav.HEADING_TYPE_COURSE_OVER_GROUND), (False, 1)):
        cmds = setpoint_commands("ardupilot", 1, 1, 90.0, 30.0, 500.0, 600.0, course=course)
        head = dict(cmds)[int(mav.MAV_CMD_GUIDED_CHANGE_HEADING)]
        assert int(head.param1) == want and head.param2 == pytest.approx(90.0)
    px4 = dict(setpoint_commands("px4", 1, 1, 90.0, 30.0, 500.0, 600.0))
    assert int(px4[int(mav.MAV_CMD_GUIDED_CHANGE_HEADING)].param1) == 0  # PX4: always a course


def test_emulated_autopilot_flies_a_course_through_the_wind(mission: Mission) -> None:
    from gcs.link.codec import cmd_change_heading

    m = with_wind(mission, 10.0, 0.0)  # from the north: a crosswind for a course east
    gcs = open_link("udpin:127.0.0.1:0", 255, 190)
    url = f"udpout:127.0.0.1:{bound_address(gcs)[1]}"
    fleet = EmulatedFleet(m, FleetConfig(gcs_url=url, seed=1))
    try:
        ap = fleet.vehicles[0].autopilot
        k = fleet.world.kinematics
        cog = _parse(cmd_change_heading(1, 1, 90.0, heading_type=0))  # course east
        assert ap._heading(cog) == mav.MAV_RESULT_ACCEPTED
        ap.hold_course(fleet.world.wind_mps[0])
        va = float(k.speed_mps[0])
        # head north of east so that the southward drift cancels: psi = asin(10 / V)
        assert float(k.cmd_heading_rad[0]) == pytest.approx(math.asin(10.0 / va), abs=1e-9)
        hdg = _parse(cmd_change_heading(1, 1, 90.0, heading_type=1))  # a heading east
        assert ap._heading(hdg) == mav.MAV_RESULT_ACCEPTED
        ap.hold_course(fleet.world.wind_mps[0])
        assert float(k.cmd_heading_rad[0]) == pytest.approx(0.0, abs=1e-9)
    finally:
        fleet.close()
        gcs.close()


def test_the_pipeline_plans_the_course_its_heading_makes_good(mission: Mission) -> None:
    m = with_wind(mission, 12.0, 300.0)
    world = World(m, seed=2)
    c = Pipeline(m).step(world.observe()).commands
    assert c.course_rad is not None
    w = world.wind_mps
    gx = c.speed_mps * np.cos(c.heading_rad) + w[:, 0]
    gy = c.speed_mps * np.sin(c.heading_rad) + w[:, 1]
    np.testing.assert_allclose(c.course_rad, np.arctan2(gy, gx), atol=1e-9)
    assert not np.allclose(c.course_rad, c.heading_rad, atol=0.05)
    off = Pipeline(with_wind(m, wind_aware=False)).step(World(m, seed=2).observe())
    assert off.commands.course_rad is None  # still-air planning commands headings


def test_ring_guidance_flies_its_ground_velocity_as_an_air_velocity() -> None:
    from dataclasses import replace

    from gcs.pipeline.guidance_stage import GuidanceInput

    m = _no_threats()
    m = replace(m, params=replace(m.params, guidance="ring"))
    pipe = Pipeline(m)
    ring = pipe.stage
    assert type(ring).__name__ == "RingGuidance"
    n = m.n_uavs
    psi = np.zeros(n)
    v = np.full(n, 35.0)
    v_des = np.tile([[35.0, 0.0]], (n, 1))  # due east over the ground at 35 m/s
    inp = GuidanceInput(
        np.array([[0.0, 1000.0 * i, 800.0] for i in range(n)]),
        psi,
        v,
        pipe.limits,
        np.ones(n, bool),
        np.zeros(n, np.int64),
        np.zeros((m.n_targets, 3)),
        np.zeros((m.n_targets, 3)),
        np.zeros(m.n_targets),
        ThreatMap.from_mission(m),
        np.zeros((m.n_targets, ring.memory_width)),
    )
    args = (inp.position_m, psi, v, v_des, np.full(n, 1000.0), np.ones(n, bool), np.ones(n, bool))
    h0, s0, _ = ring._command(*args, inp)
    np.testing.assert_allclose(h0, 0.0, atol=1e-9)
    w = np.array([0.0, -8.0])  # the air moves south: head north of east
    h1, s1, _ = ring._command(*args, replace(inp, wind_mps=np.tile(w, (n, 1))))
    np.testing.assert_allclose(h1, math.atan2(8.0, 35.0), atol=1e-9)
    np.testing.assert_allclose(s1, min(math.hypot(35.0, 8.0), 35.0 + 3.0 * 3.0), atol=1e-9)


def _learned_args() -> tuple[Any, ...]:
    """One UAV at 40 m/s 350 m behind a dummy that runs east at 25 m/s (Case 3, 50 m from the
    dummy's neighbourhood), with the learned response of the mission's prior (no threats)."""
    from gcs.pipeline.case_guidance import UavLimits
    from gcs.pipeline.response import ResponseLearner

    m = _no_threats()
    learner = ResponseLearner.from_mission(m)
    model = learner.model(learner.start()).take(np.array([0]))
    lim = UavLimits(
        np.array([20.0]),
        np.array([50.0]),
        np.array([-3.0]),
        np.array([3.0]),
        np.radians([-20.0]),
        np.radians([20.0]),
    )
    return (
        np.array([[0.0, 0.0, 800.0]]),
        np.array([0.0]),
        np.array([40.0]),
        lim,
        np.array([[350.0, 0.0]]),
        np.array([[25.0, 0.0, 0.0]]),
        ThreatMap.from_mission(m),
        None,
        model,
    )


def test_wind_aware_braking_flies_the_ground_bound_as_an_airspeed() -> None:
    from gcs.pipeline.case_guidance import _braking_speed

    g = CaseGuidance(dt_s=3.0, alpha=1.0, g_th=1.1, r_th_m=300.0, k_v=0.5, k_r=0.05)
    args = _learned_args()
    a_dn = float(args[-1].brake_accel_mps2[0])
    # the dummy 350 m ahead runs straight away at 25 m/s: the closing-speed bound (ground)
    ground = float(_braking_speed(np.array([25.0]), np.array([25.0]), np.array([a_dn]),
                                  np.array([350.0]))[0])  # fmt: skip
    v_hi = 40.0 + float(args[-1].speed_change(np.array([10.0]), 3.0)[0])
    still = g(*args)
    assert still.speed_mps[0] == pytest.approx(min(ground, v_hi, 50.0), abs=0.3)
    # into a 5 m/s headwind the same ground bound needs 5 m/s more airspeed
    windy = g(*args, wind_mps=np.array([[-5.0, 0.0]]))
    assert windy.speed_mps[0] == pytest.approx(min(ground + 5.0, v_hi, 50.0), abs=0.3)
    assert windy.speed_mps[0] > still.speed_mps[0] + 1.0 or ground >= min(v_hi, 50.0)


def test_zero_estimated_wind_is_a_noop_in_the_guidance() -> None:
    g = CaseGuidance(dt_s=3.0, alpha=1.0, g_th=1.1, r_th_m=300.0, k_v=0.5, k_r=0.05)
    args = _learned_args()
    a, b = g(*args), g(*args, wind_mps=np.zeros((1, 2)))
    for f in ("heading_rad", "speed_mps", "case", "unsafe"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_wind_awareness_in_still_air_flies_the_same_mission(mission: Mission) -> None:
    # the whole closed loop in still air: wind-aware guidance (zero estimate) against none
    from gcs.tools.closed_loop import run_closed_loop

    logs = [
        run_closed_loop(with_wind(mission, 0.0, 0.0, aware), 3, steps=60)[0]
        for aware in (True, False)
    ]
    for f in ("uav_position_m", "uav_heading_rad", "uav_speed_mps", "case", "assignment"):
        np.testing.assert_array_equal(getattr(logs[0], f), getattr(logs[1], f))
    # (and the same pair in wind does differ: the comparison can fail)
    windy = [
        run_closed_loop(with_wind(mission, 10.0, 90.0, aware), 3, steps=20)[0]
        for aware in (True, False)
    ]
    assert not np.array_equal(windy[0].uav_position_m, windy[1].uav_position_m)


def test_wind_estimate_uses_the_horizontal_airspeed_in_a_climb() -> None:
    est = WindEstimator(1)
    w = np.array([3.0, -4.0])
    v_true, vz = 40.0, 8.0  # a steep climb: VFR_HUD's airspeed is the 3-D one
    v_h = math.sqrt(v_true**2 - vz**2)
    vg = np.array([[v_h, 0.0]]) + w  # heading east
    climbing = FleetState(
        time_s=0.0,
        position_m=np.zeros((1, 3)),
        heading_rad=np.zeros(1),
        speed_mps=np.array([v_true]),
        active=np.ones(1, bool),
        ground_velocity_mps=vg,
        climb_rate_mps=np.array([vz]),
    )
    st = est.update(est.start(), climbing, np.ones(1, bool))
    np.testing.assert_allclose(st.estimate()[0], w, atol=1e-12)
    # without the climb rate the airspeed is taken as horizontal: 0.8 m/s of false headwind
    from dataclasses import replace

    blind = est.update(est.start(), replace(climbing, climb_rate_mps=None), np.ones(1, bool))
    assert abs(blind.estimate()[0, 0] - w[0] + (v_true - v_h)) < 1e-9


def test_wind_estimate_holds_through_turns() -> None:
    # a triangle sample in a turn is off (the nose is not on the air track): it weighs little
    est = WindEstimator(2, tau_s=3.0)
    w = np.array([0.0, 10.0])
    va = [40.0, 40.0]
    psi0 = [0.0, 0.0]
    vg0 = np.stack([np.multiply(va, np.cos(psi0)), np.multiply(va, np.sin(psi0))], -1) + w
    st = est.update(est.start(), _fleet(0.0, psi0, va, vg0), np.ones(2, bool))
    # 3 s later both report a 3 m/s error; UAV 0 flew straight, UAV 1 turned 45 deg (15 deg/s)
    psi1 = [0.0, math.radians(45.0)]
    vg1 = np.stack([np.multiply(va, np.cos(psi1)), np.multiply(va, np.sin(psi1))], -1) + w + 3.0
    st = est.update(st, _fleet(3.0, psi1, va, vg1), np.ones(2, bool))
    moved = np.hypot(*(st.estimate() - w).T)
    gain = 1.0 - math.exp(-1.0)
    assert moved[0] == pytest.approx(gain * 3.0 * math.sqrt(2.0), rel=1e-9)  # full weight
    rate = math.radians(15.0) / est.turn_ref_radps
    assert moved[1] == pytest.approx(gain * 3.0 * math.sqrt(2.0) / (1.0 + rate**2), rel=1e-9)
    assert moved[1] < 0.05 * moved[0]
