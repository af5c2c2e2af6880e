"""K-coverage task allocation (Sec. III-D, eq. 28-31) as one rectangular 2-D assignment."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.pipeline.allocation import AllocationInfeasible, KCoverageAllocator


def _brute_force(d: np.ndarray, k: int) -> float:
    """min sum_sn d_sn delta_sn over all delta with one target per UAV and >= K UAVs per target
    (eq. 30-31), by enumeration."""
    s, n = d.shape
    best = np.inf
    for assign in itertools.product(range(n), repeat=s):
        if np.all(np.bincount(assign, minlength=n) >= k):
            best = min(best, float(d[np.arange(s), list(assign)].sum()))
    return best


@st.composite
def _cases(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, int]:
    k = draw(st.integers(1, 2))
    n = draw(st.integers(1, 3))
    s = draw(st.integers(max(2, n * k), 6).filter(lambda v: v >= n * k))
    coord = st.floats(-5000.0, 5000.0, allow_nan=False, allow_infinity=False)
    uav = np.array(draw(st.lists(st.tuples(coord, coord), min_size=s, max_size=s)))
    tgt = np.array(draw(st.lists(st.tuples(coord, coord), min_size=n, max_size=n)))
    return uav, tgt, k


@settings(max_examples=150, deadline=None)
@given(_cases())
def test_equals_brute_force(case: tuple[np.ndarray, np.ndarray, int]) -> None:
    """The assignment (K slot columns per target + free columns) is optimal for eq. 30-31."""
    uav, tgt, k = case
    s, n = uav.shape[0], tgt.shape[0]
    alloc = KCoverageAllocator(coverage_k=k, allow_degraded=False)(uav, tgt)
    d = np.linalg.norm(uav[:, None] - tgt[None], axis=-1)
    # feasible for eq. 31: each UAV on one target, each target >= K followers
    assert alloc.target.shape == (s,)
    assert np.all((alloc.target >= 0) & (alloc.target < n))
    assert np.all(np.bincount(alloc.target, minlength=n) >= k)
    assert alloc.covered.all()
    achieved = float(d[np.arange(s), alloc.target].sum())
    assert alloc.cost_m == pytest.approx(achieved, rel=1e-9, abs=1e-6)
    assert achieved == pytest.approx(_brute_force(d, k), rel=1e-9, abs=1e-6)


def test_uses_horizontal_distance_only() -> None:
    """d_sn = ||p_hat_n - p_s|| in the plane: UAV altitude does not change the allocation."""
    uav = np.array([[0.0, 0.0, 100.0], [10.0, 0.0, 3000.0], [1000.0, 0.0, 100.0]])
    tgt = np.array([[0.0, 0.0, 0.0], [1000.0, 0.0, 0.0]])
    alloc = KCoverageAllocator(coverage_k=1)(uav, tgt)
    assert alloc.cost_m == pytest.approx(10.0)
    assert list(alloc.target) == [0, 0, 1]


def test_infeasible_refused_with_clear_message() -> None:
    """S < N K has no solution of eq. 31: AllocationInfeasible naming S, N and K."""
    uav = np.zeros((5, 3))
    tgt = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    with pytest.raises(AllocationInfeasible) as err:
        KCoverageAllocator(coverage_k=2, allow_degraded=False)(uav, tgt)
    msg = str(err.value)
    assert "5 usable UAVs" in msg
    assert "3 targets" in msg
    assert "2 followers" in msg
    assert "6" in msg  # N*K
    assert isinstance(err.value, ValueError)


def test_inactive_uavs_count_against_feasibility() -> None:
    """Inactive UAVs get no task (-1) and are not usable for eq. 31."""
    uav = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    tgt = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    active = np.array([True, False, True, True])
    with pytest.raises(AllocationInfeasible):
        KCoverageAllocator(coverage_k=2, allow_degraded=False)(uav, tgt, active)
    alloc = KCoverageAllocator(coverage_k=1, allow_degraded=False)(uav, tgt, active)
    assert alloc.target[1] == -1
    assert set(alloc.target[active]) == {0, 1}


def test_degraded_mode_covers_targets_in_mission_order() -> None:
    """Degraded coverage: with S < N K, targets 0, 1, ... get K followers each in mission order,
    even when the UAVs sit next to a later target; leftovers join their nearest covered target."""
    tgt = np.array([[0.0, 0.0, 0.0], [5000.0, 0.0, 0.0], [10000.0, 0.0, 0.0]])
    uav = np.array([[10000.0, 10.0 * i, 500.0] for i in range(5)])  # all next to target 2
    alloc = KCoverageAllocator(coverage_k=2, allow_degraded=True)(uav, tgt)
    counts = np.bincount(alloc.target, minlength=3)
    assert counts[0] >= 2 and counts[1] >= 2
    assert counts[2] == 0
    assert list(alloc.covered) == [True, True, False]
    # the fifth UAV (no full pair left) joins the nearest covered target: target 1
    assert counts[1] == 3 and counts[0] == 2
    # fewer than K usable UAVs at all: nobody covers anything but every active UAV has a target
    few = KCoverageAllocator(coverage_k=2)(uav[:1], tgt)
    assert not few.covered.any()
    assert few.target[0] == 2  # its nearest target
