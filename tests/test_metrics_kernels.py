"""The compiled per-run metrics (gcs.metrics_kernels) against their numpy reference."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcs import crb, kernel_config, metrics
from gcs.metrics import RunLog, run_metrics

pytestmark = pytest.mark.skipif(not kernel_config.enabled(), reason="STANDOFF_KERNELS=numpy")


def _random_log(seed: int, k: int = 120, s: int = 5, n: int = 2) -> RunLog:
    """A run of S UAVs wandering around N moving targets: random assignments (some -1, some
    targets with 1, 2 or more followers), some steps on station and some not, random true
    detections and estimates missing now and then."""
    rng = np.random.default_rng(seed)
    t = np.arange(k) * 3.0
    tgt = np.zeros((k, n, 3))
    tgt[..., :2] = rng.uniform(-2000, 2000, (1, n, 2)) + np.cumsum(rng.normal(0, 30, (k, n, 2)), 0)
    assign = rng.integers(-1, n, (k, s))
    own = tgt[np.arange(k)[:, None], np.clip(assign, 0, n - 1)]
    ang = rng.uniform(-np.pi, np.pi, (k, s))
    rad = rng.choice([450.0, 700.0, 2500.0], (k, s))  # on station or not (1.8 R_sf = 900 m)
    uav = np.stack(
        [own[..., 0] + rad * np.cos(ang), own[..., 1] + rad * np.sin(ang), np.full((k, s), 1000.0)],
        -1,
    )
    est = tgt + rng.normal(0, 50, tgt.shape)
    est[rng.uniform(size=(k, n)) < 0.1] = np.nan
    det = rng.uniform(size=(k, s, n)) < 0.7
    return RunLog(
        time_s=t,
        uav_position_m=uav,
        uav_heading_rad=np.zeros((k, s)),
        uav_speed_mps=np.full((k, s), 30.0),
        target_true_m=tgt,
        target_estimate_m=est,
        target_predicted_m=est,
        assignment=assign,
        case=np.full((k, s), 4),
        n_sensors=det.sum(axis=1),
        detected=det,
        soft_threat=np.zeros((k, s)),
        g_th=1.1,
        hard_incursion=np.zeros((k, s), bool),
        standoff_m=500.0,
        true_trajectories=False,
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_aasd_kernel_is_bit_identical(seed: int) -> None:
    log = _random_log(seed)
    assert metrics._aasd_steps(log) is not None  # the kernel path runs here
    got = metrics.aasd_per_target_rad(log)
    ref = metrics.aasd_per_target_rad_reference(log)
    assert np.isfinite(ref).all()
    np.testing.assert_array_equal(got, ref)
    on = metrics.aasd_on_station_rad(log)
    assert on == metrics.aasd_on_station_rad_reference(log)
    assert np.isfinite(on) and on != metrics._aasd_of(ref)  # the station filter did something


def test_aasd_kernel_hands_back_what_it_cannot_match() -> None:
    """Eight followers of one target (numpy's pairwise mean) or a NaN position: the reference
    runs instead, so the result is still numpy's."""
    log = _random_log(3, s=9, n=1)
    log.assignment[5, :] = 0
    assert metrics._aasd_steps(log) is None
    np.testing.assert_array_equal(
        metrics.aasd_per_target_rad(log), metrics.aasd_per_target_rad_reference(log)
    )
    log = _random_log(4)
    log.uav_position_m[7, :, 0] = np.nan
    assert metrics._aasd_steps(log) is None


@pytest.mark.parametrize("seed", [0, 1])
def test_pcrb_kernel_matches_reference(seed: int) -> None:
    log = _random_log(seed, s=4, n=3)
    sig = np.array([0.01, 0.02, 0.015, 0.01])
    got, have = crb._pcrb_per_step(log, sig, sig)
    ref, have_ref = crb._pcrb_per_step_reference(log, sig, sig)
    np.testing.assert_array_equal(have, have_ref)
    assert np.isfinite(ref).all()
    np.testing.assert_allclose(got, ref, rtol=1e-12)


def test_run_metrics_json_unchanged_but_for_rounding() -> None:
    """The whole per-run metrics row: every key byte for byte except the PCRB's, which agree to
    rounding (measured 9.4e-16 relative on paper-4uav and large-12uav runs)."""
    log = _random_log(5)
    got = run_metrics(log, 0.01, 0.01)
    before = kernel_config.use_kernels(False)
    try:
        ref = run_metrics(log, 0.01, 0.01)
    finally:
        kernel_config.use_kernels(before)
    assert got.keys() == ref.keys()
    for key in got:
        if key.startswith("pcrb"):
            np.testing.assert_allclose(got[key], ref[key], rtol=1e-12)
        else:
            assert json.dumps(got[key]) == json.dumps(ref[key]), key
