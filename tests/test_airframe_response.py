"""The arduplane airframe, the learned vehicle response and the guidance that uses it."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np
import pytest

from gcs.daemon.checkpoint import load_checkpoint, save_checkpoint
from gcs.link.codec import GRAVITY_MSS
from gcs.metrics import RunLog, min_hard_clearance_m
from gcs.mission import HardThreat
from gcs.pipeline.case_guidance import (
    CaseGuidance,
    UavLimits,
    _braking_speed,
    flown_paths,
    response_paths,
)
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.response import ResponseLearner, ResponseModel, lag_change, lag_error_for
from gcs.threats import ThreatMap
from gcs.tools.closed_loop import run_closed_loop
from gcs.tools.scenarios import uav_spec
from sim_vehicles.airframe import (
    AIRFRAMES,
    ARDUPLANE_ENVELOPE,
    ArduPlaneAirframe,
    ArduPlaneParams,
    make_airframe,
)
from sim_vehicles.kinematics import FleetKinematics
from sim_vehicles.world import World
from tests.test_world import four_uav_mission

DEG = math.pi / 180.0


def _uavs(n: int = 3, speed: float = 30.0) -> tuple:
    return tuple(
        uav_spec(f"u{i}", i + 1, (0.0, 0.0, 500.0), 0.0, speed_mps=speed) for i in range(n)
    )


# ---- the arduplane airframe ---------------------------------------------------------------------
def test_arduplane_turns_bank_limited_and_trails_a_steady_turn() -> None:
    a = ArduPlaneAirframe(_uavs(1))
    a.set_commands(math.pi / 2, math.nan, math.nan)
    max_roll = 0.0
    for _ in range(40):
        a.step(0.25)
        max_roll = max(max_roll, abs(float(a.roll_rad[0])))
    assert max_roll <= math.radians(45.0) + 1e-9  # ROLL_LIMIT_DEG
    assert max_roll > math.radians(40.0)  # a 90 deg error saturates the P loop
    # a loiter at the roll limit: the coordinated turn psi' = g tan(phi) / V
    lo = ArduPlaneAirframe(_uavs(1))
    lo.loiter(np.array([True]))
    lo.step(10.0)
    assert float(lo.roll_rad[0]) == pytest.approx(math.radians(45.0), abs=1e-3)
    assert float(lo.turn_rate_radps[0]) == pytest.approx(GRAVITY_MSS / 30.0, rel=1e-3)
    # a steady turn commanded 30 deg ahead every 3 s: the P loop trails by far more than the
    # mission's 0.5 s lag would (which flies 30 deg per step, i.e. 10 deg/s)
    k = FleetKinematics(_uavs(1))
    rate = []
    for airframe in (a, k):
        turned = 0.0
        for i in range(10):
            before = float(airframe.heading_rad[0])
            airframe.set_commands(airframe.heading_rad + 30 * DEG, math.nan, math.nan)
            airframe.step(3.0)
            if i >= 5:  # steady
                turned += float(np.mod(airframe.heading_rad[0] - before, 2 * math.pi))
        rate.append(turned / 15.0)
    assert rate[1] == pytest.approx(10 * DEG, rel=0.02)  # kinematic: 30 deg per step
    assert rate[0] < 7 * DEG  # arduplane (6.1 deg/s): trails the command by ~12 deg per scan


def test_arduplane_envelope_keeps_the_limits_and_drops_the_lags() -> None:
    """The envelope airframe turns at the same roll limit and slows at the same TECS rate, but
    settles on a heading where ArduPlane's P loop still trails it."""
    env = ArduPlaneAirframe(_uavs(1), params=ARDUPLANE_ENVELOPE)
    ap = ArduPlaneAirframe(_uavs(1))
    assert ARDUPLANE_ENVELOPE.bank_limit_rad == ArduPlaneParams().bank_limit_rad
    for a in (env, ap):
        a.set_commands(math.pi / 2, 20.0, math.nan)
        a.step(3.0)
    assert float(env.roll_rad[0]) == pytest.approx(math.radians(45.0), abs=1e-6)
    # TECS's 0.5 g TECS_SINK_MIN / V bounds both; the lag-free one follows it exactly
    bound = 3.0 * 0.5 * GRAVITY_MSS * 2.0 / 29.0
    assert 30.0 - float(env.speed_mps[0]) == pytest.approx(bound, rel=0.05)
    assert 30.0 - float(ap.speed_mps[0]) < 30.0 - float(env.speed_mps[0])
    for a in (env, ap):
        a.step(3.0)  # 6 s after the command: at the roll limit 90 deg take ~4.5 s
    err = [abs(math.pi / 2 - float(a.heading_rad[0])) for a in (env, ap)]
    assert err[0] < math.radians(0.1) < math.radians(10.0) < err[1]


def test_arduplane_heading_integrator_resets_at_each_command() -> None:
    a = ArduPlaneAirframe(_uavs(1), params=ArduPlaneParams(guided_i=500.0, guided_imax=1000.0))
    a.set_commands(0.5, math.nan, math.nan)
    a.step(2.0)
    assert a.heading_integrator_cd[0] > 1.0
    a.set_commands(math.nan, 25.0, math.nan)  # a speed command leaves it alone
    assert a.heading_integrator_cd[0] > 1.0
    a.set_commands(0.6, math.nan, math.nan)
    assert a.heading_integrator_cd[0] == 0.0


def test_arduplane_speed_follows_tecs_rate_limits() -> None:
    a = ArduPlaneAirframe(_uavs(1, speed=30.0))
    a.set_commands(math.nan, 20.0, math.nan)
    a.step(3.0)
    # 0.5 STEdot_min / V = 0.5 g TECS_SINK_MIN / V ~ 0.33 m/s^2 at 30 m/s
    assert (30.0 - a.speed_mps[0]) / 3.0 == pytest.approx(0.5 * GRAVITY_MSS * 2.0 / 30.0, rel=0.1)
    a.set_commands(math.nan, 60.0, 700.0)  # clipped to AIRSPEED_MAX (the mission's 50)
    for _ in range(100):
        a.step(3.0)
    assert a.speed_mps[0] == pytest.approx(50.0, abs=1e-6)
    assert a.position_m[0, 2] == pytest.approx(700.0, abs=0.5)
    assert np.all(np.abs(a.climb_rate_mps) <= 5.0 + 1e-9)  # TECS_CLMB_MAX


def test_make_airframe_and_world() -> None:
    assert AIRFRAMES == ("kinematic", "arduplane", "jsbsim")
    assert isinstance(make_airframe("arduplane", _uavs(2)), ArduPlaneAirframe)
    assert isinstance(make_airframe("kinematic", _uavs(2)), FleetKinematics)
    with pytest.raises(ValueError, match="kinematic, arduplane, jsbsim"):
        make_airframe("x-plane", _uavs(2))
    env = make_airframe("arduplane-envelope", _uavs(2))
    assert isinstance(env, ArduPlaneAirframe) and env.params == ARDUPLANE_ENVELOPE
    m = four_uav_mission()
    w = World(m, seed=1, airframe="arduplane")
    assert isinstance(w.kinematics, ArduPlaneAirframe)
    log, _ = run_closed_loop(m, 1, airframe="arduplane", steps=5)
    assert log.n_steps == 5


# ---- the response model -------------------------------------------------------------------------
def test_lag_change_matches_the_kinematics_and_inverts() -> None:
    k = FleetKinematics(_uavs(1))
    k.set_commands(80 * DEG, math.nan, math.nan)
    k.step(3.0)
    w = 20 * DEG
    d = lag_change(np.array([80 * DEG]), 3.0, np.array([0.5]), np.array([w]), np.array([w]))
    assert float(d[0]) == pytest.approx(float(k.heading_rad[0]), abs=0.5 * DEG)
    e = np.array([-1.0, -0.2, 0.1, 0.7])
    tau, up, dn = np.full(4, 2.0), np.full(4, 0.3), np.full(4, 0.2)
    ch = lag_change(e, 3.0, tau, up, dn)
    np.testing.assert_allclose(lag_error_for(ch, 3.0, tau, up, dn, 2.0), e, atol=1e-4)
    # beyond what the cap reaches: the cap
    assert float(lag_error_for(np.array([5.0]), 3.0, tau[:1], up[:1], dn[:1], 2.0)[0]) == 2.0


def _excite(airframe: ArduPlaneAirframe | FleetKinematics, learner: ResponseLearner, steps: int):
    """Fly random heading and speed commands for ``steps`` steps of 3 s, learning."""
    rng = np.random.default_rng(3)
    st = learner.start()
    n = airframe.n
    for k in range(steps):
        st = learner.update(st, 3.0 * k, airframe.heading_rad, airframe.speed_mps, np.ones(n, bool))
        hc = airframe.heading_rad + rng.uniform(-1.2, 1.2, n)
        vc = np.clip(airframe.speed_mps + rng.uniform(-6.0, 6.0, n), 25.0, 35.0)
        airframe.set_commands(hc, vc, math.nan)
        st = learner.sent(st, hc, vc)
        airframe.step(3.0)
    return st


def _prior(n: int) -> ResponseLearner:
    m = replace(four_uav_mission(), uavs=_uavs(n))
    return ResponseLearner.from_mission(m)


def test_learner_converges_to_the_arduplane_response() -> None:
    n = 3
    learner = _prior(n)
    prior = learner.model(learner.start())
    assert np.allclose(prior.heading_tau_s, 0.5, rtol=0.2)  # the mission's heading_tau_s
    a = ArduPlaneAirframe(_uavs(n))
    model = learner.model(_excite(a, learner, 60))
    v = 30.0  # the commanded speeds stay in 25..35 m/s
    p = math.radians(ArduPlaneParams().guided_p / 100.0)
    # unsaturated, the P loop and the coordinated turn give psi' ~ g P err / V: tau = V / (g P)
    tau_true = v / (GRAVITY_MSS * p)
    assert np.all(np.abs(np.log(model.heading_tau_s / tau_true)) < math.log(1.5))
    # the bank limit: a_lat = g tan(45 deg)
    assert np.all(np.abs(np.log(model.lateral_accel_mps2 / GRAVITY_MSS)) < math.log(1.5))
    # TECS: slowing 0.5 g TECS_SINK_MIN / V, speeding up 0.5 g TECS_CLMB_MAX / V
    dn, up = 0.5 * GRAVITY_MSS * 2.0 / v, 0.5 * GRAVITY_MSS * 5.0 / v
    assert np.all(np.abs(np.log(model.accel_down_mps2 / dn)) < math.log(1.5))
    assert np.all(np.abs(np.log(model.accel_up_mps2 / up)) < math.log(1.5))
    # and the kinematic airframe: it stays at the mission's constants
    k_model = learner.model(_excite(FleetKinematics(_uavs(n)), learner, 60))
    assert np.all(np.abs(np.log(k_model.heading_tau_s / 0.5)) < math.log(1.8))
    assert np.all(np.abs(np.log(k_model.accel_down_mps2 / 3.0)) < math.log(1.5))
    # learning off: the prior for ever
    off = replace(learner, learn=False)
    np.testing.assert_array_equal(
        off.model(_excite(ArduPlaneAirframe(_uavs(n)), off, 20)).heading_tau_s,
        prior.heading_tau_s,
    )


def test_learner_plans_braking_with_the_least_deceleration_not_ruled_out() -> None:
    n = 3
    learner = _prior(n)
    prior = learner.model(learner.start())
    # nothing learned yet: 2 prior sd (log) below the mission's 3 m/s^2, not the 3 m/s^2 itself
    assert np.all(prior.brake_accel_mps2 < 0.2 * prior.accel_down_mps2)
    np.testing.assert_allclose(prior.brake_accel_mps2, 3.0 * math.exp(-2.0), rtol=0.35)
    a = ArduPlaneAirframe(_uavs(n))
    st = _excite(a, learner, 60)
    model = learner.model(st)
    dn = 0.5 * GRAVITY_MSS * 2.0 / 30.0  # TECS at the 25..35 m/s flown
    assert np.all(model.brake_accel_mps2 <= model.accel_down_mps2)
    assert np.all(np.abs(np.log(model.brake_accel_mps2 / dn)) < math.log(1.5))
    # a long quiet spell (small commands): the estimate drifts back towards the prior as the
    # slow-downs are forgotten, the plan's deceleration does not
    for k in range(80):
        st = learner.update(st, 180.0 + 3.0 * k, a.heading_rad, a.speed_mps, np.ones(n, bool))
        hc, vc = a.heading_rad + 0.05, a.speed_mps + (0.3 if k % 2 else -0.3)
        a.set_commands(hc, vc, math.nan)
        st = learner.sent(st, hc, vc)
        a.step(3.0)
    quiet = learner.model(st)
    assert np.all(quiet.brake_accel_mps2 < 1.2 * dn)
    # the kinematic airframe shows its 3 m/s^2 when commanded hard: the plan may count on it
    k_model = learner.model(_excite(FleetKinematics(_uavs(n)), learner, 60))
    assert np.all(k_model.brake_accel_mps2 > 1.5)


def test_braking_speed_sheds_the_excess_exactly_over_the_distance() -> None:
    """From the bound, decelerating at a until the dummy's speed w closes exactly r_s on a dummy
    receding at w_los along the line of sight (integrated here step by step)."""
    a, r = 0.27, 950.0
    for w, w_los in ((40.0, 40.0), (20.0, 20.0), (20.0, 0.0), (30.0, 15.0), (0.0, 0.0)):
        v0 = float(
            _braking_speed(np.array([w]), np.array([w_los]), np.array([a]), np.array([r]))[0]
        )
        h, v, closed = 1e-3, v0, 0.0
        while v > w:
            closed += (v - 0.5 * a * h - w_los) * h
            v -= a * h
        assert closed == pytest.approx(r, rel=2e-3)
    # the two limits: straight away (w + sqrt(2 a r)) and across (sqrt(w^2 + 2 a r))
    b = _braking_speed(np.array([40.0, 40.0]), np.array([40.0, 0.0]), np.full(2, a), np.full(2, r))
    np.testing.assert_allclose(b, [40.0 + math.sqrt(2 * a * r), math.sqrt(40.0**2 + 2 * a * r)])


def test_speed_plan_chases_a_receding_dummy_and_brakes_for_a_crossing_one() -> None:
    """ArduPlane's slow-down (0.27 m/s^2) 950 m from the dummy: a dummy running away at 40 m/s
    is chased at the fastest airspeed reachable in dt (the old v^2 <= w^2 + 2 a (r - r_TH)
    allowed 44.2 m/s), one running away at 20 m/s at 20 + sqrt(2 a r), one crossing the line of
    sight at 20 m/s makes the UAV slow down as fast as it can."""
    one = np.ones(1)
    limits = UavLimits(20.0 * one, 50.0 * one, -3.0 * one, 3.0 * one, -0.35 * one, 0.35 * one)
    model = ResponseModel(
        3.0 * one, GRAVITY_MSS * one, 0.01 * one, 0.62 * one, 0.27 * one, 0.27 * one
    )
    none = ThreatMap.build((), ())
    g = CaseGuidance()
    p, v = np.array([[0.0, 0.0, 500.0]]), np.array([43.0])
    q = np.array([[950.0, 0.0]])

    def planned(vel: list[float]) -> float:
        out = g(p, np.zeros(1), v, limits, q, np.array([vel]), none, response=model)
        assert out.case[0] == 3
        return float(out.speed_mps[0])

    fastest = 43.0 + float(model.speed_change(np.array([7.0]), 3.0)[0])
    assert planned([40.0, 0.0, 0.0]) == pytest.approx(fastest, abs=0.05)
    assert planned([20.0, 0.0, 0.0]) == pytest.approx(20.0 + math.sqrt(2 * 0.27 * 950.0), abs=0.05)
    slowest = 43.0 + float(model.speed_change(np.array([-23.0]), 3.0)[0])
    assert planned([0.0, 20.0, 0.0]) == pytest.approx(slowest, abs=0.05)


def test_look_ahead_with_the_learned_response_predicts_the_flown_path() -> None:
    n = 3
    learner = _prior(n)
    a = ArduPlaneAirframe(_uavs(n))
    st = _excite(a, learner, 60)
    learned, prior = learner.model(st), learner.model(learner.start())
    # from the state it is in now, command turns of 30, 60 and 90 degrees held for 6 s
    err = np.array([30.0, 60.0, 90.0]) * DEG
    p0, psi0, v0 = a.position_m.copy(), a.heading_rad.copy(), a.speed_mps.copy()
    a.set_commands(psi0 + err, v0, math.nan)
    times = np.arange(0.5, 6.0 + 1e-9, 0.5)
    flown = np.zeros((n, times.size, 2))
    for j in range(times.size):
        a.step(0.5)
        flown[:, j] = a.position_m[:, :2]

    def miss(model):  # mean path error (m)
        xy = response_paths(p0, psi0, v0, err[:, None], np.zeros(n), model, times)[:, 0]
        return float(np.mean(np.linalg.norm(xy - flown, axis=-1)))

    w = np.full(n, 20 * DEG)
    legacy = flown_paths(p0, psi0, v0, err[:, None], -w, w, times)[:, 0]
    legacy_miss = float(np.mean(np.linalg.norm(legacy - flown, axis=-1)))
    assert miss(learned) < 0.4 * miss(prior)
    assert miss(learned) < 0.4 * legacy_miss
    assert miss(learned) < 10.0  # metres, over 6 s at 30 m/s


def test_pipeline_keeps_the_learned_response_in_its_checkpoint(tmp_path) -> None:
    m = four_uav_mission()
    world, pipe = World(m, seed=2, airframe="arduplane"), Pipeline(m)
    for _ in range(8):
        out = pipe.step(world.observe())
        world.advance(out.commands)
    st = pipe.state.response
    assert st is not None and st.samples_h.sum() > 0
    path = tmp_path / "ck.npz"
    save_checkpoint(path, m, 8, 0, {1: 15}, np.zeros((m.n_targets, 3)), pipe.state)
    ck = load_checkpoint(path, m, Pipeline(m).state)
    assert ck is not None and ck.state.response is not None
    np.testing.assert_array_equal(ck.state.response.sse_h, st.sse_h)
    np.testing.assert_array_equal(ck.state.response.last_heading_rad, st.last_heading_rad)
    a = pipe.response.model(st)
    b = pipe.response.model(ck.state.response)
    np.testing.assert_array_equal(a.heading_tau_s, b.heading_tau_s)


# ---- clearance ----------------------------------------------------------------------------------
def test_hard_clearance_is_the_margin_sense_distance() -> None:
    hill = HardThreat("h", (0.0, 0.0, 0.0), (900.0, 700.0, 1500.0), 0.0)
    tm = ThreatMap.build((hill,), ())
    pts = np.array([[980.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 5000.0, 0.0], [0.0, 750.0, 0.0]])
    c = tm.hard_clearance_m(pts, cap_m=1000.0)
    np.testing.assert_allclose(c, [80.0, -700.0, 1000.0, 50.0], atol=1e-3)
    # grown by its own clearance, the threat's F is 0 at the point
    f = tm.grown_f(pts[:1], 80.0)
    assert abs(float(f[0, 0])) < 1e-6


def test_run_metrics_report_the_least_clearance() -> None:
    m = four_uav_mission()
    log, _ = run_closed_loop(m, 1, steps=6)
    assert np.isfinite(log.hard_clearance_m).all()
    assert min_hard_clearance_m(log) == pytest.approx(float(log.hard_clearance_m.min()))
    old = RunLog(**{**log.__dict__, "hard_clearance_m": None})  # a log from before
    assert math.isnan(min_hard_clearance_m(old))


# ---- the command lines -------------------------------------------------------------------------
def test_airframe_options_on_the_command_lines() -> None:
    from gcs.tools import demo
    from gcs.tools.evaluate import evaluate_grid
    from sim_vehicles.cli import build_parser

    args = build_parser().parse_args(
        ["--mission", "m", "--gcs", "udpout:127.0.0.1:14550", "--airframe", "arduplane"]
    )
    assert args.airframe == "arduplane"
    with pytest.raises(SystemExit):
        build_parser().parse_args(
            ["--mission", "m", "--gcs", "udpout:127.0.0.1:14550", "--airframe", "glider"]
        )
    top = argparse.ArgumentParser()
    demo.register(top.add_subparsers())
    d = top.parse_args(["demo", "--mission", "m", "--out", "o", "--airframe", "arduplane"])
    assert d.airframe == "arduplane"
    m = four_uav_mission()
    res = evaluate_grid(m, [1.0], [1.0], 1, 1, workers=1, steps=4, airframe="arduplane")
    assert res["airframe"] == "arduplane" and res["learn_response"] is True
    row = res["rows"][0]
    assert row["min_hard_clearance_m"] is not None
    off = evaluate_grid(
        m, [1.0], [1.0], 1, 1, workers=1, steps=4, airframe="arduplane", learn_response=False
    )
    assert off["learn_response"] is False
