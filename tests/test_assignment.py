"""The compiled 2-D assignment (gcs.pipeline.assignment) against scipy's linear_sum_assignment:
the same pairs on random, tied, forbidden-entry, rectangular and degenerate matrices."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment as scipy_lsa

from gcs.pipeline.assignment import linear_sum_assignment


def _matrices(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(60):
        r, c = int(rng.integers(1, 7)), int(rng.integers(1, 9))
        kind = int(rng.integers(0, 5))
        if kind == 0:  # continuous
            m = rng.normal(0.0, 5.0, (r, c))
        elif kind == 1:  # small integers: ties everywhere
            m = rng.integers(0, 3, (r, c)).astype(float)
        elif kind == 2:  # association's shape: detections then a diagonal of misses, 1e9 off
            d = int(rng.integers(0, 4))
            m = np.full((r, d + r), 1e9)
            m[:, :d] = np.where(rng.random((r, d)) < 0.6, rng.normal(5.0, 3.0, (r, d)), 1e9)
            np.fill_diagonal(m[:, d:], rng.exponential(2.0, r))
        elif kind == 3:  # allocation's shape: K slot columns per target plus free columns
            m = np.repeat(rng.uniform(0, 3000.0, (r, max(r // 2, 1))), 2, axis=1)[:, :r]
            m = np.concatenate([m, np.repeat(m.min(axis=1, keepdims=True), c, axis=1)], axis=1)
        else:  # constant
            m = np.full((r, c), float(rng.integers(-2, 3)))
        out.append(m)
    return out


@pytest.mark.parametrize("seed", range(8))
def test_same_pairs_as_scipy(seed: int) -> None:
    for m in _matrices(seed):
        for cost in (m, m.T.copy()):
            ref_r, ref_c = scipy_lsa(cost)
            got_r, got_c = linear_sum_assignment(cost)
            assert got_r.tolist() == ref_r.tolist(), cost
            assert got_c.tolist() == ref_c.tolist(), cost


def test_errors_where_scipy_raises() -> None:
    bad = np.array([[1.0, np.nan], [0.0, 2.0]])
    with pytest.raises(ValueError):
        scipy_lsa(bad)
    with pytest.raises(ValueError):
        linear_sum_assignment(bad)
    infeasible = np.array([[np.inf, np.inf], [0.0, 1.0]])
    with pytest.raises(ValueError):
        scipy_lsa(infeasible)
    with pytest.raises(ValueError):
        linear_sum_assignment(infeasible)
    r, c = linear_sum_assignment(np.zeros((0, 3)))
    assert r.size == 0 and c.size == 0
