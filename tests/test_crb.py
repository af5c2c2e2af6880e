"""Per-scan bearing-only CRB: Jacobian, analytical cases, Monte Carlo efficiency, scaling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.crb import bearing_jacobian, crb_covariance, crb_for_log, crb_rms_m
from gcs.metrics import RunLog


def measure(sensors: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(J, 2) azimuth, elevation of p seen from each sensor (eq. 11)."""
    d = p - sensors
    return np.stack(
        [np.arctan2(d[:, 1], d[:, 0]), np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))], -1
    )


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        sensors = rng.uniform(-3000, 3000, size=(4, 3)) + [0, 0, 1000.0]
        p = rng.uniform(-2000, 2000, size=3) * [1, 1, 0.1]
        jac = bearing_jacobian(sensors, p)
        assert jac.shape == (4, 2, 3)
        h = 1e-3
        for i in range(3):
            e = np.zeros(3)
            e[i] = h
            fd = (measure(sensors, p + e) - measure(sensors, p - e)) / (2 * h)
            fd[:, 0] = (fd[:, 0] + math.pi) % (2 * math.pi) - math.pi  # never wraps at this h
            np.testing.assert_allclose(jac[:, :, i], fd, rtol=1e-6, atol=1e-12)


def test_jacobian_broadcasts() -> None:
    sensors = np.zeros((5, 3, 3)) + np.arange(3)[:, None] * [100.0, 0.0, 0.0] + [0, 500.0, 800.0]
    tgt = np.zeros((5, 3))
    assert bearing_jacobian(sensors, tgt).shape == (5, 3, 2, 3)


def test_two_sensors_crossing_at_90_deg() -> None:
    r, sig_az, sig_el = 1500.0, 0.01, 0.02
    sensors = np.array([[-r, 0.0, 0.0], [0.0, -r, 0.0]])  # level with the target
    cov = crb_covariance(sensors, np.zeros(3), sig_az, sig_el)
    # azimuth of sensor 1 fixes y, of sensor 2 fixes x, each to r * sigma; both elevations fix z
    np.testing.assert_allclose(
        np.diag(cov), [(r * sig_az) ** 2, (r * sig_az) ** 2, (r * sig_el) ** 2 / 2], rtol=1e-12
    )
    np.testing.assert_allclose(cov - np.diag(np.diag(cov)), 0.0, atol=1e-9)
    assert crb_rms_m(sensors, np.zeros(3), sig_az, sig_el, horizontal=True) == pytest.approx(
        math.sqrt(2.0) * r * sig_az
    )
    assert crb_rms_m(sensors, np.zeros(3), sig_az, sig_el) == pytest.approx(
        math.sqrt(2 * (r * sig_az) ** 2 + (r * sig_el) ** 2 / 2)
    )


def test_fewer_than_two_sensors_or_collinear_is_nan() -> None:
    sensors = np.array([[-1000.0, 0.0, 0.0], [1000.0, 0.0, 0.0], [0.0, 800.0, 500.0]])
    tgt = np.zeros(3)
    assert math.isnan(crb_rms_m(sensors, tgt, 0.01, 0.01, mask=[True, False, False]))
    # two sensors on a line through the target, level with it: range along x unobservable
    assert math.isnan(crb_rms_m(sensors, tgt, 0.01, 0.01, mask=[True, True, False]))
    assert np.isfinite(crb_rms_m(sensors, tgt, 0.01, 0.01))


def test_crb_scales_linearly_with_sigma() -> None:
    rng = np.random.default_rng(3)
    sensors = rng.uniform(-3000, 3000, size=(6, 4, 3)) + [0, 0, 1200.0]
    tgt = np.zeros((6, 3))
    b1 = crb_rms_m(sensors, tgt, 0.01, 0.015)
    b3 = crb_rms_m(sensors, tgt, 0.03, 0.045)
    np.testing.assert_allclose(b3, 3.0 * b1, rtol=1e-10)


def gauss_newton(sensors: np.ndarray, z: np.ndarray, w: np.ndarray, p0: np.ndarray) -> np.ndarray:
    p = p0.copy()
    for _ in range(20):
        res = z - measure(sensors, p)
        res[:, 0] = (res[:, 0] + math.pi) % (2 * math.pi) - math.pi
        h = bearing_jacobian(sensors, p).reshape(-1, 3)
        ww = w.reshape(-1)
        step = np.linalg.solve(h.T @ (ww[:, None] * h), h.T @ (ww * res.reshape(-1)))
        p = p + step
        if np.linalg.norm(step) < 1e-6:
            break
    return p


def test_gauss_newton_monte_carlo_approaches_crb() -> None:
    rng = np.random.default_rng(42)
    sensors = np.array([[-2000.0, 300.0, 600.0], [500.0, -1800.0, 900.0], [1500.0, 1500.0, 1200.0]])
    p_true = np.array([100.0, 200.0, 0.0])
    sig_az, sig_el = math.radians(0.2), math.radians(0.3)
    w = np.tile([1 / sig_az**2, 1 / sig_el**2], (3, 1))
    z0 = measure(sensors, p_true)
    trials = 3000
    errs = np.empty((trials, 3))
    for t in range(trials):
        z = z0 + rng.normal(size=(3, 2)) * [sig_az, sig_el]
        errs[t] = gauss_newton(sensors, z, w, p_true + rng.normal(size=3) * 20.0) - p_true
    emp = np.cov(errs.T)
    crb = crb_covariance(sensors, p_true, sig_az, sig_el)
    assert np.trace(emp) == pytest.approx(np.trace(crb), rel=0.2)
    np.testing.assert_allclose(np.diag(emp), np.diag(crb), rtol=0.2)
    assert np.linalg.norm(errs.mean(axis=0)) < 0.1 * math.sqrt(np.trace(crb))


def test_crb_for_log_uses_true_detections() -> None:
    k, s, n = 4, 3, 2
    uav = np.broadcast_to(
        np.array([[-1500.0, 0.0, 0.0], [0.0, -1500.0, 0.0], [800.0, 800.0, 1000.0]]), (k, s, 3)
    ).copy()
    tgt = np.zeros((k, n, 3))
    det = np.zeros((k, s, n), bool)
    det[:, :2, 0] = True  # target 0: the 90-degree pair at every step
    det[0, :, 1] = [True, False, False]  # target 1: never two sensors
    log = RunLog(
        time_s=np.arange(k, dtype=np.float64) * 3.0,
        uav_position_m=uav,
        uav_heading_rad=np.zeros((k, s)),
        uav_speed_mps=np.zeros((k, s)),
        target_true_m=tgt,
        target_estimate_m=tgt,
        target_predicted_m=tgt,
        assignment=np.zeros((k, s), int),
        case=np.zeros((k, s), int),
        n_sensors=det.sum(axis=1),
        detected=det,
        soft_threat=np.zeros((k, s)),
        g_th=1.1,
        hard_incursion=np.zeros((k, s), bool),
        standoff_m=500.0,
        true_trajectories=False,
    )
    sig = 0.01
    out = crb_for_log(log, sig, sig)
    assert out.shape == (n,)
    assert out[0] == pytest.approx(math.sqrt(2 * (1500 * sig) ** 2 + (1500 * sig) ** 2 / 2))
    assert math.isnan(out[1])
    per_uav = crb_for_log(log, np.full(s, sig), np.full(s, sig), horizontal=True)
    assert per_uav[0] == pytest.approx(math.sqrt(2.0) * 1500 * sig)
