"""Compiled kernels (numba) for the threat map's small-array loops, numpy kept as reference.

:func:`clearance_bisection` is :meth:`gcs.threats.ThreatMap.hard_clearance_m`'s 40-step
bisection, one loop per point instead of 40 rounds of numpy calls. Only +, -, * and / are
involved, in numpy's order, so the result is bit-identical to the numpy code (which runs with
``STANDOFF_KERNELS=numpy``, :mod:`gcs.kernel_config`).

Frame: local ENU metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gcs.kernel_config import jit

FloatArray = NDArray[np.float64]


@jit
def _bisect(
    pts: FloatArray,
    which: NDArray[np.intp],
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    lo0: FloatArray,
    hi0: FloatArray,
    iterations: int,
) -> FloatArray:
    out = np.empty(pts.shape[0])
    for k in range(pts.shape[0]):
        m = which[k]
        c, s = cos_yaw[m], sin_yaw[m]
        dx = pts[k, 0] - centre[m, 0]
        dy = pts[k, 1] - centre[m, 1]
        dz = pts[k, 2] - centre[m, 2]
        u = c * dx + s * dy
        v = -s * dx + c * dy
        lo, hi = lo0[k], hi0[k]
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            a0 = u / (axes[m, 0] + mid)
            a1 = v / (axes[m, 1] + mid)
            a2 = dz / (axes[m, 2] + mid)
            f = 1.0 - a0 * a0 - a1 * a1 - a2 * a2
            if f >= 0.0:
                hi = mid
            else:
                lo = mid
        out[k] = 0.5 * (lo + hi)
    return out


def clearance_bisection(
    pts: FloatArray,
    which: NDArray[np.intp],
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    iterations: int = 40,
) -> FloatArray:
    """The margin (K,) at which threat ``which[k]`` grown by it reaches point ``pts[k]`` (K, 3),
    bisected ``iterations`` times in [lo, hi] (K,) (F >= 0: the clearance is below mid)."""
    return _bisect(  # type: ignore[no-any-return]
        np.ascontiguousarray(pts, np.float64),
        np.ascontiguousarray(which, np.intp),
        cos_yaw,
        sin_yaw,
        centre,
        axes,
        lo,
        hi,
        int(iterations),
    )
