"""Dummy targets for UAV cooperation (Sec. III-E, eq. 32-34) and the threat-clearing turn.

Frame: local ENU metres; angles CCW from +x.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gcs.mission import HardThreat
from gcs.pipeline.bearings import wrap_pi
from gcs.pipeline.dummy_targets import DummyTargetPlanner, formation_spacing
from gcs.threats import ThreatMap

NO_THREATS = ThreatMap.build((), ())
TARGET = np.array([[2000.0, -1000.0, 0.0]])
VEL = np.array([[14.0, -6.0, 0.0]])
HEADING = np.array([0.4])


def _uavs(s: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = TARGET[0, :2] + rng.uniform(-3000.0, 3000.0, (s, 2))
    return np.c_[xy, 500.0 + 250.0 * np.arange(s)]


def _angles(points: np.ndarray) -> np.ndarray:
    d = points - TARGET[0, :2]
    return np.arctan2(d[:, 1], d[:, 0])


@pytest.mark.parametrize("avoid", [False, True])
@pytest.mark.parametrize("s_n", [1, 2, 3, 4, 5, 6])
def test_points_on_standoff_circle_with_eq34_spacing(s_n: int, avoid: bool) -> None:
    """Eq. 32-34: S_n points at R_sf, the first at psi_n + psi0, spaced pi/2 for two followers
    and 2 pi / S_n otherwise; eq. 33: each moves with the target."""
    planner = DummyTargetPlanner(avoid_threats=avoid)
    uav = _uavs(s_n, seed=s_n)
    out = planner(uav, np.zeros(s_n, np.int64), TARGET, VEL, HEADING, NO_THREATS)
    dist = np.linalg.norm(out.position_m - TARGET[0, :2], axis=1)
    np.testing.assert_allclose(dist, planner.standoff_m, rtol=1e-12)
    dpsi = np.pi / 2 if s_n == 2 else 2 * np.pi / s_n
    assert formation_spacing(s_n) == pytest.approx(dpsi)
    expected = HEADING[0] + planner.psi0_rad + dpsi * np.arange(s_n)
    got = _angles(out.position_m)
    # the same set of angles (which follower takes which is an assignment)
    diff = np.abs(wrap_pi(got[:, None] - expected[None, :]))
    assert np.all(diff.min(axis=1) < 1e-9)
    assert np.all(diff.min(axis=0) < 1e-9)
    np.testing.assert_allclose(out.velocity_mps, np.repeat(VEL, s_n, axis=0))  # eq. 33
    assert out.offset_rad[0] == 0.0


def test_followers_take_points_by_minimum_total_distance() -> None:
    """Which follower takes which point: the assignment of least total distance."""
    planner = DummyTargetPlanner(avoid_threats=False)
    for seed in range(10):
        s_n = 2 + seed % 5
        uav = _uavs(s_n, seed=100 + seed)
        out = planner(uav, np.zeros(s_n, np.int64), TARGET, VEL, HEADING, NO_THREATS)
        pts = out.position_m
        d = np.linalg.norm(uav[:, None, :2] - pts[None], axis=-1)
        chosen = np.trace(d)
        best = min(d[np.arange(s_n), list(p)].sum() for p in itertools.permutations(range(s_n)))
        assert chosen == pytest.approx(best, rel=1e-12)


def test_only_allocated_uavs_get_points() -> None:
    """UAVs with no target (-1) get NaN; two targets get separate formations (eq. 32 per n)."""
    planner = DummyTargetPlanner(avoid_threats=False)
    targets = np.array([[0.0, 0.0, 0.0], [8000.0, 0.0, 0.0]])
    uav = np.c_[np.array([[100.0, 0.0], [-100.0, 0.0], [7900.0, 0.0], [0.0, 3000.0]]), [500] * 4]
    out = planner(uav, np.array([0, 0, 1, -1]), targets, np.zeros((2, 3)), np.zeros(2), NO_THREATS)
    assert np.isnan(out.position_m[3]).all() and np.isnan(out.velocity_mps[3]).all()
    np.testing.assert_allclose(np.linalg.norm(out.position_m[:2], axis=1), 500.0)
    np.testing.assert_allclose(np.linalg.norm(out.position_m[2] - [8000.0, 0.0]), 500.0)
    # a single follower: its point at heading + psi0
    ang = np.arctan2(out.position_m[2, 1], out.position_m[2, 0] - 8000.0)
    assert wrap_pi(ang - planner.psi0_rad) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("s_n", [2, 3, 4])
def test_formation_turns_off_a_hill_and_keeps_spacing(s_n: int) -> None:
    """Product change: a hill on a dummy point turns the whole formation so no point is inside
    (margin included), keeping R_sf and eq. 34's spacing; the paper's planner leaves it there."""
    base = HEADING[0] + 3 * np.pi / 4
    centre = TARGET[0, :2] + 500.0 * np.array([np.cos(base), np.sin(base)])
    hill = HardThreat("hill", (centre[0], centre[1], 0.0), (180.0, 120.0, 2500.0), yaw_rad=0.5)
    threats = ThreatMap.build((hill,), ())
    uav = _uavs(s_n, seed=7)
    assign = np.zeros(s_n, np.int64)
    paper = DummyTargetPlanner(avoid_threats=False)(uav, assign, TARGET, VEL, HEADING, threats)
    z = np.full((s_n, 1), uav[:, 2].min())
    assert threats.inside_hard(np.c_[paper.position_m, z]).any()  # the situation is real

    planner = DummyTargetPlanner(avoid_threats=True)
    out = planner(uav, assign, TARGET, VEL, HEADING, threats)
    assert out.offset_rad[0] != 0.0
    pts3 = np.c_[out.position_m, z]
    assert not threats.inside_hard(pts3).any()
    assert not threats.inside_hard(pts3, planner.threat_margin_m).any()
    np.testing.assert_allclose(np.linalg.norm(out.position_m - TARGET[0, :2], axis=1), 500.0)
    ang = np.sort(np.mod(_angles(out.position_m) - HEADING[0] - planner.psi0_rad, 2 * np.pi))
    dpsi = formation_spacing(s_n)
    expected = np.sort(np.mod(out.offset_rad[0] + dpsi * np.arange(s_n), 2 * np.pi))
    np.testing.assert_allclose(ang, expected, atol=1e-9)
    # the next step, with the hill still there, keeps the same turn (no jumping)
    again = planner(uav, assign, TARGET, VEL, HEADING, threats, out.offset_rad)
    assert again.offset_rad[0] == out.offset_rad[0]
