"""The recursive tracker, its estimate gate, re-acquisition and clutter-aware association."""

from __future__ import annotations

import numpy as np

from gcs.pipeline.anlse import Anlse, AssociatedBearings
from gcs.pipeline.association import SequentialAssociator, in_regard_probability
from gcs.pipeline.bearings import bearing
from gcs.pipeline.estimate_gate import EstimateGate
from gcs.pipeline.reacquire import RayReacquirer
from gcs.pipeline.tracker import (
    COASTING,
    CONFIRMED,
    LOST,
    TENTATIVE,
    BearingTracker,
    surface_fix,
)
from gcs.threats import ThreatMap
from gcs.types import BearingScan

SIG = np.deg2rad(1.0)


def _bearings(sensors: np.ndarray, target: np.ndarray, rng: np.random.Generator | None = None):
    """AssociatedBearings (1, J) of ``target`` (3,) from ``sensors`` (J, 3), noisy with rng."""
    az, el = bearing(sensors, target[None, :])
    if rng is not None:
        az = az + SIG * rng.standard_normal(az.shape)
        el = el + SIG * rng.standard_normal(el.shape)
    j = sensors.shape[0]
    return AssociatedBearings(
        sensors[None],
        az[None],
        el[None],
        np.full((1, j), SIG),
        np.full((1, j), SIG),
        np.ones((1, j), bool),
    )


def _nofix(n: int = 1):
    return np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan), np.zeros(n, bool)


def _started(trk: BearingTracker, at: np.ndarray, sigma2_m2: float = 100.0):
    """A track started at ``at`` (3,) at t = 0 by two agreeing fixes (a tentative track starts
    only when a second fix confirms the first, :mod:`gcs.pipeline.initiation`)."""
    st = trk.start(at[None])
    none = _bearings(np.zeros((0, 3)), np.zeros(3))
    for _ in range(2):
        st, upd = trk.step(
            st, trk.predict(st, 0.0), 0.0, none, at[None], np.eye(3)[None] * sigma2_m2,
            np.array([True]),
        )  # fmt: skip
    assert upd[0] and st.status[0] == CONFIRMED
    return st


def test_track_initiates_from_a_fix_and_then_follows_one_bearing_per_step() -> None:
    """A constant-velocity target: initiated by a fix, then one bearing per step (alternating
    sensors) keeps the track within tens of metres, velocity included."""
    rng = np.random.default_rng(3)
    trk = BearingTracker()
    st = trk.start(np.array([[900.0, 900.0, 0.0]]))
    assert st.status[0] == TENTATIVE
    sensors = np.array([[0.0, -800.0, 800.0], [800.0, 0.0, 1000.0]])
    v = np.array([4.0, 2.0, 0.0])
    p0 = np.array([1000.0, 1000.0, 0.0])
    # initiation: the fix from the first scan's two bearings is only a candidate; the next
    # scan's fix, within the target's reach of it, starts the track there
    fix = p0 + np.array([15.0, -10.0, 0.0])
    pred = trk.predict(st, 0.0)
    st, upd = trk.step(
        st,
        pred,
        0.0,
        _bearings(sensors, p0, rng),
        fix[None],
        np.eye(3)[None] * 400.0,
        np.array([True]),
    )
    assert not upd[0] and st.status[0] == TENTATIVE
    assert np.allclose(st.candidate_m[0], fix)
    fix = p0 + v * 3.0 + np.array([-10.0, 12.0, 0.0])
    st, upd = trk.step(
        st,
        trk.predict(st, 3.0),
        3.0,
        _bearings(sensors, p0 + v * 3.0, rng),
        fix[None],
        np.eye(3)[None] * 400.0,
        np.array([True]),
    )
    assert upd[0] and st.status[0] == CONFIRMED
    assert np.linalg.norm(st.x[0, :2] - fix[:2]) < 1.0
    assert np.isnan(st.candidate_m).all()
    errs = []
    for k in range(2, 60):
        t = 3.0 * k
        p = p0 + v * t
        pred = trk.predict(st, t)
        z = _bearings(sensors[k % 2 : k % 2 + 1], p, rng)  # one bearing only
        st, upd = trk.step(st, pred, t, z, *_nofix())
        assert upd[0]
        errs.append(np.linalg.norm(st.x[0, :2] - p[:2]))
    assert np.median(errs[20:]) < 60.0, np.median(errs[20:])  # measured 39 m (1 deg, 1.5 km)
    assert np.linalg.norm(st.x[0, 3:5] - v[:2]) < 3.0


def test_iekf_beats_a_single_linearisation_from_a_wide_prior_with_the_guard() -> None:
    """Prior 2 km off with sigma 1.5 km: starting the iteration at the fix (the guard) lands
    within metres of the truth; one linearisation at the prior mean lands hundreds off."""
    trk = BearingTracker()
    truth = np.array([2000.0, 0.0, 0.0])
    sensors = np.array([[-1500.0, -1500.0, 1000.0], [2500.0, -1500.0, 800.0], [600, 1500, 900]])
    z = _bearings(sensors, truth)
    cov = np.diag([1500.0**2, 1500.0**2, 100.0, 100.0, 100.0])[None]
    xp = np.zeros((1, 5))
    x0 = xp.copy()
    x0[0, :3] = truth + np.array([5.0, -5.0, 0.0])  # the fix
    x, _, nis = trk._iekf(xp, cov, x0, z)
    assert np.linalg.norm(x[0, :3] - truth) < 5.0
    assert nis[0] < 1.0
    # the same update linearised once at the (wide, wrong) prior mean lands far off
    one = BearingTracker(iterations=1)._iekf(xp, cov, xp.copy(), z)[0]
    assert np.linalg.norm(one[0, :3] - truth) > 200.0  # measured 358 m
    # and the five-iteration filter from the wrong mean still gets there (a clean geometry)
    five = trk._iekf(xp, cov, xp.copy(), z)[0]
    assert np.linalg.norm(five[0, :3] - truth) < 5.0


def test_uncertainty_is_capped_by_the_reach_and_a_far_track_is_lost_and_gives_no_estimate() -> None:
    trk = BearingTracker()
    gate = EstimateGate()
    st = _started(trk, np.zeros(3))
    sig0 = st.horizontal_sigma_m[0]
    for t in (30.0, 300.0, 900.0):
        p = trk.predict(st, t)
        assert p.uncertainty_m[0] <= (sig0 + trk.speed_max_mps * t) / np.sqrt(2.0) + 1e-6
    # unseen for 15 s: coasting; for 600 s: lost, no estimate, still predicted
    empty = AssociatedBearings(
        np.zeros((1, 0, 3)), np.zeros((1, 0)), np.zeros((1, 0)), np.ones((1, 0)),
        np.ones((1, 0)), np.zeros((1, 0), bool),
    )  # fmt: skip
    s60, _ = trk.step(st, trk.predict(st, 15.0), 15.0, empty, *_nofix())
    assert s60.status[0] == COASTING
    s600, _ = trk.step(st, trk.predict(st, 600.0), 600.0, empty, *_nofix())
    assert s600.status[0] == LOST
    est = gate.estimate(s600.x[:, :3], s600.horizontal_sigma_m, s600.status != TENTATIVE)
    assert np.isnan(est).all()
    est60 = gate.estimate(s60.x[:, :3], s60.horizontal_sigma_m, s60.status != TENTATIVE)
    assert np.isfinite(est60).all()


def test_quality_score_declares_a_track_lost_that_gets_nothing_it_expects() -> None:
    trk = BearingTracker()
    st = _started(trk, np.zeros(3))
    empty = AssociatedBearings(
        np.zeros((1, 0, 3)), np.zeros((1, 0)), np.zeros((1, 0)), np.ones((1, 0)),
        np.ones((1, 0)), np.zeros((1, 0), bool),
    )  # fmt: skip
    statuses = []
    for k in range(1, 6):
        t = 3.0 * k
        st, _ = trk.step(st, trk.predict(st, t), t, empty, *_nofix(), np.array([3.0]))
        statuses.append(int(st.status[0]))
    # three sensors expected to see it, none did: lost within two steps
    assert LOST in statuses[:2], statuses
    # with nothing expected (hidden), the same silence only coasts
    st2 = _started(trk, np.zeros(3))
    for k in range(1, 6):
        st2, _ = trk.step(
            st2, trk.predict(st2, 3.0 * k), 3.0 * k, empty, *_nofix(), np.array([0.05])
        )
    assert st2.status[0] == COASTING


def test_fix_chi2_tells_one_point_from_crossing_false_rays() -> None:
    sensors = np.array([[0.0, 0.0, 1000.0], [3000.0, 0.0, 800.0]])
    target = np.array([1500.0, 2000.0, 0.0])
    good = _bearings(sensors, target)
    assert surface_fix(good, target[None], np.zeros(1), 10.0)[2][0] < 1e-6
    # the second sensor's elevation from a point 300 m higher: the rays cross (azimuths agree)
    # but their elevations disagree on the height
    bad_el = bearing(sensors[1:], (target + [0, 0, 300.0])[None])[1]
    bad = AssociatedBearings(
        good.sensor_m, good.azimuth_rad, np.array([[good.elevation_rad[0, 0], bad_el[0]]]),
        good.sigma_az_rad, good.sigma_el_rad, good.mask,
    )  # fmt: skip
    assert surface_fix(bad, target[None], np.zeros(1), 10.0)[2][0] > EstimateGate().max_fix_chi2


def test_a_fix_of_nearly_parallel_rays_is_refined_onto_the_surface() -> None:
    """Two sensors in line with a surface target (both look south along x = 0; the geometry of
    missions/hard-clutter.yaml, seed 100005, t = 6 s). (1) The far sensor's true ray and a false
    ray of the near one nearly meet 156 m up, 1.8 km from the target: the free-height fix sits
    there and the old consistency check passed it; a track started there took that height with
    a small sigma and then refused every fix on the ground. Refined on the surface, the fix is
    on the ground (and, two 1-degree bearings being ambiguous in range here, still far: later
    bearings must tell, which they can only with the right height). (2) True rays with
    elevations 2 and 0.5 deg off: from a start far along the rays the refined fix lands within a
    few hundred metres, on the ground, its covariance covering the truth."""
    gate = EstimateGate()
    sensors = np.array([[90.0, 5820.0, 500.0], [330.0, 16060.0, 1250.0]])
    target = np.array([60.0, 3980.0, 0.0])
    ghost = np.array([295.0, 5797.0, 156.0])
    az_t, el_t = bearing(sensors[1:], target[None])
    az_f, el_f = bearing(sensors[:1], ghost[None])
    az_g = bearing(sensors[1:], ghost[None])[0]
    # the far sensor's ray passes the ghost 1.1 sigma off in azimuth: the rays nearly meet
    assert abs(az_g[0] - az_t[0]) < 1.2 * SIG
    bad = AssociatedBearings(
        sensors[None], np.array([[az_f[0], az_t[0]]]), np.array([[el_f[0], el_t[0]]]),
        np.full((1, 2), SIG), np.full((1, 2), SIG), np.ones((1, 2), bool),
    )  # fmt: skip
    free = Anlse()(bad).position_m
    assert free[0, 2] > 100.0 and np.linalg.norm(free[0, :2] - target[:2]) > 1000.0, free
    # the old check (free height: chi^2 of the bearings alone) let it through
    assert surface_fix(bad, free, np.zeros(1), 1e6)[2][0] < gate.max_fix_chi2
    p, _, chi = surface_fix(bad, free, np.zeros(1), 20.0)
    assert abs(p[0, 2]) < 20.0, p  # measured 4 m

    z = _bearings(sensors, target)
    z = AssociatedBearings(
        z.sensor_m, z.azimuth_rad, z.elevation_rad + np.deg2rad([[-2.0, -0.5]]),
        z.sigma_az_rad, z.sigma_el_rad, z.mask,
    )  # fmt: skip
    for start in (Anlse()(z).position_m, ghost[None]):
        p, cov, chi = surface_fix(z, start, np.zeros(1), 20.0)
        err = np.linalg.norm(p[0, :2] - target[:2])
        assert err < 400.0, (start, p)  # measured 223 m
        assert abs(p[0, 2]) < 20.0
        assert chi[0] < gate.max_fix_chi2
        assert err < 3.0 * np.sqrt(cov[0, 0, 0] + cov[0, 1, 1])
    # one bearing only: no fix
    p, _, chi = surface_fix(_bearings(sensors[:1], target), target[None], np.zeros(1), 20.0)
    assert np.isnan(p).all() and np.isnan(chi).all()


def test_a_dragged_up_height_returns_to_the_surface_and_its_fixes_are_accepted() -> None:
    """A track whose height bearings once dragged 350 m up (sigma 8 m): coasting, its height
    decays towards the surface with the Gauss-Markov model, its sigma bounded by the surface's;
    lost, its predicted height is the surface's, so the gate accepts a fix on the ground (the
    random-walk height refused every one) and re-initiation starts from the surface."""
    from dataclasses import replace

    trk = BearingTracker()
    gate = EstimateGate()
    st = _started(trk, np.zeros(3))
    cov = st.cov.copy()
    cov[0, 2, 2] = 8.0**2
    up = replace(st, x=np.array([[0.0, 0.0, 350.0, 0.0, 0.0]]), cov=cov)
    # coasting 150 s: the offset decays by exp(-150 / tau), the sigma stays below the surface's
    p = trk.predict(up, 150.0)
    assert np.isclose(p.position_m[0, 2], 350.0 * np.exp(-150.0 / trk.surface_tau_s))
    assert np.sqrt(p.cov[0, 2, 2]) <= trk.surface_sigma_m + 1e-9
    # lost: the prediction's height is the surface's; a fix on the ground passes the gate
    lost = replace(up, status=np.array([LOST]))
    t = 60.0
    pred = trk.predict(lost, t)
    z_sig = np.sqrt(pred.cov[:, 2, 2])
    assert pred.position_m[0, 2] == 0.0 and np.isclose(z_sig[0], trk.surface_sigma_m)
    fix = np.array([[150.0, -80.0, 3.0]])
    ok = gate.plausible(fix, np.array([30.0]), pred.position_m, pred.uncertainty_m, None, z_sig)
    assert ok[0]
    # the same fix against the dragged-up height (what the random-walk track kept): refused
    assert not gate.plausible(fix, np.array([30.0]), up.x[:, :3], pred.uncertainty_m, None,
                              np.array([8.0]))[0]  # fmt: skip
    wide = replace(pred, uncertainty_m=np.array([1500.0]))  # lost: past lost_unc_m
    st2, upd = trk.step(lost, wide, t, _bearings(np.zeros((0, 3)), np.zeros(3)), fix,
                        np.diag([400.0, 400.0, 100.0])[None], ok)  # fmt: skip
    assert upd[0] and abs(st2.x[0, 2] - 1.5) < 5.0, st2.x


def test_a_lost_tracks_gate_covers_its_reach_not_only_its_coast() -> None:
    """A track last updated at the origin believing 40 m/s east; the target turned north there
    (a waypoint turn under weak detection) and the track was lost. 200 s on, its mean has
    coasted 8 km east and the target is 8 km north: still inside the reach disc about the last
    update (45 m/s x 200 s), so the plausibility gate about the prediction must hold it (the
    gate about the coast alone, its CV spread a few hundred metres, lost such targets for
    good: missions/hard-weak.yaml, 2 deg, seed 100004)."""
    from dataclasses import replace

    trk = BearingTracker()
    gate = EstimateGate()
    st = _started(trk, np.zeros(3))
    cov = np.diag([100.0, 100.0, 100.0, 4.0, 4.0])[None]  # a confident (wrong) velocity
    st = replace(st, x=np.array([[0.0, 0.0, 0.0, 40.0, 0.0]]), cov=cov)
    t = 200.0
    truth = np.array([[0.0, 8000.0, 0.0]])
    coasting = trk.predict(st, t)
    r_coast = gate.radius_m(coasting.uncertainty_m)[0]
    assert np.linalg.norm(truth[0, :2] - coasting.position_m[0, :2]) > r_coast  # the old gate
    lost = trk.predict(replace(st, status=np.array([LOST])), t)
    assert np.allclose(lost.position_m[0, :2], [8000.0, 0.0])  # the mean still coasts
    ok = gate.plausible(truth, np.array([50.0]), lost.position_m, lost.uncertainty_m)
    assert ok[0], (lost.uncertainty_m, gate.radius_m(lost.uncertainty_m))
    # and the widening is what the reach and the coast say, not more
    reach = (st.last_sigma_m[0] + trk.speed_max_mps * t) / np.sqrt(2.0)
    assert np.isclose(lost.uncertainty_m[0], np.hypot(reach, 40.0 * t))


def test_gate_refuses_far_wide_inconsistent_or_off_height_fixes() -> None:
    g = EstimateGate(gate_m=600.0, n_sigma=3.0, max_fix_sigma_m=400.0)
    pred = np.zeros((5, 3))
    fix = np.array([[500, 0, 0], [2000, 0, 0], [100, 0, 0], [100, 0, 0], [100, 0, 900.0]])
    sig = np.array([50.0, 50.0, 500.0, 50.0, 50.0])
    chi = np.array([1.0, 1.0, 1.0, 20.0, 1.0])
    ok = g.plausible(fix, sig, pred, np.full(5, 100.0), chi, np.full(5, 30.0))
    assert ok.tolist() == [True, False, False, False, False]


def test_reacquirer_finds_the_consistent_rays_among_false_ones() -> None:
    rng = np.random.default_rng(0)
    sensors = np.array([[0.0, 0.0, 800.0], [4000.0, 0.0, 1000.0], [2000.0, 4000.0, 1200.0]])
    target = np.array([2000.0, 1500.0, 0.0])
    rows = []
    truth_rows = []
    for j, s in enumerate(sensors):
        az, el = bearing(s[None], target[None])
        truth_rows.append(len(rows))
        rows.append([*s, az[0] + 0.3 * SIG, el[0] - 0.3 * SIG, SIG, SIG, j])
        for _ in range(3):  # false detections, some pointing near the target's area
            rows.append([*s, az[0] + rng.uniform(-0.3, 0.3), rng.uniform(-1.2, -0.1), SIG,
                         SIG, j])  # fmt: skip
    det = np.array(rows)
    z, used = RayReacquirer()(
        det, np.ones(len(det), bool), np.array([0]), np.array([[2600.0, 1000.0, 0.0]]),
        np.array([2500.0]),
    )  # fmt: skip
    assert sorted(used[0][used[0] >= 0].tolist()) == truth_rows
    assert z.mask.sum() == 3


def test_reacquirer_keeps_rays_of_a_target_behind_sensors_inside_the_gate() -> None:
    """missions/hard-weak.yaml, 2 deg, seed 100004: a lost track's followers fly about its
    coasted prediction, inside its (reach) gate disc, and the target is behind them. The
    azimuth window arcsin(min(1, R / h)) stopped at 90 degrees about the bearing to the
    prediction, so both followers' true rays (fixes 58-104 m from the truth) were thrown out at
    264, 273 and 294 s, and by 585 s the target was 10 km away, its two rays 2 degrees apart.
    A sensor inside the disc can see the target in any direction: the window is the circle."""
    sensors = np.array([[500.0, 0.0, 500.0], [900.0, 400.0, 750.0]])
    pred = np.array([[0.0, 0.0, 0.0]])
    target = np.array([3000.0, -300.0, 0.0])  # east of the sensors, the prediction west
    rows = []
    for j, sen in enumerate(sensors):
        az, el = bearing(sen[None], target[None])
        rows.append([*sen, az[0] + 0.5 * SIG, el[0] - 0.5 * SIG, 2 * SIG, 2 * SIG, j])
        # the bearing to the prediction is ~180 deg from the target's: outside the old window
        az_p = bearing(sen[None], pred)[0][0]
        assert abs(np.angle(np.exp(1j * (az[0] - az_p)))) > np.pi / 2 + 6 * SIG
    det = np.array(rows)
    z, used = RayReacquirer()(
        det, np.ones(2, bool), np.array([0]), pred, np.array([5000.0])
    )  # fmt: skip
    assert sorted(used[0][used[0] >= 0].tolist()) == [0, 1]
    fix = Anlse()(z).position_m
    assert np.linalg.norm(fix[0, :2] - target[:2]) < 150.0, fix


def test_a_tentative_track_starts_on_two_agreeing_fixes_not_on_one_ghost() -> None:
    """A tentative track's first fix is a candidate: a second fix within the target's reach of
    it (n sigma of both, plus v_max dt) starts the track; a fix elsewhere (a ghost of clutter
    and nearly parallel rays, missions/hard-weak.yaml seed 100005: 2.8 km off, sigma 96 m)
    replaces the candidate and starts nothing; a candidate older than the window is replaced.
    A lost track is re-acquired by its first accepted fix (under Pd 0.5 its fixes are rare)."""
    from dataclasses import replace

    trk = BearingTracker()
    none = _bearings(np.zeros((0, 3)), np.zeros(3))
    c = np.eye(3)[None] * 100.0**2
    ok = np.array([True])
    st = trk.start(np.array([[0.0, 0.0, 0.0]]))
    ghost = np.array([[2800.0, 500.0, 0.0]])
    st, upd = trk.step(st, trk.predict(st, 3.0), 3.0, none, ghost, c, ok)
    assert not upd[0] and st.status[0] == TENTATIVE
    true_fix = np.array([[30.0, -20.0, 0.0]])
    st, upd = trk.step(st, trk.predict(st, 6.0), 6.0, none, true_fix, c, ok)
    assert not upd[0] and st.status[0] == TENTATIVE  # 2.8 km from the ghost: no agreement
    assert np.allclose(st.candidate_m, true_fix)
    nxt = true_fix + np.array([[60.0, 40.0, 0.0]])  # 3 s on, within the reach
    st1, upd = trk.step(st, trk.predict(st, 9.0), 9.0, none, nxt, c, ok)
    assert upd[0] and st1.status[0] == CONFIRMED
    assert np.linalg.norm(st1.x[0, :2] - nxt[0, :2]) < 1.0
    # the same fix after the window: a new candidate only
    late = 6.0 + trk.initiation_window_s + 3.0
    st2, upd = trk.step(st, trk.predict(st, late), late, none, nxt, c, ok)
    assert not upd[0] and st2.status[0] == TENTATIVE and st2.candidate_time_s[0] == late
    # one fix starts a track with initiation_fixes=1 (the behaviour before)
    one = BearingTracker(initiation_fixes=1)
    s1 = one.start(np.array([[0.0, 0.0, 0.0]]))
    s1, upd = one.step(s1, one.predict(s1, 3.0), 3.0, none, ghost, c, ok)
    assert upd[0] and s1.status[0] == CONFIRMED
    # a lost track: re-acquired by its first accepted fix
    lost = replace(st1, status=np.array([LOST]))
    wide = replace(trk.predict(lost, 60.0), uncertainty_m=np.array([1500.0]))
    fix = np.array([[900.0, 700.0, 0.0]])
    st3, upd = trk.step(lost, wide, 60.0, none, fix, c, ok)
    assert upd[0] and st3.status[0] == CONFIRMED


def _scan(i: int, sensor: np.ndarray, points: list[np.ndarray], extra_az: float = 0.0):
    az, el = bearing(sensor[None], np.array(points))
    return BearingScan(
        i, 0.0, sensor, az[0] + extra_az, el[0], np.full(len(points), SIG),
        np.full(len(points), SIG),
    )  # fmt: skip


def test_clutter_density_decides_between_a_weak_detection_and_a_miss() -> None:
    """A detection 4 sigma off the prediction: taken when false detections are rare, left as
    clutter when they are dense (the likelihood ratio of the costs)."""
    sensor = np.array([0.0, 0.0, 1000.0])
    target = np.array([3000.0, 0.0, 0.0])
    scan = _scan(0, sensor, [target], extra_az=4.0 * SIG)
    assoc = SequentialAssociator(gate_sigma=5.0)
    tm = ThreatMap.build((), ())
    args = ((scan,), target[None], np.array([1.0]), np.array([70e3]), tm)
    rare = assoc(*args, clutter_density=np.array([1e-3]))
    dense = assoc(*args, clutter_density=np.array([1e3]))
    assert rare.bearings.count[0] == 1 and rare.assigned_to.tolist() == [0]
    assert dense.bearings.count[0] == 0 and dense.assigned_to.tolist() == [-1]
    assert rare.expected_detections[0] > 0.9


def test_a_sensor_beyond_its_reach_is_not_expected_to_detect() -> None:
    """Two sensors with a constant Pd 0.5 and a 15 km field of regard, one 5 km from the
    prediction, one 20 km: only the near one counts towards the expected detections (the
    quality score compares); without the field of regard both did (missions/hard-weak.yaml:
    2 of 4 sensors beyond 15 km, 2 expected where at most 1 could come, held tracks declared
    lost every few steps). A prediction straddling the edge counts by the chance it is
    inside."""
    tm = ThreatMap.build((), ())
    target = np.array([0.0, 0.0, 0.0])
    near, far = np.array([5000.0, 0.0, 1000.0]), np.array([0.0, 20000.0, 1000.0])
    scans = (_scan(0, near, [target]), _scan(1, far, [target]))
    scans = (scans[0], BearingScan(1, 0.0, far, *[np.array([0.3])] * 2,
                                   np.array([SIG]), np.array([SIG])))  # fmt: skip
    assoc = SequentialAssociator()
    args = (scans, target[None], np.array([50.0]), np.array([70e3, 70e3]), tm)
    kw = dict(clutter_density=np.array([0.1, 0.1]), p_detect=np.array([0.5, 0.5]))
    regard = np.array([[15e3, -np.pi / 2, np.pi / 2]] * 2)
    without = assoc(*args, **kw)
    with_for = assoc(*args, **kw, field_of_regard=regard)
    assert np.isclose(without.expected_detections[0], 1.0)
    assert np.isclose(with_for.expected_detections[0], 0.5, atol=2e-3)  # Pd floor 1e-3
    assert with_for.bearings.count[0] == 1  # the near sensor's detection is still taken
    # at the edge (prediction 15 km from the sensor, sigma 2 km): half a chance
    edge = np.array([0.0, 20000.0 - np.sqrt(15e3**2 - 1000.0**2), 0.0])
    p = in_regard_probability(far[None], edge[None], np.array([2000.0]), regard[:1])
    assert np.isclose(p[0, 0], 0.5, atol=0.01), p
    # an elevation band: a target above a downward-looking sensor's band is not expected
    band = np.array([[np.inf, -np.pi / 2, 0.0]])
    below = in_regard_probability(near[None], target[None], np.array([50.0]), band)
    above = in_regard_probability(near[None], (target + [0, 0, 3000.0])[None],
                                  np.array([50.0]), band)  # fmt: skip
    assert below[0, 0] > 0.99 and above[0, 0] < 0.01
