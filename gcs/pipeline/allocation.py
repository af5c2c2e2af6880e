"""Step 4: K-coverage task allocation as one 2-D assignment (Sec. III-D, eq. 28-31).

Minimise sum_sn d_sn delta_sn with every UAV on exactly one target and every target followed by
at least K UAVs, d_sn = ||p_hat_n(k+1|k) - p_s(k)|| (the paper's approximation of eq. 28).
As a rectangular assignment: K "slot" columns per target plus S - N K "free" columns whose cost
for UAV s is its cheapest target; scipy's linear_sum_assignment solves it optimally.

Degraded coverage (fewer usable UAVs than N K, e.g. after link loss): targets are covered in
mission order, K UAVs each, as many as the UAVs allow; UAVs left over (fewer than K) join their
nearest covered target. The result says which targets went uncovered.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from gcs.pipeline import guidance_kernels, kernels
from gcs.pipeline.bearings import row_norm

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


class AllocationInfeasible(ValueError):
    """Raised when S < N K and degraded coverage was not allowed."""


@dataclass(frozen=True)
class Allocation:
    """delta of eq. 30-31 as an index per UAV."""

    target: IntArray  # (S,) allocated target index, -1 for an inactive UAV
    covered: BoolArray  # (N,) target has >= K followers
    cost_m: float  # sum of d_sn over the assignment


@dataclass(frozen=True)
class KCoverageAllocator:
    """The allocation stage."""

    coverage_k: int = 2  # K of eq. 31
    allow_degraded: bool = True  # cover what is possible instead of raising when S < N K

    def __call__(
        self, uav_m: FloatArray, target_m: FloatArray, active: BoolArray | None = None
    ) -> Allocation:
        """Allocate UAVs at ``uav_m`` (S, 2+) to targets predicted at ``target_m`` (N, 2+)."""
        n_uav, n_tgt = uav_m.shape[0], target_m.shape[0]
        act = np.ones(n_uav, bool) if active is None else np.asarray(active, bool)
        k = self.coverage_k
        if kernels.enabled() and n_tgt:  # the numpy work around scipy's solver, compiled
            n_use = int(np.count_nonzero(act))
            if n_use:
                n_cover = n_tgt if n_use >= n_tgt * k else self._degraded(n_use, n_tgt)
                idx, d, cost = guidance_kernels.allocation_costs(uav_m, target_m, act, k, n_cover)
                assigned = linear_sum_assignment(cost)
                target, covered, total = guidance_kernels.allocation_result(
                    idx, d, cost, assigned, n_cover, k, n_uav
                )
                return Allocation(target, covered, total)
        out = np.full(n_uav, -1, np.int64)
        idx = np.nonzero(act)[0]
        if n_tgt == 0 or idx.size == 0:
            return Allocation(out, np.zeros(n_tgt, bool), 0.0)
        d = row_norm(uav_m[idx, None, :2] - target_m[None, :, :2])  # (S', N)
        n_cover = n_tgt
        if idx.size < n_tgt * k:
            n_cover = self._degraded(idx.size, n_tgt)
        cols = np.repeat(np.arange(n_cover), k)  # K slot columns per covered target
        n_free = idx.size - cols.size
        cover_d = d[:, :n_cover] if n_cover > 0 else d
        free_cost = np.min(cover_d, axis=1)
        cost = np.concatenate([d[:, cols], np.repeat(free_cost[:, None], n_free, axis=1)], axis=1)
        rows, chosen = linear_sum_assignment(cost)
        tgt = np.empty(idx.size, np.int64)
        slot = chosen < cols.size
        tgt[rows[slot]] = cols[chosen[slot]]
        tgt[rows[~slot]] = np.argmin(cover_d[rows[~slot]], axis=1)
        out[idx] = tgt
        covered = np.bincount(tgt, minlength=n_tgt) >= k
        return Allocation(out, covered, float(cost[rows, chosen].sum()))

    def _degraded(self, n_use: int, n_tgt: int) -> int:
        """How many targets (in mission order) ``n_use`` < N K usable UAVs cover, K each;
        :class:`AllocationInfeasible` where degraded coverage is not allowed."""
        k = self.coverage_k
        if not self.allow_degraded:
            raise AllocationInfeasible(
                f"K-coverage infeasible: {n_use} usable UAVs cannot give {n_tgt} targets "
                f"{k} followers each (needs S >= N*K = {n_tgt * k})"
            )
        return n_use // k  # targets 0..n_cover-1 get K followers, in mission order
