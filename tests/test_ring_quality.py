"""The ring's quality repairs: the shift-time cost's scope, a follower the soft filter holds off
its way (slowing to turn back, going round the nearer side), and the turn rate the ring plans
with capped at the mission's limit (a slow turn near a hill)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from gcs.metrics import steps_above_gth
from gcs.mission import SoftThreat, with_wind
from gcs.mission_file import load_mission
from gcs.pipeline.case_guidance import UavLimits
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.response import ResponseLearner, ResponseModel
from gcs.pipeline.ring_guidance import (
    RingGuidance,
    _Ctx,
    capped_turn_rate,
    fast_turn_rate,
)
from gcs.threats import ThreatMap
from gcs.tools.closed_loop import run_closed_loop, with_alpha

PAPER = Path(__file__).resolve().parent.parent / "missions" / "paper-4uav.yaml"
LARGE = PAPER.parent / "large-12uav.yaml"


def _ctx(speed_mps: float, k: int = 2) -> _Ctx:
    """One target at the origin moving along +x at ``speed_mps``, K followers 20-50 m/s."""
    ang = np.arange(k) * (np.pi / 2.0 if k == 2 else 2.0 * np.pi / k)
    return _Ctx(
        tgt_m=np.zeros((1, 2)), tgt_w=np.array([[speed_mps, 0.0]]), z_f=np.full((1, k), 500.0),
        v_min=np.full((1, k), 20.0), v_max=np.full((1, k), 50.0), slot_ang=ang[None, :],
        threats=ThreatMap.build((), ()),
    )  # fmt: skip


def test_shift_time_cost_only_about_a_target_as_fast_as_its_followers_minimum_speed() -> None:
    """The shift-time cost (``shift_time_weight``, 20 by default; 40 here) charges R_sf |delta| /
    (v_max - |w|) s per unit weight about a target at least as fast as its followers' minimum
    speed, nothing about a slower (orbited) one, whose phase stays free to follow a follower
    the soft filter holds off its slot."""
    assert RingGuidance().shift_time_weight == 20.0
    stage = RingGuidance(shift_time_weight=40.0)
    sh = np.deg2rad(np.array([0.0, 20.0, -40.0]))
    cost = stage._shift_time_cost(_ctx(30.0), sh)
    np.testing.assert_allclose(cost[0], 40.0 * 500.0 * np.abs(sh) / (50.0 - 30.0))
    np.testing.assert_allclose(
        stage._shift_time_cost(_ctx(20.0), sh)[0], 40.0 * 500.0 * np.abs(sh) / 30.0
    )
    assert not stage._shift_time_cost(_ctx(19.9), sh).any()  # orbited: below v_min 20 m/s
    assert not stage._shift_time_cost(_ctx(0.0), sh).any()
    # the spare speed is floored at 5 m/s about a target near the followers' top speed
    np.testing.assert_allclose(
        stage._shift_time_cost(_ctx(48.0), sh)[0], 40.0 * 500.0 * np.abs(sh) / 5.0
    )


def test_a_follower_held_on_a_soft_threat_contour_slows_to_turn_back() -> None:
    """paper-4uav, true target states, alpha 0.8, shift_time_weight 40: target 2 stops 1.7 km
    north of sam-5 (~700 s) and UAV 2 overshoots its slot towards the threat; the soft filter
    then holds it on G_TH less the buffer at 50 m/s, every turn back refused at that speed, and
    it rides the contour 3 km away for 150 s. With ``soft_turn_slow_deg`` it slows to the least
    reachable speed where it is held more than that far off its way and turns back inside the
    buffer (measured: at most 1068 m from the target over 600-820 s, against 3287 m; both with
    ``soft_escape_side`` off, which on its own brings the 3287 m to 1360 m and with the slowing
    to 885 m). With the turn rate capped (``turn_rate_cap``, the default, off here) this run
    does not ride the contour at all (at most 639 m either way)."""
    m = with_alpha(load_mission(PAPER, include_truth=True), 0.8)
    m = replace(m, params=replace(m.params, guidance="ring"))
    far = {}
    for slow in (60.0, 0.0):
        pipe = Pipeline(m, response=ResponseLearner.from_mission(m, True))
        assert isinstance(pipe.stage, RingGuidance)
        pipe.stage = replace(
            pipe.stage, shift_time_weight=40.0, soft_turn_slow_deg=slow, soft_escape_side=False,
            turn_rate_cap=False,
        )  # fmt: skip
        log, _ = run_closed_loop(
            m, 1, noise_sigma_rad=0.0, true_trajectories=True, steps=275, pipeline=pipe
        )
        k = (log.time_s >= 600.0) & (log.time_s <= 820.0)
        assert np.all(log.assignment[k, 1] == 1)
        d = np.hypot(*(log.uav_position_m[k, 1, :2] - log.target_true_m[k, 1, :2]).T)
        far[slow] = float(d.max())
        assert np.all(log.soft_threat[k] < log.g_th)
    assert far[60.0] < 1200.0, far
    assert far[0.0] > 2500.0, far


def test_escape_heading_goes_round_the_nearer_side_of_the_soft_threat() -> None:
    """A UAV east of an air defence's centre whose desired heading (north) crosses it turns
    east (the nearer way round); one west of it, west; the threat that weighs most at the UAV
    is the one gone round."""
    sam = SoftThreat("sam", (0.0, 0.0), np.diag([1.0e6, 1.0e6]), 1.5)
    far = SoftThreat("far", (50000.0, 0.0), np.diag([1.0e6, 1.0e6]), 1.5)
    threats = ThreatMap.build((), (sam, far))
    p = np.array([[100.0, -1000.0], [-100.0, -1000.0], [100.0, 1000.0]])
    desired = np.array([np.pi / 2.0, np.pi / 2.0, -np.pi / 2.0])
    out = RingGuidance._escape_heading(threats, p, desired)
    np.testing.assert_allclose(out, [0.0, np.pi, 0.0], atol=1e-12)


def test_a_follower_blocked_by_an_air_defence_goes_round_its_nearer_side() -> None:
    """paper-4uav, sigma 1 deg, 10 m/s wind from 180 deg (wind-aware), the run of seed 100007:
    target 2 stops 1.7 km north of sam-5 and UAV 2, its way back across the threat, was held on
    the threat's contour and turned the long way round it (to 2.7 km from its target for 300
    s, PTTR 0.819). Sent round the nearer side (``soft_escape_side``, the default) it is back
    within 1.8 R_sf sooner (measured: 0.883 over the whole run). With the turn rate capped
    (``turn_rate_cap``, the default, off here) or the fast-turn check (``fast_turn_check``, the
    default, off here) neither way loses a step there."""
    base = with_wind(load_mission(PAPER, include_truth=True), 10.0, 180.0, True)
    m = replace(base, params=replace(base.params, guidance="ring"))
    lost = {}
    for esc in (True, False):
        pipe = Pipeline(m, response=ResponseLearner.from_mission(m, True))
        assert isinstance(pipe.stage, RingGuidance)
        pipe.stage = replace(
            pipe.stage, soft_escape_side=esc, turn_rate_cap=False, fast_turn_check=False
        )
        log, _ = run_closed_loop(
            m, 100007, noise_sigma_rad=np.deg2rad(1.0), steps=345, pipeline=pipe
        )
        k = (log.time_s >= 680.0) & (log.time_s <= 1030.0) & (log.assignment[:, 1] == 1)
        d = np.hypot(*(log.uav_position_m[k, 1, :2] - log.target_true_m[k, 1, :2]).T)
        lost[esc] = int(np.sum(d > 1.8 * 500.0))
        assert steps_above_gth(log) == 0
    assert lost[True] + 30 < lost[False], lost


def test_the_turn_rate_the_ring_plans_with_is_capped_at_the_missions_limit() -> None:
    """``capped_turn_rate``: a_lat cut to w_lim V at the speed now (w_lim the smaller magnitude
    of the two turn-rate limits), unchanged where a_lat / V is already below w_lim."""
    n = 4
    w = np.deg2rad(20.0)
    lim = UavLimits(*(np.full(n, x) for x in (20.0, 50.0, -3.0, 3.0, -w, w)))
    lim = replace(lim, turn_rate_min_radps=np.array([-w, -2 * w, -w, -w]))  # the smaller: w
    resp = ResponseModel(*(np.full(n, x) for x in (0.5, 12.75, 0.01, 3.0, 3.0, 3.0)))
    v = np.array([20.0, 23.0, 40.0, 50.0])
    out = capped_turn_rate(resp, lim, v)
    np.testing.assert_allclose(out.lateral_accel_mps2, np.minimum(12.75, w * v))
    assert out.lateral_accel_mps2[0] < 12.75 and out.lateral_accel_mps2[-1] == 12.75
    np.testing.assert_allclose(out.turn_rate_radps(v)[:2], w)
    np.testing.assert_array_equal(out.heading_tau_s, resp.heading_tau_s)
    np.testing.assert_array_equal(out.brake_accel_mps2, resp.brake_accel_mps2)


def test_a_slow_turn_near_a_hill_stays_outside_the_margin_with_the_turn_rate_capped() -> None:
    """large-12uav, sigma 1 deg, alpha 0.8, the run of seed 100009: UAV 6 slowed to 23 m/s
    600 m from hill-07 and was sent into a 115 deg left turn the hard-threat check had passed
    under the learned a_lat / V (32 deg/s there); flown at the 20 deg/s limit the turn was wider
    and came to 76 m of the hill's 100 m margin (the bound's premise is 90 m). With the turn
    rate capped (``turn_rate_cap``, the default) the same run keeps 96.8 m (whole run). Both
    with ``fast_turn_check`` (the default) off: on, it alone keeps 100.4 m here."""
    m = load_mission(LARGE, include_truth=True)
    m = with_alpha(replace(m, params=replace(m.params, guidance="ring")), 0.8)
    assert RingGuidance().turn_rate_cap
    least = {}
    for cap in (True, False):
        pipe = Pipeline(m, response=ResponseLearner.from_mission(m, True))
        assert isinstance(pipe.stage, RingGuidance)
        pipe.stage = replace(pipe.stage, turn_rate_cap=cap, fast_turn_check=False)
        log, _ = run_closed_loop(
            m, 100009, noise_sigma_rad=np.deg2rad(1.0), steps=375, pipeline=pipe
        )
        assert log.hard_clearance_m is not None
        least[cap] = float(log.hard_clearance_m[340:].min())
        assert log.hard_incursion.sum() == 0
    assert least[False] < 80.0, least
    assert least[True] >= 90.0, least


def test_the_fast_turn_rate_is_the_limit_s_at_every_speed() -> None:
    """``fast_turn_rate``: a_lat = w_lim V at the speed now (w_lim the smaller magnitude of the
    two turn-rate limits), so the turn rate a_lat / V is the limit's at every speed, above the
    learned one at high speed; the other constants unchanged."""
    n = 3
    w = np.deg2rad(20.0)
    lim = UavLimits(*(np.full(n, x) for x in (20.0, 50.0, -3.0, 3.0, -w, 2 * w)))
    resp = ResponseModel(*(np.full(n, x) for x in (0.5, 8.7, 0.01, 3.0, 3.0, 3.0)))
    v = np.array([20.0, 35.0, 48.0])
    out = fast_turn_rate(resp, lim, v)
    np.testing.assert_allclose(out.turn_rate_radps(v), w)
    assert np.all(out.turn_rate_radps(v)[1:] > resp.turn_rate_radps(v)[1:])
    np.testing.assert_array_equal(out.heading_tau_s, resp.heading_tau_s)
    np.testing.assert_array_equal(out.accel_down_mps2, resp.accel_down_mps2)


def test_a_fast_turn_near_a_hill_stays_outside_the_margin_with_the_fast_turn_check() -> None:
    """large-12uav, sigma 1 deg, alpha 1, the run of seed 100020: UAV 3 at 48 m/s beside
    hill-03 held a learned a_lat of 8.7 m/s^2 (10.5 deg/s there, learned in slow turns) and was
    commanded 36.5 deg right at t = 522 s; the airframe turned at its 20 deg/s, tighter than the
    check's path, and came to 86.6 m of the hill (the bound's premise is 90 m). With each
    command near a hill also flown at the limit's rate (``fast_turn_check``, the default) the
    run keeps 98.2 m. (The whole run: flown for fewer steps the run differs.)"""
    m = load_mission(LARGE, include_truth=True)
    m = with_alpha(replace(m, params=replace(m.params, guidance="ring")), 1.0)
    assert RingGuidance().fast_turn_check
    least = {}
    for fast in (True, False):
        pipe = Pipeline(m, response=ResponseLearner.from_mission(m, True))
        assert isinstance(pipe.stage, RingGuidance)
        pipe.stage = replace(pipe.stage, fast_turn_check=fast)
        log, _ = run_closed_loop(m, 100020, noise_sigma_rad=np.deg2rad(1.0), pipeline=pipe)
        assert log.hard_clearance_m is not None
        least[fast] = float(log.hard_clearance_m.min())
        assert log.hard_incursion.sum() == 0
    assert least[False] < 88.0, least
    assert least[True] >= 90.0, least


def test_the_phase_fit_weighs_a_far_follower_less() -> None:
    """``phase_weight_m``: two followers of a target at the origin on almost one bearing, one on
    the ring (500 m, 100 deg) and one 4 km out (80 deg). Equal weights put the slots 35 deg from
    each (the near one must fly half the missing spacing round the ring); weighted, the fit
    follows the near follower (its slot within 10 deg of where it is) and the far one's slot is
    90 deg round, which it reaches on its way in."""
    b = np.deg2rad([100.0, 80.0])
    pm = (np.array([500.0, 4000.0])[:, None] * np.column_stack([np.cos(b), np.sin(b)]))[None]
    uav = np.array([[0, 1]], np.int64)
    nan = np.full(1, np.nan)
    off = {}
    for w in (0.0, 500.0):
        stage = RingGuidance(phase_weight_m=w)
        uav_o, phase0, _, slot = stage._phase_fit(pm, np.zeros((1, 2)), uav, nan, nan, 2)
        near = int(np.flatnonzero(uav_o[0] == 0)[0])
        ang = phase0[0] + slot[0] * (np.pi / 2.0)
        off[w] = float(np.rad2deg(abs(np.angle(np.exp(1j * (ang[near] - b[0]))))))
        far_gap = np.rad2deg(abs(np.angle(np.exp(1j * (ang[1 - near] - ang[near])))))
        np.testing.assert_allclose(far_gap, 90.0, atol=1e-9)
    np.testing.assert_allclose(off[0.0], 35.0, atol=1e-9)
    assert off[500.0] < 10.0, off


def test_the_phase_fit_lets_an_incoming_follower_set_the_phase() -> None:
    """``phase_lead_m``: the case of ``phase_weight_m``'s test the other way round. Two
    followers of a target at the origin, one on the ring (500 m, 100 deg) and one 4 km out
    (80 deg). Equal weights put each slot 35 deg from its follower; with the incoming one
    weighing 1 + (4000 - 800) / 100 = 33 its slot is within 2 deg of its own bearing (it flies
    straight in) and the arrived one's is 90 deg round from it, on the side it already is (it
    flies 68 deg round the ring, at R_sf, so the spacing holds while the other comes in)."""
    assert RingGuidance().phase_lead_m == 0.0
    b = np.deg2rad([100.0, 80.0])
    pm = (np.array([500.0, 4000.0])[:, None] * np.column_stack([np.cos(b), np.sin(b)]))[None]
    uav = np.array([[0, 1]], np.int64)
    nan = np.full(1, np.nan)
    off = {}
    for lead in (0.0, 100.0):
        stage = RingGuidance(phase_lead_m=lead)
        uav_o, phase0, _, slot = stage._phase_fit(pm, np.zeros((1, 2)), uav, nan, nan, 2)
        far = int(np.flatnonzero(uav_o[0] == 1)[0])
        ang = phase0[0] + slot[0] * (np.pi / 2.0)
        off[lead] = float(np.rad2deg(abs(np.angle(np.exp(1j * (ang[far] - b[1]))))))
        gap = np.rad2deg(np.angle(np.exp(1j * (ang[1 - far] - ang[far]))))
        np.testing.assert_allclose(gap, 90.0, atol=1e-9)  # the arrived one CCW of it
    np.testing.assert_allclose(off[0.0], 35.0, atol=1e-9)
    assert off[100.0] < 2.0, off
    # a follower within phase_lead_from_m weighs 1: two near followers fit as without it
    pm_near = (np.array([500.0, 700.0])[:, None] * np.column_stack([np.cos(b), np.sin(b)]))[None]
    ref = RingGuidance()._phase_fit(pm_near, np.zeros((1, 2)), uav, nan, nan, 2)
    got = RingGuidance(phase_lead_m=100.0)._phase_fit(pm_near, np.zeros((1, 2)), uav, nan, nan, 2)
    for r_, g_ in zip(ref, got, strict=True):
        np.testing.assert_allclose(g_, r_, atol=1e-12)
    # phase_lead_once: a target already formed (lead False) fits as without the option
    once = RingGuidance(phase_lead_m=100.0, phase_lead_once=True)
    ref = RingGuidance()._phase_fit(pm, np.zeros((1, 2)), uav, nan, nan, 2)
    got = once._phase_fit(pm, np.zeros((1, 2)), uav, nan, nan, 2, np.array([False]))
    for r_, g_ in zip(ref, got, strict=True):
        np.testing.assert_allclose(g_, r_, atol=1e-12)
