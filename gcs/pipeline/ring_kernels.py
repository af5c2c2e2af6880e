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
from gcs.pipeline.guidance_kernels import (
    _closest,
    _commands,
    _keep_safe,
    _learned_reach,
    _near_hills,
    _nmax,
    _nmin,
    _pairwise_sum,
    _wrap,
)  # fmt: skip
from gcs.pipeline.kernels import _arange, _hard_pen, _lag1, _sincos_fast
from gcs.threat_kernels import segment_hits

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
_jit = kernel_config.jit
enabled = kernel_config.enabled
# RingGuidance._command under a learned response in one call (:func:`command`); False: the
# piecewise kernels (the tests compare the two)
FUSED_COMMAND = True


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
    # a point farther horizontally than the larger grown semi-axis is outside (F < 0 there: u^2
    # + v^2 = dx^2 + dy^2; the slack covers rounding): no divisions for the far hills
    reach = max(axes[m, 0], axes[m, 1]) + margin
    if dx * dx + dy * dy > reach * reach * (1.0 + 1e-9) + 1e-6:
        return False
    dz = z - centre[m, 2]
    u = c * dx + s * dy
    v = -s * dx + c * dy
    a0 = u / (axes[m, 0] + margin)
    a1 = v / (axes[m, 1] + margin)
    a2 = dz / (axes[m, 2] + margin)
    return bool(1.0 - a0 * a0 - a1 * a1 - a2 * a2 >= 0.0)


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
    s_sigma: FloatArray,
    g_th: float,
    speed_margin: float,
) -> FloatArray:
    n_g, n_c = phase.shape
    n_t, k = tau.size, slot_ang.shape[1]
    n_m = near.shape[1]
    n_q = s_lam.size
    use_soft = n_q > 0
    terms = np.empty(max(n_q, 1))
    kept = np.empty((n_t, max(n_q, 1)), np.int64)
    n_kept = np.zeros(n_t, np.int64)
    slack = np.zeros(n_t)
    ct_k = np.empty(k)
    st_k = np.empty(k)
    out = np.zeros((n_g, n_c))
    for g in range(n_g):
        w0, w1 = tgt_w[g, 0], tgt_w[g, 1]
        # every point of sample t lies R_sf from the target's predicted position: soft threats
        # that cannot add 1e-8 within R_sf + 2 m of it are left out of the sum, their bound kept
        # (ThreatMap.soft_at_least's test; the same decisions as the full sum)
        for t in range(n_t):
            cx = tgt_m[g, 0] + tau[t] * w0
            cy = tgt_m[g, 1] + tau[t] * w1
            n_kept[t] = 0
            slack[t] = 0.0
            for q in range(n_q):
                gap = max(math.hypot(s_centre[q, 0] - cx, s_centre[q, 1] - cy) - (r + 2.0), 0.0)
                a = gap / s_sigma[q]
                bound = s_lam[q] * math.exp(-0.5 * (a * a))
                if bound > 1e-8:
                    kept[t, n_kept[t]] = q
                    n_kept[t] += 1
                else:
                    slack[t] += bound
        for c in range(n_c):
            hard_t = 0.0
            soft_t = 0.0
            viol_t = 0.0
            blocked = 0
            om = rate[g, c] * r
            still = rate[g, c] == 0.0  # the same angles at every sample
            for t in range(n_t):
                cx = tgt_m[g, 0] + tau[t] * w0
                cy = tgt_m[g, 1] + tau[t] * w1
                base = phase[g, c] + rate[g, c] * tau[t]
                n_hard = 0
                n_soft = 0
                viol = 0.0
                nk = n_kept[t]
                for kk in range(k):
                    if t == 0 or not still:
                        th = base + slot_ang[g, kk]
                        ct_k[kk], st_k[kk] = math.cos(th), math.sin(th)
                    ct, st = ct_k[kk], st_k[kk]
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
                            a_z = z_f[g, kk]
                            b_x, b_y = tgt_m[g, 0], tgt_m[g, 1]
                            if segment_hits(
                                px, py, a_z, b_x, b_y, 0.0, h_centre, shape_inv, seg_reach, seg_box
                            ):
                                blocked += 1
                    if use_soft and (nk or slack[t] >= g_th - 1e-9):
                        part = 0.0
                        if nk:
                            for j in range(nk):
                                q = kept[t, j]
                                dx = px - s_centre[q, 0]
                                dy = py - s_centre[q, 1]
                                e = s_quad[q, 0] * dx * dx + s_quad[q, 1] * dx * dy
                                e += s_quad[q, 2] * dy * dy
                                terms[j] = s_lam[q] * math.exp(e)
                            part = _pairwise_sum(terms, nk)
                        if nk == n_q:
                            hit = part >= g_th
                        elif part >= g_th + 1e-9:
                            hit = True
                        elif part + slack[t] >= g_th - 1e-9:  # too close to call: the full sum
                            hit = _soft_g(px, py, s_centre, s_quad, s_lam, terms) >= g_th
                        else:
                            hit = False
                        if hit:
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
    soft: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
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
    -1/2 Q^-1 coefficients (M2, 3), intensities (M2,), largest standard deviations (M2,)):
    threats that cannot reach 1e-8 within the look-ahead's reach of a target are summed only
    where the decision is too close to call without them (the full sum's decisions)."""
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


# ---- RingGuidance._plan_group: the formation's phase fit ------------------------------------
@_jit
def _phase_sums(
    beta: FloatArray, uav: NDArray[np.int64], dpsi: float
) -> tuple[NDArray[np.int64], FloatArray, NDArray[np.complex128]]:
    n_g, k = uav.shape
    uav_o = np.empty((n_g, k), np.int64)
    beta_o = np.empty((n_g, k))
    z = np.empty((n_g, k), np.complex128)
    idx = np.empty(k, np.int64)
    xr = np.empty(k)
    xi = np.empty(k)
    inv = 1.0 / (k + 0.0 * 0.0)  # numpy's complex division by (K + 0j): Smith's scale
    for g in range(n_g):
        for i in range(k):
            idx[i] = i
        for i in range(1, k):  # insertion sort (numpy's for so few: stable)
            j = i
            while j > 0 and beta[g, idx[j]] < beta[g, idx[j - 1]]:
                idx[j], idx[j - 1] = idx[j - 1], idx[j]
                j -= 1
        for i in range(k):
            uav_o[g, i] = uav[g, idx[i]]
            beta_o[g, i] = beta[g, idx[i]]
        for c in range(k):
            for i in range(k):
                a = beta_o[g, i] - ((i - c) % k) * dpsi
                xr[i] = math.cos(a)
                xi[i] = math.sin(a)
            re, im = _complex_sum(xr, xi, k)
            z[g, c] = complex((re + im * 0.0) * inv, (im - re * 0.0) * inv)
    return uav_o, beta_o, z


@_jit
def _complex_sum(xr: FloatArray, xi: FloatArray, k: int) -> tuple[float, float]:
    """The sum of k complex numbers (xr + 1j xi) in numpy's pairwise order (its reduction
    over a contiguous axis: sequential below 4 terms, else 4 interleaved accumulators, for
    k <= 64; beyond, numpy splits in halves: the last bits may differ there)."""
    if k < 4:
        re = -0.0
        im = -0.0
        for i in range(k):
            re += xr[i]
            im += xi[i]
        return re, im
    r0, r1, r2, r3 = xr[0], xr[1], xr[2], xr[3]
    i0, i1, i2, i3 = xi[0], xi[1], xi[2], xi[3]
    j = 4
    while j < k - (k % 4):
        r0 += xr[j]
        r1 += xr[j + 1]
        r2 += xr[j + 2]
        r3 += xr[j + 3]
        i0 += xi[j]
        i1 += xi[j + 1]
        i2 += xi[j + 2]
        i3 += xi[j + 3]
        j += 4
    re = (r0 + r1) + (r2 + r3)
    im = (i0 + i1) + (i2 + i3)
    while j < k:
        re += xr[j]
        im += xi[j]
        j += 1
    return re, im


@_jit
def _weighted_sums(beta_o: FloatArray, w_o: FloatArray, dpsi: float) -> NDArray[np.complex128]:
    n_g, k = beta_o.shape
    z = np.empty((n_g, k), np.complex128)
    xr = np.empty(k)
    xi = np.empty(k)
    for g in range(n_g):
        tot = 0.0
        for i in range(k):
            tot += w_o[g, i]
        inv = 1.0 / (tot + 0.0 * 0.0)  # numpy's complex division by (W + 0j): Smith's scale
        for c in range(k):
            for i in range(k):
                a = beta_o[g, i] - ((i - c) % k) * dpsi
                xr[i] = math.cos(a) * w_o[g, i] - math.sin(a) * 0.0
                xi[i] = math.cos(a) * 0.0 + math.sin(a) * w_o[g, i]
            re, im = _complex_sum(xr, xi, k)
            z[g, c] = complex((re + im * 0.0) * inv, (im - re * 0.0) * inv)
    return z


def weighted_sums(beta_o: FloatArray, w_o: FloatArray, dpsi: float) -> NDArray[np.complex128]:
    """RingGuidance._phase_fit's weighted circular means (``phase_weight_m``) compiled: for
    bearings ``beta_o`` (G, K) in rank order and their weights ``w_o`` (G, K), z (G, c) = the
    weighted mean over the ranks i of exp(1j (beta_i - ((i - c) mod K) dpsi)) (numpy's
    complex product, sum and division)."""
    return _weighted_sums(_c(beta_o), _c(w_o), float(dpsi))  # type: ignore[no-any-return]


def phase_sums(
    beta: FloatArray, uav: NDArray[np.int64], dpsi: float
) -> tuple[NDArray[np.int64], FloatArray, NDArray[np.complex128]]:
    """RingGuidance._phase_fit's sorting and circular means compiled: the followers ``uav``
    (G, K) and their bearings ``beta`` (G, K) ordered by bearing, and z (G, c) = the mean over
    the ranks i of exp(1j (beta_i - ((i - c) mod K) dpsi)) for each label cycle c (numpy's
    complex mean: the same cos, sin, sums and Smith division)."""
    return _phase_sums(  # type: ignore[no-any-return]
        _c(beta), np.ascontiguousarray(uav, np.int64), float(dpsi)
    )


# ---- RingGuidance._plan_group: slots, feed-forward and correction ---------------------------
@_jit
def _slots(
    phi: FloatArray,
    omega: FloatArray,
    slot_ang: FloatArray,
    tgt_m: FloatArray,
    tgt_p: FloatArray,
    tgt_w: FloatArray,
    pm_f: FloatArray,
    v_max: FloatArray,
    r: float,
    dt: float,
    far: float,
    r_th: float,
    tc: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    n_g, k = slot_ang.shape
    vd = np.empty((n_g, k, 2))
    ff_o = np.empty((n_g, k, 2))
    end = np.empty((n_g, k, 2))
    err = np.empty((n_g, k))
    spd = np.empty((n_g, k))
    for g in range(n_g):
        om = omega[g]
        for i in range(k):
            th = phi[g] + slot_ang[g, i]
            ct, st = math.cos(th), math.sin(th)
            ex = (tgt_m[g, 0] + r * ct) - pm_f[g, i, 0]
            ey = (tgt_m[g, 1] + r * st) - pm_f[g, i, 1]
            e_n = math.hypot(ex, ey)
            fade = min(max((far - e_n) / (far - r_th), 0.0), 1.0)
            om_ff = om * fade
            f0 = tgt_w[g, 0] + -om_ff * r * st
            f1 = tgt_w[g, 1] + om_ff * r * ct
            c0, c1 = ex / tc, ey / tc
            cap = v_max[g, i]
            ff_n = math.hypot(f0, f1)
            scale = min(1.0, cap / max(ff_n, 1e-9))
            f0, f1 = f0 * scale, f1 * scale
            b = f0 * c0 + f1 * c1
            cc = c0 * c0 + c1 * c1
            ffn2 = f0 * f0 + f1 * f1
            disc = max(b * b - cc * (ffn2 - cap * cap), 0.0)
            s_max = (-b + math.sqrt(disc)) / max(cc, 1e-12) if cc > 1e-12 else 1.0
            sc = min(max(s_max, 0.0), 1.0)
            vd[g, i, 0] = f0 + sc * c0
            vd[g, i, 1] = f1 + sc * c1
            ff_o[g, i, 0], ff_o[g, i, 1] = f0, f1
            th_end = th + om * 0.5 * dt
            end[g, i, 0] = tgt_p[g, 0] + r * math.cos(th_end)
            end[g, i, 1] = tgt_p[g, 1] + r * math.sin(th_end)
            err[g, i] = e_n
            spd[g, i] = math.hypot(f0, f1)
    return vd, ff_o, end, err, spd


def slots(
    phi: FloatArray,
    omega: FloatArray,
    slot_ang: FloatArray,
    tgt_m: FloatArray,
    tgt_p: FloatArray,
    tgt_w: FloatArray,
    pm_f: FloatArray,
    v_max: FloatArray,
    r: float,
    dt: float,
    far: float,
    r_th: float,
    tc: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """RingGuidance._plan_group's slot block compiled: for the formation (phase ``phi``,
    rotation ``omega`` (G,), slot offsets ``slot_ang`` (G, K)) about targets at mid-step
    ``tgt_m``, at t ``tgt_p`` moving at ``tgt_w`` (G, 2), followers at mid-step ``pm_f``
    (G, K, 2) with top speeds ``v_max`` (G, K): (desired velocities (G, K, 2), slot
    velocities (G, K, 2), slots at t + dt (G, K, 2), distances to the slots at mid-step
    (G, K), the slots' speeds (G, K)). ``far`` / ``r_th``: the rotation's feed-forward fades
    from full at r_TH to none at ``far``; ``tc`` the time constant of the correction."""
    return _slots(  # type: ignore[no-any-return]
        _c(phi), _c(omega), _c(slot_ang), _c(tgt_m), _c(tgt_p), _c(tgt_w), _c(pm_f), _c(v_max),
        float(r), float(dt), float(far), float(r_th), float(tc),
    )  # fmt: skip


# ---- RingGuidance._route_lead: where each slot enters and leaves a hill ---------------------
@_jit
def _route_exits(
    phi: FloatArray,
    omega: FloatArray,
    slot_ang: FloatArray,
    tgt_m: FloatArray,
    tgt_w: FloatArray,
    z_f: FloatArray,
    near: BoolArray,
    tau: FloatArray,
    block_s: float,
    r: float,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    margin: float,
) -> tuple[BoolArray, FloatArray, FloatArray]:
    n_g, k = slot_ang.shape
    n_t, n_m = tau.size, near.shape[1]
    lead = np.zeros((n_g, k), np.bool_)
    goal = np.zeros((n_g, k, 2))
    t_exit = np.zeros((n_g, k))
    for g in range(n_g):
        for i in range(k):
            soon = False
            entered = False
            for t in range(n_t):
                th = (phi[g] + omega[g] * tau[t]) + slot_ang[g, i]
                px = (tgt_m[g, 0] + tau[t] * tgt_w[g, 0]) + r * math.cos(th)
                py = (tgt_m[g, 1] + tau[t] * tgt_w[g, 1]) + r * math.sin(th)
                inside = False
                for m in range(n_m):
                    if near[g, m] and _grown_inside(px, py, z_f[g, i], m, cos_yaw, sin_yaw,
                                                    centre, axes, margin):  # fmt: skip
                        inside = True
                        break
                if inside:
                    if tau[t] <= block_s:
                        soon = True
                    entered = True
                elif entered:  # the first free sample after the first blocked one
                    if soon:
                        lead[g, i] = True
                        goal[g, i, 0], goal[g, i, 1] = px, py
                        t_exit[g, i] = tau[t]
                    break
                elif tau[t] > block_s:
                    break  # not blocked soon: no lead
    return lead, goal, t_exit


def route_exits(
    phi: FloatArray,
    omega: FloatArray,
    slot_ang: FloatArray,
    tgt_m: FloatArray,
    tgt_w: FloatArray,
    z_f: FloatArray,
    near: BoolArray,
    tau: FloatArray,
    block_s: float,
    r: float,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    margin: float,
) -> tuple[BoolArray, FloatArray, FloatArray]:
    """RingGuidance._route_lead's hill test compiled: each slot of the formation (``phi``,
    ``omega`` (G,), ``slot_ang`` (G, K)) flown along the targets' predicted paths at the times
    ``tau`` (T,); (lead (G, K): inside a hill grown by ``margin`` (at the follower's height,
    ``near`` (G, M1) pairs only) at some tau <= ``block_s`` and out again later; the slot's
    position at its first free sample after it first entered (G, K, 2); that sample's time
    (G, K)). Entries where lead is False are 0."""
    return _route_exits(  # type: ignore[no-any-return]
        _c(phi), _c(omega), _c(slot_ang), _c(tgt_m), _c(tgt_w), _c(z_f), _cb(near), _c(tau),
        float(block_s), float(r), *hills, float(margin),
    )  # fmt: skip


# ---- case_guidance.response_paths (the ring's flown-forward candidate paths) ----------------
@_jit
def _response_paths(
    out: FloatArray,
    rows: NDArray[np.int64],
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    err_h: FloatArray,
    err_v: FloatArray,
    tau_h: FloatArray,
    a_lat: FloatArray,
    tau_v: FloatArray,
    a_up: FloatArray,
    a_dn: FloatArray,
    t0: float,
    n_t: int,
    substeps: int,
) -> None:
    n_c = err_h.shape[1]
    h = t0 / substeps
    n_j = n_t * substeps
    step = np.empty(n_j)
    for s in rows:
        w = a_lat[s] / max(v[s], 1.0)
        for j in range(n_j):
            mid = (j + 0.5) * h
            step[j] = (v[s] + _lag1(err_v[s], mid, tau_v[s], a_up[s], a_dn[s])) * h
        for c in range(n_c):
            x = 0.0
            y = 0.0
            for j in range(n_j):
                mid = (j + 0.5) * h
                hd = psi[s] + _lag1(err_h[s, c], mid, tau_h[s], w, w)
                x += step[j] * math.cos(hd)
                y += step[j] * math.sin(hd)
                if j % substeps == substeps - 1:
                    out[s, c, j // substeps, 0] = x + p[s, 0]
                    out[s, c, j // substeps, 1] = y + p[s, 1]


def response_paths(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    err_h: FloatArray,
    err_v: FloatArray,
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    t: FloatArray,
    substeps: int = 2,
    rows: NDArray[np.int64] | None = None,
    out: FloatArray | None = None,
) -> FloatArray:
    """:func:`gcs.pipeline.case_guidance.response_paths` compiled: horizontal positions
    (S, C, T, 2) at times ``t`` (T,) (equally spaced from t[0]) of UAVs at ``p`` (S, 2+)
    heading ``psi`` at speed ``v`` (S,) holding the heading commands psi + ``err_h`` (S, C) and
    speed commands v + ``err_v`` (S,), responding as ``model`` = (heading tau, lateral
    acceleration, speed tau, acceleration up, down) (S,) each says; midpoint rule on
    ``substeps`` sub-intervals per sample. Only the UAVs ``rows`` (None: all) are flown, into
    ``out`` (S, C, T, 2) (None: a new array, the other rows left unset); returns ``out``."""
    n_s, n_c = err_h.shape
    if out is None:
        out = np.empty((n_s, n_c, t.size, 2))
    r = np.arange(n_s) if rows is None else np.ascontiguousarray(rows, np.int64)
    p2 = np.ascontiguousarray(np.asarray(p, np.float64)[:, :2])
    tau_h, a_lat, tau_v, a_up, a_dn = (_c(x) for x in model)
    _response_paths(
        out, r, p2, _c(psi), _c(v), _c(err_h), _c(err_v), tau_h, a_lat, tau_v, a_up, a_dn,
        float(t[0]), int(t.size), int(substeps),
    )  # fmt: skip
    return out


@_jit
def _separation_rows(
    p: FloatArray, v_fly: FloatArray, act: BoolArray, h_sep: float, v_sep: float, t_max: float
) -> BoolArray:
    n = p.shape[0]
    out = np.zeros(n, np.bool_)
    for i in range(n):
        for j in range(i + 1, n):
            if not (act[i] and act[j] and abs(p[i, 2] - p[j, 2]) < v_sep):
                continue
            d0 = math.hypot(p[i, 0] - p[j, 0], p[i, 1] - p[j, 1])
            if d0 <= h_sep + (v_fly[i] + v_fly[j]) * t_max + 1.0:
                out[i] = True
                out[j] = True
    return out


def separation_rows(
    p: FloatArray, v_fly: FloatArray, act: BoolArray, h_sep: float, v_sep: float, t_max: float
) -> BoolArray:
    """(S,) the UAVs of some pair :func:`separation` may find meeting within ``t_max`` (its
    first test): the only rows of the flown paths it reads."""
    return _separation_rows(  # type: ignore[no-any-return]
        _c(p), _c(v_fly), _cb(act), float(h_sep), float(v_sep), float(t_max)
    )


# ---- RingGuidance._separation_mask ---------------------------------------------------------
@_jit
def _separation(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    v_fly: FloatArray,
    act: BoolArray,
    xy: FloatArray,
    t: FloatArray,
    h_sep: float,
    v_sep: float,
    t_max: float,
    max_nb: int,
) -> tuple[BoolArray, int]:
    n = p.shape[0]
    n_c, n_t = xy.shape[1], xy.shape[2]
    out = np.ones((n, n_c), np.bool_)
    # the pairs that may meet: 0 none within the longest horizon, 1 some but none within the
    # paths' own, 2 some (then the mask below)
    stage = 0
    t_last = t[n_t - 1] if n_t else 0.0
    n_pair = 0
    pi = np.empty(n * (n - 1), np.int64)
    pj = np.empty(n * (n - 1), np.int64)
    pd = np.empty(n * (n - 1))
    for i in range(n):
        for j in range(i + 1, n):
            if not (act[i] and act[j] and abs(p[i, 2] - p[j, 2]) < v_sep):
                continue
            d0 = math.hypot(p[i, 0] - p[j, 0], p[i, 1] - p[j, 1])
            if not d0 <= h_sep + (v_fly[i] + v_fly[j]) * t_max + 1.0:
                continue
            stage = max(stage, 1)
            if n_t == 0 or not d0 <= h_sep + (v_fly[i] + v_fly[j]) * t_last + 1.0:
                continue
            stage = 2
            pi[n_pair], pj[n_pair], pd[n_pair] = i, j, d0
            n_pair += 1
    if stage < 2:
        return out, stage
    # each UAV against its nearest few (by distance, ties in the reference's order: the pairs
    # where it is the first, then those where it is the second)
    cand = np.empty(2 * n_pair, np.int64)
    cd = np.empty(2 * n_pair)
    for u in range(n):
        m = 0
        for q in range(n_pair):
            if pi[q] == u:
                cand[m], cd[m] = pj[q], pd[q]
                m += 1
        for q in range(n_pair):
            if pj[q] == u:
                cand[m], cd[m] = pi[q], pd[q]
                m += 1
        for a in range(1, m):  # stable insertion sort by distance
            b = a
            while b > 0 and cd[b] < cd[b - 1]:
                cand[b], cand[b - 1] = cand[b - 1], cand[b]
                cd[b], cd[b - 1] = cd[b - 1], cd[b]
                b -= 1
        for q in range(min(m, max_nb)):
            o = cand[q]
            co, so = math.cos(psi[o]), math.sin(psi[o])
            for c in range(n_c):
                dmin = np.inf
                for k in range(n_t):
                    sx = p[o, 0] + v[o] * t[k] * co
                    sy = p[o, 1] + v[o] * t[k] * so
                    d = math.hypot(xy[u, c, k, 0] - sx, xy[u, c, k, 1] - sy)
                    if d < dmin or d != d:
                        dmin = d
                if dmin < h_sep and dmin < cd[q]:
                    out[u, c] = False
    return out, stage


def separation(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    v_fly: FloatArray,
    act: BoolArray,
    xy: FloatArray,
    t: FloatArray,
    h_sep: float,
    v_sep: float,
    t_max: float,
    max_nb: int,
) -> tuple[BoolArray, int]:
    """RingGuidance._separation_mask compiled, on the flown paths ``xy`` (S, C, T, 2) at times
    ``t`` (T,): (the (S, C) mask, how far the pair tests went: 0 no pair within the longest
    horizon ``t_max``, 1 none within the paths' own, 2 the mask holds). With no path samples
    (T = 0) only the first test: 1 where some pair may meet within ``t_max``."""
    return _separation(  # type: ignore[no-any-return]
        _c(p), _c(psi), _c(v), _c(v_fly), _cb(act), _c(xy), _c(t), float(h_sep), float(v_sep),
        float(t_max), int(max_nb),
    )  # fmt: skip


# ---- RingGuidance._command: the soft-threat tiers and the narrowing of the admissible set ---
@_jit
def _soft_tiers(
    admissible: BoolArray, look: NDArray[np.int64], g_peak: FloatArray, g_buf: float, g_top: float
) -> BoolArray:
    n, n_c = admissible.shape
    ok = np.ones((n, n_c), np.bool_)
    g_adm = np.empty(n_c)
    for li in range(look.size):
        s = look[li]
        least = np.inf
        clear = False
        below = False
        for j in range(n_c):
            g_adm[j] = g_peak[li, j] if admissible[s, j] else np.inf
            if g_adm[j] < least or g_adm[j] != g_adm[j]:
                least = g_adm[j]
            clear = clear or g_adm[j] < g_buf
            below = below or g_adm[j] < g_top
        for j in range(n_c):
            if clear:
                ok[s, j] = g_peak[li, j] < g_buf
            elif below:
                ok[s, j] = g_peak[li, j] < g_top
            else:
                ok[s, j] = g_adm[j] <= least + 1e-3
    return ok


def soft_tiers(
    admissible: BoolArray, look: NDArray[np.int64], g_peak: FloatArray, g_buf: float, g_top: float
) -> BoolArray:
    """RingGuidance._command's soft-threat mask compiled: for the UAVs ``look`` (L,), whose
    paths peak at ``g_peak`` (L, C): the headings clear of G_TH by the buffer (peak below
    ``g_buf``) where an admissible one is, else those below ``g_top`` where an admissible one
    is, else those whose peak is within 1e-3 of the least admissible one; (S, C), True for the
    other UAVs."""
    return _soft_tiers(  # type: ignore[no-any-return]
        _cb(admissible), np.ascontiguousarray(look, np.int64), _c(g_peak), float(g_buf),
        float(g_top),
    )  # fmt: skip


@_jit
def _narrow(
    admissible: BoolArray, mask: BoolArray, cand: FloatArray, desired: FloatArray, moved: BoolArray
) -> BoolArray:
    n, n_c = admissible.shape
    out = admissible.copy()
    for s in range(n):
        keep = False
        for j in range(n_c):
            if admissible[s, j] and mask[s, j]:
                keep = True
                break
        if not keep:
            continue
        best = 0.0
        bi = 0
        for j in range(n_c):
            val = abs(_wrap(cand[s, j] - desired[s])) if admissible[s, j] else 9.0
            if j == 0 or val < best:
                best, bi = val, j
        if not mask[s, bi]:
            moved[s] = True
        for j in range(n_c):
            out[s, j] = admissible[s, j] and mask[s, j]
    return out


def narrow(
    admissible: BoolArray, mask: BoolArray, cand: FloatArray, desired: FloatArray, moved: BoolArray
) -> BoolArray:
    """RingGuidance._command's ``narrow`` compiled: the admissible headings (S, C) that also
    pass ``mask`` (S, C), for each UAV where any does (else unchanged); ``moved`` (S,) set in
    place where the admissible heading nearest the ``desired`` one (S,) (candidates ``cand``
    (S, C)) is lost."""
    assert moved.dtype == np.bool_ and moved.flags.c_contiguous and moved.flags.writeable
    return _narrow(_cb(admissible), _cb(mask), _c(cand), _c(desired), moved)  # type: ignore[no-any-return]


# ---- RingGuidance.__call__: geometry at mid-step and the followers by target ----------------
_FMAX = float(np.finfo(np.float64).max)


@_jit
def _mid_step(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    act: BoolArray,
    assignment: NDArray[np.int64],
    tgt_p: FloatArray,
    tgt_v: FloatArray,
    wind: FloatArray,
    has_wind: bool,
    dt: float,
) -> tuple[
    FloatArray, FloatArray, FloatArray, BoolArray, NDArray[np.int64], NDArray[np.int64],
    NDArray[np.int64],
]:  # fmt: skip
    n, n_t = p.shape[0], tgt_p.shape[0]
    h = 0.5 * dt
    pm = np.empty((n, 2))
    for s in range(n):
        step = h * v[s]
        pm[s, 0] = p[s, 0] + step * math.cos(psi[s])
        pm[s, 1] = p[s, 1] + step * math.sin(psi[s])
        if has_wind:
            pm[s, 0] = pm[s, 0] + h * wind[s, 0]
            pm[s, 1] = pm[s, 1] + h * wind[s, 1]
    tgt_w = np.empty((n_t, 2))
    tgt_m = np.empty((n_t, 2))
    ok = np.empty(n_t, np.bool_)
    for t in range(n_t):
        for j in range(2):
            w = tgt_v[t, j]
            if w != w:
                w = 0.0
            elif w > _FMAX:
                w = _FMAX
            elif w < -_FMAX:
                w = -_FMAX
            tgt_w[t, j] = w
            tgt_m[t, j] = tgt_p[t, j] - h * w
        ok[t] = math.isfinite(tgt_p[t, 0]) and math.isfinite(tgt_p[t, 1])
    task = np.zeros(n, np.bool_)
    s_n = np.zeros(n_t, np.int64)
    for s in range(n):
        a = assignment[s]
        task[s] = act[s] and a >= 0 and a < n_t and ok[a]
        if task[s]:
            s_n[a] += 1
    start = np.empty(n_t, np.int64)
    total = 0
    for t in range(n_t):
        start[t] = total
        total += s_n[t]
    fol = np.empty(total, np.int64)
    fill = start.copy()
    for s in range(n):  # by target, in UAV order within one (a stable sort)
        if task[s]:
            fol[fill[assignment[s]]] = s
            fill[assignment[s]] += 1
    return pm, tgt_m, tgt_w, task, fol, s_n, start


# ---- RingGuidance._command: desired heading, wanted speed, case, candidates -----------------
@_jit
def _wants(
    task: BoolArray,
    ang: FloatArray,
    v_des: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    v_lo: FloatArray,
    v_hi: FloatArray,
    brake_on: bool,
    slot_speed: FloatArray,
    a_dn: FloatArray,
    err_m: FloatArray,
    r_th: float,
    delta: FloatArray,
) -> tuple[FloatArray, FloatArray, NDArray[np.int64], FloatArray, FloatArray]:
    n, n_c = delta.shape
    desired = np.empty(n)
    speed = np.empty(n)
    case = np.empty(n, np.int64)
    cand = np.empty((n, n_c))
    change = np.empty((n, n_c + 1))
    for s in range(n):
        d = ang[s] if task[s] else psi[s]
        desired[s] = d if math.isfinite(d) else psi[s]
        want = math.hypot(v_des[s, 0], v_des[s, 1]) if task[s] else v[s]
        if not math.isfinite(want):
            want = v[s]
        if brake_on:
            brake = math.sqrt(slot_speed[s] * slot_speed[s] + 2.0 * a_dn[s] * err_m[s])
            if task[s] and math.isfinite(brake):
                want = _nmin(want, brake)
        speed[s] = _nmin(_nmax(want, v_lo[s]), v_hi[s])
        case[s] = 3 if err_m[s] > r_th else 4
        for c in range(n_c):
            cand[s, c] = _wrap(psi[s] + delta[s, c])
            change[s, c] = delta[s, c]
        change[s, n_c] = _wrap(desired[s] - psi[s])
    return desired, speed, case, cand, change


def wants(
    task: BoolArray,
    ang: FloatArray,
    v_des: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    v_lo: FloatArray,
    v_hi: FloatArray,
    brake: tuple[FloatArray, FloatArray] | None,
    err_m: FloatArray,
    r_th: float,
    delta: FloatArray,
) -> tuple[FloatArray, FloatArray, NDArray[np.int64], FloatArray, FloatArray]:
    """RingGuidance._command's set-up compiled: (desired headings (S,): the desired velocity's
    direction ``ang`` (np.arctan2 of ``v_des`` (S, 2)) for UAVs with a task, else the heading;
    speeds (S,): |v_des| within the reachable [v_lo, v_hi] (S,), at most the learned braking
    speed where ``brake`` = (slot speeds, deceleration) (S,) each; cases (S,) 3 beyond r_TH of
    the slot, else 4; the candidate headings (S, C) psi + ``delta`` wrapped; the heading changes
    (S, C + 1) the commands are planned for: ``delta`` and the desired heading's)."""
    on = brake is not None
    ss, a_dn = brake if brake is not None else (v, v)
    return _wants(  # type: ignore[no-any-return]
        _cb(task), _c(ang), _c(v_des), _c(psi), _c(v), _c(v_lo), _c(v_hi), on, _c(ss),
        _c(a_dn), _c(err_m), float(r_th), _c(delta),
    )  # fmt: skip


# ---- RingGuidance._around: the way round the first hill in the way -------------------------
@_jit
def _around(
    start: FloatArray,
    goal: FloatArray,
    z: FloatArray,
    d: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    section: FloatArray,
    shape_inv: FloatArray,
    seg_reach: FloatArray,
    seg_box: FloatArray,
    margin: float,
    s_centre: FloatArray,
    s_quad: FloatArray,
    s_lam: FloatArray,
    soft_thr: float,
) -> FloatArray:
    n_l, n_m = start.shape[0], centre.shape[0]
    out = d.copy()
    terms = np.empty(max(s_lam.size, 1))
    for i in range(n_l):
        sx, sy, zi = start[i, 0], start[i, 1], z[i]
        if not segment_hits(sx, sy, zi, goal[i, 0], goal[i, 1], zi, centre, shape_inv,
                                seg_reach, seg_box):  # fmt: skip
            continue
        g0, g1 = goal[i, 0] - sx, goal[i, 1] - sy
        ss = max(g0 * g0 + g1 * g1, 1e-9)
        m_best = -1
        t_best = np.inf
        for m in range(n_m):
            dz = (zi - centre[m, 2]) / axes[m, 2]
            if not 1.0 - dz * dz > 0.0:
                continue
            t = ((centre[m, 0] - sx) * g0 + (centre[m, 1] - sy) * g1) / ss
            t = min(max(t, 0.0), 1.0)
            if _grown_inside(sx + t * g0, sy + t * g1, zi, m, cos_yaw, sin_yaw, centre, axes,
                             margin) and t < t_best:  # fmt: skip
                m_best, t_best = m, t
        if m_best < 0:
            continue
        m = m_best
        dz = (zi - centre[m, 2]) / axes[m, 2]
        scale = 1.0 - dz * dz
        norm = max(math.hypot(g0, g1), 1e-9)
        n0, n1 = -g1 / norm, g0 / norm
        v0 = n0 * (section[m, 0, 0] * scale) + n1 * (section[m, 1, 0] * scale)
        v1 = n0 * (section[m, 0, 1] * scale) + n1 * (section[m, 1, 1] * scale)
        reach = math.sqrt(max(v0 * n0 + v1 * n1, 0.0)) + margin + 200.0
        best_x, best_y, best_cost = 0.0, 0.0, np.inf
        for side in (1.0, -1.0):
            vx = centre[m, 0] + side * reach * n0
            vy = centre[m, 1] + side * reach * n1
            cost = math.hypot(vx - sx, vy - sy) + math.hypot(goal[i, 0] - vx, goal[i, 1] - vy)
            for q in range(n_m):
                if _grown_inside(vx, vy, zi, q, cos_yaw, sin_yaw, centre, axes, margin):
                    cost += 1e5
                    break
            if s_lam.size and _soft_g(vx, vy, s_centre, s_quad, s_lam, terms) >= soft_thr:
                cost += 1e4
            if cost < best_cost:
                best_x, best_y, best_cost = vx, vy, cost
        out[i, 0] = best_x - sx
        out[i, 1] = best_y - sy
    return out


def around(
    start: FloatArray,
    goal: FloatArray,
    z: FloatArray,
    d: FloatArray,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    segments: tuple[FloatArray, FloatArray, FloatArray],
    margin: float,
    soft: tuple[FloatArray, FloatArray, FloatArray],
    soft_thr: float,
) -> FloatArray:
    """RingGuidance._around compiled: the directions (L, 2) from ``start`` to ``goal`` (L, 2)
    at heights ``z`` (L,): ``d`` where the segment crosses no hill, else towards the better of
    the two points beside the first hill (grown by ``margin``) in the way. ``hills`` = (cos
    yaw, sin yaw, centres, semi-axes, sections at the centre height (M1, 2, 2)); ``segments``
    as :func:`score`'s; ``soft`` = (centres, -1/2 Q^-1 coefficients, intensities): a point at
    G >= ``soft_thr`` costs 1e4 m, one inside a hill 1e5 m. The hill's extent across the line
    is summed in order (numpy's matmul, BLAS, may fuse multiply-adds: last-bit differences)."""
    return _around(  # type: ignore[no-any-return]
        _c(start), _c(goal), _c(z), _c(d), *hills, *segments, float(margin), *soft,
        float(soft_thr),
    )  # fmt: skip


# ---- RingGuidance.__call__'s formation planning, every group in one call ---------------------
@_jit
def _num(x: float) -> float:
    """bearings.nan_to_num of one float (NaN -> 0, +-inf -> +-max float)."""
    if x != x:
        return 0.0
    return min(max(x, -_FMAX), _FMAX)


@_jit
def _argmin_row(a: FloatArray, g: int) -> int:
    """np.argmin(a[g]): the first least entry (the first NaN if any)."""
    best = 0
    for c in range(1, a.shape[1]):
        x = a[g, c]
        if x != x:
            if a[g, best] == a[g, best]:
                return c
        elif x < a[g, best]:
            best = c
    return best


@_jit
def _plan(
    p: FloatArray,
    pm: FloatArray,
    tgt_p: FloatArray,
    tgt_m: FloatArray,
    tgt_w: FloatArray,
    fol: NDArray[np.int64],
    s_n: NDArray[np.int64],
    start: NDArray[np.int64],
    memory: FloatArray,
    v_min_all: FloatArray,
    v_max_all: FloatArray,
    shifts: FloatArray,
    rates: FloatArray,
    tau: FloatArray,
    wt: FloatArray,
    route_tau: FloatArray,
    prm: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    h_centre: FloatArray,
    h_axes: FloatArray,
    section: FloatArray,
    shape_inv: FloatArray,
    seg_reach: FloatArray,
    seg_box: FloatArray,
    s_centre: FloatArray,
    s_quad: FloatArray,
    s_lam: FloatArray,
    s_sigma: FloatArray,
    v_des: FloatArray,
    slot_end: FloatArray,
    err_m: FloatArray,
    slot_speed: FloatArray,
) -> None:
    r, dt, g_th, margin = prm[0], prm[1], prm[2], prm[3]
    speed_margin, shift_w, block_s, far = prm[4], prm[5], prm[6], prm[7]
    r_th, tc, soft_thr = prm[8], prm[9], prm[10]
    route_on = prm[11] > 0.0
    w_len = prm[12]
    lead_m, lead_from, lead_once = prm[13], prm[14], prm[15] > 0.0
    n_tgt = tgt_p.shape[0]
    n_m = h_centre.shape[0]
    n_q = s_lam.size
    n_t = tau.size
    terms = np.empty(max(n_q, 1))
    k_top = 0
    for t in range(n_tgt):
        k_top = max(k_top, s_n[t])
    for k in range(1, k_top + 1):  # the groups of targets with k followers, k ascending
        n_g = 0
        for t in range(n_tgt):
            if s_n[t] == k:
                n_g += 1
        if n_g == 0:
            continue
        group = np.empty(n_g, np.int64)
        j = 0
        for t in range(n_tgt):
            if s_n[t] == k:
                group[j] = t
                j += 1
        dpsi = math.pi / 2.0 if k == 2 else 2.0 * math.pi / max(k, 1)
        uav = np.empty((n_g, k), np.int64)
        beta = np.empty((n_g, k))
        tg_m = np.empty((n_g, 2))
        tg_w = np.empty((n_g, 2))
        tg_p = np.empty((n_g, 2))
        w0 = np.empty(n_g)
        phi_pred = np.empty(n_g)
        for gi in range(n_g):
            t = group[gi]
            tg_m[gi, 0], tg_m[gi, 1] = tgt_m[t, 0], tgt_m[t, 1]
            tg_w[gi, 0], tg_w[gi, 1] = tgt_w[t, 0], tgt_w[t, 1]
            tg_p[gi, 0], tg_p[gi, 1] = tgt_p[t, 0], tgt_p[t, 1]
            w0[gi] = _num(memory[t, 1])
            phi_pred[gi] = memory[t, 0] + w0[gi] * dt
            for i in range(k):
                u = fol[start[t] + i]
                uav[gi, i] = u
                beta[gi, i] = math.atan2(pm[u, 1] - tg_m[gi, 1], pm[u, 0] - tg_m[gi, 0])
        # _phase_fit: the label cycle of the best circular fit and the formation's phase
        uav_o, _beta_o, z = _phase_sums(beta, uav, dpsi)
        if w_len > 0.0 or lead_m > 0.0:  # RingGuidance._phase_fit's one weight array:
            # phase_lead_m (an incoming follower weighs more) times phase_weight_m's factor
            w_o = np.empty((n_g, k))
            for gi in range(n_g):
                t = group[gi]
                leading = lead_m > 0.0
                if leading and lead_once and memory.shape[1] > 3:  # until formed once
                    formed = memory[t, 3] > 0.0
                    leading = not formed
                    near_all = True
                    for i in range(k):
                        u = fol[start[t] + i]
                        d_u = math.hypot(pm[u, 0] - tg_m[gi, 0], pm[u, 1] - tg_m[gi, 1])
                        if not d_u <= r + r_th:
                            near_all = False
                    memory[t, 3] = 1.0 if formed or near_all else np.nan
                for i in range(k):
                    u = uav_o[gi, i]
                    d_i = math.hypot(pm[u, 0] - tg_m[gi, 0], pm[u, 1] - tg_m[gi, 1])
                    wl = 1.0 + max(d_i - lead_from, 0.0) / lead_m if leading else 1.0
                    if w_len > 0.0:
                        wl = wl / (1.0 + max(d_i - r - r_th, 0.0) / w_len)
                    w_o[gi, i] = wl
            z = _weighted_sums(_beta_o, w_o, dpsi)
        phase0 = np.empty(n_g)
        c_best = np.zeros(n_g, np.int64)
        slot_ang = np.empty((n_g, k))
        for gi in range(n_g):
            has_prev = math.isfinite(phi_pred[gi])
            best = -np.inf
            for c in range(k):
                zc = z[gi, c]
                fit = abs(zc)
                if has_prev:
                    fit = fit + 0.05 * math.cos(math.atan2(zc.imag, zc.real) - phi_pred[gi])
                else:
                    fit = fit + 0.0
                if fit > best or c == 0:
                    best = fit
                    c_best[gi] = c
            zb = z[gi, c_best[gi]]
            phase0[gi] = math.atan2(zb.imag, zb.real)
            for i in range(k):
                slot_ang[gi, i] = ((i - c_best[gi]) % k) * dpsi
        v_min = np.empty((n_g, k))
        v_max = np.empty((n_g, k))
        z_f = np.empty((n_g, k))
        pm_f = np.empty((n_g, k, 2))
        for gi in range(n_g):
            for i in range(k):
                u = uav_o[gi, i]
                v_min[gi, i] = v_min_all[u]
                v_max[gi, i] = v_max_all[u]
                z_f[gi, i] = p[u, 2]
                pm_f[gi, i, 0], pm_f[gi, i, 1] = pm[u, 0], pm[u, 1]
        # _hill_gap and _hazard
        speed_w = -np.inf
        for gi in range(n_g):
            speed_w = _nmax(speed_w, math.hypot(tg_w[gi, 0], tg_w[gi, 1]))
        reach = r + speed_w * tau[n_t - 1] + 1.0
        gap = np.empty((n_g, n_m))
        near = np.zeros((n_g, n_m), np.bool_)
        any_near = False
        for gi in range(n_g):
            for m in range(n_m):
                grown = max(h_axes[m, 0], h_axes[m, 1]) + margin
                dcx = h_centre[m, 0] - tg_m[gi, 0]
                dcy = h_centre[m, 1] - tg_m[gi, 1]
                gap[gi, m] = math.hypot(dcx, dcy) - grown
                near[gi, m] = gap[gi, m] <= reach
                any_near = any_near or near[gi, m]
        hazard = any_near
        if not hazard and n_q:
            for gi in range(n_g):
                for q in range(n_q):
                    dcx = s_centre[q, 0] - tg_m[gi, 0]
                    dcy = s_centre[q, 1] - tg_m[gi, 1]
                    a = _nmax(math.hypot(dcx, dcy) - reach, 0.0) / s_sigma[q]
                    terms[q] = s_lam[q] * math.exp(-0.5 * (a * a))
                if _pairwise_sum(terms, n_q) >= g_th:
                    hazard = True
                    break
        # candidates: phase shifts at the last rate ...
        n_sh = shifts.size if hazard else 1
        phase = np.empty((n_g, n_sh))
        rate = np.empty((n_g, n_sh))
        for gi in range(n_g):
            for c in range(n_sh):
                phase[gi, c] = phase0[gi] + shifts[c]
                rate[gi, c] = w0[gi]
        sc = _score(
            tg_m, tg_w, z_f, v_min, v_max, slot_ang, phase, rate, tau, wt, r, near, any_near,
            True, cos_yaw, sin_yaw, h_centre, h_axes, margin, shape_inv, seg_reach, seg_box,
            s_centre, s_quad, s_lam, s_sigma, g_th, speed_margin,
        )  # fmt: skip
        phi = np.empty(n_g)
        for gi in range(n_g):
            spare = np.inf
            fast_t = 0.0  # the shift-time cost only about a target at least as fast as every
            if shift_w > 0.0:  # follower's minimum speed (_shift_time_cost)
                w_n = math.hypot(tg_w[gi, 0], tg_w[gi, 1])
                v_lo_top = -np.inf
                for i in range(k):
                    spare = _nmin(spare, v_max[gi, i])
                    v_lo_top = _nmax(v_lo_top, v_min[gi, i])
                spare = spare - w_n
                fast_t = 1.0 if w_n >= v_lo_top else 0.0
            has_prev = math.isfinite(phi_pred[gi])
            for c in range(n_sh):
                sc[gi, c] += 3.0 * abs(shifts[c])
                if shift_w > 0.0:
                    sc[gi, c] += shift_w * (r * abs(shifts[c]) / _nmax(spare, 5.0)) * fast_t
                if has_prev:
                    cont = abs(_wrap(phase0[gi] + shifts[c] - phi_pred[gi]))
                    sc[gi, c] += 2.0 * _num(cont)
                else:
                    sc[gi, c] += 0.0
            phi[gi] = _wrap(phase0[gi] + shifts[_argmin_row(sc, gi)])
        # ... then rotation rates at the best shift
        fast = True
        any_w0 = False
        for gi in range(n_g):
            ws = math.hypot(tg_w[gi, 0], tg_w[gi, 1])
            any_w0 = any_w0 or w0[gi] != 0.0
            for i in range(k):
                if not ((ws >= v_min[gi, i] + speed_margin + 1.0) and (ws <= v_max[gi, i] - 5.0)):
                    fast = False
        omega = np.zeros(n_g)
        if hazard or not fast or any_w0:
            n_r = rates.size
            phase_r = np.empty((n_g, n_r))
            rate_r = np.empty((n_g, n_r))
            for gi in range(n_g):
                for c in range(n_r):
                    phase_r[gi, c] = phi[gi]
                    rate_r[gi, c] = rates[c]
            sc = _score(
                tg_m, tg_w, z_f, v_min, v_max, slot_ang, phase_r, rate_r, tau, wt, r, near,
                any_near, False, cos_yaw, sin_yaw, h_centre, h_axes, margin, shape_inv,
                seg_reach, seg_box, s_centre, s_quad, s_lam, s_sigma, g_th, speed_margin,
            )  # fmt: skip
            for gi in range(n_g):
                sw = np.sign(w0[gi])
                for c in range(n_r):
                    sc[gi, c] += abs(rates[c]) * r / 10.0
                    if np.sign(rates[c]) * sw < 0.0:  # reversing the rotation's sense
                        sc[gi, c] += 3.0
                    else:
                        sc[gi, c] += 0.0
                omega[gi] = rates[_argmin_row(sc, gi)]
        for gi in range(n_g):
            t = group[gi]
            memory[t, 0], memory[t, 1], memory[t, 2] = phi[gi], omega[gi], c_best[gi]
        # slots, feed-forward and correction
        vd, ff, end, err, spd = _slots(
            phi, omega, slot_ang, tg_m, tg_p, tg_w, pm_f, v_max, r, dt, far, r_th, tc
        )
        # _route_lead: the detour a hill on the route forces, started early
        if hazard and n_m and route_on:
            reach_r = r + speed_w * route_tau[route_tau.size - 1] + 1.0
            near_r = np.zeros((n_g, n_m), np.bool_)
            any_r = False
            for gi in range(n_g):
                for m in range(n_m):
                    near_r[gi, m] = gap[gi, m] <= reach_r
                    any_r = any_r or near_r[gi, m]
            if any_r:
                lead, goal, t_gk = _route_exits(
                    phi, omega, slot_ang, tg_m, tg_w, z_f, near_r, route_tau, block_s, r,
                    cos_yaw, sin_yaw, h_centre, h_axes, margin,
                )  # fmt: skip
                n_l = 0
                for gi in range(n_g):
                    for i in range(k):
                        if lead[gi, i]:
                            n_l += 1
                if n_l:
                    st = np.empty((n_l, 2))
                    gl = np.empty((n_l, 2))
                    zl = np.empty(n_l)
                    dl = np.empty((n_l, 2))
                    li = 0
                    for gi in range(n_g):
                        for i in range(k):
                            if lead[gi, i]:
                                st[li, 0], st[li, 1] = pm_f[gi, i, 0], pm_f[gi, i, 1]
                                gl[li, 0], gl[li, 1] = goal[gi, i, 0], goal[gi, i, 1]
                                zl[li] = z_f[gi, i]
                                dl[li, 0] = gl[li, 0] - st[li, 0]
                                dl[li, 1] = gl[li, 1] - st[li, 1]
                                li += 1
                    way = _around(
                        st, gl, zl, dl, cos_yaw, sin_yaw, h_centre, h_axes, section, shape_inv,
                        seg_reach, seg_box, margin, s_centre, s_quad, s_lam, soft_thr,
                    )  # fmt: skip
                    li = 0
                    for gi in range(n_g):
                        for i in range(k):
                            if lead[gi, i]:
                                dist = math.hypot(dl[li, 0], dl[li, 1])
                                t_e = _nmax(t_gk[gi, i], dt)
                                need = _nmax(
                                    1.25 * dist / t_e, math.hypot(ff[gi, i, 0], ff[gi, i, 1])
                                )
                                need = _nmin(need, v_max[gi, i])
                                dn = _nmax(math.hypot(way[li, 0], way[li, 1]), 1e-9)
                                vd[gi, i, 0] = way[li, 0] / dn * need
                                vd[gi, i, 1] = way[li, 1] / dn * need
                                li += 1
        for gi in range(n_g):
            for i in range(k):
                u = uav_o[gi, i]
                v_des[u, 0], v_des[u, 1] = vd[gi, i, 0], vd[gi, i, 1]
                slot_end[u, 0], slot_end[u, 1] = end[gi, i, 0], end[gi, i, 1]
                err_m[u] = err[gi, i]
                slot_speed[u] = spd[gi, i]


@_jit
def _mid_plan(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    act: BoolArray,
    assignment: NDArray[np.int64],
    tgt_p: FloatArray,
    tgt_v: FloatArray,
    wind: FloatArray,
    has_wind: bool,
    memory: FloatArray,
    v_min_all: FloatArray,
    v_max_all: FloatArray,
    shifts: FloatArray,
    rates: FloatArray,
    tau: FloatArray,
    wt: FloatArray,
    route_tau: FloatArray,
    prm: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    h_centre: FloatArray,
    h_axes: FloatArray,
    section: FloatArray,
    shape_inv: FloatArray,
    seg_reach: FloatArray,
    seg_box: FloatArray,
    s_centre: FloatArray,
    s_quad: FloatArray,
    s_lam: FloatArray,
    s_sigma: FloatArray,
) -> tuple[BoolArray, FloatArray, FloatArray, FloatArray, FloatArray, BoolArray]:
    pm, tgt_m, tgt_w, task, fol, s_n, start = _mid_step(
        p, psi, v, act, assignment, tgt_p, tgt_v, wind, has_wind, prm[1]
    )
    n = p.shape[0]
    v_des = np.full((n, 2), np.nan)
    slot_end = np.full((n, 2), np.nan)
    err_m = np.zeros(n)
    slot_speed = np.zeros(n)
    _plan(
        p, pm, tgt_p, tgt_m, tgt_w, fol, s_n, start, memory, v_min_all, v_max_all, shifts, rates,
        tau, wt, route_tau, prm, cos_yaw, sin_yaw, h_centre, h_axes, section, shape_inv,
        seg_reach, seg_box, s_centre, s_quad, s_lam, s_sigma, v_des, slot_end, err_m, slot_speed,
    )  # fmt: skip
    slow_tgt = np.zeros(n, np.bool_)  # RingGuidance._slow_targets
    for s in range(n):
        if task[s]:
            t = assignment[s]
            slow_tgt[s] = math.hypot(tgt_w[t, 0], tgt_w[t, 1]) < v_min_all[s]
    return task, v_des, slot_end, err_m, slot_speed, slow_tgt


def mid_plan(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    act: BoolArray,
    assignment: NDArray[np.int64],
    tgt_p: FloatArray,
    tgt_v: FloatArray,
    wind: FloatArray | None,
    memory: FloatArray,
    speed_limits: tuple[FloatArray, FloatArray],
    grids: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    prm: FloatArray,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    segments: tuple[FloatArray, FloatArray, FloatArray],
    soft: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
) -> tuple[BoolArray, FloatArray, FloatArray, FloatArray, FloatArray, BoolArray]:
    """RingGuidance.__call__ up to its commands compiled: :func:`_mid_step`'s set-up (the
    arguments up to ``wind`` as its), then the formation planning, every group of targets in one
    call: (RingGuidance._plan_group for each follower count K, ascending: _phase_fit, _hill_gap,
    _hazard, the phase-shift then rotation-rate candidates by :func:`_score`, the continuity,
    shift, rate and sense costs, _slots, _route_lead by :func:`_route_exits` and
    :func:`_around`), the same operations in the same order. ``memory`` (N, 3)
    updated in place; ``speed_limits`` (v_min, v_max) (S,); ``grids`` = (phase shifts, rotation
    rates, look-ahead times, their weights, the route look-ahead's times); ``prm`` = (R_sf, dt,
    G_TH, margin, speed margin, shift_time_weight, route_block_s, approach_far_m, r_TH,
    time_constant_s, G_TH less the soft buffer, route look-ahead on (1) / off (0),
    phase_weight_m, phase_lead_m, phase_lead_from_m, phase_lead_once (1) / off (0));
    ``memory`` (N, 4) with phase_lead_once (its fourth column the "formed once" flag); ``hills``
    as :func:`around`'s, ``segments`` as :func:`score`'s, ``soft`` = (centres, -1/2 Q^-1
    coefficients, intensities, largest standard deviations). Returns (which UAVs follow a
    target with a position (S,), their desired velocities (S, 2), slots at t + dt (S, 2),
    distances to the slots at mid-step (S,), the slots' speeds (S,); NaN / 0 for the others;
    the followers of targets slower than their minimum speed (S,), RingGuidance._slow_targets)."""
    w = np.zeros((0, 2)) if wind is None else _c(wind)
    return _mid_plan(  # type: ignore[no-any-return]
        _c(p), _c(psi), _c(v), _cb(act), np.ascontiguousarray(assignment, np.int64), _c(tgt_p),
        _c(tgt_v), w, wind is not None, memory, _c(speed_limits[0]), _c(speed_limits[1]),
        *grids, prm, *hills, *segments, *soft,
    )  # fmt: skip


# ---- RingGuidance._command's learned-response plan, per UAV as the checks need it -----------
@_jit
def _plan_rows(
    rows: NDArray[np.int64],
    done: BoolArray,
    err_x: FloatArray,
    err_v: FloatArray,
    v: FloatArray,
    speed: FloatArray,
    change: FloatArray,
    tau_h: FloatArray,
    a_lat: FloatArray,
    tau_v: FloatArray,
    a_up: FloatArray,
    a_dn: FloatArray,
    v_min: FloatArray,
    v_max: FloatArray,
    dt: float,
    cap: float,
    frac: FloatArray,
) -> None:
    n_new = 0
    for s in rows:
        if not done[s]:
            n_new += 1
    if n_new == 0:
        return
    idx = np.empty(n_new, np.int64)
    j = 0
    for s in rows:
        if not done[s]:
            idx[j] = s
            j += 1
    e_h, d_v = _commands(
        v[idx], speed[idx], change[idx], tau_h[idx], a_lat[idx], tau_v[idx], a_up[idx],
        a_dn[idx], v_min[idx], v_max[idx], dt, cap, frac,
    )  # fmt: skip
    for j in range(n_new):
        s = idx[j]
        err_x[s, :] = e_h[j, :]
        err_v[s] = (v[s] + d_v[j]) - v[s]
        done[s] = True


@_jit
def _turning_paths(
    out: FloatArray,
    rows: NDArray[np.int64],
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    err_h: FloatArray,
    err_v: FloatArray,
    tau_h: FloatArray,
    a_lat: FloatArray,
    tau_v: FloatArray,
    a_up: FloatArray,
    a_dn: FloatArray,
    t0: float,
    n_t: int,
    substeps: int,
) -> None:
    """:func:`_response_paths` (the first ``out.shape[1]`` columns of ``err_h``) with the
    heading's sines and cosines taken as :func:`gcs.pipeline.kernels._learned_penetration`
    takes them: on the lag's ramp the heading turns by the same angle every substep (a
    rotation), in its decay it is (psi + a) -+ e_s E_j with E_j geometric, whose small angles'
    sin and cos are their series (:func:`_sincos_fast`); one exp and a few sines a path instead
    of an exp, a sin and a cos a substep. The same positions to rounding (1e-12 relative;
    tests/test_ring_kernels.py)."""
    n_c = out.shape[1]
    h = t0 / substeps
    n_j = n_t * substeps
    step = np.empty(n_j)
    for s in rows:
        tau, rate = tau_h[s], a_lat[s] / max(v[s], 1.0)
        q = math.exp(-h / tau)
        for j in range(n_j):
            mid = (j + 0.5) * h
            step[j] = (v[s] + _lag1(err_v[s], mid, tau_v[s], a_up[s], a_dn[s])) * h
        for c in range(n_c):
            e = err_h[s, c]
            a = abs(e)
            knee = rate * tau
            e_s = knee if knee < a else a  # _lag1's constants of this candidate
            t_sat = (a - e_s) / rate
            sgn = 1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0)
            if e != e or not (tau > 0.0) or not (rate > 0.0):
                sgn = np.nan  # (NaN in, NaN out, as _lag1)
            ch = math.cos(psi[s] + sgn * rate * 0.5 * h)  # the ramp: psi + sgn w t
            sh = math.sin(psi[s] + sgn * rate * 0.5 * h)
            cd, sd = math.cos(sgn * rate * h), math.sin(sgn * rate * h)
            hh = psi[s] + sgn * a  # the decay: hh - sgn e_s E
            c_h, s_h = math.cos(hh), math.sin(hh)
            ramp = True
            left = 0.0
            x, y = 0.0, 0.0
            for j in range(n_j):
                mid = (j + 0.5) * h
                if ramp and mid <= t_sat:
                    if j > 0:
                        ch, sh = ch * cd - sh * sd, sh * cd + ch * sd
                    cj, sj = ch, sh
                else:
                    if ramp:
                        ramp = False
                        left = e_s * math.exp(-(mid - t_sat) / tau)
                    else:
                        left = left * q
                    f = sgn * left
                    if abs(f) <= 0.3:
                        sf, cf = _sincos_fast(f)
                    else:
                        sf, cf = math.sin(f), math.cos(f)
                    cj = c_h * cf + s_h * sf
                    sj = s_h * cf - c_h * sf
                x += step[j] * cj
                y += step[j] * sj
                if j % substeps == substeps - 1:
                    out[s, c, j // substeps, 0] = x + p[s, 0]
                    out[s, c, j // substeps, 1] = y + p[s, 1]


@_jit
def _fly_rows(
    rows: NDArray[np.int64],
    flown: BoolArray,
    out: FloatArray,
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    err_x: FloatArray,
    err_v: FloatArray,
    tau_h: FloatArray,
    a_lat: FloatArray,
    tau_v: FloatArray,
    a_up: FloatArray,
    a_dn: FloatArray,
    times: FloatArray,
    wind: FloatArray,
    windy: bool,
) -> None:
    n_new = 0
    for s in rows:
        if not flown[s]:
            n_new += 1
    if n_new == 0:
        return
    idx = np.empty(n_new, np.int64)
    j = 0
    for s in rows:
        if not flown[s]:
            idx[j] = s
            j += 1
    n_c = out.shape[1]
    _turning_paths(out, idx, p, psi, v, err_x, err_v, tau_h, a_lat, tau_v, a_up, a_dn, times[0],
                   times.size, 2)  # fmt: skip
    for s in idx:
        flown[s] = True
        if windy:  # the air mass carries the path: + w t
            for c in range(n_c):
                for t in range(times.size):
                    out[s, c, t, 0] += wind[s, 0] * times[t]
                    out[s, c, t, 1] += wind[s, 1] * times[t]


@_jit
def _chosen(
    idx: NDArray[np.int64],
    exact: BoolArray,
    change: FloatArray,
    done: BoolArray,
    err_x: FloatArray,
    err_v: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    speed: FloatArray,
    tau_h: FloatArray,
    a_lat: FloatArray,
    tau_v: FloatArray,
    a_up: FloatArray,
    a_dn: FloatArray,
    v_min: FloatArray,
    v_max: FloatArray,
    dt: float,
    cap: float,
    frac: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    n = v.size
    n_c = err_x.shape[1] - 1
    e_cmd = np.empty(n)
    e_v = err_v.copy()
    n_rest = 0
    for s in range(n):
        e_cmd[s] = err_x[s, n_c] if exact[s] else err_x[s, idx[s]]
        if not done[s]:
            n_rest += 1
    if n_rest:
        rest = np.empty(n_rest, np.int64)
        j = 0
        for s in range(n):
            if not done[s]:
                rest[j] = s
                j += 1
        ch = np.empty((n_rest, 1))
        for j in range(n_rest):
            ch[j, 0] = change[rest[j]]
        e_h, d_v = _commands(
            v[rest], speed[rest], ch, tau_h[rest], a_lat[rest], tau_v[rest], a_up[rest],
            a_dn[rest], v_min[rest], v_max[rest], dt, cap, frac,
        )  # fmt: skip
        for j in range(n_rest):
            s = rest[j]
            e_cmd[s] = e_h[j, 0]
            e_v[s] = (v[s] + d_v[j]) - v[s]
    heading = np.empty(n)
    cmd_v = np.empty(n)
    for s in range(n):
        heading[s] = _wrap(psi[s] + e_cmd[s])
        cmd_v[s] = v[s] + e_v[s]
    return heading, cmd_v


@_jit
def _filters(
    done: BoolArray,
    err_x: FloatArray,
    err_v: FloatArray,
    flown: BoolArray,
    xy: FloatArray,
    v: FloatArray,
    speed: FloatArray,
    change: FloatArray,
    tau_h: FloatArray,
    a_lat: FloatArray,
    tau_v: FloatArray,
    a_up: FloatArray,
    a_dn: FloatArray,
    v_min: FloatArray,
    v_max: FloatArray,
    dt: float,
    cap: float,
    frac: FloatArray,
    times: FloatArray,
    p: FloatArray,
    psi: FloatArray,
    act: BoolArray,
    wind: FloatArray,
    windy: bool,
    admissible: BoolArray,
    cand: FloatArray,
    desired: FloatArray,
    moved: BoolArray,
    soft_moved: BoolArray,
    s_centre: FloatArray,
    s_cov_inv: FloatArray,
    s_quad: FloatArray,
    s_lam: FloatArray,
    s_sigma: FloatArray,
    prm: FloatArray,
) -> BoolArray:
    g_th, g_buf, g_top = prm[0], prm[1], prm[2]
    h_sep, v_sep, t_max, max_nb = prm[3], prm[4], prm[5], int(prm[6])
    n = v.size
    n_t = times.size
    adm = admissible
    # the soft-threat filter: the UAVs that could reach G_TH within the horizon
    if s_lam.size:
        terms = np.empty(s_lam.size)
        n_look = 0
        look = np.empty(n, np.int64)
        for s in range(n):
            if act[s] and _soft_g(p[s, 0], p[s, 1], s_centre, s_quad, s_lam, terms) >= 0.3 * g_th:
                look[n_look] = s
                n_look += 1
        if n_look:
            look = look[:n_look]
            _plan_rows(look, done, err_x, err_v, v, speed, change, tau_h, a_lat, tau_v, a_up,
                       a_dn, v_min, v_max, dt, cap, frac)  # fmt: skip
            _fly_rows(look, flown, xy, p, psi, v, err_x, err_v, tau_h, a_lat, tau_v, a_up, a_dn,
                      times, wind, windy)  # fmt: skip
            top = -np.inf
            for s in range(n):
                top = _nmax(top, _nmax(v[s], speed[s]))
            reach = top * (times[n_t - 1] + 0.5) + 1.0
            if windy:
                w_top = -np.inf
                for s in range(n):
                    w_top = _nmax(w_top, math.hypot(wind[s, 0], wind[s, 1]))
                reach += w_top * times[n_t - 1]
            centre = np.empty((n_look, 2))
            for j in range(n_look):
                centre[j, 0], centre[j, 1] = p[look[j], 0], p[look[j], 1]
            g_peak = _soft_peak(xy[look], centre, reach, s_centre, s_cov_inv, s_lam, s_sigma)
            ok = _soft_tiers(adm, look, g_peak, g_buf, g_top)
            adm = _narrow(adm, ok, cand, desired, moved)
    soft_moved[:] = moved  # the soft filter moved these UAVs' headings
    # separation between UAVs
    if n >= 2 and h_sep > 0.0:
        v_fly = np.empty(n)
        for s in range(n):
            v_fly[s] = _nmax(v[s], speed[s])
        rows = _separation_rows(p, v_fly, act, h_sep, v_sep, t_max)
        need = np.flatnonzero(rows)
        if need.size:
            _plan_rows(need, done, err_x, err_v, v, speed, change, tau_h, a_lat, tau_v, a_up,
                       a_dn, v_min, v_max, dt, cap, frac)  # fmt: skip
            _fly_rows(need, flown, xy, p, psi, v, err_x, err_v, tau_h, a_lat, tau_v, a_up, a_dn,
                      times, wind, windy)  # fmt: skip
            mask, stage = _separation(p, psi, v, v_fly, act, xy, times, h_sep, v_sep, t_max,
                                      max_nb)  # fmt: skip
            if stage == 2:
                adm = _narrow(adm, mask, cand, desired, moved)
    return adm


class LazyPlan:
    """The commands that reach each candidate heading change (S, C + 1; last column the
    desired heading's) under the learned response (:meth:`CaseGuidance.commands`, compiled),
    planned only for the UAVs a check or the command needs, and the candidates' flown paths
    (:func:`response_paths`) likewise: each UAV is planned and flown on its own, so the values
    are those of planning and flying all at once. ``model`` = (heading tau, lateral
    acceleration, speed tau, acceleration up, down) (S,) each; ``frac`` the inverse table's
    fractions."""

    def __init__(
        self,
        v: FloatArray,
        speed: FloatArray,
        change: FloatArray,
        model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
        limits: tuple[FloatArray, FloatArray],
        dt: float,
        cap: float,
        frac: FloatArray,
    ) -> None:
        self.v, self.speed, self.change = _c(v), _c(speed), _c(change)
        self.model = (_c(model[0]), _c(model[1]), _c(model[2]), _c(model[3]), _c(model[4]))
        self.limits = (_c(limits[0]), _c(limits[1]))
        self.consts = (float(dt), float(cap), frac)
        self.err_x = np.empty(change.shape)
        self.err_v = np.empty(v.shape)
        self.done = np.zeros(v.shape, np.bool_)
        self.xy: FloatArray | None = None
        self.flown = np.zeros(v.shape, np.bool_)

    def rows(self, rows: NDArray[np.int64]) -> None:
        """Plan every candidate of the UAVs ``rows`` not yet planned."""
        dt, cap, frac = self.consts
        _plan_rows(
            rows, self.done, self.err_x, self.err_v, self.v, self.speed, self.change,
            *self.model, *self.limits, dt, cap, frac,
        )  # fmt: skip

    def paths(
        self,
        rows: NDArray[np.int64],
        p: FloatArray,
        psi: FloatArray,
        times: FloatArray,
        wind: FloatArray | None,
    ) -> FloatArray:
        """The candidates' flown paths (S, C, T, 2) at ``times`` (T,; the same every call),
        drifting with ``wind`` (S, 2; None: still air), of UAVs at ``p`` (S, 2) heading
        ``psi`` (S,); only the rows ``rows`` are sure to be set (planned first where not)."""
        if self.xy is None:
            self.xy = np.empty((self.v.size, self.change.shape[1] - 1, times.size, 2))
        self.rows(rows)
        w = np.zeros((0, 2)) if wind is None else _c(wind)
        _fly_rows(
            rows, self.flown, self.xy, _c(p), _c(psi), self.v, self.err_x, self.err_v, *self.model,
            _c(times), w, wind is not None,
        )  # fmt: skip
        return self.xy

    def filters(
        self,
        p: FloatArray,
        psi: FloatArray,
        act: BoolArray,
        times: FloatArray,
        wind: FloatArray | None,
        admissible: BoolArray,
        cand: FloatArray,
        desired: FloatArray,
        moved: tuple[BoolArray, BoolArray],
        soft: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
        prm: FloatArray,
    ) -> BoolArray:
        """RingGuidance._command's soft-threat and separation filters compiled, on the
        candidates' paths flown (:meth:`paths`) at ``times`` (T,) for the UAVs each needs:
        the admissible headings (S, C) they leave of ``admissible``; ``moved`` = (S,) x2, set in
        place where they took the heading nearest the ``desired`` one (:func:`narrow`), and
        a copy of the first after the soft-threat filter (before the separation filter). ``soft`` =
        (centres (M2, 2), Q^-1 (M2, 2, 2), -1/2 Q^-1 coefficients (M2, 3), intensities (M2,),
        largest standard deviations (M2,)); ``prm`` = (G_TH, G_TH less the buffer, G_TH less
        the margin, h_sep, v_sep, the longest horizon, neighbours checked)."""
        if self.xy is None:
            self.xy = np.empty((self.v.size, self.change.shape[1] - 1, times.size, 2))
        dt, cap, frac = self.consts
        w = np.zeros((0, 2)) if wind is None else _c(wind)
        return _filters(  # type: ignore[no-any-return]
            self.done, self.err_x, self.err_v, self.flown, self.xy, self.v, self.speed,
            self.change, *self.model, *self.limits, dt, cap, frac, _c(times), _c(p), _c(psi),
            _cb(act), w, wind is not None, _cb(admissible), _c(cand), _c(desired), *moved,
            *soft, prm,
        )  # fmt: skip

    def chosen(
        self, idx: NDArray[np.int64], exact: BoolArray, change: FloatArray, psi: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The heading and speed commands (S,) of the chosen headings (candidate ``idx``, or
        the desired heading where ``exact``; ``change`` their heading changes (S,)) from
        headings ``psi``: from the plan where planned, else planned for that one heading."""
        dt, cap, frac = self.consts
        return _chosen(  # type: ignore[no-any-return]
            np.ascontiguousarray(idx, np.int64), _cb(exact), _c(change), self.done, self.err_x,
            self.err_v, _c(psi), self.v, self.speed, *self.model, *self.limits, dt, cap, frac,
        )  # fmt: skip


# ---- RingGuidance._command under the learned response: the whole of it in one call ---------
# (np.arange's values, the hard check's row kernel, its fast pass and its UAV and hill selection
# are shared with the paper's check: gcs.pipeline.kernels._arange, _pen_row,
# _learned_penetration, _hard_pen)


@_jit
def _either_turn(pen: FloatArray, pen_f: FloatArray) -> FloatArray:
    """RingGuidance.fast_turn_check's combination of the hard check's penetrations (S, C)
    under the learned turn rate ``pen`` and the fast one ``pen_f``: per UAV, the larger of
    the two where that leaves a clear candidate, else ``pen`` (the check gives way)."""
    n, n_c = pen.shape
    out = pen.copy()
    for s in range(n):
        clear = False
        for c in range(n_c):
            if max(pen[s, c], pen_f[s, c]) < 0.0:
                clear = True
                break
        if clear:
            for c in range(n_c):
                out[s, c] = max(pen[s, c], pen_f[s, c])
    return out


def either_turn(pen: FloatArray, pen_f: FloatArray) -> FloatArray:
    """:func:`_either_turn` (numpy's reference: RingGuidance._either_turn)."""
    return _either_turn(_c(pen), _c(pen_f))  # type: ignore[no-any-return]


@_jit
def _command(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    act: BoolArray,
    task: BoolArray,
    ang: FloatArray,
    v_des: FloatArray,
    err_m: FloatArray,
    brake_on: bool,
    slot_speed: FloatArray,
    tau_h: FloatArray,
    a_lat: FloatArray,
    tau_v: FloatArray,
    a_up: FloatArray,
    a_dn: FloatArray,
    v_min: FloatArray,
    v_max: FloatArray,
    frac: FloatArray,
    frac_inv: FloatArray,
    wind: FloatArray,
    windy: bool,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    h_centre: FloatArray,
    h_axes: FloatArray,
    h_reach: FloatArray,
    s_centre: FloatArray,
    s_cov_inv: FloatArray,
    s_quad: FloatArray,
    s_lam: FloatArray,
    s_sigma: FloatArray,
    f_prm: FloatArray,
    slow_on: bool,
    slow_target: BoolArray,
    prm: FloatArray,
    fast_on: bool,
    a_fast: FloatArray,
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    dt, cap, r_th, margin = prm[0], prm[1], prm[2], prm[3]
    horizon_s, max_horizon_s, sample_s, path_s = prm[4], prm[5], prm[6], prm[7]
    slow_rad, escape_on = prm[8], prm[9] > 0.0
    n = v.size
    # CaseGuidance.reachable (guidance_kernels.learned_reach) and the ring's wants
    delta, lo, hi, spacing, _, _, v_lo, v_hi = _learned_reach(
        v, tau_h, a_lat, tau_v, a_up, a_dn, v_min, v_max, dt, cap, frac
    )
    desired, speed, case, cand, change = _wants(
        task, ang, v_des, psi, v, v_lo, v_hi, brake_on, slot_speed, a_dn, err_m, r_th, delta
    )
    n_c = cand.shape[1]
    # the learned plan (LazyPlan's state), per UAV as the checks need it
    err_x = np.empty((n, n_c + 1))
    err_v = np.empty(n)
    done = np.zeros(n, np.bool_)
    flown = np.zeros(n, np.bool_)
    admissible = np.ones((n, n_c), np.bool_)
    unsafe = np.zeros(n, np.bool_)
    # the hard-threat check on the UAVs near a hill (CaseGuidance._near_hills' horizon is
    # the learned times' too: the same formula of the same speeds)
    near, horizon = _near_hills(
        p, v, tau_h, a_lat, True, wind, windy, h_centre, h_reach, margin, horizon_s,
        max_horizon_s,
    )  # fmt: skip
    if h_centre.shape[0]:
        close = np.empty(n, np.int64)
        n_close = 0
        for s in range(n):
            for m in range(near.shape[1]):
                if near[s, m]:
                    close[n_close] = s
                    n_close += 1
                    break
        if n_close:
            _plan_rows(close[:n_close], done, err_x, err_v, v, speed, change, tau_h, a_lat,
                       tau_v, a_up, a_dn, v_min, v_max, dt, cap, frac_inv)  # fmt: skip
            t_pen = _arange(sample_s, horizon + 1e-9, sample_s)
            pen = _hard_pen(p, psi, v, err_x, err_v, tau_h, a_lat, tau_v, a_up, a_dn,
                            wind if windy else np.zeros((0, 2)), near, t_pen, cos_yaw, sin_yaw,
                            h_centre, h_axes, margin)  # fmt: skip
            if fast_on:  # RingGuidance.fast_turn_check: the same commands at the fast rate
                near_f = np.zeros(near.shape, np.bool_)
                for s in range(n):
                    if a_fast[s] > a_lat[s]:
                        for m in range(near.shape[1]):
                            near_f[s, m] = near[s, m]
                pen_f = _hard_pen(p, psi, v, err_x, err_v, tau_h, a_fast, tau_v, a_up, a_dn,
                                  wind if windy else np.zeros((0, 2)), near_f, t_pen, cos_yaw,
                                  sin_yaw, h_centre, h_axes, margin)  # fmt: skip
                pen = _either_turn(pen, pen_f)
            admissible, unsafe = _keep_safe(admissible, pen)
    # the soft-threat and separation filters on the flown paths (LazyPlan.filters)
    times = _arange(path_s, horizon + 1e-9, path_s)
    xy = np.empty((n, n_c, times.size, 2))
    moved = np.zeros(n, np.bool_)
    soft_moved = np.zeros(n, np.bool_)
    admissible = _filters(
        done, err_x, err_v, flown, xy, v, speed, change, tau_h, a_lat, tau_v, a_up, a_dn,
        v_min, v_max, dt, cap, frac_inv, times, p, psi, act, wind, windy, admissible, cand,
        desired, moved, soft_moved, s_centre, s_cov_inv, s_quad, s_lam, s_sigma, f_prm,
    )  # fmt: skip
    any_unsafe = False
    any_soft = False
    for s in range(n):
        if moved[s]:
            case[s] = 2
        if unsafe[s]:
            case[s] = 1
            speed[s] = v_lo[s]
            any_unsafe = True
        any_soft = any_soft or soft_moved[s]
    heading, change_c, idx, exact = _closest(psi, cand, delta, admissible, desired, lo, hi,
                                             spacing)  # fmt: skip
    slow = np.zeros(n, np.bool_)
    if slow_on and any_soft:
        for s in range(n):
            off = abs(_wrap(heading[s] - desired[s]))
            slow[s] = slow_target[s] and soft_moved[s] and not unsafe[s] and off > slow_rad
    if escape_on and s_lam.size and any_soft:
        # RingGuidance._escape_heading: round the soft threat weighing most, its nearer side
        new_des = desired.copy()
        esc = np.zeros(n, np.bool_)
        n_esc = 0
        for s in range(n):
            off = abs(_wrap(heading[s] - desired[s]))
            esc[s] = soft_moved[s] and not unsafe[s] and off > math.pi / 3.0
            if not esc[s]:
                continue
            n_esc += 1
            m_top, g_top = 0, -np.inf
            for m in range(s_lam.size):
                dx, dy = p[s, 0] - s_centre[m, 0], p[s, 1] - s_centre[m, 1]
                q = s_quad[m, 0] * (dx * dx) + s_quad[m, 1] * dx * dy + s_quad[m, 2] * (dy * dy)
                g = s_lam[m] * math.exp(q)
                if g > g_top or g != g:  # np.argmax: the first largest, or the first NaN
                    if g_top == g_top:
                        m_top, g_top = m, g
            to_x, to_y = s_centre[m_top, 0] - p[s, 0], s_centre[m_top, 1] - p[s, 1]
            left = math.cos(desired[s]) * to_y - math.sin(desired[s]) * to_x > 0.0
            new_des[s] = _wrap(desired[s] + (-0.5 if left else 0.5) * math.pi)
        if n_esc:
            _, _, i2, _ = _closest(psi, cand, delta, admissible, new_des, lo, hi, spacing)
            for s in range(n):
                if esc[s]:
                    heading[s] = cand[s, i2[s]]
                    change_c[s] = delta[s, i2[s]]
                    idx[s] = i2[s]
                    exact[s] = False
    # the commands that reach the chosen headings in dt
    if any_unsafe:  # CaseGuidance.learned_command
        ch = np.empty((n, 1))
        for s in range(n):
            ch[s, 0] = change_c[s]
        e_cmd, d_v = _commands(v, speed, ch, tau_h, a_lat, tau_v, a_up, a_dn, v_min, v_max, dt,
                               cap, frac_inv)  # fmt: skip
        cmd_v = np.empty(n)
        for s in range(n):
            heading[s] = _wrap(psi[s] + e_cmd[s, 0])
            cmd_v[s] = v[s] + d_v[s]
    else:  # LazyPlan.chosen
        heading, cmd_v = _chosen(
            idx, exact, change_c, done, err_x, err_v, psi, v, speed, tau_h, a_lat, tau_v, a_up,
            a_dn, v_min, v_max, dt, cap, frac_inv,
        )  # fmt: skip
    for s in range(n):
        if slow[s]:
            cmd_v[s] = _nmin(cmd_v[s], v_lo[s])
        if not act[s]:
            heading[s], cmd_v[s], case[s] = np.nan, np.nan, 0
    return heading, cmd_v, case


def command(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    act: BoolArray,
    task: BoolArray,
    v_des: FloatArray,
    err_m: FloatArray,
    braking: FloatArray | None,
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    limits: tuple[FloatArray, FloatArray],
    fractions: tuple[FloatArray, FloatArray],
    wind: FloatArray | None,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    soft: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    filter_prm: FloatArray,
    slow_target: BoolArray | None,
    prm: FloatArray,
    fast_a_lat: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """RingGuidance._command under a learned response compiled, its numpy and piecewise
    kernel path's operations in their order: CaseGuidance.reachable, :func:`wants`, the
    hard-threat check on the UAVs near a hill (CaseGuidance._near_hills,
    :meth:`LazyPlan.rows`, _path_penetration's learned branch, keep_safe),
    :meth:`LazyPlan.filters`, closest_admissible, the soft filter's slowing and escape side,
    the commands (CaseGuidance.learned_command where a UAV is unsafe, else
    :meth:`LazyPlan.chosen`). ``v_des`` (S, 2) the desired air velocities; ``braking`` the
    slots' speeds (S,) (None: no braking); ``model`` = (heading tau, lateral acceleration,
    speed tau, acceleration up, down) (S,) each; ``limits`` (v_min, v_max) (S,);
    ``fractions`` = (the candidate grid's (C,), the inverse table's); ``hills`` = (cos yaw,
    sin yaw, centres (M1, 3), semi-axes (M1, 3), reach (M1,)); ``soft`` as
    :meth:`LazyPlan.filters`' and ``filter_prm`` its ``prm``; ``slow_target`` (S,) the
    followers ``soft_turn_slow_deg`` may slow (None: none); ``prm`` = (dt, max command,
    r_TH, margin, horizon_s, max_horizon_s, the check's sampling, the filters' sampling,
    soft_turn_slow_deg in rad, soft_escape_side (1 / 0)); ``fast_a_lat`` (S,) the lateral
    accelerations of RingGuidance.fast_turn_check (None: off). Returns heading and speed
    commands (S,; NaN inactive) and the cases (S,)."""
    n = v.size
    ang = np.arctan2(v_des[:, 1], v_des[:, 0])  # (numpy's, as the numpy path's)
    w = np.zeros((n, 2)) if wind is None else _c(wind)
    tau_h, a_lat, tau_v, a_up, a_dn = (_c(x) for x in model)
    brake = w[:, 0].copy() if braking is None else _c(braking)
    slow = np.zeros(n, np.bool_) if slow_target is None else _cb(slow_target)
    return _command(  # type: ignore[no-any-return]
        _c(p), _c(psi), _c(v), _cb(act), _cb(task), ang, _c(v_des), _c(err_m),
        braking is not None, brake, tau_h, a_lat, tau_v, a_up, a_dn, _c(limits[0]),
        _c(limits[1]), *fractions, w, wind is not None, *hills, *soft, filter_prm,
        slow_target is not None, slow, prm, fast_a_lat is not None,
        a_lat if fast_a_lat is None else _c(fast_a_lat),
    )  # fmt: skip


_WARM = False


def warm_up() -> None:
    """Compile (or load from the disk cache) every kernel of this module now, once per process,
    on tiny inputs of the types the ring passes, so that no step compiles. A no-op with the
    kernels off."""
    global _WARM
    if _WARM or not enabled():
        return
    f1, f2, f3 = np.ones(1), np.ones((1, 2)), np.ones((1, 3))
    b1 = np.ones(1, np.bool_)
    hills = (f1, f1 * 0.0, f3, f3 * 100.0)
    segments = (np.ones((1, 3, 3)), f1 * 100.0, np.ones((4, 1)))
    soft = (f2, f3 * -1e-6, f1, f1 * 100.0)
    near = np.ones((1, 1), np.bool_)
    for nr in (near, None):
        for los in (True, False):
            score(f2, f2, f2[:, :1], f2[:, :1], f2[:, :1] + 10.0, f2[:, :1], f2, f2, f1, f1,
                  500.0, nr, los, hills, 100.0, segments, soft, 1.1, 2.0)  # fmt: skip
    hard_hits(np.ones((1, 2, 1, 2)), f2[:, :1], near, hills, 100.0)
    soft_peak(np.ones((1, 2, 3, 2)), f2, 100.0, (f2, np.ones((1, 2, 2)), f1, f1 * 100.0))
    i2 = np.zeros((1, 2), np.int64)
    phase_sums(f2, i2, 1.5)
    slots(f1, f1, f2, f2, f2, f2, np.ones((1, 2, 2)), f2 * 30.0, 500.0, 3.0, 2000.0, 300.0, 8.0)
    route_exits(f1, f1, f2, f2, f2, f2, near, f1, 45.0, 500.0, hills, 100.0)
    model = (f1, f1, f1, f1, f1)
    response_paths(f3, f1, f1 * 20.0, f2, f1, model, np.arange(1.0, 3.0))
    separation_rows(np.ones((2, 3)), f2[0], np.ones(2, np.bool_), 150.0, 100.0, 20.0)
    separation(np.ones((2, 3)), f2[0], f2[0], f2[0], np.ones(2, np.bool_), np.ones((2, 1, 2, 2)),
               np.arange(1.0, 3.0), 150.0, 100.0, 20.0, 4)  # fmt: skip
    b2 = np.ones((1, 2), np.bool_)
    soft_tiers(b2, np.zeros(1, np.int64), f2, 1.0, 1.1)
    narrow(b2, b2, f2, f1, np.zeros(1, np.bool_))
    for brake in (None, (f1, f1)):
        wants(b1, f1, f2, f1, f1, f1, f1, brake, f1, 300.0, f2)
    around(f2, f2 + 1.0, f1, f2, (*hills, np.ones((1, 2, 2))), segments, 100.0, soft[:3], 1.0)
    grids = (f1 * 0.0, f1 * 0.0, f1, f1, f1)
    i1 = np.zeros(1, np.int64)
    for wind in (None, f2):
        mid_plan(f3, f1, f1, b1, i1, f2, f3, wind, np.full((1, 3), np.nan), (f1, f1 + 10.0),
                 grids, np.ones(13), (*hills, np.ones((1, 2, 2))), segments, soft)  # fmt: skip
    f5 = np.linspace(0.0, 1.0, 5)
    f5.flags.writeable = False  # (as response._fractions': read-only)
    ch = np.zeros((1, 3))
    lazy = LazyPlan(f1 * 25.0, f1 * 25.0, ch, model, (f1 * 20.0, f1 * 50.0), 3.0, 0.5, f5)
    lazy.paths(i1, f3, f1, np.arange(1.0, 3.0), None)
    lazy.paths(i1, f3, f1, np.arange(1.0, 3.0), f2)
    lazy.chosen(i1, b1, f1, f1)
    soft5 = (f2, np.ones((1, 2, 2)), f3 * -1e-6, f1, f1 * 100.0)
    for wind in (None, f2):
        lazy.filters(f3, f1, b1, np.arange(1.0, 3.0), wind, np.ones((1, 2), np.bool_), f2, f1,
                     (np.zeros(1, np.bool_), np.zeros(1, np.bool_)), soft5, np.ones(7))  # fmt: skip
    LazyPlan(f1 * 25.0, f1 * 25.0, ch, model, (f1 * 20.0, f1 * 50.0), 3.0, 0.5, f5).chosen(
        i1, b1, f1, f1
    )
    f61 = np.linspace(0.0, 1.0, 5)  # (as CaseGuidance._frac: writeable)
    prm = np.array([3.0, 2.0, 300.0, 100.0, 6.0, 20.0, 0.5, 1.0, 1.0, 1.0])
    hills5 = (*hills, f1 * 100.0)
    for wind in (None, f2):
        for brk in (None, f1):
            for slow in (None, b1):
                command(f3, f1, f1 * 25.0, b1, b1, f2, f1, brk, model, (f1 * 20.0, f1 * 50.0),
                        (f61, f5), wind, hills5, soft5, np.ones(7), slow, prm)  # fmt: skip
    either_turn(f2, f2)
    _WARM = True
