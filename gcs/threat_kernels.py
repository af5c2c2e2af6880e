"""Compiled kernels (numba) for the threat map's small-array loops, numpy kept as reference.

:func:`clearance_bisection` is :meth:`gcs.threats.ThreatMap.hard_clearance_m`'s 40-step
bisection, one loop per point instead of 40 rounds of numpy calls. Only +, -, * and / are
involved, in numpy's order, so the result is bit-identical to the numpy code (which runs with
``STANDOFF_KERNELS=numpy``, :mod:`gcs.kernel_config`). :func:`segment_blocked` is
:meth:`~gcs.threats.ThreatMap.segment_blocked`'s line-of-sight test, one loop over the
(segment, hill) pairs.

Frame: local ENU metres.
"""

from __future__ import annotations

import math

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


@jit
def segment_hits(
    ax: float,
    ay: float,
    az: float,
    bx: float,
    by: float,
    bz: float,
    centre: FloatArray,
    shape_inv: FloatArray,
    reach: FloatArray,
    box: FloatArray,
) -> bool:
    """One segment a -> b against the hills (as :func:`segment_blocked`, in its order): the
    bounding boxes, the horizontal reach of the closest point, then the ellipsoid's quadratic
    along the segment; True at the first crossing. Callable from other kernels."""
    a = (ax, ay, az)
    b = (bx, by, bz)
    lo_x, hi_x = min(ax, bx), max(ax, bx)
    lo_y, hi_y = min(ay, by), max(ay, by)
    for m in range(centre.shape[0]):
        if not (box[0, m] >= lo_x and box[2, m] <= hi_x):
            continue
        if not (box[1, m] >= lo_y and box[3, m] <= hi_y):
            continue
        sx, sy = bx - ax, by - ay
        rx, ry = centre[m, 0] - ax, centre[m, 1] - ay
        len2 = sx * sx + sy * sy
        t = (rx * sx + ry * sy) / max(len2, 1e-12)
        t = min(max(t, 0.0), 1.0)
        ex, ey = rx - t * sx, ry - t * sy
        if not (ex * ex + ey * ey <= reach[m] * reach[m]):
            continue
        qa = 0.0
        qb = 0.0
        qc = 0.0
        for i in range(3):
            di = b[i] - a[i]
            wi = a[i] - centre[m, i]
            for j in range(3):
                dj = b[j] - a[j]
                wj = a[j] - centre[m, j]
                qa += di * shape_inv[m, i, j] * dj
                qb += di * shape_inv[m, i, j] * wj
                qc += wi * shape_inv[m, i, j] * wj
        qc = qc - 1.0
        disc = qb * qb - qa * qc
        ok = disc >= 0.0
        sq = math.sqrt(disc if ok else 0.0)
        qa_safe = qa if qa > 0.0 else 1.0
        t1 = (-qb - sq) / qa_safe
        t2 = (-qb + sq) / qa_safe
        if (ok and qa > 0.0 and t2 >= 0.0 and t1 <= 1.0) or qc <= 0.0:
            return True
    return False


@jit
def _blocked(
    a: FloatArray,
    b: FloatArray,
    centre: FloatArray,
    shape_inv: FloatArray,
    reach: FloatArray,
    box: FloatArray,
) -> NDArray[np.bool_]:
    out = np.zeros(a.shape[0], np.bool_)
    for k in range(a.shape[0]):
        out[k] = segment_hits(
            a[k, 0], a[k, 1], a[k, 2], b[k, 0], b[k, 1], b[k, 2], centre, shape_inv, reach, box
        )
    return out


def _plain(x: FloatArray) -> bool:
    """``x`` is float64, C-contiguous and writeable (np.require's test, without its cost)."""
    f = x.flags
    return bool(x.dtype == np.float64 and f.c_contiguous and f.writeable)


def segment_blocked(
    a: FloatArray,
    b: FloatArray,
    centre: FloatArray,
    shape_inv: FloatArray,
    reach: FloatArray,
    box: FloatArray,
) -> NDArray[np.bool_]:
    """:meth:`gcs.threats.ThreatMap.segment_blocked` of segments a -> b (K, 3) against the hills
    (centres (M1, 3), P^-1 (M1, 3, 3), reach (M1,), box (4, M1)): the same tests in the same
    order per (segment, hill) pair, stopping at a segment's first crossing. The quadratic's
    sums run in a fixed order, so a crossing exactly at rounding level may differ from numpy's
    einsum."""
    # C-contiguous and writeable: numba compiles one specialisation per (layout, read-only) type,
    # so a read-only segment array (a broadcast view, a frozen cache) would compile a second one
    # in flight; a copy is made only where the array is not already so
    a, b = (x if _plain(x) else np.array(x, np.float64, order="C") for x in (a, b))
    return _blocked(a, b, centre, shape_inv, reach, box)  # type: ignore[no-any-return]
