"""Issue 13's hard scenarios (missions/hard-*.yaml), short closed loops: tracks must survive them.

Each mission is flown once (seed 0, its own sensor noise, 700 s) with the whole pipeline. The
bounds are about twice the figures measured when the scenarios were written (in comments).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.metrics import (
    availability,
    error_percentiles_m,
    hard_threat_incursions,
    identity_swaps,
    permanent_losses,
    track_lost_s,
)
from gcs.mission_file import load_mission
from gcs.tools.closed_loop import run_closed_loop

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def _fly(name: str):
    m = load_mission(MISSIONS / f"{name}.yaml", include_truth=True)
    log, _ = run_closed_loop(m, seed=0)
    return m, log


def test_crossing_targets_keep_their_identities() -> None:
    """Two targets cross within 100 m at the same time: no identity swap, both held."""
    m, log = _fly("hard-crossing")
    d = np.linalg.norm(log.target_true_m[:, 0, :2] - log.target_true_m[:, 1, :2], axis=-1)
    assert d.min() < 100.0  # the scenario really crosses
    assert identity_swaps(log) == 0
    assert permanent_losses(log) == 0
    assert hard_threat_incursions(log) == 0
    assert (availability(log) > 0.95).all(), availability(log)  # measured 1.0 / 1.0
    med = error_percentiles_m(log)[:, 0]
    assert (med < 20.0).all(), med  # measured ~8 m


def test_long_occlusion_is_re_acquired() -> None:
    """About 260 s without line of sight to one target: it is lost, then held again."""
    m, log = _fly("hard-occlusion")
    hidden = ~log.detected[:, :, 1].any(axis=1)
    assert hidden.sum() * m.params.dt_s > 200.0  # the scenario really hides it that long
    assert permanent_losses(log) == 0
    assert hard_threat_incursions(log) == 0
    lost = track_lost_s(log)
    assert lost[1] < 300.0, lost  # hidden 291 s; measured 138 s
    # after it reappears, the target is held again within a minute
    back = np.nonzero(hidden)[0].max() + 1
    err = np.linalg.norm(log.target_estimate_m[:, 1] - log.target_true_m[:, 1], axis=-1)
    held = np.isfinite(err) & (np.nan_to_num(err, nan=np.inf) < 200.0)
    assert held[back : back + 20].any()
    assert held[back + 20 :].mean() > 0.9


@pytest.mark.parametrize("name", ["hard-clutter", "hard-weak"])
def test_clutter_and_weak_sensors_lose_no_target(name: str) -> None:
    """False detections on every scan (and weak, 2-degree, Pd 0.5 sensors): no permanent loss,
    no incursion, estimates most of the time with a median error of metres to tens."""
    m, log = _fly(name)
    assert permanent_losses(log) == 0
    assert hard_threat_incursions(log) == 0
    assert (availability(log) > 0.8).all(), availability(log)  # measured 0.97-0.99
    med = error_percentiles_m(log)[:, 0]
    assert (med < 60.0).all(), med  # measured 9.5 / 8.6 m (clutter), 25 / 23 m (weak)


def test_dense_downward_clutter_does_not_corrupt_a_track_height() -> None:
    """hard-clutter, seed 100005 (evaluate's grid seed 1, run 2): a free-height fix from a
    false and a true ray, nearly parallel, started target 2's track 1.8 km off and 360 m up
    (sigma_z 8 m), and every later fix on the ground failed the height gate: target 2's median
    error 795 m, availability 0.36, estimates 500 m+ off a third of the time, heights to 486 m,
    one permanent loss. With the surface-height model and fixes refined on the surface
    (tracker.py) it is held throughout: medians 15 / 11 m, availability 0.99 / 1.0, heights
    within 20 m."""
    m = load_mission(MISSIONS / "hard-clutter.yaml", include_truth=True)
    log, _ = run_closed_loop(m, seed=100005, noise_sigma_rad=float(np.deg2rad(1.0)))
    assert permanent_losses(log) == 0
    assert hard_threat_incursions(log) == 0
    avail = availability(log)
    assert (avail > 0.9).all(), avail
    med = error_percentiles_m(log)[:, 0]
    assert (med < 20.0).all(), med
    err = np.linalg.norm(log.target_estimate_m - log.target_true_m, axis=-1)
    assert np.nanmax(np.abs(log.target_estimate_m[..., 2])) < 150.0  # heights stay near ground
    assert np.nanmean(err[:, 1] > 500.0) < 0.02


def test_weak_sensors_do_not_lose_a_turning_target_for_good() -> None:
    """hard-weak at its own 2 deg, seed 100004: target 2 was lost 660 s for good (availability
    0.22). Its track started 1.5 km off on a ghost fix (a near sensor's false ray across two
    far, nearly parallel true rays), took 40-45 m/s along the lines of sight when bearings pulled
    it back, and its followers, flying about its coasted prediction, had the target behind
    them: re-acquisition's azimuth window (arcsin(R / h), at most 90 degrees) threw out their
    true rays at 264-294 s (fixes 58-104 m from the truth), and by 585 s the target was 10 km
    away, its two rays 2 degrees apart. Fixed by the whole-circle window for a sensor inside
    the gate disc (reacquire.py), the field of regard in Pd (association.py: 2 of the 4 sensors
    were beyond their 15 km and counted as a 0.5 chance each) and two-fix initiation
    (initiation.py); measured lost 6 / 69 s, availability 0.99 / 0.90, medians 24 / 23 m."""
    m = load_mission(MISSIONS / "hard-weak.yaml", include_truth=True)
    log, _ = run_closed_loop(m, seed=100004, noise_sigma_rad=float(np.deg2rad(2.0)))
    assert permanent_losses(log) == 0
    assert hard_threat_incursions(log) == 0
    lost = track_lost_s(log)
    assert (lost < 250.0).all(), lost  # measured 6 / 69 s
    assert (availability(log) > 0.7).all(), availability(log)  # measured 0.99 / 0.90
    assert (error_percentiles_m(log)[:, 0] < 60.0).all()  # measured 24 / 23 m
