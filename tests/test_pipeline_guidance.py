"""Case-based guidance (Sec. III-F, eq. 38-50, Table 1, Appendix eq. 54-57) and its safety filter.

Frame: local ENU metres; headings CCW from +x (rad); speeds m/s.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs.mission import HardThreat, SoftThreat
from gcs.mission_file import load_mission
from gcs.pipeline.bearings import wrap_pi
from gcs.pipeline.case_guidance import CaseGuidance, UavLimits, flown_paths
from gcs.threats import ThreatMap

V_MIN, V_MAX = 20.0, 50.0
A_MIN, A_MAX = -3.0, 3.0
W = np.deg2rad(20.0)
DT = 3.0
NO_THREATS = ThreatMap.build((), ())


def _limits(s: int) -> UavLimits:
    one = np.ones(s)
    return UavLimits(V_MIN * one, V_MAX * one, A_MIN * one, A_MAX * one, -W * one, W * one)


def _run(
    guidance: CaseGuidance,
    p: list[float] | np.ndarray,
    psi: float,
    v: float,
    dummy: list[float] | np.ndarray,
    threats: ThreatMap,
    dummy_vel: list[float] | None = None,
):
    pp = np.atleast_2d(np.asarray(p, float))
    dq = np.atleast_2d(np.asarray(dummy, float))
    dv = np.atleast_2d(np.asarray(dummy_vel if dummy_vel is not None else [0.0, 0.0, 0.0], float))
    return guidance(pp, np.array([psi]), np.array([v]), _limits(1), dq, dv, threats)


# ---- Appendix eq. 54-57: psi_a is the outward normal ---------------------------------------------


@pytest.mark.parametrize("yaw_deg", [0.0, 30.0, 75.0, -50.0, 120.0])
def test_psi_a_is_outward_normal_of_rotated_ellipse(yaw_deg: float) -> None:
    """For UAVs all around a rotated hill, psi_a (eq. 54-57) is the outward normal at p_i, the
    point where the line from the centre A(z) to the UAV meets the ellipse: parallel to
    P(z)^-1 (p_i - A) (positive dot product with the gradient), and a small step along it from
    p_i increases (p - A)^T P(z)^-1 (p - A)."""
    hill = HardThreat("h", (300.0, -200.0, 0.0), (900.0, 250.0, 1500.0), np.deg2rad(yaw_deg))
    threats = ThreatMap.build((hill,), ())
    z = 600.0
    ang = np.linspace(0.0, 2 * np.pi, 72, endpoint=False)
    radius = np.array([0.3, 1.0, 1.7, 4.0])
    rr, aa = np.meshgrid(radius, ang)
    pos = np.c_[
        300.0 + 900.0 * rr.ravel() * np.cos(aa.ravel()),
        -200.0 + 900.0 * rr.ravel() * np.sin(aa.ravel()),
        np.full(rr.size, z),
    ]
    psi_a = CaseGuidance._escape_heading(pos, threats, np.array([0]))
    centre, shape, valid = threats.cross_section(pos[:, 2])
    assert valid.all()
    p_inv = np.linalg.inv(shape[:, 0])
    d = pos[:, :2] - centre[:, 0]
    t = 1.0 / np.sqrt(np.einsum("si,sij,sj->s", d, p_inv, d))
    p_i = centre[:, 0] + t[:, None] * d  # boundary point on the ray A -> UAV
    np.testing.assert_allclose(
        np.einsum("si,sij,sj->s", p_i - centre[:, 0], p_inv, p_i - centre[:, 0]), 1.0
    )
    grad = 2.0 * np.einsum("sij,sj->si", p_inv, p_i - centre[:, 0])
    u = np.stack([np.cos(psi_a[:, 0]), np.sin(psi_a[:, 0])], -1)
    dots = np.sum(u * grad, -1)
    assert np.all(dots > 0.0)
    # a normal, not just outward: parallel to the gradient
    cos = dots / np.linalg.norm(grad, axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)
    step = p_i + 1.0 * u
    q = np.einsum("si,sij,sj->s", step - centre[:, 0], p_inv, step - centre[:, 0])
    assert np.all(q > 1.0)


# ---- Table 1, case by case -----------------------------------------------------------------------


def test_case1_cahr_empty_heads_psi_a_and_decelerates() -> None:
    """Case 1: a large hill close ahead -> V_a cap V_psi empty; head psi_a (closest reachable:
    the full-rate turn toward it, eq. 39) at V + a_min dt clipped to V_V (eq. 40)."""
    hill = HardThreat("h", (0.0, 0.0, 0.0), (1000.0, 1000.0, 2000.0))
    threats = ThreatMap.build((hill,), ())
    g = CaseGuidance(safety_filter=False)
    p = [-1100.0, 100.0, 500.0]
    out = _run(g, p, 0.0, 30.0, [3000.0, 0.0], threats)
    assert out.case[0] == 1
    psi_a = np.arctan2(100.0, -1100.0)  # outward normal of a circle: away from the centre
    assert abs(wrap_pi(psi_a - 0.0)) > np.pi / 2 + W * DT  # V_a and V_psi really are disjoint
    assert out.heading_rad[0] == pytest.approx(W * DT)  # turning left toward psi_a at full rate
    assert out.speed_mps[0] == pytest.approx(30.0 + A_MIN * DT)
    slow = _run(g, p, 0.0, 22.0, [3000.0, 0.0], threats)
    assert slow.case[0] == 1 and slow.speed_mps[0] == pytest.approx(V_MIN)  # clipped to V_V


def test_case1_turns_the_shorter_way_toward_psi_a() -> None:
    """Case 1 mirrored: with psi_a to the right of the nose the full-rate right turn is taken.

    (psi_a itself is never reachable in Case 1: psi_a in V_psi would make CAHR non-empty.)"""
    hill = HardThreat("h", (0.0, 0.0, 0.0), (1000.0, 1000.0, 2000.0))
    threats = ThreatMap.build((hill,), ())
    out = _run(
        CaseGuidance(safety_filter=False),
        [-1100.0, -100.0, 500.0],
        0.0,
        30.0,
        [3000.0, 0.0],
        threats,
    )
    assert out.case[0] == 1
    assert out.heading_rad[0] == pytest.approx(-W * DT)


def test_case2_soft_threat_ahead_heads_psi_min_and_decelerates() -> None:
    """Case 2: G >= G_TH at the look-ahead points (eq. 44-48) with -grad G pointing back ->
    TAHR empty; head psi_min within CAHR (= V_psi here), speed V + a_min dt."""
    sam = SoftThreat("sam", (300.0, 30.0), np.diag([300.0**2, 300.0**2]), intensity=5.0)
    threats = ThreatMap.build((), (sam,))
    g = CaseGuidance(g_th=1.1)
    out = _run(g, [0.0, 0.0, 500.0], 0.0, 30.0, [3000.0, 0.0], threats)
    assert out.case[0] == 2
    psi_min = np.arctan2(-30.0, -300.0)  # -grad G: straight away from the site
    assert abs(wrap_pi(psi_min)) > np.pi / 2 + W * DT
    assert out.heading_rad[0] == pytest.approx(-W * DT)  # toward psi_min (right turn)
    assert out.speed_mps[0] == pytest.approx(30.0 + A_MIN * DT)


@pytest.mark.parametrize(
    ("dummy", "v", "heading", "speed"),
    [
        ([2000.0, 500.0], 30.0, np.arctan2(500.0, 2000.0), 30.0 + A_MAX * DT),  # reachable
        ([-2000.0, 1200.0], 30.0, W * DT, 30.0 + A_MAX * DT),  # behind-left: clipped to V_psi
        ([-2000.0, -1200.0], 30.0, -W * DT, 30.0 + A_MAX * DT),  # behind-right
        ([2000.0, 0.0], 48.0, 0.0, V_MAX),  # speed clipped to V_max (eq. 40)
    ],
)
def test_case3_far_dummy_heads_for_it_and_accelerates(
    dummy: list[float], v: float, heading: float, speed: float
) -> None:
    """Case 3: r_s > r_TH -> head psi_c (eq. 43) clipped to V_psi;
    speed min(V + a_max dt, V_max)."""
    g = CaseGuidance()
    out = _run(g, [0.0, 0.0, 500.0], 0.0, v, dummy, NO_THREATS)
    assert np.hypot(*dummy) > g.r_th_m
    assert out.case[0] == 3
    assert out.heading_rad[0] == pytest.approx(heading, abs=1e-12)
    assert out.speed_mps[0] == pytest.approx(speed)


@pytest.mark.parametrize(("w_speed", "v"), [(25.0, 30.0), (0.0, 30.0), (60.0, 45.0)])
def test_case4_near_dummy_blends_heading_and_speed(w_speed: float, v: float) -> None:
    """Case 4: r_s <= r_TH -> heading atan2(alpha sin psi_c + beta sin psi_min, alpha cos psi_c +
    beta cos psi_min) and speed V + K_V dV + K_r r_s / dt (eq. 41-42) clipped to V_V (eq. 40)."""
    sam = SoftThreat("sam", (0.0, -1000.0), np.diag([1000.0**2, 1000.0**2]), intensity=0.5)
    threats = ThreatMap.build((), (sam,))
    alpha = 0.8
    g = CaseGuidance(alpha=alpha, g_th=alpha + 0.1)
    p = np.array([0.0, 0.0, 500.0])
    dummy = np.array([200.0, 100.0])
    out = _run(g, p, 0.0, v, dummy, threats, [w_speed, 0.0, 0.0])
    assert out.case[0] == 4
    psi_c = np.arctan2(100.0, 200.0)
    grad = threats.soft_grad(p[None, :2])[0]
    psi_min = np.arctan2(-grad[1], -grad[0])
    assert psi_min == pytest.approx(np.pi / 2)  # straight away from the site
    beta = 1 - alpha
    blend = np.arctan2(
        alpha * np.sin(psi_c) + beta * np.sin(psi_min),
        alpha * np.cos(psi_c) + beta * np.cos(psi_min),
    )
    assert out.heading_rad[0] == pytest.approx(blend, abs=1e-12)
    r_s = np.hypot(200.0, 100.0)
    raw = v + g.k_v * (w_speed - v) + g.k_r * r_s / DT
    lo, hi = max(v + A_MIN * DT, V_MIN), min(v + A_MAX * DT, V_MAX)
    assert out.speed_mps[0] == pytest.approx(np.clip(raw, lo, hi))


def test_case4_heading_clipped_to_reachable_range() -> None:
    """Case 4 with the blend behind the UAV: the command is the closest heading in V_psi."""
    g = CaseGuidance()
    out = _run(g, [0.0, 0.0, 500.0], 0.0, 30.0, [-150.0, 100.0], NO_THREATS)
    assert out.case[0] == 4
    assert out.heading_rad[0] == pytest.approx(W * DT)


# ---- invariants ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mission_threats() -> ThreatMap:
    return ThreatMap.from_mission(load_mission("missions/paper-4uav.yaml"))


@pytest.mark.parametrize("safety", [True, False])
def test_command_always_within_reachable_sets(mission_threats: ThreatMap, safety: bool) -> None:
    """Eq. 39-40: whatever the case, psi_cmd - psi is in [w_min dt, w_max dt] and the speed
    in V_V, for random states over the paper's threat field."""
    rng = np.random.default_rng(42)
    s = 300
    hc = mission_threats.hard_center_m
    lo, hi = hc[:, :2].min(0) - 3000.0, hc[:, :2].max(0) + 3000.0
    p = np.c_[rng.uniform(lo, hi, (s, 2)), rng.uniform(400.0, 1300.0, s)]
    psi = rng.uniform(-np.pi, np.pi, s)
    v = rng.uniform(V_MIN, V_MAX, s)
    dummy = p[:, :2] + rng.normal(0.0, 1500.0, (s, 2))
    dvel = np.c_[rng.uniform(-30.0, 30.0, (s, 2)), np.zeros(s)]
    g = CaseGuidance(safety_filter=safety)
    out = g(p, psi, v, _limits(s), dummy, dvel, mission_threats)
    turn = wrap_pi(out.heading_rad - psi)
    assert np.all(turn >= -W * DT - 1e-9) and np.all(turn <= W * DT + 1e-9)
    assert np.all(out.speed_mps >= np.maximum(v + A_MIN * DT, V_MIN) - 1e-9)
    assert np.all(out.speed_mps <= np.minimum(v + A_MAX * DT, V_MAX) + 1e-9)
    assert set(np.unique(out.case)) <= {1, 2, 3, 4}
    assert len(set(np.unique(out.case))) >= 2  # the sample really exercises several cases


def _fly(p: np.ndarray, psi: float, v: float, psi_cmd: float, t_end: float) -> np.ndarray:
    """Eq. 5 with the turn rate limit: turn at full rate onto psi_cmd, then straight."""
    h = 0.01
    xs = []
    x, y, hd = float(p[0]), float(p[1]), psi
    for _ in range(int(round(t_end / h))):
        err = float(wrap_pi(psi_cmd - hd))
        hd += float(np.clip(err, -W * h, W * h))
        x += v * np.cos(hd) * h
        y += v * np.sin(hd) * h
        xs.append((x, y, p[2]))
    return np.array(xs)


def _integrate(p: np.ndarray, psi: float, v: float, rate: float, d_psi: float, t: np.ndarray):
    """Eq. 5 integrated in small steps: turn at ``rate`` until the heading changed by d_psi,
    then straight; positions (T, 2) at the times t."""
    h = 2e-3
    x, y, turned = float(p[0]), float(p[1]), 0.0
    out, k = [], 0
    for i in range(1, int(round(t[-1] / h)) + 1):
        dpsi = float(np.clip(d_psi - turned, -abs(rate) * h, abs(rate) * h))
        # midpoint heading over the sub-step
        x += v * np.cos(psi + turned + 0.5 * dpsi) * h
        y += v * np.sin(psi + turned + 0.5 * dpsi) * h
        turned += dpsi
        if k < t.size and abs(i * h - t[k]) < 0.5 * h:
            out.append((x, y))
            k += 1
    return np.array(out)


def test_flown_paths_follow_the_kinematics() -> None:
    """The safety filter's sampled paths (turn at full rate onto each candidate heading, then
    straight) agree with eq. 5 integrated numerically: left, right, no turn, a turn longer than
    the horizon, and unequal left/right rate limits."""
    p = np.array([[100.0, -50.0, 500.0], [-3000.0, 2000.0, 800.0]])
    psi = np.array([0.3, -2.9])
    v = np.array([30.0, 42.0])
    w_min, w_max = np.array([-0.2, -0.15]), np.array([0.25, 0.15])
    delta = np.array([[0.6, -0.45, 0.0, 1e-8, 2.0], [-0.45, 0.3, -1e-7, 0.05, -1.2]])
    t = np.arange(0.5, 6.0 + 1e-9, 0.5)
    got = flown_paths(p, psi, v, delta, w_min, w_max, t)
    assert got.shape == (2, 5, t.size, 2)
    for s in range(2):
        for c in range(5):
            rate = w_max[s] if delta[s, c] >= 0 else w_min[s]
            ref = _integrate(p[s], psi[s], v[s], rate, delta[s, c], t)
            np.testing.assert_allclose(got[s, c], ref, atol=0.02)


def test_safety_filter_keeps_the_flown_path_clear() -> None:
    """Product change: with the dummy behind a hill the paper's Case 3 heads straight in
    (the hill is beyond the eq. 44-45 look-ahead); the filter picks a heading whose flown path
    over the horizon stays clear of the hill."""
    hill = HardThreat("h", (0.0, 0.0, 0.0), (1000.0, 1000.0, 2000.0))
    threats = ThreatMap.build((hill,), ())
    p = np.array([-1250.0, 0.0, 500.0])
    v = 30.0
    paper = _run(CaseGuidance(safety_filter=False), p, 0.0, v, [3000.0, 0.0], threats)
    assert paper.case[0] == 3 and paper.heading_rad[0] == pytest.approx(0.0)
    g = CaseGuidance(safety_filter=True)
    bad = _fly(p, 0.0, v + A_MAX * DT, 0.0, g.horizon_s + 6.0)
    assert threats.inside_hard(bad).any()  # the paper's command does hit the hill
    out = _run(g, p, 0.0, v, [3000.0, 0.0], threats)
    assert not out.unsafe[0]
    assert abs(out.heading_rad[0]) > 1e-3
    for speed in (v, out.speed_mps[0]):
        path = _fly(p, 0.0, speed, out.heading_rad[0], g.horizon_s)
        assert not threats.inside_hard(path).any()
        assert np.all(threats.hard_f(path) < 0.0)


def test_inactive_uavs_get_nan_and_case_0() -> None:
    """Inactive UAVs get no command: NaN heading and speed, case 0; the others are unaffected."""
    g = CaseGuidance()
    p = np.array([[0.0, 0.0, 500.0], [100.0, 0.0, 700.0], [200.0, 0.0, 900.0]])
    dummy = np.array([[2000.0, 0.0], [2000.0, 0.0], [np.nan, np.nan]])
    args = (p, np.zeros(3), np.full(3, 30.0), _limits(3), dummy, np.zeros((3, 3)), NO_THREATS)
    out = g(*args, active=np.array([True, False, True]))
    assert np.isnan(out.heading_rad[1]) and np.isnan(out.speed_mps[1]) and out.case[1] == 0
    assert np.isfinite(out.heading_rad[[0, 2]]).all() and np.isfinite(out.speed_mps[[0, 2]]).all()
    assert out.case[0] == 3
    all_on = g(*args)
    assert out.heading_rad[0] == all_on.heading_rad[0]
    assert out.speed_mps[2] == pytest.approx(30.0)  # no task: holds speed


def test_safe_heading_pieces_shared_with_the_ring() -> None:
    """keep_safe: admissible and clear, else any clear heading, else the least penetrating;
    closest_admissible: the admissible candidate nearest the desired heading, or the desired
    heading itself where it is reachable and its neighbour admissible."""
    from gcs.pipeline.case_guidance import _TurnGrid, closest_admissible, keep_safe

    adm = np.array([[True, True, False], [True, False, False], [True, True, True]])
    pen = np.array([[0.5, -1.0, -1.0], [0.2, -0.5, 0.3], [0.4, 0.1, 0.1]])
    choice, unsafe = keep_safe(adm, pen)
    np.testing.assert_array_equal(
        choice, [[False, True, False], [False, True, False], [False, True, True]]
    )
    np.testing.assert_array_equal(unsafe, [False, False, True])
    delta = np.tile(np.array([-0.2, 0.0, 0.2]), (2, 1))
    grid = _TurnGrid(delta, np.full(2, -0.2), np.full(2, 0.2), np.full(2, 0.2), delta, delta)
    psi = np.array([1.0, 1.0])
    cand = psi[:, None] + delta
    adm2 = np.array([[True, True, True], [True, False, False]])
    heading, change, idx, exact = closest_admissible(
        psi, cand, delta, adm2, np.array([1.15, 1.15]), grid
    )
    np.testing.assert_allclose(heading, [1.15, 0.8])  # exact where reachable; else nearest
    np.testing.assert_allclose(change, [0.15, -0.2])
    np.testing.assert_array_equal(idx, [2, 0])
    np.testing.assert_array_equal(exact, [True, False])
