"""Track-continuity metrics (availability, track_lost_s, permanent_losses, identity_swaps) and
the posterior CRB."""

from __future__ import annotations

import numpy as np

from gcs.crb import crb_for_log, pcrb_for_log
from gcs.metrics import (
    RunLog,
    aggregate,
    availability,
    identity_swaps,
    permanent_losses,
    run_metrics,
    track_lost_s,
)


def _log(est: np.ndarray, tgt: np.ndarray, uav: np.ndarray | None = None) -> RunLog:
    k, n, _ = tgt.shape
    if uav is None:
        uav = np.broadcast_to(
            np.array([[0.0, -3000.0, 800.0], [3000.0, 0.0, 1000.0]]), (k, 2, 3)
        ).copy()
    s = uav.shape[1]
    return RunLog(
        time_s=np.arange(k) * 3.0, uav_position_m=uav, uav_heading_rad=np.zeros((k, s)),
        uav_speed_mps=np.full((k, s), 30.0), target_true_m=tgt, target_estimate_m=est,
        target_predicted_m=est.copy(), assignment=np.zeros((k, s), np.int64),
        case=np.full((k, s), 4), n_sensors=np.full((k, n), s), detected=np.ones((k, s, n), bool),
        soft_threat=np.zeros((k, s)), g_th=1.1, hard_incursion=np.zeros((k, s), bool),
        standoff_m=500.0, true_trajectories=False,
    )  # fmt: skip


def _two_targets(k: int = 40) -> np.ndarray:
    t = np.zeros((k, 2, 3))
    t[:, 0, 0] = np.linspace(0, 4000, k)
    t[:, 1, 0] = np.linspace(0, 4000, k)
    t[:, 1, 1] = 3000.0
    return t


def test_losses_availability_and_lost_seconds() -> None:
    tgt = _two_targets()
    est = tgt + 10.0
    est[5:10, 0] = np.nan  # 5 steps without an estimate
    est[30:, 1] = tgt[30:, 1] + [5000.0, 0, 0]  # wandered off for the last quarter
    log = _log(est, tgt)
    np.testing.assert_allclose(availability(log), [35 / 40, 1.0])
    np.testing.assert_allclose(track_lost_s(log), [15.0, 30.0])
    assert permanent_losses(log) == 1
    est[39, 1] = tgt[39, 1]  # held once in the last quarter: not a permanent loss
    assert permanent_losses(_log(est, tgt)) == 0


def test_identity_swaps_count_takeovers() -> None:
    tgt = _two_targets()
    est = tgt.copy()
    est[10:15, 0] = tgt[10:15, 1] + 20.0  # target 0's estimate sits on target 1
    est[20:22, 0] = tgt[20:22, 1]  # and again, later
    assert identity_swaps(_log(est, tgt)) == 2
    assert identity_swaps(_log(tgt.copy(), tgt)) == 0


def test_pcrb_is_below_the_per_scan_bound_and_falls_with_time() -> None:
    """A slow target seen by two sensors every step: the recursive bound ends well below the
    per-scan one (information accumulates), and both are in the run metrics."""
    k = 60
    tgt = np.zeros((k, 1, 3))
    tgt[:, 0, 0] = 1000.0 + 2.0 * np.arange(k) * 3.0
    tgt[:, 0, 1] = 500.0
    log = _log(tgt + 5.0, tgt)
    sig = np.deg2rad(1.0)
    crb = crb_for_log(log, sig, sig)
    pcrb = pcrb_for_log(log, sig, sig)
    med = pcrb_for_log(log, sig, sig, median=True)
    assert pcrb[0] < crb[0] and med[0] < 0.6 * crb[0], (crb, pcrb, med)
    row = run_metrics(log, sig, sig)
    assert row["pcrb_m"][0] == float(pcrb[0]) and row["permanent_losses"] == 0
    agg = aggregate([row, row])
    assert agg["permanent_losses"] == 0 and agg["lost_runs"] == 0 and agg["identity_swaps"] == 0
    assert agg["pcrb_m"][0] == float(pcrb[0]) and len(agg["track_lost_s"]) == 1
