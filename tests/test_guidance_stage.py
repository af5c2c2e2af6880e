"""Steps 5-6 as one stage: the contract both guidance laws keep, and the ring's own behaviour."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs.metrics import (
    aasd_on_station_rad,
    aasd_rad,
    hard_threat_incursions,
    min_horizontal_separation_m,
    standoff_error_m,
    steps_above_gth,
)
from gcs.mission import (
    AlgorithmParams,
    GeodeticOrigin,
    HardThreat,
    Mission,
    SoftThreat,
    TargetSpec,
    TargetTruth,
)
from gcs.mission_file import MissionError, load_mission
from gcs.pipeline.bearings import wrap_pi
from gcs.pipeline.case_guidance import CaseGuidance, flown_paths
from gcs.pipeline.dummy_targets import DummyTargetPlanner
from gcs.pipeline.guidance_stage import GuidanceInput, GuidanceStage, PaperGuidance
from gcs.pipeline.pipeline import Pipeline, make_guidance_stage
from gcs.pipeline.ring_guidance import RingGuidance
from gcs.threats import ThreatMap
from gcs.tools.closed_loop import run_closed_loop
from gcs.tools.scenarios import uav_spec

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "missions" / "paper-4uav.yaml"


def small_mission(
    guidance: str,
    uav_xyz: list[tuple[float, float, float]],
    target_xy: list[tuple[float, float]],
    target_speed_mps: float = 0.0,
    soft: tuple[SoftThreat, ...] = (),
    hard: tuple[HardThreat, ...] = (),
    **params: float,
) -> Mission:
    """UAVs at ``uav_xyz`` (ENU m) heading east; targets at ``target_xy`` driving east."""
    uavs = tuple(uav_spec(f"u{i}", i + 1, xyz, 0.0) for i, xyz in enumerate(uav_xyz))
    targets = tuple(TargetSpec(f"t{i}", (x, y, 0.0)) for i, (x, y) in enumerate(target_xy))
    truth = tuple(
        TargetTruth(
            f"t{i}",
            np.array([[x, y], [x + 100_000.0, y]]),
            np.array([0.0]),
            np.array([target_speed_mps]),
        )
        for i, (x, y) in enumerate(target_xy)
    )
    p = AlgorithmParams(guidance=guidance, coverage_k=min(2, len(uavs)), **params)  # type: ignore[arg-type]
    return Mission("small", GeodeticOrigin(47.0, 8.0, 400.0), uavs, targets, hard, soft, p, truth)


def stages(mission: Mission) -> list[GuidanceStage]:
    pipe = Pipeline(mission)
    ring = make_guidance_stage(
        replace(mission, params=replace(mission.params, guidance="ring")),
        pipe.planner,
        pipe.guidance,
    )
    return [PaperGuidance(pipe.planner, pipe.guidance), ring]


@pytest.mark.parametrize("which", ["paper", "ring"])
def test_contract_both_stages(which: str) -> None:
    """Both laws: the protocol, shapes, NaN and case 0 for an inactive UAV, commands inside what
    the UAV can reach in one step (eq. 39-40), the point sent to on the standoff circle of its
    target at t + dt, memory of the declared width, and a pure function of the input."""
    m = load_mission(PAPER, include_truth=True)
    m = replace(m, params=replace(m.params, guidance=which))
    pipe = Pipeline(m)
    stage = pipe.stage
    assert isinstance(stage, GuidanceStage)
    assert isinstance(stage, PaperGuidance if which == "paper" else RingGuidance)
    n = m.n_uavs
    pos = np.array([u.position_m for u in m.uavs], float)
    pos[:, :2] += [[3000.0, 1000.0], [2500.0, 9000.0], [2000.0, -1000.0], [3500.0, 1500.0]]
    heading = np.array([0.3, -1.0, 2.0, 3.0])
    speed = np.array([25.0, 30.0, 45.0, 50.0])
    active = np.array([True, True, True, False])
    assign = np.array([0, 0, 1, -1])
    tgt = np.array([[3000.0, 17000.0, 0.0], [500.0, 4500.0, 0.0]])
    vel = np.array([[20.0, 5.0, 0.0], [0.0, 0.0, 0.0]])
    inp = GuidanceInput(
        pos, heading, speed, pipe.limits, active, assign, tgt, vel, np.array([0.2, 0.0]),
        pipe.threats, pipe.state.guidance_memory,
    )  # fmt: skip
    out = stage(inp)
    again = stage(inp)
    np.testing.assert_array_equal(out.heading_rad, again.heading_rad)
    np.testing.assert_array_equal(out.speed_mps, again.speed_mps)
    assert out.memory.shape == (m.n_targets, stage.memory_width)
    assert out.heading_rad.shape == out.speed_mps.shape == out.case.shape == (n,)
    assert math.isnan(out.heading_rad[3]) and math.isnan(out.speed_mps[3]) and out.case[3] == 0
    lim, dt = pipe.limits, m.params.dt_s
    turn = wrap_pi(out.heading_rad[:3] - heading[:3])
    assert np.all(turn >= lim.turn_rate_min_radps[:3] * dt - 1e-9)
    assert np.all(turn <= lim.turn_rate_max_radps[:3] * dt + 1e-9)
    lo = np.maximum(speed + lim.accel_min_mps2 * dt, lim.speed_min_mps)[:3]
    hi = np.minimum(speed + lim.accel_max_mps2 * dt, lim.speed_max_mps)[:3]
    assert np.all((out.speed_mps[:3] >= lo - 1e-9) & (out.speed_mps[:3] <= hi + 1e-9))
    d = np.hypot(*(out.dummy_m[:3] - tgt[assign[:3], :2]).T)
    np.testing.assert_allclose(d, m.params.standoff_m, rtol=1e-9)
    assert np.isin(out.case[:3], [1, 2, 3, 4]).all()


def test_mission_key_selects_the_stage(tmp_path: Path) -> None:
    text = PAPER.read_text()
    ring = tmp_path / "ring.yaml"
    ring.write_text(text.replace("  lost_after_s: 5.0", "  lost_after_s: 5.0\n  guidance: ring"))
    assert isinstance(Pipeline(load_mission(ring)).stage, RingGuidance)
    assert isinstance(Pipeline(load_mission(PAPER)).stage, RingGuidance)  # the default
    paper = tmp_path / "paper.yaml"
    paper.write_text(text.replace("  lost_after_s: 5.0", "  lost_after_s: 5.0\n  guidance: paper"))
    assert isinstance(Pipeline(load_mission(paper)).stage, PaperGuidance)
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("  lost_after_s: 5.0", "  lost_after_s: 5.0\n  guidance: rings"))
    with pytest.raises(MissionError, match=r"algorithm\.guidance: 'rings' is not a guidance"):
        load_mission(bad)


def test_ring_orbits_a_stopped_target() -> None:
    """A stopped target, two followers: the ring turns (an orbit), the followers hold R_sf to
    within 40 m once formed and keep eq. 34's spacing (pi/2) to within 0.1 rad."""
    m = small_mission("ring", [(-3000.0, 0.0, 500.0), (-3000.0, 800.0, 750.0)], [(0.0, 0.0)])
    log, _ = run_closed_loop(m, 1, noise_sigma_rad=0.0, true_trajectories=True, steps=200)
    tail = slice(80, None)
    d = np.hypot(
        *(log.uav_position_m[tail, :, :2] - log.target_true_m[tail, :1, :2]).transpose(2, 0, 1)
    )
    assert np.abs(d - 500.0).max() < 40.0, np.abs(d - 500.0).max()
    bearing = np.unwrap(
        np.arctan2(*(log.uav_position_m[tail, 0, 1::-1] - log.target_true_m[tail, 0, 1::-1]).T)
    )
    assert abs(bearing[-1] - bearing[0]) > np.pi  # it went round
    assert aasd_on_station_rad(log) < 0.1
    # the paper's law (slots tied to a heading) loops about its slot instead
    paper, _ = run_closed_loop(
        replace(m, params=replace(m.params, guidance="paper")), 1, noise_sigma_rad=0.0,
        true_trajectories=True, steps=200,
    )  # fmt: skip
    assert standoff_error_m(log) < standoff_error_m(paper)


def test_ring_approaches_an_orbit_straight() -> None:
    """A follower 4 km from a stopped target, whose ring turns (an orbit, omega R about 25 m/s):
    the rotation is fed forward only near the slot, so the follower flies straight in and comes
    within 1.8 R_sf about as soon as straight flight at v_max allows (3.1 km at 50 m/s after the
    climb from its 30 m/s start: 66 s; with the rotation fed forward all the way, 75 s)."""
    m = small_mission("ring", [(-4000.0, 0.0, 500.0)], [(0.0, 0.0)])
    pipe = Pipeline(m)
    log, _ = run_closed_loop(
        m, 1, noise_sigma_rad=0.0, true_trajectories=True, steps=40, pipeline=pipe
    )
    assert abs(pipe.state.guidance_memory[0, 1]) > 0.02  # the ring turns (rad/s)
    d = np.hypot(*(log.uav_position_m[:, 0, :2] - log.target_true_m[:, 0, :2]).T)
    first = float(log.time_s[np.argmax(d <= 900.0)])
    assert d.min() <= 900.0 and first <= (4000.0 - 900.0) / 50.0 + 6.0, first


def test_ring_keeps_its_orbit_out_of_a_soft_threat() -> None:
    """An air defence covers an arc of the stopped target's ring above G_TH: the ring guidance's
    orbit (checked as flown) never reaches G_TH, while the paper's slots do."""
    q = np.diag([300.0**2, 300.0**2])
    soft = (SoftThreat("sam", (900.0, 0.0), q, 3.0),)
    m = small_mission(
        "ring", [(-3000.0, 0.0, 500.0), (-3000.0, 800.0, 750.0)], [(0.0, 0.0)], soft=soft
    )
    log, _ = run_closed_loop(m, 1, noise_sigma_rad=0.0, true_trajectories=True, steps=200)
    assert steps_above_gth(log) == 0
    assert standoff_error_m(log) < 250.0


def _fly(
    stage: RingGuidance,
    m: Mission,
    pos: np.ndarray,
    psi: np.ndarray,
    v: np.ndarray,
    assign: np.ndarray,
    steps: int,
) -> float:
    """Least horizontal distance between UAVs 0 and 1 when the stage's commands are flown (full
    rate turn, then straight, as the safety filter models it)."""
    pipe = Pipeline(m)
    threats = ThreatMap.from_mission(m)
    tgt = np.array([t.initial_position_m for t in m.targets], float)
    vel = np.array([[30.0, 0.0, 0.0], [-30.0, 0.0, 0.0]])  # driving away from their followers
    memory = np.full((m.n_targets, stage.memory_width), np.nan)
    lim = pipe.limits
    t = np.linspace(0.25, 3.0, 12)
    least = math.inf
    for _ in range(steps):
        out = stage(
            GuidanceInput(
                pos,
                psi,
                v,
                lim,
                np.ones(len(psi), bool),
                assign,
                tgt,
                vel,
                np.zeros(len(tgt)),
                threats,
                memory,
            )
        )
        memory = out.memory
        delta = wrap_pi(out.heading_rad - psi)[:, None]
        xy = flown_paths(
            pos, psi, out.speed_mps, delta, lim.turn_rate_min_radps, lim.turn_rate_max_radps, t
        )[:, 0]
        least = min(least, float(np.hypot(*(xy[0] - xy[1]).T).min()))
        pos = np.column_stack([xy[:, -1], pos[:, 2]])
        psi, v = out.heading_rad, out.speed_mps
        tgt = tgt + 3.0 * vel
    return least


def test_ring_keeps_horizontal_separation_unless_vertically_separated() -> None:
    """Two UAVs at one altitude fly head-on to targets behind each other: with the separation
    (150 m) they pass at least ~150 m apart; with it off, or 200 m apart vertically, the
    straight line brings them within 30 m horizontally."""

    def case(h_sep: float, z1: float) -> float:
        m = small_mission(
            "ring",
            [(0.0, 0.0, 500.0), (900.0, 10.0, z1)],
            [(4000.0, 0.0), (-3100.0, 10.0)],
            horizontal_separation_m=h_sep,
        )
        stage = make_guidance_stage(m, DummyTargetPlanner(), CaseGuidance())
        assert isinstance(stage, RingGuidance)
        pos = np.array([[0.0, 0.0, 500.0], [900.0, 10.0, z1]])
        return _fly(
            stage, m, pos, np.array([0.0, np.pi]), np.array([40.0, 40.0]), np.array([0, 1]), 8
        )

    assert case(150.0, 500.0) >= 140.0
    assert case(0.0, 500.0) < 30.0
    assert case(150.0, 700.0) < 30.0


def test_min_horizontal_separation_metric() -> None:
    m = small_mission(
        "ring", [(0.0, 0.0, 500.0), (0.0, 0.0, 900.0)], [(5000.0, 0.0)], target_speed_mps=20.0
    )
    log, _ = run_closed_loop(m, 1, noise_sigma_rad=0.0, true_trajectories=True, steps=3)
    # both start over the same point: 0 m horizontally, 400 m in 3-D
    assert min_horizontal_separation_m(log) == pytest.approx(0.0, abs=1e-9)


def test_route_goes_round_a_hill_on_the_side_clear_of_soft_threats() -> None:
    """A hill lies across the line to the goal; an air defence covers the hill's north side:
    the way round is the south side, even though the two sides are equally long."""
    from gcs.pipeline.ring_guidance import _Ctx

    hill = HardThreat("hill", (0.0, 0.0, 0.0), (600.0, 600.0, 2000.0))
    q = np.diag([400.0**2, 400.0**2])
    sam = SoftThreat("sam", (0.0, 1100.0), q, 3.0)
    m = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(3000.0, 0.0)], soft=(sam,), hard=(hill,))
    threats = ThreatMap.from_mission(m)
    stage = make_guidance_stage(m, DummyTargetPlanner(), CaseGuidance())
    assert isinstance(stage, RingGuidance)
    ctx = _Ctx(
        np.zeros((1, 2)), np.zeros((1, 2)), np.full((1, 1), 500.0), np.full((1, 1), 20.0),
        np.full((1, 1), 50.0), np.zeros((1, 1)), threats,
    )  # fmt: skip
    start, goal = np.array([[-3000.0, 0.0]]), np.array([[3000.0, 0.0]])
    d = stage._around(ctx, start, goal, np.array([500.0]), goal - start)
    assert d[0, 1] < -100.0  # south
    # no soft threat: either side, but round the hill (not straight through it)
    m2 = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(3000.0, 0.0)], hard=(hill,))
    ctx2 = replace(ctx, threats=ThreatMap.from_mission(m2))
    d2 = stage._around(ctx2, start, goal, np.array([500.0]), goal - start)
    assert abs(d2[0, 1]) > 100.0
    # nothing in the way: straight
    d3 = stage._around(
        ctx2, start, np.array([[-1000.0, 0.0]]), np.array([500.0]), np.array([[2000.0, 0.0]])
    )
    np.testing.assert_array_equal(d3, [[2000.0, 0.0]])


def test_ring_plans_its_safety_with_the_learned_response() -> None:
    """Two followers of a 12 m/s target that drives past a hill, on the ArduPlane airframe (a
    bank-limited, lagging turn the mission's constants do not describe): with the learned
    response the ring's look-ahead and turn planning keep them at least 80 m (of the 100 m
    margin) clear of the hill; trusting the mission's constants, they come nearer."""
    from gcs.pipeline.response import ResponseLearner

    hill = HardThreat("hill", (2500.0, -600.0, 0.0), (400.0, 400.0, 2000.0))
    m = small_mission(
        "ring", [(-3000.0, 0.0, 500.0), (-3000.0, 800.0, 750.0)], [(0.0, 0.0)],
        target_speed_mps=12.0, hard=(hill,),
    )  # fmt: skip

    def clearance(learn: bool) -> float:
        pipe = Pipeline(m, response=ResponseLearner.from_mission(m, learn))
        log, _ = run_closed_loop(
            m, 1, noise_sigma_rad=0.0, true_trajectories=True, steps=150, airframe="arduplane",
            pipeline=pipe,
        )  # fmt: skip
        return float(np.nanmin(log.hard_clearance_m))

    assert clearance(True) >= 80.0
    assert clearance(False) < 80.0


def test_ring_rides_no_soft_threat_contour_above_g_th() -> None:
    """paper-4uav, 1 deg, the seed on which a follower rode an air defence's G_TH contour at
    50 m/s (the flown path a hair above the modelled one: 6 steps at G = 1.1001): with the
    0.01 margin under G_TH, no step is above it."""
    m = load_mission(PAPER, include_truth=True)
    m = replace(m, params=replace(m.params, guidance="ring"))
    log, _ = run_closed_loop(m, 100011, noise_sigma_rad=math.radians(1.0), steps=300)
    assert steps_above_gth(log) == 0


def test_ring_does_not_swing_its_formation_past_a_hill_beside_the_road() -> None:
    """A 40 m/s target drives past a hill whose grown edge the ring just touches: with a phase
    shift costing the time its followers need to fly it (``shift_time_weight`` 40, an option,
    off by default), the formation keeps its spacing and radius instead of swinging round the
    target whenever a far look-ahead sample touches the hill (measured: AASD 0.004 rad and mean
    |d - R_sf| 1 m, against 0.071 rad and 9 m with the cost off)."""
    hill = HardThreat("hill", (6000.0, 900.0, 0.0), (900.0, 900.0, 2000.0))
    m = small_mission(
        "ring", [(-500.0, 0.0, 500.0), (0.0, 500.0, 750.0)], [(0.0, 0.0)],
        target_speed_mps=40.0, hard=(hill,),
    )  # fmt: skip
    runs = {}
    for w in (40.0, 0.0):
        pipe = Pipeline(m)
        assert isinstance(pipe.stage, RingGuidance)
        pipe.stage = replace(pipe.stage, shift_time_weight=w)
        runs[w], _ = run_closed_loop(
            m, 1, noise_sigma_rad=0.0, true_trajectories=True, steps=120, pipeline=pipe
        )
    assert aasd_rad(runs[40.0]) < 0.02, aasd_rad(runs[40.0])
    assert standoff_error_m(runs[40.0]) < 4.0, standoff_error_m(runs[40.0])
    assert aasd_rad(runs[0.0]) > 2.0 * aasd_rad(runs[40.0]) + 0.02
    assert hard_threat_incursions(runs[40.0]) == 0
