"""Compiled kernels (numba) for the ring guidance, the numpy code kept as reference.

At a few targets the ring guidance (:mod:`gcs.pipeline.ring_guidance`) is bound by the overhead
of several hundred numpy calls on arrays of 2-200 elements per step, not by arithmetic: the
candidate formations' scoring (hills grown by the margin, lines of sight, soft threats at
G >= G_TH, ring speed), the hill test of the route look-ahead and the soft-threat peak along the
flown paths. Each kernel below replaces the body of one numpy function, element by element,
with the same operations in the same order; the numpy code stays where it was and runs instead
with ``STANDOFF_KERNELS=numpy`` (:mod:`gcs.kernel_config`). tests/test_ring_kernels.py compares
each kernel with its reference, and the whole stage with the kernels on and off.

Agreement: +, -, *, /, comparisons and sqrt are IEEE-exact in both; sin, cos, exp and hypot are
the C library's here and numpy's own SIMD versions there, which may differ in the last bit now
and then; sums over the soft threats run in numpy's pairwise order
(:func:`gcs.pipeline.guidance_kernels._pairwise_sum`); the look-ahead weights' dot product runs
in order (numpy's matmul may pair its terms differently: last-bit differences of a score).

:func:`warm_up` compiles (or loads from the disk cache) every kernel on the argument types the
ring passes, once per process (``Pipeline()`` calls it for a ring mission).

Frame and units: as :mod:`gcs.pipeline.ring_guidance` (local ENU metres, radians
counter-clockwise from +x, seconds, m/s).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numpy.typing import NDArray

from gcs import kernel_config
from gcs.pipeline.guidance_kernels import _pairwise_sum

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
_jit = kernel_config.jit
enabled = kernel_config.enabled


def _c(x: FloatArray) -> FloatArray:
    """``x`` as a C-contiguous, writeable float64 array (itself where it already is one): numba
    compiles one specialisation per (layout, read-only) type, so a broadcast view or a read-only
    array would compile another one in flight."""
    f = x.flags
    if x.dtype == np.float64 and f.c_contiguous and f.writeable:
        return x
    return np.array(x, np.float64, order="C")


def _cb(x: BoolArray) -> BoolArray:
    """:func:`_c` for a bool array."""
    f = x.flags
    if x.dtype == np.bool_ and f.c_contiguous and f.writeable:
        return x
    return np.array(x, np.bool_, order="C")


# ---- pieces shared by the kernels (scalar, inlined by numba) ----------------------------------
@_jit
def _grown_inside(
    x: float,
    y: float,
    z: float,
    m: int,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    margin: float,
) -> bool:
    """ThreatMap.grown_f_xy(...) >= 0 of one point against hill m (the same operations)."""
    c, s = cos_yaw[m], sin_yaw[m]
    dx = x - centre[m, 0]
    dy = y - centre[m, 1]
    dz = z - centre[m, 2]
    u = c * dx + s * dy
    v = -s * dx + c * dy
    a0 = u / (axes[m, 0] + margin)
    a1 = v / (axes[m, 1] + margin)
    a2 = dz / (axes[m, 2] + margin)
    return 1.0 - a0 * a0 - a1 * a1 - a2 * a2 >= 0.0


@_jit
def _segment_blocked(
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
    """ThreatMap.segment_blocked of one segment a -> b (threat_kernels._blocked's tests in its
    order)."""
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


@_jit
def _soft_g(x: float, y: float, centre: FloatArray, quad: FloatArray, lam: FloatArray,
            terms: FloatArray) -> float:  # fmt: skip
    """ThreatMap.soft_g of one point (``terms`` (M2,) scratch): the same terms, summed in
    numpy's pairwise order."""
    n_q = lam.size
    for q in range(n_q):
        dx = x - centre[q, 0]
        dy = y - centre[q, 1]
        e = quad[q, 0] * dx * dx + quad[q, 1] * dx * dy + quad[q, 2] * dy * dy
        terms[q] = lam[q] * math.exp(e)
    return _pairwise_sum(terms, n_q)


# ---- RingGuidance._score -------------------------------------------------------------------
@_jit
def _score(
    tgt_m: FloatArray,
    tgt_w: FloatArray,
    z_f: FloatArray,
    v_min: FloatArray,
    v_max: FloatArray,
    slot_ang: FloatArray,
    phase: FloatArray,
    rate: FloatArray,
    tau: FloatArray,
    wt: FloatArray,
    r: float,
    near: BoolArray,
    use_hard: bool,
    los: bool,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    h_centre: FloatArray,
    h_axes: FloatArray,
    margin: float,
    shape_inv: FloatArray,
    seg_reach: FloatArray,
    seg_box: FloatArray,
    s_centre: FloatArray,
    s_quad: FloatArray,
    s_lam: FloatArray,
    g_th: float,
    speed_margin: float,
) -> FloatArray:
    n_g, n_c = phase.shape
    n_t, k = tau.size, slot_ang.shape[1]
    n_m = near.shape[1]
    use_soft = s_lam.size > 0
    terms = np.empty(max(s_lam.size, 1))
    out = np.zeros((n_g, n_c))
    for g in range(n_g):
        w0, w1 = tgt_w[g, 0], tgt_w[g, 1]
        for c in range(n_c):
            hard_t = 0.0
            soft_t = 0.0
            viol_t = 0.0
            blocked = 0
            om = rate[g, c] * r
            for t in range(n_t):
                cx = tgt_m[g, 0] + tau[t] * w0
                cy = tgt_m[g, 1] + tau[t] * w1
                base = phase[g, c] + rate[g, c] * tau[t]
                n_hard = 0
                n_soft = 0
                viol = 0.0
                for kk in range(k):
                    th = base + slot_ang[g, kk]
                    ct, st = math.cos(th), math.sin(th)
                    px = cx + r * ct
                    py = cy + r * st
                    if use_hard:
                        for m in range(n_m):
                            if near[g, m] and _grown_inside(
                                px, py, z_f[g, kk], m, cos_yaw, sin_yaw, h_centre, h_axes,
                                margin,
                            ):  # fmt: skip
                                n_hard += 1
                                break
                        if los and t == 0:
                            if _segment_blocked(px, py, z_f[g, kk], tgt_m[g, 0], tgt_m[g, 1],
                                                0.0, h_centre, shape_inv, seg_reach, seg_box):  # fmt: skip
                                blocked += 1
                    if use_soft:
                        if _soft_g(px, py, s_centre, s_quad, s_lam, terms) >= g_th:
                            n_soft += 1
                    spd = math.hypot(w0 - om * st, w1 + om * ct)
                    lo = v_min[g, kk] + speed_margin
                    hi = v_max[g, kk] - speed_margin
                    viol += max(lo - spd, 0.0) + max(spd - hi, 0.0)
                hard_t += n_hard * wt[t]
                soft_t += n_soft * wt[t]
                viol_t += viol * wt[t]
            s = 0.0
            if use_hard:
                s += 1000.0 * hard_t
                if los:
                    s += 40.0 * blocked
            if use_soft:
                s += 300.0 * soft_t
            s += 10.0 * viol_t
            out[g, c] = s
    return out


def score(
    tgt_m: FloatArray,
    tgt_w: FloatArray,
    z_f: FloatArray,
    v_min: FloatArray,
    v_max: FloatArray,
    slot_ang: FloatArray,
    phase: FloatArray,
    rate: FloatArray,
    tau: FloatArray,
    wt: FloatArray,
    r: float,
    near: BoolArray | None,
    los: bool,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    margin: float,
    segments: tuple[FloatArray, FloatArray, FloatArray],
    soft: tuple[FloatArray, FloatArray, FloatArray],
    g_th: float,
    speed_margin: float,
) -> FloatArray:
    """RingGuidance._score compiled: the cost (G, C) of formations of phase ``phase`` (G, C)
    turning at ``rate`` (G, C) about targets at ``tgt_m`` (G, 2) moving at ``tgt_w`` (G, 2),
    followers at heights ``z_f`` (G, K) with speed limits ``v_min`` / ``v_max`` (G, K) and slot
    offsets ``slot_ang`` (G, K), flown at the look-ahead times ``tau`` (T,) weighted ``wt``
    (T,), ring radius ``r``. ``near`` (G, M1) the (target, hill) pairs to test (None: no hill
    near any target); ``los`` whether lines of sight count; ``hills`` = (cos yaw, sin yaw,
    centres (M1, 3), semi-axes (M1, 3)) grown by ``margin``; ``segments`` = (P^-1 (M1, 3, 3),
    reach (M1,), box (4, M1)) of ThreatMap.segment_blocked; ``soft`` = (centres (M2, 2),
    -1/2 Q^-1 coefficients (M2, 3), intensities (M2,))."""
    use_hard = near is not None
    nr = _cb(near) if near is not None else np.zeros((phase.shape[0], 0), np.bool_)
    return _score(  # type: ignore[no-any-return]
        _c(tgt_m), _c(tgt_w), _c(z_f), _c(v_min), _c(v_max), _c(slot_ang), _c(phase), _c(rate),
        _c(tau), _c(wt), float(r), nr, use_hard, bool(los), *hills, float(margin), *segments,
        *soft, float(g_th), float(speed_margin),
    )  # fmt: skip


# ---- RingGuidance._hard_hits ---------------------------------------------------------------
@_jit
def _hard_hits(
    pts: FloatArray,
    z_f: FloatArray,
    near: BoolArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    margin: float,
) -> BoolArray:
    n_g, n_p, k = pts.shape[0], pts.shape[1], pts.shape[2]
    n_m = near.shape[1]
    out = np.zeros((n_g, n_p, k), np.bool_)
    for g in range(n_g):
        for m in range(n_m):
            if not near[g, m]:
                continue
            for i in range(n_p):
                for kk in range(k):
                    if out[g, i, kk]:
                        continue
                    if _grown_inside(pts[g, i, kk, 0], pts[g, i, kk, 1], z_f[g, kk], m, cos_yaw,
                                     sin_yaw, centre, axes, margin):  # fmt: skip
                        out[g, i, kk] = True
    return out


def hard_hits(
    pts: FloatArray,
    z_f: FloatArray,
    near: BoolArray,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    margin: float,
) -> BoolArray:
    """RingGuidance._hard_hits compiled: inside a hill grown by ``margin``, (G, ..., K), for
    points ``pts`` (G, ..., K, 2) of each target's followers at heights ``z_f`` (G, K), only
    the (target, hill) pairs of ``near`` (G, M1) tested; ``hills`` as :func:`score`'s."""
    shape = pts.shape[:-1]
    flat = _c(pts).reshape(shape[0], -1, shape[-1], 2)
    out = _hard_hits(flat, _c(z_f), _cb(near), *hills, float(margin))
    return out.reshape(shape)  # type: ignore[no-any-return]


# ---- ring_guidance._soft_peak --------------------------------------------------------------
@_jit
def _soft_peak(
    pts: FloatArray,
    centre: FloatArray,
    radius: float,
    s_centre: FloatArray,
    s_cov_inv: FloatArray,
    s_lam: FloatArray,
    s_sigma: FloatArray,
) -> FloatArray:
    n_s, n_c, n_t = pts.shape[0], pts.shape[1], pts.shape[2]
    n_q = s_lam.size
    out = np.zeros((n_s, n_c))
    keep = np.zeros(n_q, np.bool_)
    acc = np.empty(n_t)
    for s in range(n_s):
        anyk = False
        for q in range(n_q):
            dx = s_centre[q, 0] - centre[s, 0]
            dy = s_centre[q, 1] - centre[s, 1]
            gap = max(math.hypot(dx, dy) - radius, 0.0)
            a = gap / s_sigma[q]
            keep[q] = s_lam[q] * math.exp(-0.5 * (a * a)) > 1e-8
            anyk = anyk or keep[q]
        if not anyk:
            continue
        for c in range(n_c):
            first = True
            for q in range(n_q):
                if not keep[q]:
                    continue
                q01 = s_cov_inv[q, 0, 1] + s_cov_inv[q, 1, 0]
                for t in range(n_t):
                    dx = pts[s, c, t, 0] - s_centre[q, 0]
                    dy = pts[s, c, t, 1] - s_centre[q, 1]
                    e = s_cov_inv[q, 0, 0] * dx * dx + q01 * dx * dy + s_cov_inv[q, 1, 1] * dy * dy
                    term = s_lam[q] * math.exp(-0.5 * e)
                    if first:
                        acc[t] = term
                    else:
                        acc[t] += term
                first = False
            best = acc[0]
            for t in range(1, n_t):
                if acc[t] > best or acc[t] != acc[t]:
                    best = acc[t]
            out[s, c] = best
    return out


def soft_peak(
    pts: FloatArray,
    centre: FloatArray,
    radius: float,
    soft: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
) -> FloatArray:
    """ring_guidance._soft_peak compiled: the peak G along each path (S, C) of ``pts``
    (S, C, T, 2) within ``radius`` of ``centre`` (S, 2); ``soft`` = (centres (M2, 2), Q^-1
    (M2, 2, 2), intensities (M2,), largest standard deviations (M2,))."""
    return _soft_peak(_c(pts), _c(centre), float(radius), *soft)  # type: ignore[no-any-return]


_WARM = False


def warm_up() -> None:
    """Compile (or load from the disk cache) every kernel of this module now, once per process,
    on tiny inputs of the types the ring passes, so that no step compiles. A no-op with the
    kernels off."""
    global _WARM
    if _WARM or not enabled():
        return
    f1, f2, f3 = np.ones(1), np.ones((1, 2)), np.ones((1, 3))
    hills = (f1, f1 * 0.0, f3, f3 * 100.0)
    segments = (np.ones((1, 3, 3)), f1 * 100.0, np.ones((4, 1)))
    soft = (f2, f3 * -1e-6, f1)
    near = np.ones((1, 1), np.bool_)
    for nr in (near, None):
        for los in (True, False):
            score(f2, f2, f2[:, :1], f2[:, :1], f2[:, :1] + 10.0, f2[:, :1], f2, f2, f1, f1,
                  500.0, nr, los, hills, 100.0, segments, soft, 1.1, 2.0)  # fmt: skip
    hard_hits(np.ones((1, 2, 1, 2)), f2[:, :1], near, hills, 100.0)
    soft_peak(np.ones((1, 2, 3, 2)), f2, 100.0, (f2, np.ones((1, 2, 2)), f1, f1 * 100.0))
    _WARM = True
