"""sim_vehicles: kinematics (eq. 5-9), target truth, bearing sensor (eq. 11-12) and the World."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gcs.frames import wrap_pi
from gcs.mission import (
    AlgorithmParams,
    GeodeticOrigin,
    HardThreat,
    Mission,
    SoftThreat,
    TargetSpec,
    TargetTruth,
    UavSpec,
)
from gcs.threats import ThreatMap
from gcs.tools.scenarios import uav_spec
from gcs.types import GuidanceCommands
from sim_vehicles.kinematics import FleetKinematics
from sim_vehicles.sensor import BearingSensorModel, bearing
from sim_vehicles.targets import TargetMotion
from sim_vehicles.world import World

DEG = math.pi / 180.0


# ---- fixture builders ----------------------------------------------------------------------------
def make_uav(
    i: int = 0,
    position: tuple[float, float, float] = (0.0, 0.0, 500.0),
    heading: float = 0.0,
    speed: float = 30.0,
    **kw: float,
) -> UavSpec:
    """The generated missions' UAV (gcs.tools.scenarios.uav_spec), named uav<i>, system i + 1."""
    return uav_spec(f"uav{i}", i + 1, position, heading, speed_mps=speed, **kw)


def make_truth(
    name: str,
    waypoints: list[tuple[float, float]],
    times: list[float],
    speeds: list[float],
    loop: bool = False,
) -> TargetTruth:
    return TargetTruth(
        name=name,
        waypoints_m=np.array(waypoints, dtype=float),
        speed_times_s=np.array(times, dtype=float),
        speeds_mps=np.array(speeds, dtype=float),
        loop=loop,
    )


def make_mission(
    uavs: tuple[UavSpec, ...],
    truths: tuple[TargetTruth, ...],
    hard: tuple[HardThreat, ...] = (),
    soft: tuple[SoftThreat, ...] = (),
    dt: float = 3.0,
) -> Mission:
    return Mission(
        name="test",
        origin=GeodeticOrigin(47.0, 8.0, 400.0),
        uavs=uavs,
        targets=tuple(
            TargetSpec(t.name, (float(t.waypoints_m[0, 0]), float(t.waypoints_m[0, 1]), 0.0))
            for t in truths
        ),
        hard_threats=hard,
        soft_threats=soft,
        params=AlgorithmParams(dt_s=dt),
        truth=truths,
    )


def four_uav_mission(**uav_kw: float) -> Mission:
    uavs = tuple(
        make_uav(i, position=(0.0, 2000.0 * i, 500.0 + 250.0 * i), **uav_kw) for i in range(4)
    )
    truths = (
        make_truth("t1", [(3000, 17000), (8000, 17000), (8000, 9000)], [0, 200], [0, 40]),
        make_truth("t2", [(0, 4000), (6000, 4000)], [0, 300, 700], [10, 30, 0]),
    )
    hills = (HardThreat("hill", (4000.0, 10000.0, 0.0), (800.0, 500.0, 700.0), 0.3),)
    soft = (SoftThreat("sam", (5000.0, 6000.0), np.diag([1e6, 2e6])),)
    return make_mission(uavs, truths, hills, soft)


# ---- kinematics ----------------------------------------------------------------------------------
def test_full_rate_circle_radius() -> None:
    v, w = 30.0, 20.0 * DEG
    kin = FleetKinematics((make_uav(speed=v),), loiter_turn_fraction=1.0)
    kin.loiter(np.array([True]))
    period = 2.0 * math.pi / w
    pts = []
    for _ in range(360):
        kin.step(period / 360.0)
        pts.append(kin.position_m[0, :2].copy())
    p = np.array(pts)
    centre = p.mean(axis=0)  # evenly spaced over one revolution
    r = np.linalg.norm(p - centre, axis=1)
    np.testing.assert_allclose(r, v / w, rtol=1e-6)
    np.testing.assert_allclose(centre, [0.0, v / w], atol=1e-6)  # left turn from heading east
    np.testing.assert_allclose(p[-1], [0.0, 0.0], atol=1e-6)  # closed after one period
    assert kin.distance_flown_m[0] == pytest.approx(v * period, rel=1e-9)


def test_saturated_heading_command_circles() -> None:
    """Re-commanding 'far to the left' keeps the turn rate saturated: a V / w_max circle."""
    v, w = 40.0, 20.0 * DEG
    kin = FleetKinematics((make_uav(speed=v),))
    pts = []
    for _ in range(200):
        kin.set_commands(kin.heading_rad + 170.0 * DEG, np.nan, np.nan)
        kin.step(0.5)
        pts.append(kin.position_m[0, :2].copy())
    p = np.array(pts)
    np.testing.assert_allclose(np.linalg.norm(p - [0.0, v / w], axis=1), v / w, rtol=1e-6)
    np.testing.assert_allclose(kin.turn_rate_radps, w)


def test_limits_respected_under_random_commands() -> None:
    rng = np.random.default_rng(3)
    uavs = tuple(make_uav(i, position=(0.0, 0.0, 400.0 + 100 * i)) for i in range(5))
    kin = FleetKinematics(uavs)
    for _ in range(300):
        kin.set_commands(
            rng.uniform(-math.pi, math.pi, 5), rng.uniform(0.0, 80.0, 5), rng.uniform(0, 2000, 5)
        )
        for _ in range(6):  # check after each 0.05 s substep
            z0 = kin.position_m[:, 2].copy()
            kin.step(0.05)
            assert np.all(kin.speed_mps >= 20.0 - 1e-12) and np.all(kin.speed_mps <= 50.0 + 1e-12)
            assert np.all(np.abs(kin.turn_rate_radps) <= 20.0 * DEG * (1 + 1e-12))
            assert np.all(kin.accel_mps2 >= -3.0 - 1e-9) and np.all(kin.accel_mps2 <= 3.0 + 1e-9)
            assert np.all(np.abs(kin.position_m[:, 2] - z0) <= 5.0 * 0.05 + 1e-9)
            assert np.all(np.abs(kin.heading_rad) <= math.pi)


def test_heading_lag_63_percent_at_tau() -> None:
    kin = FleetKinematics((make_uav(heading=0.3),))
    kin.set_commands(0.3 + 5.0 * DEG, np.nan, np.nan)  # small: stays below the rate limit
    kin.step(0.5)  # tau
    frac = (kin.heading_rad[0] - 0.3) / (5.0 * DEG)
    assert frac == pytest.approx(1.0 - math.exp(-1.0), abs=1e-9)


def test_speed_lag_63_percent_at_tau_and_fast_lag_stable() -> None:
    slow = FleetKinematics((make_uav(speed_tau_s=2.0, accel_min_mps2=-50, accel_max_mps2=50),))
    slow.set_commands(np.nan, 31.0, np.nan)
    slow.step(2.0)
    assert slow.speed_mps[0] - 30.0 == pytest.approx(1.0 - math.exp(-1.0), abs=1e-9)
    # the paper's 0.01 s lag: acceleration-limited ramp, no overshoot, exact arrival
    fast = FleetKinematics((make_uav(),))
    fast.set_commands(np.nan, 45.0, np.nan)
    fast.step(3.0)
    assert fast.speed_mps[0] == pytest.approx(39.0)  # 3 m/s^2 for 3 s
    fast.step(3.0)
    assert fast.speed_mps[0] == pytest.approx(45.0)
    fast.step(3.0)
    assert fast.speed_mps[0] == pytest.approx(45.0)


def test_speed_and_turn_commands_clipped() -> None:
    kin = FleetKinematics((make_uav(),))
    kin.set_commands(np.nan, 500.0, np.nan)
    kin.step(30.0)
    assert kin.speed_mps[0] == pytest.approx(50.0)
    kin.set_commands(np.nan, 0.0, np.nan)
    kin.step(30.0)
    assert kin.speed_mps[0] == pytest.approx(20.0)


def test_altitude_converges() -> None:
    kin = FleetKinematics((make_uav(position=(0.0, 0.0, 500.0)),))
    kin.set_commands(np.nan, np.nan, 800.0)
    kin.step(10.0)
    assert kin.position_m[0, 2] == pytest.approx(550.0, abs=1e-6)  # climb-rate limited
    kin.step(200.0)
    assert kin.position_m[0, 2] == pytest.approx(800.0, abs=1e-3)


def test_set_commands_nan_and_mask_keep_previous() -> None:
    uavs = (make_uav(0), make_uav(1, position=(0.0, 100.0, 600.0)))
    kin = FleetKinematics(uavs)
    kin.set_commands(np.array([1.0, 2.0]), np.array([40.0, 45.0]), np.array([700.0, 900.0]))
    kin.set_commands(
        np.array([np.nan, -1.0]), np.array([25.0, 30.0]), np.array([1.0, 2.0]), mask=[True, False]
    )
    np.testing.assert_allclose(kin.cmd_heading_rad, [1.0, 2.0])
    np.testing.assert_allclose(kin.cmd_speed_mps, [25.0, 45.0])
    np.testing.assert_allclose(kin.cmd_altitude_m, [1.0, 900.0])


def test_loiter_until_commanded_and_distance() -> None:
    kin = FleetKinematics((make_uav(0), make_uav(1)))
    kin.loiter(np.array([True, False]))
    kin.step(3.0)
    assert kin.turn_rate_radps[0] == pytest.approx(0.8 * 20.0 * DEG)
    assert kin.turn_rate_radps[1] == pytest.approx(0.0)
    kin.set_commands(np.array([0.0, np.nan]), np.nan, np.nan)
    assert not kin.loitering.any()
    np.testing.assert_allclose(kin.distance_flown_m, 90.0)
    np.testing.assert_allclose(kin.position_m[1], [90.0, 0.0, 500.0])


# ---- targets -------------------------------------------------------------------------------------
def test_speed_profile_followed() -> None:
    tm = TargetMotion(
        (make_truth("a", [(0, 0), (100_000, 0)], [0, 200, 400, 600], [0, 40, 40, 20]),)
    )
    for t, v in [(0, 0), (100, 20), (200, 40), (300, 40), (500, 30), (600, 20), (900, 20)]:
        assert tm.profile_speed(t)[0] == pytest.approx(v)
        assert np.linalg.norm(tm.velocity(t)[0]) == pytest.approx(v)
    # trapezoid integral of the profile
    for t, s in [(100, 1000), (200, 4000), (300, 8000), (500, 15500), (600, 18000), (700, 20000)]:
        assert tm.arc_length(t)[0] == pytest.approx(s)
        np.testing.assert_allclose(tm.position(t)[0], [s, 0.0, 0.0])
    # the numerical derivative of the position matches the velocity
    h = 1e-3
    for tc in [50.0, 250.0, 450.0]:
        fd = (tm.position(tc + h) - tm.position(tc - h)) / (2 * h)
        np.testing.assert_allclose(fd, tm.velocity(tc), atol=1e-5)


def _dist_to_polyline(p: np.ndarray, w: np.ndarray) -> float:
    best = math.inf
    for a, b in zip(w[:-1], w[1:], strict=True):
        d = b - a
        u = np.clip(np.dot(p - a, d) / np.dot(d, d), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (a + u * d))))
    return best


def test_polyline_followed_and_stop_at_end() -> None:
    w = np.array([(0.0, 0.0), (1000.0, 0.0), (1000.0, 2000.0), (-500.0, 2000.0)])
    tm = TargetMotion((make_truth("a", [tuple(x) for x in w], [0.0], [25.0]),))
    total = 1000.0 + 2000.0 + 1500.0
    assert tm.path_length_m[0] == pytest.approx(total)
    prev = -1.0
    for t in np.linspace(0.0, total / 25.0, 97):
        p, v = tm.state(float(t))
        assert _dist_to_polyline(p[0, :2], w) < 1e-9
        assert tm.arc_length(float(t))[0] > prev
        prev = tm.arc_length(float(t))[0]
    np.testing.assert_allclose(tm.position(60.0)[0], [1000.0, 500.0, 0.0])  # 1500 m along
    np.testing.assert_allclose(tm.velocity(60.0)[0], [0.0, 25.0, 0.0])
    # non-looping: stops at the last waypoint with zero velocity
    p, v = tm.state(total / 25.0 + 100.0)
    np.testing.assert_allclose(p[0], [-500.0, 2000.0, 0.0])
    np.testing.assert_allclose(v[0], 0.0)


def test_loop_goes_round() -> None:
    sq = [(0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0)]
    tm = TargetMotion((make_truth("a", sq, [0.0], [10.0], loop=True),))
    assert tm.path_length_m[0] == pytest.approx(400.0)
    np.testing.assert_allclose(tm.position(40.0)[0], [0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(tm.position(35.0)[0], [0.0, 50.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(tm.velocity(35.0)[0], [0.0, -10.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(tm.position(45.0)[0], [50.0, 0.0, 0.0], atol=1e-9)


def test_stops_while_profile_speed_is_zero() -> None:
    tr = make_truth("a", [(0, 0), (0, 50_000)], [0, 100, 200, 300, 400], [20, 0, 0, 20, 20])
    tm = TargetMotion((tr,))
    p100 = tm.position(100.0)
    for t in [100.0, 130.0, 170.0, 200.0]:
        np.testing.assert_allclose(tm.position(t), p100)
        np.testing.assert_allclose(tm.velocity(t), 0.0, atol=1e-12)
    assert p100[0, 1] == pytest.approx(1000.0)
    assert tm.position(300.0)[0, 1] == pytest.approx(2000.0)


def test_several_targets_vectorised_and_truth_override() -> None:
    truths = (
        make_truth("a", [(0, 0), (1000, 0)], [0.0], [10.0]),
        make_truth("b", [(0, 0), (0, 500), (500, 500), (500, 0)], [0, 10, 20], [0, 10, 5]),
        make_truth("c", [(7, 7)], [0.0], [3.0]),  # a single waypoint: stays put
    )
    tm = TargetMotion(truths)
    pos, vel = tm.state(50.0)
    assert pos.shape == vel.shape == (3, 3)
    for i, tr in enumerate(truths):
        single = TargetMotion((tr,))
        np.testing.assert_allclose(single.position(50.0)[0], pos[i])
        np.testing.assert_allclose(single.velocity(50.0)[0], vel[i])
    np.testing.assert_allclose(pos[2], [7.0, 7.0, 0.0])
    np.testing.assert_allclose(vel[2], 0.0)
    ov = tm.truth_override(50.0, 3.0)
    np.testing.assert_allclose(ov.position_m, pos)
    np.testing.assert_allclose(ov.next_position_m, tm.position(53.0))
    np.testing.assert_allclose(ov.next_velocity_mps, tm.velocity(53.0))


# ---- sensor --------------------------------------------------------------------------------------
def _sensor_mission(
    n_uavs: int = 3, r0: float = 1e12, hard: tuple[HardThreat, ...] = ()
) -> Mission:
    uavs = tuple(make_uav(i, position=(0.0, 0.0, 0.0), r0_m=r0) for i in range(n_uavs))
    truths = (make_truth("a", [(0, 0), (1, 0)], [0.0], [0.0]),)
    return make_mission(uavs, truths, hard)


def test_exact_bearings_without_noise() -> None:
    m = _sensor_mission()
    rng = np.random.default_rng(0)
    sm = BearingSensorModel(m, ThreatMap.from_mission(m), rng)
    uav = rng.uniform(-5000, 5000, (3, 3))
    tgt = rng.uniform(-5000, 5000, (4, 3))
    scans, det = sm.scan(12.0, uav, tgt, np.zeros(3), np.zeros(3))
    assert det.all()
    for s, scan in enumerate(scans):
        assert scan.uav_index == s and scan.time_s == 12.0
        np.testing.assert_array_equal(scan.sensor_position_m, uav[s])
        d = tgt - uav[s]
        az = np.arctan2(d[:, 1], d[:, 0])
        el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
        np.testing.assert_allclose(np.sort(scan.azimuth_rad), np.sort(az), atol=1e-15)
        np.testing.assert_allclose(np.sort(scan.elevation_rad), np.sort(el), atol=1e-15)
        np.testing.assert_array_equal(scan.sigma_az_rad, np.zeros(4))
    az2, el2 = bearing(uav, tgt)
    assert az2.shape == (3, 4)


def test_noise_statistics() -> None:
    m = _sensor_mission(n_uavs=2)
    sm = BearingSensorModel(m, ThreatMap.from_mission(m), np.random.default_rng(1))
    uav = np.array([[0.0, 0.0, 500.0], [100.0, 0.0, 1000.0]])
    tgt = np.array([[3000.0, 4000.0, 0.0]])
    az0, el0 = bearing(uav, tgt)
    sig = np.array([0.5 * DEG, 2.0 * DEG])
    res_az, res_el = [], []
    for k in range(4000):
        scans, _ = sm.scan(float(k), uav, tgt, sig, sig)
        res_az.append([wrap_pi(sc.azimuth_rad[0] - az0[i, 0]) for i, sc in enumerate(scans)])
        res_el.append([sc.elevation_rad[0] - el0[i, 0] for i, sc in enumerate(scans)])
        assert scans[1].sigma_az_rad[0] == sig[1]
    for res in (np.array(res_az), np.array(res_el)):
        np.testing.assert_allclose(res.std(axis=0), sig, rtol=0.06)
        assert np.all(np.abs(res.mean(axis=0)) < 5 * sig / math.sqrt(4000))


def test_detection_rate_matches_exp_range() -> None:
    r0 = 1000.0
    m = _sensor_mission(n_uavs=1, r0=r0)
    sm = BearingSensorModel(m, ThreatMap.from_mission(m), np.random.default_rng(2))
    ranges = np.array([100.0, 700.0, 1500.0, 3000.0])
    uav = np.array([[0.0, 0.0, 300.0]])
    ang = np.linspace(0, 2 * math.pi, 4, endpoint=False)
    tgt = np.column_stack([ranges * np.cos(ang), ranges * np.sin(ang), np.full(4, 300.0)])
    n = 20_000
    hits = np.zeros(4)
    for k in range(n):
        scans, det = sm.scan(float(k), uav, tgt)
        hits += det[0]
        assert scans[0].azimuth_rad.size == det[0].sum()
    p = np.exp(-ranges / r0)
    # 5-sigma binomial bound: fails with probability ~1e-6 per target
    assert np.all(np.abs(hits / n - p) < 5.0 * np.sqrt(p * (1 - p) / n) + 1e-12)


def test_masked_by_hill() -> None:
    hill = HardThreat("hill", (1000.0, 0.0, 0.0), (300.0, 300.0, 400.0))
    m = _sensor_mission(n_uavs=2, hard=(hill,))
    sm = BearingSensorModel(m, ThreatMap.from_mission(m), np.random.default_rng(4))
    uav = np.array([[0.0, 0.0, 100.0], [0.0, 0.0, 2000.0]])  # low: behind the hill; high: clear
    tgt = np.array([[2000.0, 0.0, 0.0]])
    assert sm.detection_probability(uav, tgt)[0, 0] == 0.0
    for k in range(200):
        scans, det = sm.scan(float(k), uav, tgt)
        assert not det[0, 0] and scans[0].azimuth_rad.size == 0
        assert det[1, 0]


def test_shuffled_order_hides_identity() -> None:
    m = _sensor_mission(n_uavs=1)
    sm = BearingSensorModel(m, ThreatMap.from_mission(m), np.random.default_rng(5))
    uav = np.zeros((1, 3))
    tgt = np.array([[1000.0, 0.0, 0.0], [0.0, 1000.0, 0.0], [-1000.0, 0.0, 0.0]])
    first_is_0 = 0
    n = 3000
    for k in range(n):
        scans, _ = sm.scan(float(k), uav, tgt, np.zeros(1), np.zeros(1))
        first_is_0 += abs(scans[0].azimuth_rad[0]) < 1e-9
    assert abs(first_is_0 / n - 1 / 3) < 5 * math.sqrt(2 / 9 / n)


def test_sensor_same_seed_same_output() -> None:
    m = _sensor_mission(n_uavs=3, r0=2000.0)
    uav = np.array([[0.0, 0.0, 100.0], [500.0, 0.0, 200.0], [0.0, 900.0, 300.0]])
    tgt = np.array([[1000.0, 1000.0, 0.0], [-800.0, 300.0, 0.0]])
    outs = []
    for _ in range(2):
        sm = BearingSensorModel(m, ThreatMap.from_mission(m), np.random.default_rng(42))
        outs.append([sm.scan(float(k), uav, tgt) for k in range(20)])
    for (sa, da), (sb, db) in zip(outs[0], outs[1], strict=True):
        np.testing.assert_array_equal(da, db)
        for a, b in zip(sa, sb, strict=True):
            np.testing.assert_array_equal(a.azimuth_rad, b.azimuth_rad)
            np.testing.assert_array_equal(a.elevation_rad, b.elevation_rad)


# ---- world ---------------------------------------------------------------------------------------
def _commands(world: World, heading: float, speed: float) -> GuidanceCommands:
    s = world.mission.n_uavs
    return GuidanceCommands(
        heading_rad=np.full(s, heading),
        speed_mps=np.full(s, speed),
        altitude_m=np.full(s, np.nan),
        case=np.full(s, 3, dtype=np.int64),
    )


def _run(world: World, heading: float, speed: float, steps: int) -> list[tuple[np.ndarray, ...]]:
    rec = []
    for _ in range(steps):
        obs = world.observe()
        rec.append(
            (
                obs.fleet.position_m,
                world.last_detected.copy(),
                *[sc.azimuth_rad for sc in obs.scans],
                *[sc.elevation_rad for sc in obs.scans],
            )
        )
        world.advance(_commands(world, heading, speed))
    return rec


def test_world_deterministic() -> None:
    m = four_uav_mission()
    a, b = World(m, seed=7), World(m, seed=7)
    ra, rb = _run(a, 0.5, 35.0, 40), _run(b, 0.5, 35.0, 40)
    for xa, xb in zip(ra, rb, strict=True):
        assert len(xa) == len(xb)
        for u, v in zip(xa, xb, strict=True):
            np.testing.assert_array_equal(u, v)
    np.testing.assert_array_equal(a.distance_flown_m, b.distance_flown_m)
    c = World(m, seed=8)
    rc = _run(c, 0.5, 35.0, 40)
    assert any(
        not np.array_equal(u, v)
        for xa, xc in zip(ra, rc, strict=True)
        for u, v in zip(xa[2:], xc[2:], strict=False)
    )


def test_world_noise_independent_of_commands() -> None:
    """Same seed, different commands: same target motion and the same noise draws."""
    m = replace(four_uav_mission(r0_m=1e12), hard_threats=())  # every UAV sees every target
    a, b = World(m, seed=11, noise_sigma_rad=1e-4), World(m, seed=11, noise_sigma_rad=1e-4)
    for _ in range(15):
        oa, ob = a.observe(), b.observe()
        np.testing.assert_array_equal(a.target_position_m, b.target_position_m)
        ta, _ = bearing(oa.fleet.position_m, a.target_position_m)
        tb, _ = bearing(ob.fleet.position_m, b.target_position_m)
        for s in range(m.n_uavs):
            # same shuffle keys, all detected: detection j is the same target in both worlds;
            # its residual against the nearest true bearing is the same noise draw
            assert oa.scans[s].azimuth_rad.size == ob.scans[s].azimuth_rad.size == 2
            ra = np.asarray(wrap_pi(oa.scans[s].azimuth_rad[:, None] - ta[s][None, :]))
            rb = np.asarray(wrap_pi(ob.scans[s].azimuth_rad[:, None] - tb[s][None, :]))
            pick_a = ra[np.arange(2), np.argmin(np.abs(ra), axis=1)]
            pick_b = rb[np.arange(2), np.argmin(np.abs(rb), axis=1)]
            np.testing.assert_allclose(pick_a, pick_b, atol=1e-12)
            assert np.all(np.abs(pick_a) < 1e-3)
        a.advance(_commands(a, 0.0, 30.0))
        b.advance(_commands(b, 2.0, 45.0))
    assert not np.allclose(a.uav_position_m, b.uav_position_m)


def test_world_truth_and_logging() -> None:
    m = four_uav_mission()
    w = World(m, seed=1, noise_sigma_rad=0.0)
    assert w.time_s == 0.0
    obs = w.observe(include_truth=True)
    assert obs.truth is not None and obs.fleet.active.all()
    assert obs.time_s == 0.0 and len(obs.scans) == 4
    assert w.observe() is w.observe()  # drawn once per step
    for s, sc in enumerate(obs.scans):
        az, _ = bearing(obs.fleet.position_m[s : s + 1], w.target_position_m)
        det = w.last_detected[s]
        np.testing.assert_allclose(np.sort(sc.azimuth_rad), np.sort(az[0, det]), atol=1e-14)
    ov = w.truth_now()
    w.advance(_commands(w, 0.0, 30.0))
    assert w.time_s == pytest.approx(3.0)
    np.testing.assert_allclose(w.target_position_m, ov.next_position_m)
    np.testing.assert_allclose(w.target_velocity_mps, ov.next_velocity_mps)
    assert w.hard_incursion.shape == (4,) and not w.hard_incursion.any()
    np.testing.assert_allclose(w.soft_threat, w.threat_map.soft_g(w.uav_position_m))
    assert w.min_separation_m > 200.0
    np.testing.assert_allclose(w.distance_flown_m, 90.0)


def test_world_hard_incursion_flag() -> None:
    m = four_uav_mission()
    inside = replace(m.uavs[0], position_m=(4000.0, 10000.0, 100.0))
    w = World(replace(m, uavs=(inside, *m.uavs[1:])), seed=0)
    np.testing.assert_array_equal(w.hard_incursion, [True, False, False, False])


def test_world_needs_truth() -> None:
    with pytest.raises(ValueError, match="needs the mission's target truth"):
        World(replace(four_uav_mission(), truth=None), seed=0)
