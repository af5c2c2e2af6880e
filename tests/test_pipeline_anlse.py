"""ANLSE (Sec. III-B, eq. 14-21): triangulation, Gauss-Newton, the eq. 19/20 averages.

Frame: local ENU metres; azimuth CCW from +x (east), elevation up (eq. 11).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gcs.pipeline.anlse import Anlse, AssociatedBearings, triangulate_pairs
from gcs.pipeline.bearings import bearing

TARGET = np.array([1200.0, 800.0, 0.0])
SENSORS = np.array(
    [
        [0.0, 0.0, 500.0],
        [2500.0, 0.0, 750.0],
        [2600.0, 2200.0, 1000.0],
        [-300.0, 2000.0, 1250.0],
        [1200.0, -1500.0, 600.0],
    ]
)


def _bearings(
    sensors: np.ndarray,
    target: np.ndarray,
    sigma: float = 0.0,
    rng: np.random.Generator | None = None,
    mask: np.ndarray | None = None,
) -> AssociatedBearings:
    """One target's J-tuple (eq. 14) seen from ``sensors``, optional Gaussian noise (eq. 11)."""
    az, el = bearing(sensors, target[None, :])
    if sigma > 0.0:
        assert rng is not None
        az = az + rng.normal(0.0, sigma, az.shape)
        el = el + rng.normal(0.0, sigma, el.shape)
    j = sensors.shape[0]
    m = np.ones(j, bool) if mask is None else np.asarray(mask, bool)
    sig = np.full(j, sigma if sigma > 0 else 1e-6)
    return AssociatedBearings(
        sensors[None].astype(float), az[None], el[None], sig[None], sig[None].copy(), m[None]
    )


def _pairs(j: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(j, 1)


# ---- eq. 15-17: two-ray triangulation ------------------------------------------------------------


def test_triangulation_exact_on_noise_free_bearings() -> None:
    """Eq. 15-17: every pair of exact bearings meets at the target (x, y from eq. 15-16, z 17)."""
    z = _bearings(SENSORS, TARGET)
    ii, jj = _pairs(len(SENSORS))
    pts, usable, _ = triangulate_pairs(z, ii, jj)
    assert usable.all()
    np.testing.assert_allclose(pts[0], np.broadcast_to(TARGET, pts[0].shape), atol=1e-6)


@pytest.mark.parametrize("az_deg", [90.0, -90.0, 89.9999, -89.9999])
def test_triangulation_exact_near_plus_minus_90_deg(az_deg: float) -> None:
    """Eq. 15's tan form is singular at theta = +-90 deg; the vector form must stay exact."""
    a = np.deg2rad(az_deg)
    s1 = np.array([100.0, 50.0, 400.0])
    target = s1 + np.array([1500.0 * np.cos(a), 1500.0 * np.sin(a), -400.0])
    target[2] = 0.0
    s2 = np.array([target[0] + 1300.0, target[1] - np.sign(az_deg) * 700.0, 900.0])
    sensors = np.stack([s1, s2])
    z = _bearings(sensors, target)
    assert abs(np.rad2deg(z.azimuth_rad[0, 0]) - az_deg) < 1e-6
    pts, usable, _ = triangulate_pairs(z, *_pairs(2))
    assert usable.all()
    np.testing.assert_allclose(pts[0, 0], target, atol=1e-6)
    # and the same with the singular ray second in the pair
    z_rev = _bearings(sensors[::-1].copy(), target)
    pts_r, usable_r, _ = triangulate_pairs(z_rev, *_pairs(2))
    assert usable_r.all()
    np.testing.assert_allclose(pts_r[0, 0], target, atol=1e-6)


def test_triangulation_collinear_sensors_different_altitudes() -> None:
    """Sensors in line with the target: eq. 15 has no solution (parallel horizontal rays), but
    the elevations fix the range; the 3-D closest-approach fallback recovers the target."""
    target = np.array([1500.0, 300.0, 0.0])
    d = np.array([np.cos(0.3), np.sin(0.3)])
    s1 = np.r_[target[:2] - 1000.0 * d, 400.0]
    s2 = np.r_[target[:2] - 1800.0 * d, 1200.0]
    z = _bearings(np.stack([s1, s2]), target)
    assert abs(z.azimuth_rad[0, 0] - z.azimuth_rad[0, 1]) < 1e-12  # parallel in the plane
    pts, usable, _ = triangulate_pairs(z, *_pairs(2))
    assert usable.all()
    np.testing.assert_allclose(pts[0, 0], target, atol=1e-6)
    # the full estimator too (eq. 18 is well posed: the elevations separate range and height)
    res = Anlse()(z)
    np.testing.assert_allclose(res.position_m[0], target, atol=1e-3)


def test_triangulation_rejects_rays_behind_a_sensor() -> None:
    """Eq. 15-17 intersect lines; a crossing behind a sensor is no target (not usable)."""
    s = np.array([[0.0, 0.0, 500.0], [1000.0, 0.0, 500.0]])
    # both look away from each other: the lines cross behind both sensors
    az = np.array([[np.deg2rad(135.0), np.deg2rad(45.0)]])
    z = AssociatedBearings(
        s[None],
        az,
        np.full((1, 2), -0.1),
        np.full((1, 2), 0.01),
        np.full((1, 2), 0.01),
        np.ones((1, 2), bool),
    )
    _, usable, _ = triangulate_pairs(z, *_pairs(2))
    assert not usable.any()
    assert np.isnan(Anlse()(z).position_m).all()


# ---- eq. 18: Gauss-Newton ------------------------------------------------------------------------


def test_gauss_newton_converges_from_perturbed_start() -> None:
    """Eq. 18 with exact bearings converges to the truth from points hundreds of metres off."""
    rng = np.random.default_rng(3)
    z = _bearings(SENSORS, TARGET)
    n_runs = 8
    init = TARGET + rng.normal(0.0, 250.0, (1, n_runs, 3))
    est = Anlse(eps_m=1e-3)
    final, conv, iters = est._gauss_newton(z, init, np.ones((1, n_runs), bool))
    assert conv.all()
    assert 1 < iters < est.max_iterations
    np.testing.assert_allclose(final[0], np.broadcast_to(TARGET, final[0].shape), atol=1e-3)


def test_noisy_estimate_within_information_covariance() -> None:
    """With small noise the error is consistent with (H^T R^-1 H)^-1 of eq. 18: the normalised
    squared error (chi-square, 3 dof) averages about 3 and never exceeds the 99.99% bound."""
    rng = np.random.default_rng(11)
    sigma = np.deg2rad(0.5)
    est = Anlse()
    nees = []
    for _ in range(60):
        z = _bearings(SENSORS[:4], TARGET, sigma, rng)
        res = est(z)
        assert res.converged[0] == res.runs[0] == 6
        e = res.position_m[0] - TARGET
        nees.append(float(e @ np.linalg.solve(res.covariance_m2[0], e)))
    nees_a = np.array(nees)
    assert nees_a.max() < 21.1  # chi2(3).ppf(0.9999)
    assert 1.5 < nees_a.mean() < 5.0


def test_estimate_is_mean_of_converged_runs() -> None:
    """Eq. 20: with every run converged, the estimate is the mean of the runs' end points
    (all close to the single least-squares minimum)."""
    rng = np.random.default_rng(5)
    z = _bearings(SENSORS, TARGET, np.deg2rad(1.0), rng)
    res = Anlse(eps_m=1e-4)(z)
    assert res.runs[0] == 10 and res.converged[0] == 10
    ii, jj = _pairs(len(SENSORS))
    init, usable, _ = triangulate_pairs(z, ii, jj)
    final, conv, _ = Anlse(eps_m=1e-4)._gauss_newton(z, init, usable)
    np.testing.assert_allclose(res.position_m[0], final[0][conv[0]].mean(axis=0), atol=1e-9)


# ---- eq. 19 / eq. 21: fallback and the converged count -------------------------------------------


def test_eq19_fallback_when_no_run_converges() -> None:
    """Eq. 19: no converged run (L_max = 1 with a tiny eps) -> mean of the initial points.

    Also the count semantics of eq. 21 as docs/method.md fixes it: a run that stops on the
    iteration cap L_max did not stop on the step tolerance, so c_m = 0."""
    rng = np.random.default_rng(7)
    z = _bearings(SENSORS, TARGET, np.deg2rad(1.0), rng)
    ii, jj = _pairs(len(SENSORS))
    init, usable, _ = triangulate_pairs(z, ii, jj)
    assert usable.all()
    res = Anlse(eps_m=1e-12, max_iterations=1)(z)
    assert res.runs[0] == 10
    assert res.converged[0] == 0
    np.testing.assert_allclose(res.position_m[0], init[0].mean(axis=0), atol=1e-9)
    # with the paper's L_max the same bearings converge, and the estimate moves off eq. 19's
    full = Anlse(eps_m=1e-3)(z)
    assert full.converged[0] == 10
    assert np.linalg.norm(full.position_m[0] - init[0].mean(axis=0)) > 1e-6


def test_cap_hit_runs_are_not_counted_as_converged() -> None:
    """A run still moving at L_max is not converged (c_m = 0) even though its step is small."""
    z = _bearings(SENSORS[:3], TARGET)
    init = TARGET + np.array([[[400.0, -300.0, 200.0], [5.0, 5.0, 5.0]]])
    final, conv, iters = Anlse(eps_m=1e-9, max_iterations=2)._gauss_newton(
        z, init, np.ones((1, 2), bool)
    )
    assert iters == 2
    assert not conv.any()
    # one more allowance of iterations and the close one does converge on the tolerance
    _, conv2, _ = Anlse(eps_m=1e-3, max_iterations=50)._gauss_newton(z, init, np.ones((1, 2), bool))
    assert conv2.all()


@pytest.mark.parametrize("n_real", [0, 1])
def test_fewer_than_two_bearings_gives_nan(n_real: int) -> None:
    """Sec. III-B: J < 2 gives no estimate (NaN position and covariance, no runs)."""
    mask = np.zeros(3, bool)
    mask[:n_real] = True
    z = _bearings(SENSORS[:3], TARGET, mask=mask)
    res = Anlse()(z)
    assert np.isnan(res.position_m).all()
    assert np.isnan(res.covariance_m2).all()
    assert res.runs[0] == 0 and res.converged[0] == 0


def test_single_column_input_gives_nan() -> None:
    """J_max = 1 (one sensor saw the target): no pair exists at all."""
    z = _bearings(SENSORS[:1], TARGET)
    res = Anlse()(z)
    assert np.isnan(res.position_m).all() and res.runs[0] == 0


def test_padding_is_ignored_across_targets() -> None:
    """Targets with different J in one batch: padding never enters a pair (eq. 14's J-tuples)."""
    t2 = np.array([-500.0, 1500.0, 0.0])
    za = _bearings(SENSORS, TARGET)
    zb = _bearings(SENSORS, t2, mask=np.array([True, False, True, False, False]))
    z = AssociatedBearings(
        *(
            np.concatenate([getattr(za, f), getattr(zb, f)])
            for f in (
                "sensor_m",
                "azimuth_rad",
                "elevation_rad",
                "sigma_az_rad",
                "sigma_el_rad",
                "mask",
            )
        )
    )
    res = Anlse()(z)
    assert list(res.runs) == [10, 1]
    np.testing.assert_allclose(res.position_m, np.stack([TARGET, t2]), atol=1e-3)


@pytest.mark.parametrize("max_pairs", [1, 3, 6])
def test_max_pairs_bounds_the_runs(max_pairs: int) -> None:
    """Bounding M = C(J, 2) (a product bound on eq. 19's runs): at most ``max_pairs`` runs, and
    the estimate stays exact on noise-free bearings."""
    z = _bearings(SENSORS, TARGET)
    res = Anlse(max_pairs=max_pairs)(z)
    assert res.runs[0] == max_pairs
    assert res.converged[0] <= max_pairs
    np.testing.assert_allclose(res.position_m[0], TARGET, atol=1e-2)
    assert Anlse(max_pairs=None)(z).runs[0] == len(list(itertools.combinations(range(5), 2)))
