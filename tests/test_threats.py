"""The threat map's shortcuts agree with the plain formulas (eq. 1-4) they stand in for.

Frame: local ENU metres.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs.mission import HardThreat, SoftThreat
from gcs.threats import _SOFT_FULL_SUM, ThreatMap


def _map(n_hard: int, n_soft: int, seed: int = 0) -> ThreatMap:
    rng = np.random.default_rng(seed)
    hard = tuple(
        HardThreat(
            f"h{i}",
            (*rng.uniform(-20000.0, 20000.0, 2), 0.0),
            (*rng.uniform(200.0, 1500.0, 2), rng.uniform(500.0, 2500.0)),
            yaw_rad=float(rng.uniform(-np.pi, np.pi)),
        )
        for i in range(n_hard)
    )
    soft = []
    for i in range(n_soft):
        a = rng.normal(size=(2, 2)) * rng.uniform(300.0, 1500.0)
        cov = a @ a.T + 1e4 * np.eye(2)
        soft.append(
            SoftThreat(
                f"s{i}",
                tuple(rng.uniform(-20000.0, 20000.0, 2)),
                cov,
                float(rng.uniform(0.5, 2.0)),
            )
        )
    return ThreatMap.build(hard, tuple(soft))


@pytest.mark.parametrize("n_soft", [3, _SOFT_FULL_SUM + 1, 60])
def test_soft_at_least_is_exactly_the_threshold_of_soft_g(n_soft: int) -> None:
    """The per-column bound skips far threats but decides as soft_g(p) >= G_TH would, also for
    points whose G lies right at the threshold."""
    tm = _map(0, n_soft, seed=n_soft)
    rng = np.random.default_rng(1)
    radius = 500.0
    # formation-like columns: 37 points on a circle about each of 40 centres, many of them near
    # a threat's centre so that G takes all values
    centres = np.concatenate(
        [
            rng.uniform(-20000.0, 20000.0, (20, 2)),
            tm.soft_center_m[:20] + rng.normal(0, 600, (min(20, n_soft), 2)),
        ]
    )
    ang = rng.uniform(-np.pi, np.pi, (37, centres.shape[0]))
    pts = centres + radius * np.stack([np.cos(ang), np.sin(ang)], -1)  # (37, F, 2)
    g = tm.soft_g(pts)
    assert (g > 0.2).any() and (g < 0.01).any()  # the cases are real
    for g_th in (0.3, 1.1, float(np.median(g)), float(g.max())):
        got = tm.soft_at_least(pts, g_th, centres, radius + 1.0)
        np.testing.assert_array_equal(got, g >= g_th)


def test_soft_at_least_needs_points_inside_the_radius() -> None:
    """The bound holds only for points within the radius: a column centre far from its points
    may miss a threat (this is the precondition the callers keep, shown here to matter)."""
    tm = _map(0, _SOFT_FULL_SUM + 4, seed=3)
    pts = tm.soft_center_m[None, :1]  # a point at a threat's centre: G >= lambda
    far_centre = pts[0] + 50000.0
    g = tm.soft_g(pts)
    assert bool((g >= 0.4)[0, 0])
    assert not tm.soft_at_least(pts, 0.4, far_centre, 10.0)[0, 0]
    assert tm.soft_at_least(pts, 0.4, pts[0], 10.0)[0, 0]


def test_grown_f_paired_matches_the_full_evaluation() -> None:
    """grown_f with one hill per point gives the same values as the (point x hill) table."""
    tm = _map(9, 0, seed=4)
    rng = np.random.default_rng(2)
    pts = np.c_[rng.uniform(-20000.0, 20000.0, (50, 2)), rng.uniform(0.0, 2000.0, 50)]
    full = tm.grown_f(pts, 100.0)  # (50, 9)
    hill = rng.integers(0, 9, 50)
    np.testing.assert_array_equal(
        tm.grown_f(pts, 100.0, hill, paired=True), full[np.arange(50), hill]
    )
    sub = np.array([2, 5, 7])
    np.testing.assert_array_equal(tm.grown_f(pts, 100.0, sub), full[:, sub])
    # margin 0 is F of eq. 1 itself
    np.testing.assert_allclose(tm.grown_f(pts, 0.0), tm.hard_f(pts), atol=1e-9)


def test_section_shape_is_cross_sections_shape() -> None:
    """section_shape is cross_section without the centres; centres are A_m's (x, y)."""
    tm = _map(5, 0, seed=5)
    z = np.array([0.0, 300.0, 900.0, 5000.0])
    centres, shape, valid = tm.cross_section(z)
    shape2, valid2 = tm.section_shape(z)
    np.testing.assert_array_equal(shape, shape2)
    np.testing.assert_array_equal(valid, valid2)
    np.testing.assert_array_equal(centres, np.broadcast_to(tm.hard_center_m[:, :2], (4, 5, 2)))
    assert not valid[-1].any()  # above every hill
    np.testing.assert_array_equal(tm.hard_reach_m, tm.hard_semi_axes_m[:, :2].max(axis=1))
