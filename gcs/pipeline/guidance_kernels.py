"""Compiled kernels (numba) for the guidance side of a step, the numpy code kept as reference.

At a few UAVs the guidance stages (:mod:`gcs.pipeline.case_guidance`,
:mod:`gcs.pipeline.response`'s model, :mod:`gcs.pipeline.dummy_targets`) are bound by the
overhead of some hundred numpy calls on arrays of 4-61 elements per step, not by arithmetic.
Each kernel below replaces the body of one numpy block, element by element, with the same
operations in the same order; the numpy code stays where it was and runs instead with
``STANDOFF_KERNELS=numpy`` (:mod:`gcs.kernel_config`). tests/test_guidance_kernels.py compares
each kernel with its reference.

Agreement: +, -, *, /, comparisons and sqrt are IEEE-exact in both, so a kernel made only of
them is bit-identical (``keep_safe``, ``closest_admissible``, the response model's grid
minimum). sin, cos, exp, arctan2, arcsin and hypot are the C library's here and numpy's own
SIMD versions there, which differ in the last bit now and then; sums over the soft threats run
in order (numpy's pairwise summation is the same order up to 8 threats).

:func:`warm_up` compiles (or loads from the disk cache) every kernel on the argument types the
stages pass, once per process (``Pipeline()`` calls it), so that no step compiles.

Frame and units: as the calling stages (local ENU metres, radians counter-clockwise from +x,
seconds, m/s).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs import kernel_config
from gcs.pipeline.kernels import (
    _arange,
    _hard_pen,
    _lag1,
    _lag_error_rows,
    _near_rows,
    _sse_heading,
    _sse_speed,
)  # fmt: skip

# (re-exported: the ring's kernels import them from here)
from gcs.pipeline.kernels import _nmax as _nmax
from gcs.pipeline.kernels import _nmin as _nmin

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]
_jit = kernel_config.jit
enabled = kernel_config.enabled


@_jit
def _wrap(a: float) -> float:
    """bearings.wrap_pi of one angle, pi - mod(pi - a, 2 pi) (kernels._wrap_pi), the float
    modulo skipped where pi - a already lies in [0, 2 pi) (it returns its argument there:
    the same bits, a tenth of the time)."""
    x = math.pi - a
    if x >= 0.0 and x < 2.0 * math.pi:
        return math.pi - x
    return math.pi - (x % (2.0 * math.pi))


@_jit
def _pairwise_sum(a: FloatArray, n: int) -> float:
    """0.0 + a[0] + ... + a[n - 1] in numpy's pairwise order (np.add.reduce over a contiguous
    axis) for n <= 128; beyond, the 128-term blocks' sums in order (numpy splits in halves:
    the last bits may differ there). Not recursive: numba's disk cache of a self-recursive
    function crashed a later process."""
    total = 0.0
    for start in range(0, n, 128):
        m = min(n - start, 128)
        if m < 8:
            res = 0.0
            for i in range(m):
                res += a[start + i]
        else:
            r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
            r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
            i = 8
            while i < m - (m % 8):
                r0 += a[start + i]
                r1 += a[start + i + 1]
                r2 += a[start + i + 2]
                r3 += a[start + i + 3]
                r4 += a[start + i + 4]
                r5 += a[start + i + 5]
                r6 += a[start + i + 6]
                r7 += a[start + i + 7]
                i += 8
            res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
            while i < m:
                res += a[start + i]
                i += 1
        total += res
    return total


# ---- case guidance: the reachable set under the learned response (CaseGuidance.reachable) -----
@_jit
def _learned_reach(
    v: FloatArray,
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
) -> tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray
]:
    n, n_c = v.size, frac.size
    delta = np.empty((n, n_c))
    lo = np.empty(n)
    hi = np.empty(n)
    spacing = np.empty(n)
    rates = np.empty((n, 2))
    look_t = np.empty(n)
    v_lo = np.empty(n)
    v_hi = np.empty(n)
    for s in range(n):
        w = a_lat[s] / _nmax(v[s], 1.0)
        h = _lag1(cap, dt, tau_h[s], w, w)
        lo[s], hi[s] = -h, h
        span = h - (-h)
        for c in range(n_c):
            delta[s, c] = -h + frac[c] * span
        spacing[s] = span / (n_c - 1)
        rates[s, 0], rates[s, 1] = w, -w
        look_t[s] = math.pi / (2 * w)
        v_lo[s] = v[s] + _lag1(v_min[s] - v[s], dt, tau_v[s], a_up[s], a_dn[s])
        v_hi[s] = v[s] + _lag1(v_max[s] - v[s], dt, tau_v[s], a_up[s], a_dn[s])
    return delta, lo, hi, spacing, rates, look_t, v_lo, v_hi


def learned_reach(
    v: FloatArray,
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    v_min: FloatArray,
    v_max: FloatArray,
    dt: float,
    cap: float,
    frac: FloatArray,
) -> tuple[FloatArray, ...]:
    """``_learned_grid`` and the speed bounds of ``CaseGuidance.reachable`` under the learned
    response ``model`` = (tau_h, a_lat, tau_v, a_up, a_dn) (S,) each: the candidate changes
    (S, C), their bounds lo, hi (S,), spacing (S,), the look-ahead rates (S, 2) and time (S,),
    and V_V = [v_lo, v_hi] (S,)."""
    c = np.ascontiguousarray
    tau_h, a_lat, tau_v, a_up, a_dn = (c(x, np.float64) for x in model)
    return _learned_reach(  # type: ignore[no-any-return]
        c(v, np.float64), tau_h, a_lat, tau_v, a_up, a_dn, c(v_min, np.float64),
        c(v_max, np.float64), float(dt), float(cap), c(frac, np.float64),
    )  # fmt: skip


# ---- case guidance: eq. 44-48, the look-ahead points and what they trigger --------------------
@_jit
def _look_ahead(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    delta: FloatArray,
    rates: FloatArray,
    look_t: FloatArray,
    wind: FloatArray,
    windy: bool,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    section: FloatArray,
    margin: float,
    soft_centre: FloatArray,
    soft_cov_inv: FloatArray,
    soft_quad: FloatArray,
    soft_lam: FloatArray,
    g_th: float,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray, FloatArray, NDArray[np.bool_]]:
    n, n_c = delta.shape
    n_m, n_q = centre.shape[0], soft_lam.size
    cand = np.empty((n, n_c))
    for s in range(n):
        for c in range(n_c):
            cand[s, c] = _wrap(psi[s] + delta[s, c])
    # eq. 44-45: the end points of the 90-degree turns (S, 2, 2)
    look = np.empty((n, 2, 2))
    for s in range(n):
        s0, c0 = math.sin(psi[s]), math.cos(psi[s])
        for k in range(2):
            w = rates[s, k]
            v_w = v[s] / w
            t_k = w * look_t[s]
            look[s, k, 0] = p[s, 0] + v_w * (math.sin(psi[s] + t_k) - s0)
            look[s, k, 1] = p[s, 1] + v_w * (c0 - math.cos(psi[s] + t_k))
            if windy:
                look[s, k, 0] += wind[s, 0] * look_t[s]
                look[s, k, 1] += wind[s, 1] * look_t[s]
    # eq. 46: the hard threats a look-ahead point enters (grown by the margin)
    trig = np.zeros((n, n_m), np.bool_)
    f_max = np.empty((n, n_m))
    hit = np.zeros(n_m, np.bool_)
    for s in range(n):
        for m in range(n_m):
            best = -np.inf
            any_in = False
            for k in range(2):
                dx = look[s, k, 0] - centre[m, 0]
                dy = look[s, k, 1] - centre[m, 1]
                dz = p[s, 2] - centre[m, 2]
                u = cos_yaw[m] * dx + sin_yaw[m] * dy
                vv = -sin_yaw[m] * dx + cos_yaw[m] * dy
                a0 = u / (axes[m, 0] + margin)
                a1 = vv / (axes[m, 1] + margin)
                a2 = dz / (axes[m, 2] + margin)
                f = 1.0 - a0 * a0 - a1 * a1 - a2 * a2
                if f >= 0.0:
                    any_in = True
                if f > best or f != f:
                    best = f
            trig[s, m] = any_in
            f_max[s, m] = best
            if any_in:
                hit[m] = True
    in_va = np.ones((n, n_c), np.bool_)
    psi_a = psi.copy()
    first = -1
    for m in range(n_m):
        if hit[m]:
            first = m
            break
    if first >= 0:
        for s in range(n):
            worst_f = -np.inf
            worst_m = first
            for m in range(n_m):
                if not hit[m]:
                    continue
                # psi_a (eq. 54-57) of this UAV away from hill m
                dx = p[s, 0] - centre[m, 0]
                dy = p[s, 1] - centre[m, 1]
                dz = (p[s, 2] - centre[m, 2]) / axes[m, 2]
                scale = 1.0 - dz * dz
                if scale > 0.0:
                    s00 = section[m, 0, 0] * scale
                    s01 = section[m, 0, 1] * scale
                    s11 = section[m, 1, 1] * scale
                    esc = math.atan2(s00 * dy - s01 * dx, s11 * dx - s01 * dy)
                else:
                    esc = math.atan2(dy, dx)
                if trig[s, m]:
                    for c in range(n_c):
                        if not abs(_wrap(cand[s, c] - esc)) <= math.pi / 2:
                            in_va[s, c] = False
                    x = f_max[s, m]
                    if (x > worst_f or x != x) and worst_f == worst_f:  # np.argmax's rule
                        worst_f = x
                        worst_m = m
                if m == worst_m:
                    psi_a[s] = esc
    # eq. 47-48: the soft threat's gradient at the UAV and whether a look-ahead point is in it
    psi_min = np.empty(n)
    soft_trig = np.zeros(n, np.bool_)
    terms = np.empty(n_q)
    for s in range(n):
        gx, gy = 0.0, 0.0
        for q in range(n_q):
            d0 = p[s, 0] - soft_centre[q, 0]
            d1 = p[s, 1] - soft_centre[q, 1]
            q0 = soft_cov_inv[q, 0, 0] * d0 + soft_cov_inv[q, 0, 1] * d1
            q1 = soft_cov_inv[q, 1, 0] * d0 + soft_cov_inv[q, 1, 1] * d1
            g = soft_lam[q] * math.exp(-0.5 * (d0 * q0 + d1 * q1))
            gx += g * q0
            gy += g * q1
        grad_x, grad_y = -gx, -gy  # soft_grad: minus the sum (a zero sum gives -0.0)
        psi_min[s] = math.atan2(-grad_y, -grad_x)
        if n_q:
            for k in range(2):
                for q in range(n_q):
                    dx = look[s, k, 0] - soft_centre[q, 0]
                    dy = look[s, k, 1] - soft_centre[q, 1]
                    e = soft_quad[q, 0] * dx * dx + soft_quad[q, 1] * dx * dy
                    e += soft_quad[q, 2] * dy * dy
                    terms[q] = soft_lam[q] * math.exp(e)
                if _pairwise_sum(terms, n_q) >= g_th:
                    soft_trig[s] = True
    return cand, in_va, psi_a, psi_min, soft_trig


def look_ahead(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    delta: FloatArray,
    rates: FloatArray,
    look_t: FloatArray,
    wind: FloatArray | None,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    margin_m: float,
    soft: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    g_th: float,
) -> tuple[FloatArray, BoolArray, FloatArray, FloatArray, BoolArray]:
    """The part of ``CaseGuidance.__call__`` from the candidates to eq. 48: the candidate
    headings (S, C), V_a (eq. 46) as a mask over them (S, C), psi_a (S,) (eq. 54-57, of the
    threat entered deepest), psi_min (S,) (eq. 47) and whether a look-ahead point (eq. 44-45,
    drifted by ``wind``) is in the soft threats at G >= ``g_th`` (S,). ``hills`` = (cos yaw,
    sin yaw, centres (M1, 3), semi-axes (M1, 3), horizontal sections at the centre height
    (M1, 2, 2)); ``soft`` = (centres (M2, 2), Q^-1 (M2, 2, 2), the -1/2 d^T Q^-1 d
    coefficients (M2, 3), intensities (M2,))."""
    c = np.ascontiguousarray
    n = p.shape[0]
    wnd = np.zeros((n, 2)) if wind is None else c(wind, np.float64)
    cy, sy, centre, axes, section = (c(x, np.float64) for x in hills)
    sc, sq, quad, lam = (c(x, np.float64) for x in soft)
    return _look_ahead(  # type: ignore[no-any-return]
        c(p, np.float64), c(psi, np.float64), c(v, np.float64), c(delta, np.float64),
        c(rates, np.float64), c(look_t, np.float64), wnd, wind is not None, cy, sy, centre,
        axes, section, float(margin_m), sc, sq, quad, lam, float(g_th),
    )  # fmt: skip


# ---- case guidance: eq. 41-43 and Table 1 --------------------------------------------------
@_jit
def _table1(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    v_lo: FloatArray,
    v_hi: FloatArray,
    dv_min: FloatArray,
    dv_max: FloatArray,
    cand: FloatArray,
    cahr: NDArray[np.bool_],
    psi_a: FloatArray,
    psi_min: FloatArray,
    soft_trig: NDArray[np.bool_],
    dummy: FloatArray,
    dummy_vel: FloatArray,
    wind: FloatArray,
    windy: bool,
    brake_accel: FloatArray,
    learned: bool,
    alpha: float,
    r_th: float,
    k_v: float,
    k_r: float,
    dt: float,
) -> tuple[NDArray[np.int64], FloatArray, NDArray[np.bool_], FloatArray]:
    n, n_c = cand.shape
    beta = 1.0 - alpha
    case = np.empty(n, np.int64)
    desired = np.empty(n)
    admissible = np.empty((n, n_c), np.bool_)
    speed = np.empty(n)
    for s in range(n):
        tahr_any = False
        cahr_any = False
        for c in range(n_c):
            ok = cahr[s, c]
            if ok:
                cahr_any = True
                if soft_trig[s]:
                    ok = abs(_wrap(cand[s, c] - psi_min[s])) <= math.pi / 2
                if ok:
                    tahr_any = True
        has = True
        for i in range(dummy.shape[1]):
            if not math.isfinite(dummy[s, i]):
                has = False
        dq0 = dummy[s, 0] - p[s, 0] if has else 0.0
        dq1 = dummy[s, 1] - p[s, 1] if has else 0.0
        r_s = math.hypot(dq0, dq1)
        psi_c = math.atan2(dq1, dq0) if has else psi[s]
        w_speed = math.hypot(dummy_vel[s, 0], dummy_vel[s, 1]) if has else v[s]
        if windy:
            v_g = math.hypot(
                v[s] * math.cos(psi[s]) + wind[s, 0], v[s] * math.sin(psi[s]) + wind[s, 1]
            )
        else:
            v_g = v[s]
        d_v = w_speed - v_g
        case1 = not cahr_any
        case2 = not tahr_any
        far = r_s > r_th
        if case1:
            case[s], des = 1, psi_a[s]
        elif case2:
            case[s], des = 2, psi_min[s]
        elif far:
            case[s], des = 3, psi_c
        else:
            case[s] = 4
            des = math.atan2(
                alpha * math.sin(psi_c) + beta * math.sin(psi_min[s]),
                alpha * math.cos(psi_c) + beta * math.cos(psi_min[s]),
            )
        for c in range(n_c):
            if case1:
                admissible[s, c] = True
            elif case2 or not soft_trig[s]:
                admissible[s, c] = cahr[s, c]
            else:
                admissible[s, c] = cahr[s, c] and (
                    abs(_wrap(cand[s, c] - psi_min[s])) <= math.pi / 2
                )
        slow = case1 or case2
        if slow:
            v_des = v[s] + dv_min[s]
        elif far:
            v_des = v[s] + dv_max[s]
        else:
            v_des = v_g + k_v * d_v + k_r * r_s / dt
        uc0, uc1 = math.cos(psi_c), math.sin(psi_c)
        if windy:
            # the desired direction is a course: the heading that makes it good (_crab)
            w_perp = -wind[s, 0] * math.sin(des) + wind[s, 1] * math.cos(des)
            ratio = _nmin(_nmax(w_perp / _nmax(v[s], 1.0), -1.0), 1.0)
            des = _wrap(des - math.asin(ratio))
            if not slow and not far:
                v_des = math.hypot(v_des * uc0 - wind[s, 0], v_des * uc1 - wind[s, 1])
        if learned:
            if has and r_s > 0.0:
                w_los = (dummy_vel[s, 0] * dq0 + dummy_vel[s, 1] * dq1) / _nmax(r_s, 1e-9)
            else:
                w_los = 0.0
            b = _nmax(w_speed - w_los, 0.0)
            x = math.sqrt(b * b + 2.0 * brake_accel[s] * _nmax(r_s, 0.0)) - b
            brake = w_speed + x
            if windy:
                brake = math.hypot(brake * uc0 - wind[s, 0], brake * uc1 - wind[s, 1])
            if has and not slow:
                v_des = _nmin(v_des, brake)
        if not (has or slow):
            v_des = v[s]
        desired[s] = des
        speed[s] = _nmin(_nmax(v_des, v_lo[s]), v_hi[s])
    return case, desired, admissible, speed


def table1(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    cand: FloatArray,
    cahr: BoolArray,
    psi_a: FloatArray,
    psi_min: FloatArray,
    soft_trig: BoolArray,
    dummy_m: FloatArray,
    dummy_vel_mps: FloatArray,
    wind: FloatArray | None,
    brake_mps2: FloatArray | None,
    gains: tuple[float, float, float, float, float],
) -> tuple[IntArray, FloatArray, BoolArray, FloatArray]:
    """The part of ``CaseGuidance.__call__`` from eq. 41 to the speeds clipped to V_V: Table 1's
    case (S,), desired heading (S,) (drift-corrected in ``wind``), admissible set (S, C) and
    speed (S,). ``bounds`` = (v_lo, v_hi, dv_min, dv_max) (S,) each; ``brake_mps2`` (S,) the
    deceleration the speed plan counts on (learned response; None: no braking bound);
    ``gains`` = (alpha, r_TH, K_V, K_r, dt)."""
    c = np.ascontiguousarray
    n = p.shape[0]
    wnd = np.zeros((n, 2)) if wind is None else c(wind, np.float64)
    brake = np.zeros(n) if brake_mps2 is None else c(brake_mps2, np.float64)
    v_lo, v_hi, dv_min, dv_max = (c(x, np.float64) for x in bounds)
    alpha, r_th, k_v, k_r, dt = (float(x) for x in gains)
    return _table1(  # type: ignore[no-any-return]
        c(p, np.float64), c(psi, np.float64), c(v, np.float64), v_lo, v_hi, dv_min, dv_max,
        c(cand, np.float64), c(cahr, np.bool_), c(psi_a, np.float64), c(psi_min, np.float64),
        c(soft_trig, np.bool_), c(dummy_m, np.float64), c(dummy_vel_mps, np.float64), wnd,
        wind is not None, brake, brake_mps2 is not None, alpha, r_th, k_v, k_r, dt,
    )  # fmt: skip


# ---- the three above chained, under the learned response (CaseGuidance.__call__) ------------
@_jit
def _learned_front(
    v: FloatArray,
    tau_h: FloatArray,
    a_lat: FloatArray,
    tau_v: FloatArray,
    a_up: FloatArray,
    a_dn: FloatArray,
    brake: FloatArray,
    v_min: FloatArray,
    v_max: FloatArray,
    dt: float,
    cap: float,
    frac: FloatArray,
    p: FloatArray,
    psi: FloatArray,
    wind: FloatArray,
    windy: bool,
    cy: FloatArray,
    sy: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    section: FloatArray,
    margin: float,
    soft_centre: FloatArray,
    soft_cov_inv: FloatArray,
    soft_quad: FloatArray,
    soft_lam: FloatArray,
    g_th: float,
    dummy: FloatArray,
    dummy_vel: FloatArray,
    alpha: float,
    r_th: float,
    k_v: float,
    k_r: float,
) -> tuple[NDArray[Any], ...]:
    delta, lo, hi, spacing, rates, look_t, v_lo, v_hi = _learned_reach(
        v, tau_h, a_lat, tau_v, a_up, a_dn, v_min, v_max, dt, cap, frac
    )
    cand, in_va, psi_a, psi_min, soft_trig = _look_ahead(
        p, psi, v, delta, rates, look_t, wind, windy, cy, sy, centre, axes, section, margin,
        soft_centre, soft_cov_inv, soft_quad, soft_lam, g_th,
    )  # fmt: skip
    n = v.size
    dv_min = np.empty(n)
    dv_max = np.empty(n)
    for s in range(n):  # (v_lo - v, v_hi - v)
        dv_min[s] = v_lo[s] - v[s]
        dv_max[s] = v_hi[s] - v[s]
    case, desired, admissible, speed = _table1(
        p, psi, v, v_lo, v_hi, dv_min, dv_max, cand, in_va, psi_a, psi_min, soft_trig, dummy,
        dummy_vel, wind, windy, brake, True, alpha, r_th, k_v, k_r, dt,
    )  # fmt: skip
    return delta, lo, hi, spacing, rates, look_t, v_lo, cand, case, desired, admissible, speed


def learned_front(
    v: FloatArray,
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    brake_mps2: FloatArray,
    v_bounds: tuple[FloatArray, FloatArray],
    reach: tuple[float, float, FloatArray],
    p: FloatArray,
    psi: FloatArray,
    wind: FloatArray | None,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    margin_m: float,
    soft: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    g_th: float,
    dummy_m: FloatArray,
    dummy_vel_mps: FloatArray,
    gains: tuple[float, float, float, float],
) -> tuple[NDArray[Any], ...]:
    """:func:`learned_reach`, :func:`look_ahead` and :func:`table1` (with the learned
    ``brake_mps2``) chained in one compiled call, the same kernels: bit-identical to the three
    calls. ``v_bounds`` = (v_min, v_max) (S,); ``reach`` = (dt, heading command cap, grid
    fractions); ``gains`` = (alpha, r_TH, K_V, K_r). Returns the grid (delta (S, C), lo, hi,
    spacing (S,), look-ahead rates (S, 2), time (S,)), v_lo (S,), the candidates (S, C) and
    Table 1's case, desired heading, admissible set and speed."""
    c = np.ascontiguousarray
    n = p.shape[0]
    tau_h, a_lat, tau_v, a_up, a_dn = (c(x, np.float64) for x in model)
    wnd = np.zeros((n, 2)) if wind is None else c(wind, np.float64)
    cy, sy, centre, axes, section = (c(x, np.float64) for x in hills)
    sc, sq, quad, lam = (c(x, np.float64) for x in soft)
    dt, cap, frac = reach
    alpha, r_th, k_v, k_r = (float(x) for x in gains)
    return _learned_front(  # type: ignore[no-any-return]
        c(v, np.float64), tau_h, a_lat, tau_v, a_up, a_dn, c(brake_mps2, np.float64),
        c(v_bounds[0], np.float64), c(v_bounds[1], np.float64), float(dt), float(cap),
        c(frac, np.float64), c(p, np.float64), c(psi, np.float64), wnd, wind is not None, cy,
        sy, centre, axes, section, float(margin_m), sc, sq, quad, lam, float(g_th),
        c(dummy_m, np.float64), c(dummy_vel_mps, np.float64), alpha, r_th, k_v, k_r,
    )  # fmt: skip


# ---- the safety filter and the choice (case_guidance.keep_safe, closest_admissible) ----------
@_jit
def _keep_safe(
    admissible: NDArray[np.bool_], pen: FloatArray
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    n, n_c = pen.shape
    choice = np.empty((n, n_c), np.bool_)
    unsafe = np.empty(n, np.bool_)
    for s in range(n):
        any_safe = False
        any_choice = False
        low = np.inf
        for c in range(n_c):
            x = pen[s, c]
            if x < 0.0:
                any_safe = True
                if admissible[s, c]:
                    any_choice = True
            if x < low or x != x:
                if low == low:  # np.min: the first NaN wins
                    low = x
        unsafe[s] = not any_safe
        for c in range(n_c):
            if not any_safe:
                choice[s, c] = pen[s, c] == low
            elif any_choice:
                choice[s, c] = admissible[s, c] and pen[s, c] < 0.0
            else:
                choice[s, c] = pen[s, c] < 0.0
    return choice, unsafe


def keep_safe(admissible: BoolArray, pen: FloatArray) -> tuple[BoolArray, BoolArray]:
    """:func:`gcs.pipeline.case_guidance.keep_safe` compiled (bit-identical)."""
    c = np.ascontiguousarray
    return _keep_safe(c(admissible, np.bool_), c(pen, np.float64))  # type: ignore[no-any-return]


@_jit
def _closest(
    psi: FloatArray,
    cand: FloatArray,
    delta: FloatArray,
    admissible: NDArray[np.bool_],
    desired: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    spacing: FloatArray,
) -> tuple[FloatArray, FloatArray, NDArray[np.int64], NDArray[np.bool_]]:
    n, n_c = cand.shape
    heading = np.empty(n)
    change = np.empty(n)
    idx = np.empty(n, np.int64)
    exact = np.empty(n, np.bool_)
    for s in range(n):
        best = np.inf
        i_best = 0
        e_best = 0.0
        first = True
        for c in range(n_c):
            e = abs(_wrap(cand[s, c] - desired[s]))
            x = e if admissible[s, c] else np.inf
            if first:
                best, i_best, e_best, first = x, c, e, False
                if x != x:
                    break
            elif x < best or x != x:  # np.argmin: the least, or the first NaN
                best, i_best, e_best = x, c, e
                if x != x:
                    break
        d_des = _wrap(desired[s] - psi[s])
        ex = (d_des >= lo[s]) and (d_des <= hi[s]) and (e_best <= spacing[s])
        idx[s] = i_best
        exact[s] = ex
        heading[s] = _wrap(desired[s]) if ex else cand[s, i_best]
        change[s] = d_des if ex else delta[s, i_best]
    return heading, change, idx, exact


def closest_admissible(
    psi: FloatArray,
    cand: FloatArray,
    delta: FloatArray,
    admissible: BoolArray,
    desired: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    spacing: FloatArray,
) -> tuple[FloatArray, FloatArray, IntArray, BoolArray]:
    """:func:`gcs.pipeline.case_guidance.closest_admissible` compiled (the grid's lo, hi and
    spacing (S,) passed apart)."""
    c = np.ascontiguousarray
    return _closest(  # type: ignore[no-any-return]
        c(psi, np.float64), c(cand, np.float64), c(delta, np.float64), c(admissible, np.bool_),
        c(desired, np.float64), c(lo, np.float64), c(hi, np.float64), c(spacing, np.float64),
    )  # fmt: skip


# ---- the learned response's model (ResponseLearner.model) -----------------------------------
@_jit
def _argmin_flat(a: FloatArray, b: FloatArray) -> int:
    """np.argmin of a + b (flat, same shape): the first least, or the first NaN."""
    best = np.inf
    k_best = 0
    for k in range(a.size):
        x = a[k] + b[k]
        if x != x:
            return k
        if x < best:
            best, k_best = x, k
    return k_best


@_jit
def _response_model(
    sse_h: FloatArray,
    zh: FloatArray,
    sse_v: FloatArray,
    zv: FloatArray,
    chi2: float,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Per UAV: the flat argmin of sse_h + zh, of sse_v + zv, and the least a_dn index whose
    profile (min over tau_v, a_up) is within chi2 of the least (-1: chi2 <= 0); np.argmin's
    and np.min's rules (the first least, the first NaN).

    One pass over the speed grid keeps only the profile (elementwise minima over the first
    two axes) and whether a NaN was seen; the argmin is then the first flat entry equal to
    the profile's least (the first r attaining each profile entry, r-major), found by a scan
    that stops there; with a NaN, np.argmin's first NaN (or first least) as before."""
    n = sse_h.shape[0]
    n_d = sse_v.shape[3]
    n_td = sse_v.shape[1] * sse_v.shape[2]
    ih = np.empty(n, np.int64)
    iv = np.empty(n, np.int64)
    ib = np.full(n, -1, np.int64)
    prof = np.empty(n_d)
    for s in range(n):
        ih[s] = _argmin_flat(sse_h[s].ravel(), zh[s].ravel())
        a = sse_v[s].ravel()
        b = zv[s].ravel()
        for d in range(n_d):
            prof[d] = np.inf
        bad = False
        for r in range(n_td):
            o = r * n_d
            for d in range(n_d):
                x = a[o + d] + b[o + d]
                p = prof[d]
                prof[d] = x if x < p else p
                bad |= x != x
        if bad:  # np.min's NaN profile: the argmin is the first NaN, no a_dn within chi2
            iv[s] = _argmin_flat(a, b)
            if chi2 > 0.0:
                ib[s] = 0  # np.argmax of all False
            continue
        low = np.inf
        for d in range(n_d):
            if prof[d] < low:
                low = prof[d]
        k_best = 0  # (every entry +inf: np.argmin's 0)
        if low != np.inf:
            k_best = a.size
            for k in range(a.size):
                if a[k] + b[k] == low:
                    k_best = k
                    break
        iv[s] = k_best
        if chi2 > 0.0:
            top = low + chi2
            ib[s] = 0  # np.argmax of all False
            for d in range(n_d):
                if prof[d] <= top:
                    ib[s] = d
                    break
    return ih, iv, ib


@_jit
def _response_values(
    sse_h: FloatArray,
    zh: FloatArray,
    sse_v: FloatArray,
    zv: FloatArray,
    g_tau_h: FloatArray,
    g_alat: FloatArray,
    g_tau_v: FloatArray,
    g_acc: FloatArray,
    chi2: float,
) -> FloatArray:
    ih, iv, ib = _response_model(sse_h, zh, sse_v, zv, chi2)
    n = ih.size
    n_a = sse_h.shape[2]
    n_u, n_d = sse_v.shape[2], sse_v.shape[3]
    out = np.empty((6, n))  # rows: tau_h, a_lat, tau_v, a_up, a_dn, brake (one array boxed)
    for s in range(n):
        out[0, s] = g_tau_h[ih[s] // n_a]
        out[1, s] = g_alat[ih[s] % n_a]
        out[2, s] = g_tau_v[iv[s] // (n_u * n_d)]
        out[3, s] = g_acc[(iv[s] // n_d) % n_u]
        a_dn = g_acc[iv[s] % n_d]
        out[4, s] = a_dn
        out[5, s] = a_dn if ib[s] < 0 else _nmin(g_acc[ib[s]], a_dn)
    return out


def response_model(
    sse_h: FloatArray,
    zh: FloatArray,
    sse_v: FloatArray,
    zv: FloatArray,
    grids: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    brake_chi2: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """:meth:`gcs.pipeline.response.ResponseLearner.model` compiled (bit-identical): the
    grids' least-squares point (tau_h, a_lat, tau_v, a_up, a_dn) and the braking deceleration,
    (S,) each; ``grids`` = (tau_h, a_lat, tau_v, acceleration) grid values."""
    c = np.ascontiguousarray
    g_th, g_al, g_tv, g_acc = (c(x, np.float64) for x in grids)
    out = _response_values(
        c(sse_h, np.float64), c(zh, np.float64), c(sse_v, np.float64), c(zv, np.float64),
        g_th, g_al, g_tv, g_acc, float(brake_chi2),
    )  # fmt: skip
    return out[0], out[1], out[2], out[3], out[4], out[5]  # (views of its rows)


# ---- turn planning under the learned response (CaseGuidance.commands, learned_command) -------
@_jit
def _commands(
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
) -> tuple[FloatArray, FloatArray]:
    n = v.size
    w = np.empty(n)
    caps = np.full(n, cap)
    dv = np.empty((n, 1))
    cap_v = np.empty(n)
    for s in range(n):
        w[s] = a_lat[s] / _nmax(v[s], 1.0)
        d = speed[s] - v[s]
        dv[s, 0] = d
        cap_v[s] = _nmax(v_max[s] - v[s] if d >= 0.0 else v[s] - v_min[s], 0.0)
    err_h = _lag_error_rows(change, dt, tau_h, w, w, caps, frac)
    e = _lag_error_rows(dv, dt, tau_v, a_up, a_dn, cap_v, frac)
    out_v = np.empty(n)
    for s in range(n):
        out_v[s] = _nmin(_nmax(v[s] + e[s, 0], v_min[s]), v_max[s]) - v[s]
    return err_h, out_v


def commands(
    v: FloatArray,
    speed: FloatArray,
    change: FloatArray,
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    v_min: FloatArray,
    v_max: FloatArray,
    dt: float,
    cap: float,
    frac: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """``case_guidance._heading_commands`` and ``_speed_commands`` in one compiled call: the
    heading errors (S, C) whose learned response changes the heading by ``change`` (S, C) in
    dt (at most ``cap``), and the speed change (S,) to command so that the airspeed is
    ``speed`` (S,) after dt; ``model`` = (tau_h, a_lat, tau_v, a_up, a_dn) (S,) each, ``frac``
    the inverse table's fractions (as :func:`gcs.pipeline.response.lag_error_for`'s)."""
    c = np.ascontiguousarray
    tau_h, a_lat, tau_v, a_up, a_dn = (c(x, np.float64) for x in model)
    return _commands(  # type: ignore[no-any-return]
        c(v, np.float64), c(speed, np.float64), c(change, np.float64), tau_h, a_lat, tau_v,
        a_up, a_dn, c(v_min, np.float64), c(v_max, np.float64), float(dt), float(cap), frac,
    )  # fmt: skip


# ---- the choice and its commands, under the learned response (CaseGuidance.__call__) -------
@_jit
def _learned_back(
    psi: FloatArray,
    cand: FloatArray,
    delta: FloatArray,
    admissible: NDArray[np.bool_],
    desired: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    spacing: FloatArray,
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
    n = psi.size
    _, change, _, _ = _closest(psi, cand, delta, admissible, desired, lo, hi, spacing)
    ch = np.empty((n, 1))
    for s in range(n):
        ch[s, 0] = change[s]
    e_cmd, d_v = _commands(v, speed, ch, tau_h, a_lat, tau_v, a_up, a_dn, v_min, v_max, dt, cap,
                           frac)  # fmt: skip
    heading = np.empty(n)
    out_v = np.empty(n)
    for s in range(n):  # (wrap_pi(psi + e_cmd[:, 0]), v + d_v)
        heading[s] = _wrap(psi[s] + e_cmd[s, 0])
        out_v[s] = v[s] + d_v[s]
    return heading, out_v


def learned_back(
    psi: FloatArray,
    cand: FloatArray,
    delta: FloatArray,
    admissible: BoolArray,
    desired: FloatArray,
    grid: tuple[FloatArray, FloatArray, FloatArray],
    v: FloatArray,
    speed: FloatArray,
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    v_bounds: tuple[FloatArray, FloatArray],
    dt: float,
    cap: float,
    frac: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """:func:`closest_admissible` and the learned command of its heading change
    (``CaseGuidance.learned_command``: :func:`commands` on the change, the heading wrapped)
    in one compiled call, the same kernels chained: bit-identical. ``grid`` = (lo, hi,
    spacing) (S,); returns the heading and speed commands (S,)."""
    c = np.ascontiguousarray
    tau_h, a_lat, tau_v, a_up, a_dn = (c(x, np.float64) for x in model)
    lo, hi, spacing = (c(x, np.float64) for x in grid)
    return _learned_back(  # type: ignore[no-any-return]
        c(psi, np.float64), c(cand, np.float64), c(delta, np.float64), c(admissible, np.bool_),
        c(desired, np.float64), lo, hi, spacing, c(v, np.float64), c(speed, np.float64), tau_h,
        a_lat, tau_v, a_up, a_dn, c(v_bounds[0], np.float64), c(v_bounds[1], np.float64),
        float(dt), float(cap), frac,
    )  # fmt: skip


# ---- which hills the safety check's paths can reach (CaseGuidance._near_hills) --------------
@_jit
def _near_hills(
    p: FloatArray,
    v: FloatArray,
    tau_h: FloatArray,
    a_lat: FloatArray,
    learned: bool,
    wind: FloatArray,
    windy: bool,
    centre: FloatArray,
    reach_m: FloatArray,
    margin: float,
    horizon_s: float,
    max_horizon_s: float,
) -> tuple[NDArray[np.bool_], float]:
    n, n_m = p.shape[0], centre.shape[0]
    horizon = horizon_s
    if learned:
        top = -np.inf
        for s in range(n):
            need = tau_h[s] + 0.5 * np.pi / (a_lat[s] / _nmax(v[s], 1.0))
            if (need > top or need != need) and top == top:
                top = need
        horizon = _nmin(_nmax(top, horizon_s), max_horizon_s)
    near = np.empty((n, n_m), np.bool_)
    for s in range(n):
        reach = v[s] * horizon + 1.0
        if windy:
            reach = reach + math.hypot(wind[s, 0], wind[s, 1]) * horizon
        for m in range(n_m):
            d = math.hypot(p[s, 0] - centre[m, 0], p[s, 1] - centre[m, 1])
            near[s, m] = d <= reach + (reach_m[m] + margin)
    return near, horizon


def near_hills(
    p: FloatArray,
    v: FloatArray,
    model: tuple[FloatArray, FloatArray] | None,
    wind: FloatArray | None,
    hills: tuple[FloatArray, FloatArray],
    margin_m: float,
    horizons: tuple[float, float],
) -> tuple[BoolArray, float]:
    """``CaseGuidance._near_hills`` compiled: which hills (S, M1) the flown paths can reach
    and their horizon (s); ``model`` = (tau_h, a_lat) (S,) of the learned response (None: the
    fixed horizon), ``hills`` = (centres (M1, 3), reach (M1,)), ``horizons`` = (horizon_s,
    max_horizon_s)."""
    c = np.ascontiguousarray
    n = p.shape[0]
    tau_h, a_lat = (np.zeros(n), np.zeros(n)) if model is None else model
    wnd = np.zeros((n, 2)) if wind is None else c(wind, np.float64)
    near, horizon = _near_hills(
        c(p, np.float64), c(v, np.float64), c(tau_h, np.float64), c(a_lat, np.float64),
        model is not None, wnd, wind is not None, c(hills[0], np.float64),
        c(hills[1], np.float64), float(margin_m), float(horizons[0]), float(horizons[1]),
    )  # fmt: skip
    return near, float(horizon)


# ---- the whole stage under the learned response (CaseGuidance.__call__), one call ----------
@_jit
def _learned_guidance(
    v: FloatArray,
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    v_min: FloatArray,
    v_max: FloatArray,
    frac: FloatArray,
    frac_inv: FloatArray,
    p: FloatArray,
    psi: FloatArray,
    wind: FloatArray,
    windy: bool,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    soft: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    dummy: FloatArray,
    dummy_vel: FloatArray,
    act: NDArray[np.bool_],
    prm: FloatArray,
) -> tuple[FloatArray, FloatArray, NDArray[np.int64], NDArray[np.bool_]]:
    dt, cap, margin, g_th = prm[0], prm[1], prm[2], prm[3]
    alpha, r_th, k_v, k_r = prm[4], prm[5], prm[6], prm[7]
    horizon_s, max_horizon_s, sample_s, check = prm[8], prm[9], prm[10], prm[11] > 0.0
    tau_h, a_lat, tau_v, a_up, a_dn, brake_a = model
    cy, sy, centre, axes, section, reach = hills
    n = v.size
    brake = np.empty(n)
    for s in range(n):  # brake_fraction * brake_accel_mps2
        brake[s] = prm[12] * brake_a[s]
    if windy:  # CaseGuidance.__call__'s nan_to_num of the wind (in place: the wrapper's copy),
        windy = False  # and still air where it is all 0
        for s in range(n):
            for k in range(2):
                x = wind[s, k]
                x = 0.0 if x != x else _nmin(_nmax(x, -_FMAX), _FMAX)
                wind[s, k] = x
                windy = windy or x != 0.0
    delta, lo, hi, spacing, _, _, v_lo, cand, case, desired, admissible, speed = _learned_front(
        v, tau_h, a_lat, tau_v, a_up, a_dn, brake, v_min, v_max, dt, cap, frac, p, psi, wind,
        windy, cy, sy, centre, axes, section, margin, soft[0], soft[1], soft[2], soft[3], g_th,
        dummy, dummy_vel, alpha, r_th, k_v, k_r,
    )  # fmt: skip
    n_c = delta.shape[1]
    unsafe = np.zeros(n, np.bool_)
    if check and centre.shape[0]:  # CaseGuidance.hard_penetration and keep_safe
        near, horizon = _near_hills(p, v, tau_h, a_lat, True, wind, windy, centre, reach, margin,
                                    horizon_s, max_horizon_s)  # fmt: skip
        rr = _near_rows(near)
        n_r = rr.size
        if n_r:
            # the commands (CaseGuidance.commands) of the UAVs near a hill (each UAV's own)
            e_h, d_v = _commands(v[rr], speed[rr], delta[rr], tau_h[rr], a_lat[rr], tau_v[rr],
                                 a_up[rr], a_dn[rr], v_min[rr], v_max[rr], dt, cap,
                                 frac_inv)  # fmt: skip
            err_x = np.zeros((n, n_c + 1))  # (_hard_pen's layout: the ring's last column)
            err_v = np.zeros(n)
            for j in range(n_r):
                s = rr[j]
                err_x[s, :n_c] = e_h[j, :]
                err_v[s] = (v[s] + d_v[j]) - v[s]
            # _path_penetration's samples: every sample_s over the learned horizon
            t_pen = _arange(sample_s, (horizon if horizon > horizon_s else horizon_s) + 1e-9,
                            sample_s)  # fmt: skip
            pen = _hard_pen(p, psi, v, err_x, err_v, tau_h, a_lat, tau_v, a_up, a_dn,
                            wind if windy else np.zeros((0, 2)), near, t_pen, cy, sy, centre,
                            axes, margin)  # fmt: skip
            admissible, unsafe = _keep_safe(admissible, pen)
            for s in range(n):
                if unsafe[s]:
                    case[s] = 1
                    speed[s] = v_lo[s]
    heading, cmd_v = _learned_back(psi, cand, delta, admissible, desired, lo, hi, spacing, v,
                                   speed, tau_h, a_lat, tau_v, a_up, a_dn, v_min, v_max, dt,
                                   cap, frac_inv)  # fmt: skip
    for s in range(n):
        if not act[s]:
            heading[s], cmd_v[s], case[s], unsafe[s] = np.nan, np.nan, 0, False
    return heading, cmd_v, case, unsafe


def _cf(x: FloatArray) -> FloatArray:
    """``x`` as a C-contiguous float64 array, itself where it already is one (the flags test
    costs a fraction of np.ascontiguousarray's)."""
    if x.dtype == np.float64 and x.flags.c_contiguous:
        return x
    return np.ascontiguousarray(x, np.float64)


def learned_guidance(
    v: FloatArray,
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    v_bounds: tuple[FloatArray, FloatArray],
    fractions: tuple[FloatArray, FloatArray],
    p: FloatArray,
    psi: FloatArray,
    wind: FloatArray | None,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    soft: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    dummy_m: FloatArray,
    dummy_vel_mps: FloatArray,
    act: BoolArray,
    prm: FloatArray,
) -> tuple[FloatArray, FloatArray, IntArray, BoolArray]:
    """``CaseGuidance.__call__`` under the learned response in one compiled call, the same
    kernels chained in its order (bit-identical): :func:`learned_front`, the hard-threat check
    on the UAVs near a hill (``_near_hills``, ``commands`` of those UAVs, the flown paths'
    penetration as far as keep_safe reads it, kernels._hard_pen), :func:`keep_safe` and the
    unsafe UAVs' Case 1 at v_lo, :func:`learned_back`, and the inactive UAVs' NaN commands.
    ``wind`` (S, 2) as the pipeline estimates it (NaN read as 0; all 0: still air, as None).
    ``model`` = (tau_h, a_lat, tau_v, a_up, a_dn, brake) (S,) each; ``fractions`` = (the
    candidate grid's (C,), the inverse table's); ``hills`` = guidance_hills + (reach (M1,));
    ``soft`` = guidance_soft; ``prm`` = (dt, max command, margin, G_TH, alpha, r_TH, K_V, K_r,
    horizon_s, max_horizon_s, sample_s, safety filter (1 / 0), brake_fraction). Returns the
    heading and speed commands (S,; NaN inactive), the cases and the unsafe flags."""
    n = p.shape[0]
    wnd = np.zeros((n, 2)) if wind is None else np.array(wind, np.float64).reshape(n, 2)
    tau_h, a_lat, tau_v, a_up, a_dn, brake = (_cf(x) for x in model)
    return _learned_guidance(  # type: ignore[no-any-return]
        _cf(v), (tau_h, a_lat, tau_v, a_up, a_dn, brake), _cf(v_bounds[0]), _cf(v_bounds[1]),
        *fractions, _cf(p), _cf(psi), wnd, wind is not None, hills, soft, _cf(dummy_m),
        _cf(dummy_vel_mps), np.ascontiguousarray(act, np.bool_), prm,
    )  # fmt: skip


# ---- K-coverage allocation (KCoverageAllocator.__call__) around scipy's assignment ------------
@_jit
def _allocation_costs(
    uav: FloatArray, target: FloatArray, act: NDArray[np.bool_], k: int, n_cover: int
) -> tuple[NDArray[np.int64], FloatArray, FloatArray]:
    n_idx = 0
    for s in range(act.size):
        if act[s]:
            n_idx += 1
    idx = np.empty(n_idx, np.int64)
    j = 0
    for s in range(act.size):
        if act[s]:
            idx[j] = s
            j += 1
    n_tgt = target.shape[0]
    d = np.empty((n_idx, n_tgt))
    for r in range(n_idx):
        for n in range(n_tgt):
            dx = uav[idx[r], 0] - target[n, 0]
            dy = uav[idx[r], 1] - target[n, 1]
            d[r, n] = math.sqrt(dx * dx + dy * dy)  # bearings.row_norm
    n_cols = n_cover * k
    n_look = n_cover if n_cover > 0 else n_tgt  # the covered targets (all, if none is)
    cost = np.empty((n_idx, n_idx))
    for r in range(n_idx):
        free = np.inf
        for n in range(n_look):  # np.min: NaN propagating
            x = d[r, n]
            if (x < free or x != x) and free == free:
                free = x
        for c in range(n_idx):
            cost[r, c] = d[r, c // k] if c < n_cols else free
    return idx, d, cost


@_jit
def _allocation_result(
    idx: NDArray[np.int64],
    d: FloatArray,
    cost: FloatArray,
    rows: NDArray[np.int64],
    chosen: NDArray[np.int64],
    n_cover: int,
    k: int,
    n_uav: int,
) -> tuple[NDArray[np.int64], NDArray[np.bool_], float]:
    n_tgt = d.shape[1]
    n_cols = n_cover * k
    n_look = n_cover if n_cover > 0 else n_tgt
    out = np.full(n_uav, -1, np.int64)
    count = np.zeros(n_tgt, np.int64)
    picked = np.empty(rows.size)
    for i in range(rows.size):
        r, c = rows[i], chosen[i]
        picked[i] = cost[r, c]
        if c < n_cols:
            t = c // k
        else:  # a free column: the nearest covered target (np.argmin)
            t = 0
            best = np.inf
            for n in range(n_look):
                x = d[r, n]
                if x != x:
                    t = n
                    break
                if x < best:
                    best, t = x, n
        out[idx[r]] = t
        count[t] += 1
    covered = np.empty(n_tgt, np.bool_)
    for n in range(n_tgt):
        covered[n] = count[n] >= k
    return out, covered, _pairwise_sum(picked, picked.size)


def allocation_costs(
    uav_m: FloatArray, target_m: FloatArray, active: BoolArray, k: int, n_cover: int
) -> tuple[IntArray, FloatArray, FloatArray]:
    """The usable UAVs (S',), their horizontal distances to the targets (S', N) and the
    assignment's cost matrix (S', S') of ``KCoverageAllocator`` (K slot columns for each of the
    first ``n_cover`` targets, then free columns at each UAV's least distance to them)."""
    c = np.ascontiguousarray
    return _allocation_costs(  # type: ignore[no-any-return]
        c(uav_m, np.float64), c(target_m, np.float64), c(active, np.bool_), int(k), int(n_cover)
    )


def allocation_result(
    idx: IntArray,
    d: FloatArray,
    cost: FloatArray,
    assigned: tuple[IntArray, IntArray],
    n_cover: int,
    k: int,
    n_uav: int,
) -> tuple[IntArray, BoolArray, float]:
    """``KCoverageAllocator``'s target per UAV (S,), coverage (N,) and total cost from scipy's
    assignment ``assigned`` = (rows, columns) of :func:`allocation_costs`' matrix."""
    c = np.ascontiguousarray
    out, covered, total = _allocation_result(
        idx, d, cost, c(assigned[0], np.int64), c(assigned[1], np.int64), int(n_cover), int(k),
        int(n_uav),
    )  # fmt: skip
    return out, covered, float(total)


# ---- dummy targets (DummyTargetPlanner.__call__, eq. 32-34 and the formation turn) -----------
@_jit
def _point_flags(
    px: float,
    py: float,
    z: float,
    near: NDArray[np.bool_],
    centre: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    axes: FloatArray,
    margin: float,
    soft_centre: FloatArray,
    soft_quad: FloatArray,
    soft_lam: FloatArray,
    g_th: float,
    terms: FloatArray,
) -> int:
    """DummyTargetPlanner._blocked's flags of one point: 1 inside a near hill grown by the
    margin (at height z), 2 in the soft threats at G >= G_TH."""
    flag = 0
    for m in range(centre.shape[0]):
        if not near[m]:
            continue
        dx, dy, dz = px - centre[m, 0], py - centre[m, 1], z - centre[m, 2]
        u = cos_yaw[m] * dx + sin_yaw[m] * dy
        vv = -sin_yaw[m] * dx + cos_yaw[m] * dy
        a0 = u / (axes[m, 0] + margin)
        a1 = vv / (axes[m, 1] + margin)
        a2 = dz / (axes[m, 2] + margin)
        if 1.0 - a0 * a0 - a1 * a1 - a2 * a2 >= 0.0:
            flag = 1
            break
    n_q = soft_lam.size
    for q in range(n_q):
        dx = px - soft_centre[q, 0]
        dy = py - soft_centre[q, 1]
        e = soft_quad[q, 0] * dx * dx + soft_quad[q, 1] * dx * dy
        e += soft_quad[q, 2] * dy * dy
        terms[q] = soft_lam[q] * math.exp(e)
    if _pairwise_sum(terms, n_q) >= g_th:
        flag += 2
    return flag


@_jit
def _dummy_plan(
    uav: FloatArray,
    assignment: NDArray[np.int64],
    target: FloatArray,
    target_vel: FloatArray,
    target_heading: FloatArray,
    prev: FloatArray,
    avoid: bool,
    standoff: float,
    psi0: float,
    margin: float,
    g_th: float,
    centre: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    axes: FloatArray,
    reach: FloatArray,
    soft_centre: FloatArray,
    soft_quad: FloatArray,
    soft_lam: FloatArray,
    turns: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, bool]:
    n_uav, n_tgt = uav.shape[0], target.shape[0]
    n_m = centre.shape[0]
    pos = np.full((n_uav, 2), np.nan)
    vel = np.full((n_uav, 3), np.nan)
    offsets = prev.copy()
    count = np.zeros(n_tgt, np.int64)
    for s in range(n_uav):
        a = assignment[s]
        if a >= 0 and a < n_tgt:
            count[a] += 1
    for n in range(n_tgt):
        if count[n] > 3 or (avoid and n_m > 0 and margin == 0.0):
            return pos, vel, offsets, False  # the numpy code (scipy's assignment; eq. 1 itself)
    members = np.empty(3, np.int64)
    base = np.empty(3)
    pts = np.empty((3, 2))
    near = np.zeros(n_m, np.bool_)
    terms = np.empty(soft_lam.size)
    two_pi = 2.0 * np.pi
    for n in range(n_tgt):
        k = count[n]
        if k == 0:
            continue
        j = 0
        z = np.inf
        for s in range(n_uav):
            if assignment[s] == n:
                members[j] = s
                j += 1
                if uav[s, 2] < z or uav[s, 2] != uav[s, 2]:
                    z = uav[s, 2] if z == z else z
        dpsi = np.pi / 2.0 if k == 2 else two_pi / max(k, 1)
        for i in range(k):
            base[i] = target_heading[n] + psi0 + dpsi * i  # eq. 32
        off = 0.0
        if avoid:
            for m in range(n_m):
                if margin != 0.0:
                    dcx = centre[m, 0] - target[n, 0]
                    dcy = centre[m, 1] - target[n, 1]
                    near[m] = math.hypot(dcx, dcy) <= standoff + (reach[m] + margin) + 1.0
                else:
                    near[m] = False
            turned = abs(prev[n]) >= 1e-9
            bad0 = 0
            for i in range(k):
                px = math.cos(base[i]) * standoff + target[n, 0]
                py = math.sin(base[i]) * standoff + target[n, 1]
                bad0 |= _point_flags(px, py, z, near, centre, cos_yaw, sin_yaw, axes, margin,
                                     soft_centre, soft_quad, soft_lam, g_th, terms)  # fmt: skip
            if bad0 != 0 or turned:
                best_score = np.inf
                for c in range(turns.size):
                    bad = 0
                    for i in range(k):
                        ang = base[i] + turns[c]
                        px = math.cos(ang) * standoff + target[n, 0]
                        py = math.sin(ang) * standoff + target[n, 1]
                        bad |= _point_flags(px, py, z, near, centre, cos_yaw, sin_yaw, axes,
                                            margin, soft_centre, soft_quad, soft_lam, g_th,
                                            terms)  # fmt: skip
                    x = turns[c] - prev[n]
                    change = abs(math.atan2(math.sin(x), math.cos(x)))
                    score = 4.0 * ((bad & 1) > 0) + 2.0 * ((bad & 2) > 0)
                    score = score + abs(turns[c]) / two_pi + change / (4.0 * np.pi)
                    if score < best_score:
                        best_score, off = score, turns[c]
        offsets[n] = off
        for i in range(k):
            ang = base[i] + off
            pts[i, 0] = math.cos(ang) * standoff + target[n, 0]
            pts[i, 1] = math.sin(ang) * standoff + target[n, 1]
        # which follower takes which point: the least total distance (first such permutation)
        if k == 1:
            pos[members[0], 0], pos[members[0], 1] = pts[0, 0], pts[0, 1]
        else:
            best_total = np.inf
            p0, p1, p2 = 0, 1, 2
            for a0 in range(k):
                for a1 in range(k):
                    if a1 == a0:
                        continue
                    for a2 in range(k if k == 3 else 1):
                        if k == 3 and (a2 == a0 or a2 == a1):
                            continue
                        u0, u1 = members[0], members[1]
                        t = 0.0 + math.hypot(uav[u0, 0] - pts[a0, 0], uav[u0, 1] - pts[a0, 1])
                        t += math.hypot(uav[u1, 0] - pts[a1, 0], uav[u1, 1] - pts[a1, 1])
                        if k == 3:
                            u2 = members[2]
                            t += math.hypot(uav[u2, 0] - pts[a2, 0], uav[u2, 1] - pts[a2, 1])
                        if t < best_total:
                            best_total, p0, p1, p2 = t, a0, a1, a2
            chosen = (p0, p1, p2)
            for i in range(k):
                pos[members[i], 0] = pts[chosen[i], 0]
                pos[members[i], 1] = pts[chosen[i], 1]
        for i in range(k):
            for d in range(3):
                vel[members[i], d] = target_vel[n, d]  # eq. 33
    return pos, vel, offsets, True


def dummy_plan(
    uav_m: FloatArray,
    assignment: IntArray,
    target_m: FloatArray,
    target_vel_mps: FloatArray,
    target_heading_rad: FloatArray,
    prev_offset_rad: FloatArray,
    params: tuple[bool, float, float, float, float],
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    soft: tuple[FloatArray, FloatArray, FloatArray],
    turns: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, bool]:
    """:class:`gcs.pipeline.dummy_targets.DummyTargetPlanner`'s points, velocities and formation
    turns compiled, target by target: ``params`` = (avoid_threats, R_sf, psi_0, margin, G_TH),
    ``hills`` = (centres (M1, 3), cos yaw, sin yaw, semi-axes (M1, 3), reach (M1,)), ``soft`` =
    (centres (M2, 2), the -1/2 d^T Q^-1 d coefficients (M2, 3), intensities (M2,)), ``turns``
    the candidate turns in order. The last value is False (nothing computed) where the numpy
    code must run: a target with more than three followers (scipy's assignment) or hills
    checked without a margin (eq. 1 itself)."""
    avoid, standoff, psi0, margin, g_th = params
    centre, cy, sy, axes, reach = (_cf(x) for x in hills)
    sc, quad, lam = (_cf(x) for x in soft)
    return _dummy_plan(  # type: ignore[no-any-return]
        _cf(uav_m), np.ascontiguousarray(assignment, np.int64), _cf(target_m),
        _cf(target_vel_mps), _cf(target_heading_rad), _cf(prev_offset_rad), bool(avoid),
        float(standoff), float(psi0), float(margin), float(g_th), centre, cy, sy, axes, reach,
        sc, quad, lam, _cf(turns),
    )  # fmt: skip


# ---- the learned response's update (ResponseLearner.update) ----------------------------------
_FMAX = float(np.finfo(np.float64).max)


@_jit
def _nan_to_num(x: float) -> float:
    """bearings.nan_to_num of one value (NaN -> 0, +-inf -> +-max float)."""
    if x != x:
        return 0.0
    return min(max(x, -_FMAX), _FMAX)


@_jit
def _response_update(
    sse_h: FloatArray,
    sse_v: FloatArray,
    last_t: FloatArray,
    last_h: FloatArray,
    last_v: FloatArray,
    cmd_h: FloatArray,
    cmd_v: FloatArray,
    n_h: FloatArray,
    n_v: FloatArray,
    time_s: float,
    psi1: FloatArray,
    v1: FloatArray,
    valid: NDArray[np.bool_],
    learn: bool,
    lam: float,
    max_gap: float,
    sd_h: tuple[float, float, float],
    sd_v: tuple[float, float, float],
    g_tau_h: FloatArray,
    g_alat: FloatArray,
    g_tau_v: FloatArray,
    g_acc: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    n = psi1.size
    ok = np.empty(n, np.bool_)
    have = np.empty(n, np.bool_)
    any_have = False
    for s in range(n):
        ok[s] = valid[s] and math.isfinite(psi1[s]) and math.isfinite(v1[s])
        dt = time_s - last_t[s]
        h = ok[s] and math.isfinite(dt) and dt > 1e-3 and dt <= max_gap
        h = h and math.isfinite(last_h[s]) and math.isfinite(last_v[s])
        have[s] = h
        any_have = any_have or h
    out_h, out_v = sse_h, sse_v
    new_nh, new_nv = n_h.copy(), n_v.copy()
    if learn and any_have:
        dt_ = np.empty(n)
        psi0 = np.empty(n)
        v0 = np.empty(n)
        v_mean = np.empty(n)
        for s in range(n):
            dt_[s] = time_s - last_t[s] if have[s] else 1.0
            psi0[s] = last_h[s] if have[s] else 0.0
            v0[s] = last_v[s] if have[s] else 1.0
            v_mean[s] = _nmax(0.5 * (v0[s] + (v1[s] if have[s] else v0[s])), 1.0)
        # heading: the change over the step against the grid's predictions
        rows = np.empty(n, np.intp)
        e_r, dt_r, vm_r, obs_r, sd_r = (
            np.empty(n),
            np.empty(n),
            np.empty(n),
            np.empty(n),
            np.empty(n),
        )
        r = 0
        for s in range(n):
            e = _wrap(_nan_to_num(cmd_h[s]) - psi0[s])
            if have[s] and math.isfinite(cmd_h[s]) and abs(e) >= sd_h[2]:
                rows[r], e_r[r], dt_r[r], vm_r[r] = s, e, dt_[s], v_mean[s]
                obs_r[r] = _wrap(psi1[s] - psi0[s])
                sd_r[r] = sd_h[0] + sd_h[1] * abs(e)
                new_nh[s] += 1.0
                r += 1
        if r:
            out_h = _sse_heading(sse_h, rows[:r], e_r[:r], dt_r[:r], vm_r[:r], obs_r[:r],
                                 sd_r[:r], g_tau_h, g_alat, lam)  # fmt: skip
        # speed
        r = 0
        for s in range(n):
            e = _nan_to_num(cmd_v[s]) - v0[s]
            if have[s] and math.isfinite(cmd_v[s]) and abs(e) >= sd_v[2]:
                rows[r], e_r[r], dt_r[r] = s, e, dt_[s]
                obs_r[r] = v1[s] - v0[s]
                sd_r[r] = sd_v[0] + sd_v[1] * abs(e)
                new_nv[s] += 1.0
                r += 1
        if r:
            out_v = _sse_speed(sse_v, rows[:r], e_r[:r], dt_r[:r], obs_r[:r], sd_r[:r], g_tau_v,
                               g_acc, lam)  # fmt: skip
    t_out = np.empty(n)
    h_out = np.empty(n)
    v_out = np.empty(n)
    for s in range(n):
        t_out[s] = time_s if ok[s] else np.nan
        h_out[s] = psi1[s] if ok[s] else np.nan
        v_out[s] = v1[s] if ok[s] else np.nan
    return out_h, out_v, new_nh, new_nv, t_out, h_out, v_out


def response_update(
    state: tuple[FloatArray, ...],
    time_s: float,
    heading_rad: FloatArray,
    speed_mps: FloatArray,
    valid: BoolArray,
    learn: bool,
    forgetting: float,
    max_gap_s: float,
    sd_h: tuple[float, float, float],
    sd_v: tuple[float, float, float],
    grids: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
) -> tuple[FloatArray, ...]:
    """:meth:`gcs.pipeline.response.ResponseLearner.update` compiled: ``state`` = (sse_h,
    sse_v, last time, heading, speed, commanded heading, speed, heading samples, speed samples);
    ``sd_h`` / ``sd_v`` = (absolute sd, relative sd, least command error); returns the new
    (sse_h, sse_v, heading samples, speed samples, last time, heading, speed). The SSE grids are
    new arrays where they learned, the given ones otherwise."""
    c = np.ascontiguousarray
    st = tuple(c(x, np.float64) for x in state)
    return _response_update(  # type: ignore[no-any-return]
        st[0], st[1], st[2], st[3], st[4], st[5], st[6], st[7], st[8], float(time_s),
        c(heading_rad, np.float64), c(speed_mps, np.float64), c(valid, np.bool_), bool(learn),
        float(forgetting), float(max_gap_s), _floats3(sd_h), _floats3(sd_v),
        *(c(g, np.float64) for g in grids),
    )  # fmt: skip


def _floats3(x: tuple[float, float, float]) -> tuple[float, float, float]:
    return float(x[0]), float(x[1]), float(x[2])


_WARM = False


def warm_up() -> None:
    """Compile (or load from the disk cache) every kernel of this module now, once per process,
    on tiny inputs of the types the stages pass (C-contiguous, writeable float64 / bool / int64
    arrays; the inverse table's fractions read-only, as response's cache keeps them), so that
    no step compiles. A no-op with the kernels off."""
    global _WARM
    if _WARM or not enabled():
        return
    f1, f2, f3 = np.ones(1), np.ones((1, 2)), np.ones((1, 3))
    b2 = np.ones((1, 2), np.bool_)
    b1 = np.ones(1, np.bool_)
    model = (f1, f1, f1, f1, f1)
    frac = np.linspace(0.0, 1.0, 2)
    learned_reach(f1 * 20.0, model, f1, f1 * 30.0, 3.0, 2.0, frac)
    hills = (f1, f1 * 0.0, f3, f3 * 100.0, np.ones((1, 2, 2)))
    soft = (f2, np.ones((1, 2, 2)), f3 * -1e-6, f1)
    for wind in (None, f2):
        look_ahead(f3, f1, f1 * 20.0, f2, f2, f1, wind, hills, 10.0, soft, 1.1)
        for brake in (None, f1):
            table1(f3, f1, f1 * 20.0, (f1, f1, f1, f1), f2, b2, f1, f1, b1, f2,
                   f3, wind, brake, (1.0, 300.0, 0.5, 0.05, 3.0))  # fmt: skip
        learned_front(f1 * 20.0, model, f1, (f1 * 15.0, f1 * 30.0), (3.0, 2.0, frac), f3, f1,
                      wind, hills, 10.0, soft, 1.1, f3, f3, (1.0, 300.0, 0.5, 0.05))  # fmt: skip
    keep_safe(b2, f2)
    closest_admissible(f1, f2, f2, b2, f1, f1, f1, f1)
    response_model(np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), np.zeros((1, 2, 2, 2)),
                   np.zeros((1, 2, 2, 2)), (frac, frac, frac, frac), 4.0)  # fmt: skip
    table = np.linspace(0.0, 1.0, 3)
    table.flags.writeable = False  # read-only, as response's cached table fractions
    commands(f1 * 20.0, f1 * 21.0, f2, model, f1, f1 * 30.0, 3.0, 2.0, table)
    learned_back(f1, f2, f2, b2, f1, (f1, f1, f1), f1 * 20.0, f1 * 21.0, model,
                 (f1, f1 * 30.0), 3.0, 2.0, table)  # fmt: skip
    prm = np.array([3.0, 2.0, 100.0, 1.1, 1.0, 300.0, 0.5, 0.05, 6.0, 20.0, 0.5, 1.0, 1.0])
    for wind in (None, f2):
        learned_guidance(f1 * 20.0, (*model, f1), (f1 * 15.0, f1 * 30.0), (frac, table), f3, f1,
                         wind, (*hills, f1 * 100.0), soft, f3, f3, b1, prm)  # fmt: skip
    i1 = np.zeros(1, np.int64)
    idx, d, cost = allocation_costs(f3, f3, b1, 1, 1)
    allocation_result(idx, d, cost, (i1, i1), 1, 1, 1)
    for model_ in (None, (f1, f1)):
        for wind in (None, f2):
            near_hills(f3, f1 * 20.0, model_, wind, (f3, f1), 100.0, (6.0, 20.0))
    nan = f1 * np.nan
    for learn in (True, False):
        state = (np.zeros((1, 2, 2)), np.zeros((1, 2, 2, 2)), f1 * 0.0, f1, f1 * 20.0, f1 * 2.0,
                 f1 * 25.0, f1 * 0.0, f1 * 0.0)  # fmt: skip
        response_update(state, 1.0, nan, nan, b1, learn, 0.97, 10.0, (0.01, 0.1, 0.01),
                        (0.1, 0.1, 0.2), (frac, frac, frac, frac))  # fmt: skip
    dummy_plan(f3, np.zeros(1, np.int64), f3, f3, f1, f1 * 0.0, (True, 500.0, 2.0, 100.0, 1.1),
               (f3, f1, f1 * 0.0, f3 * 100.0, f1 * 100.0), (f2, f3 * -1e-6, f1), f2[0])  # fmt: skip
    _WARM = True
