"""Compiled kernels (numba) for the fixes of a step: ANLSE and its refinement on the surface.

:func:`anlse` is :meth:`gcs.pipeline.anlse.Anlse.reference` (eq. 14-21: the bounded pair
choice, the two-ray triangulation of eq. 15-17, Gauss-Newton of eq. 18 on every usable pair,
the means of eq. 19-20 and the information covariance) and :func:`surface_fix` is
:func:`gcs.pipeline.tracker.surface_fix_reference` (Gauss-Newton on the surface prior with step
halving, the covariance and the chi^2 per degree of freedom the estimate gate reads), each as
one loop over targets and runs. At a few UAVs the numpy versions are some hundred small-array
calls per Gauss-Newton iteration; a step that needs a fix spent 0.8-1.1 ms in them.

Same operations in numpy's order (sums sequential, as numpy reduces short axes), except that
numpy's matmul / einsum hand the normal matrices to BLAS, and that numba's trigonometry is the C
library's where numpy may use its own SIMD versions: results agree to rounding, not bit for bit
(tests/test_anlse_kernels.py). The numpy code runs instead with ``STANDOFF_KERNELS=numpy``
(:mod:`gcs.kernel_config`).

Frame and units: as :mod:`gcs.pipeline.anlse` (local ENU metres, radians).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.kernel_config import jit

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@jit
def bearing_jacobian_row(dx: float, dy: float, dz: float, jac: FloatArray, j: int) -> None:
    """Row j of bearings.bearing_jacobian, d(azimuth, elevation)/d(target) (2, 3), written into
    jac (J, 2, 3) for the offset (dx, dy, dz) = target - sensor (m; horizontal range floored at
    1e-6 m); the same operations as the numpy code. Callable from other kernels."""
    h2 = max(dx * dx + dy * dy, 1e-12)
    h = math.sqrt(h2)
    r2 = h2 + dz * dz
    hr2 = h * r2
    jac[j, 0, 0] = -dy / h2
    jac[j, 0, 1] = dx / h2
    jac[j, 0, 2] = 0.0
    jac[j, 1, 0] = -dx * dz / hr2
    jac[j, 1, 1] = -dy * dz / hr2
    jac[j, 1, 2] = h / r2


_FAR_M = 1.0e6  # as gcs.pipeline.anlse
_MIN_CROSSING_SIN = math.sin(math.radians(1.0))


@jit
def _weights(mask: BoolArray, sig_az: FloatArray, sig_el: FloatArray, floor: float) -> FloatArray:
    """anlse.bearing_weights: 1 / max(sigma, floor)^2 (NaN sigma: 1 rad), 0 for padding."""
    n, j_max = mask.shape
    w = np.zeros((n, j_max, 2))
    for t in range(n):
        for j in range(j_max):
            if mask[t, j]:
                sa, se = sig_az[t, j], sig_el[t, j]
                sa = 1.0 if sa != sa else max(sa, floor)
                se = 1.0 if se != se else max(se, floor)
                w[t, j, 0] = 1.0 / (sa * sa)
                w[t, j, 1] = 1.0 / (se * se)
    return w


@jit
def _less(a: float, b: float) -> bool:
    """numpy's sort order: NaN after every number."""
    if b != b:
        return a == a
    return a < b


@jit
def _stable_order(key: FloatArray) -> IntArray:
    """np.argsort(key, kind="stable") of a short row (insertion sort, NaN last)."""
    n = key.size
    order = np.arange(n)
    for i in range(1, n):
        o = order[i]
        k = i
        while k > 0 and _less(key[o], key[order[k - 1]]):
            order[k] = order[k - 1]
            k -= 1
        order[k] = o
    return order


@jit
def _normal(
    q0: float,
    q1: float,
    q2: float,
    sensor: FloatArray,
    t: int,
    w: FloatArray,
    pi_az: FloatArray,
    el: FloatArray,
    with_res: bool,
    nm: FloatArray,
) -> None:
    """[H | r]^T R^-1 [H | r]'s first three rows (3, 4) at q for target t (anlse._bearing_rows
    and Anlse._gauss_newton's product, per element, bearings summed in order)."""
    j_max = sensor.shape[1]
    for i in range(3):
        for k in range(4):
            nm[i, k] = 0.0
    g = np.zeros((2, 4))
    for j in range(j_max):
        dx = q0 - sensor[t, j, 0]
        dy = q1 - sensor[t, j, 1]
        dz = q2 - sensor[t, j, 2]
        h2 = max(dx * dx + dy * dy, 1e-12)
        r2 = h2 + dz * dz
        h = math.sqrt(h2)
        g[0, 0] = dy * (-1.0 / h2)
        g[0, 1] = dx * (1.0 / h2)
        c = -dz / (h * r2)
        g[1, 0] = dx * c
        g[1, 1] = dy * c
        g[1, 2] = h / r2
        if with_res:
            g[0, 3] = math.pi - ((pi_az[t, j] + math.atan2(dy, dx)) % (2.0 * math.pi))
            g[1, 3] = el[t, j] - math.atan2(dz, h)
        for a in range(2):
            wa = w[t, j, a]
            for i in range(3):
                gw = g[a, i] * wa
                for k in range(4):
                    nm[i, k] += gw * g[a, k]


@jit
def _adjugate(nm: FloatArray, adj: FloatArray) -> None:
    """adj(A) of the leading 3x3 block (anlse._adjugate_3x3's cyclic cofactors)."""
    for i in range(3):
        for j in range(3):
            j1, j2, i1, i2 = (j + 1) % 3, (j + 2) % 3, (i + 1) % 3, (i + 2) % 3
            adj[i, j] = nm[j1, i1] * nm[j2, i2] - nm[j1, i2] * nm[j2, i1]


@jit
def _anlse(
    sensor: FloatArray,
    az: FloatArray,
    el: FloatArray,
    sig_az: FloatArray,
    sig_el: FloatArray,
    mask: BoolArray,
    prior: FloatArray,
    has_prior: bool,
    max_pairs: int,
    eps_m: float,
    max_iterations: int,
    rho_m: float,
    sigma_floor: float,
) -> tuple[FloatArray, FloatArray, IntArray, IntArray, int]:
    n, j_max = mask.shape
    w = _weights(mask, sig_az, sig_el, sigma_floor)
    pi_az = np.empty((n, j_max))
    for t in range(n):
        for j in range(j_max):
            pi_az[t, j] = math.pi - az[t, j]
    # the sensors triangulated: all J, or the J' nearest the prior (Anlse._bounded_pairs)
    bounded = max_pairs >= 0
    j_use = j_max
    cand = np.empty((n, j_max), np.int64)
    for t in range(n):
        for j in range(j_max):
            cand[t, j] = j
    if bounded:
        k = max_pairs
        j_cand = max(2, int(math.ceil((1.0 + math.sqrt(1.0 + 16.0 * k)) / 2.0)))
        if has_prior and j_max > j_cand:
            rng = np.empty(j_max)
            for t in range(n):
                lost = not (
                    math.isfinite(prior[t, 0])
                    and math.isfinite(prior[t, 1])
                    and math.isfinite(prior[t, 2])
                )
                for j in range(j_max):
                    if not mask[t, j]:
                        rng[j] = np.inf
                    elif lost:
                        rng[j] = 0.0
                    else:
                        d0 = sensor[t, j, 0] - prior[t, 0]
                        d1 = sensor[t, j, 1] - prior[t, 1]
                        d2 = sensor[t, j, 2] - prior[t, 2]
                        rng[j] = d0 * d0 + d1 * d1 + d2 * d2
                order = _stable_order(rng)
                for j in range(j_cand):
                    cand[t, j] = order[j]
            j_use = j_cand
    n_pairs = j_use * (j_use - 1) // 2
    ii = np.empty(n_pairs, np.int64)
    jj = np.empty(n_pairs, np.int64)
    m = 0
    for a in range(j_use):  # np.triu_indices(j_use, 1)
        for b in range(a + 1, j_use):
            ii[m] = a
            jj[m] = b
            m += 1
    ranked = bounded and n_pairs > max_pairs
    keep = min(n_pairs, max_pairs) if ranked else n_pairs
    init = np.full((n, keep, 3), np.nan)
    usable = np.zeros((n, keep), np.bool_)
    pts = np.empty((n_pairs, 3))
    use = np.empty(n_pairs, np.bool_)
    key = np.empty(n_pairs)
    for t in range(n):
        # triangulate_pairs (eq. 15-17, the closest approach where the horizontal rays coincide)
        for m in range(n_pairs):
            bi, bj = cand[t, ii[m]], cand[t, jj[m]]
            ai, aj, ei, ej = az[t, bi], az[t, bj], el[t, bi], el[t, bj]
            ui0, ui1, uj0, uj1 = math.cos(ai), math.sin(ai), math.cos(aj), math.sin(aj)
            cross = ui0 * uj1 - ui1 * uj0
            dsp0 = sensor[t, bj, 0] - sensor[t, bi, 0]
            dsp1 = sensor[t, bj, 1] - sensor[t, bi, 1]
            abs_cross = abs(cross)
            safe = cross if abs_cross > 1e-12 else 1.0
            t_i = (dsp0 * uj1 - dsp1 * uj0) / safe
            t_j = (dsp0 * ui1 - dsp1 * ui0) / safe
            p0 = sensor[t, bi, 0] + t_i * ui0
            p1 = sensor[t, bi, 1] + t_i * ui1
            p2 = sensor[t, bi, 2] + t_i * math.tan(ei)
            ok = (abs_cross > _MIN_CROSSING_SIN) and (t_i > 0.0) and (t_j > 0.0)
            real = mask[t, bi] and mask[t, bj]
            if real and not ok:
                ce_i, ce_j = math.cos(ei), math.cos(ej)
                di0, di1, di2 = ce_i * ui0, ce_i * ui1, math.sin(ei)
                dj0, dj1, dj2 = ce_j * uj0, ce_j * uj1, math.sin(ej)
                w0 = sensor[t, bi, 0] - sensor[t, bj, 0]
                w1 = sensor[t, bi, 1] - sensor[t, bj, 1]
                w2 = sensor[t, bi, 2] - sensor[t, bj, 2]
                bb = di0 * dj0 + di1 * dj1 + di2 * dj2
                dd = di0 * w0 + di1 * w1 + di2 * w2
                ee = dj0 * w0 + dj1 * w1 + dj2 * w2
                den = 1.0 - bb * bb
                sd = den if den > 1e-12 else 1.0
                s_i = (bb * ee - dd) / sd
                s_j = (ee - bb * dd) / sd
                p0 = 0.5 * ((sensor[t, bi, 0] + s_i * di0) + (sensor[t, bj, 0] + s_j * dj0))
                p1 = 0.5 * ((sensor[t, bi, 1] + s_i * di1) + (sensor[t, bj, 1] + s_j * dj1))
                p2 = 0.5 * ((sensor[t, bi, 2] + s_i * di2) + (sensor[t, bj, 2] + s_j * dj2))
                ok = (den > _MIN_CROSSING_SIN**2) and (s_i > 0.0) and (s_j > 0.0)
            pts[m, 0], pts[m, 1], pts[m, 2] = p0, p1, p2
            u = real and ok and math.isfinite(p0) and math.isfinite(p1) and math.isfinite(p2)
            use[m] = u
            if ranked:
                score = abs_cross / max(max(t_i, t_j), 1.0)
                key[m] = -score if u else np.inf
        if ranked:
            order = _stable_order(key)
            for m in range(keep):
                o = order[m]
                for c in range(3):
                    init[t, m, c] = pts[o, c]
                usable[t, m] = use[o]
        else:
            for m in range(keep):
                for c in range(3):
                    init[t, m, c] = pts[m, c]
                usable[t, m] = use[m]
    # eq. 18 for every usable run, each run on its own (the batch's stopping rules per run)
    eps2, rho2, far2 = eps_m * eps_m, rho_m * rho_m, _FAR_M * _FAR_M
    check_far = max_iterations * rho_m > _FAR_M
    final = np.full((n, keep, 3), np.nan)
    conv = np.zeros((n, keep), np.bool_)
    nm = np.empty((3, 4))
    adj = np.empty((3, 3))
    iters = 0
    for t in range(n):
        for m in range(keep):
            if not usable[t, m]:
                continue
            q0, q1, q2 = init[t, m, 0], init[t, m, 1], init[t, m, 2]
            it = 0
            converged = False
            while it < max_iterations:
                it += 1
                _normal(q0, q1, q2, sensor, t, w, pi_az, el, True, nm)
                _adjugate(nm, adj)
                det = adj[0, 0] * nm[0, 0] + adj[0, 1] * nm[1, 0] + adj[0, 2] * nm[2, 0]
                ok = abs(det) > 1e-30
                den = det if ok else np.inf
                s0 = (adj[0, 0] * nm[0, 3] + adj[0, 1] * nm[1, 3] + adj[0, 2] * nm[2, 3]) / den
                s1 = (adj[1, 0] * nm[0, 3] + adj[1, 1] * nm[1, 3] + adj[1, 2] * nm[2, 3]) / den
                s2 = (adj[2, 0] * nm[0, 3] + adj[2, 1] * nm[1, 3] + adj[2, 2] * nm[2, 3]) / den
                q0, q1, q2 = q0 + s0, q1 + s1, q2 + s2
                n2 = s0 * s0 + s1 * s1 + s2 * s2
                going = (n2 >= eps2) and (n2 <= rho2)
                if eps2 <= 0.0:
                    going = going and ok
                if check_far:
                    m0, m1, m2 = q0 - init[t, m, 0], q1 - init[t, m, 1], q2 - init[t, m, 2]
                    going = going and (m0 * m0 + m1 * m1 + m2 * m2 <= far2)
                if not going:
                    converged = ok and n2 < eps2
                    break
            final[t, m, 0], final[t, m, 1], final[t, m, 2] = q0, q1, q2
            conv[t, m] = converged
            iters = max(iters, it)
    # eq. 19-20 and the information covariance at the estimate
    est = np.empty((n, 3))
    cov = np.full((n, 3, 3), np.nan)
    runs = np.zeros(n, np.int64)
    n_conv = np.zeros(n, np.int64)
    for t in range(n):
        for m in range(keep):
            runs[t] += usable[t, m]
            n_conv[t] += conv[t, m]
        for c in range(3):
            a_conv = 0.0
            a_init = 0.0
            for m in range(keep):
                x = final[t, m, c] if conv[t, m] else 0.0
                y = init[t, m, c] if usable[t, m] else 0.0
                a_conv = x if m == 0 else a_conv + x
                a_init = y if m == 0 else a_init + y
            if runs[t] == 0:
                est[t, c] = np.nan
            elif n_conv[t] > 0:
                est[t, c] = a_conv / max(n_conv[t], 1)
            else:
                est[t, c] = a_init / max(runs[t], 1)
        if not (math.isfinite(est[t, 0]) and math.isfinite(est[t, 1])
                and math.isfinite(est[t, 2])):  # fmt: skip
            continue
        _normal(est[t, 0], est[t, 1], est[t, 2], sensor, t, w, pi_az, el, False, nm)
        _adjugate(nm, adj)
        det = adj[0, 0] * nm[0, 0] + adj[0, 1] * nm[1, 0] + adj[0, 2] * nm[2, 0]
        den = det if abs(det) > 1e-30 else np.nan
        for i in range(3):
            for k in range(3):
                cov[t, i, k] = adj[i, k] / den
    return est, cov, runs, n_conv, iters


def _c(a: Any, dtype: Any = np.float64) -> Any:
    if isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype)


def anlse(
    sensor_m: FloatArray,
    azimuth_rad: FloatArray,
    elevation_rad: FloatArray,
    sigma_az_rad: FloatArray,
    sigma_el_rad: FloatArray,
    mask: BoolArray,
    prior_m: FloatArray | None,
    max_pairs: int | None,
    eps_m: float,
    max_iterations: int,
    rho_m: float,
    sigma_floor_rad: float,
) -> tuple[FloatArray, FloatArray, IntArray, IntArray, int]:
    """:meth:`gcs.pipeline.anlse.Anlse.reference` compiled, on the J-tuples' arrays (N, J[, 3]):
    the estimates (N, 3), their covariance (N, 3, 3), the runs started and converged (N,) and
    the Gauss-Newton iterations the batch needed. ``max_pairs`` None: every pair."""
    n = mask.shape[0]
    prior = np.zeros((n, 3)) if prior_m is None else _c(prior_m)
    kernel: Any = _anlse
    est, cov, runs, conv, iters = kernel(
        _c(sensor_m), _c(azimuth_rad), _c(elevation_rad), _c(sigma_az_rad), _c(sigma_el_rad),
        _c(mask, np.bool_), prior, prior_m is not None,
        -1 if max_pairs is None else int(max_pairs), float(eps_m), int(max_iterations),
        float(rho_m), float(sigma_floor_rad),
    )  # fmt: skip
    return est, cov, runs, conv, int(iters)


# ---- the fix on the surface (gcs.pipeline.tracker.surface_fix) --------------------------------
@jit
def _surface_terms(
    x0: float,
    x1: float,
    x2: float,
    sensor: FloatArray,
    t: int,
    meas_az: FloatArray,
    meas_el: FloatArray,
    mask: BoolArray,
    w: FloatArray,
    surface: float,
    w_s: float,
    r: FloatArray,
    jac: FloatArray,
) -> float:
    """surface_fix's residuals(x) for one row: r (J, 2), jac (J, 2, 3) written (0 for padding,
    bearing_jacobian's operations), chi^2 returned."""
    j_max = mask.shape[1]
    chi = 0.0
    for j in range(j_max):
        if not mask[t, j]:
            for a in range(2):
                r[j, a] = 0.0
                for i in range(3):
                    jac[j, a, i] = 0.0
        else:
            dx = x0 - sensor[t, j, 0]
            dy = x1 - sensor[t, j, 1]
            dz = x2 - sensor[t, j, 2]
            hor = math.hypot(dx, dy)
            a0 = meas_az[t, j] - math.atan2(dy, dx)
            r[j, 0] = math.pi - ((math.pi - a0) % (2.0 * math.pi))  # bearings.wrap_pi
            r[j, 1] = meas_el[t, j] - math.atan2(dz, hor)
            bearing_jacobian_row(dx, dy, dz, jac, j)
        for a in range(2):
            chi += r[j, a] * r[j, a] * w[t, j, a]
    d = x2 - surface
    return chi + w_s * (d * d)


@jit
def _surface_info(jac: FloatArray, w: FloatArray, t: int, w_s: float, info: FloatArray) -> None:
    j_max = jac.shape[0]
    for i in range(3):
        for k in range(3):
            acc = 0.0
            for j in range(j_max):
                for a in range(2):
                    acc += jac[j, a, i] * w[t, j, a] * jac[j, a, k]
            info[i, k] = acc
    info[2, 2] += w_s


@jit
def _surface_fix(
    sensor: FloatArray,
    az: FloatArray,
    el: FloatArray,
    sig_az: FloatArray,
    sig_el: FloatArray,
    mask: BoolArray,
    fix: FloatArray,
    surface: FloatArray,
    w_s: float,
    iterations: int,
    tol_m: float,
    sigma_floor: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    n, j_max = mask.shape
    out_x = np.full((n, 3), np.nan)
    out_c = np.full((n, 3, 3), np.nan)
    out_chi = np.full(n, np.nan)
    rows = np.empty(n, np.int64)
    n_r = 0
    for t in range(n):
        cnt = 0
        for j in range(j_max):
            cnt += mask[t, j]
        if (
            math.isfinite(fix[t, 0])
            and math.isfinite(fix[t, 1])
            and math.isfinite(fix[t, 2])
            and cnt >= 2
        ):
            rows[n_r] = t
            n_r += 1
    if n_r == 0:
        return out_x, out_c, out_chi
    w = _weights(mask, sig_az, sig_el, sigma_floor)
    x = np.empty((n_r, 3))
    r = np.empty((n_r, j_max, 2))
    jac = np.empty((n_r, j_max, 2, 3))
    chi = np.empty(n_r)
    r_new = np.empty((j_max, 2))
    jac_new = np.empty((j_max, 2, 3))
    info = np.empty((3, 3))
    grad = np.empty(3)
    for q in range(n_r):
        t = rows[q]
        for c in range(3):
            x[q, c] = fix[t, c]
        chi[q] = _surface_terms(x[q, 0], x[q, 1], x[q, 2], sensor, t, az, el, mask, w,
                                surface[t], w_s, r[q], jac[q])  # fmt: skip
    for _ in range(iterations):
        all_small = True
        for q in range(n_r):
            t = rows[q]
            _surface_info(jac[q], w, t, w_s, info)
            for i in range(3):
                acc = 0.0
                for j in range(j_max):
                    for a in range(2):
                        acc += jac[q, j, a, i] * w[t, j, a] * r[q, j, a]
                grad[i] = acc
            grad[2] += w_s * (surface[t] - x[q, 2])
            dx = np.linalg.solve(info, grad)
            step = 1.0
            n0 = n1 = n2 = 0.0
            chi_new = 0.0
            for _halving in range(5):
                n0 = x[q, 0] + dx[0] * step
                n1 = x[q, 1] + dx[1] * step
                n2 = x[q, 2] + dx[2] * step
                chi_new = _surface_terms(n0, n1, n2, sensor, t, az, el, mask, w, surface[t],
                                         w_s, r_new, jac_new)  # fmt: skip
                if chi_new <= chi[q]:
                    break
                step = 0.5 * step
            if chi_new <= chi[q]:
                x[q, 0], x[q, 1], x[q, 2] = n0, n1, n2
                r[q] = r_new
                jac[q] = jac_new
                chi[q] = chi_new
            d0, d1, d2 = dx[0] * step, dx[1] * step, dx[2] * step
            if not (math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < tol_m):
                all_small = False
        if all_small:
            break
    for q in range(n_r):
        t = rows[q]
        _surface_info(jac[q], w, t, w_s, info)
        cv = np.linalg.inv(info)
        cnt = 0
        for j in range(j_max):
            cnt += mask[t, j]
        for c in range(3):
            out_x[t, c] = x[q, c]
            for k in range(3):
                out_c[t, c, k] = 0.5 * (cv[c, k] + cv[k, c])
        out_chi[t] = chi[q] / (2.0 * cnt - 2.0)
    return out_x, out_c, out_chi


def surface_fix(
    sensor_m: FloatArray,
    azimuth_rad: FloatArray,
    elevation_rad: FloatArray,
    sigma_az_rad: FloatArray,
    sigma_el_rad: FloatArray,
    mask: BoolArray,
    fix_m: FloatArray,
    surface_m: FloatArray,
    sigma_m: float,
    iterations: int,
    tol_m: float,
    sigma_floor_rad: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`gcs.pipeline.tracker.surface_fix_reference` compiled, on the J-tuples' arrays:
    the points (N, 3), covariances (N, 3, 3) and chi^2 per degree of freedom (N,)."""
    w_s = 1.0 / max(float(sigma_m), 1e-3) ** 2
    kernel: Any = _surface_fix
    return kernel(  # type: ignore[no-any-return]
        _c(sensor_m), _c(azimuth_rad), _c(elevation_rad), _c(sigma_az_rad), _c(sigma_el_rad),
        _c(mask, np.bool_), _c(fix_m), _c(surface_m), w_s, int(iterations), float(tol_m),
        float(sigma_floor_rad),
    )  # fmt: skip


def warm_up() -> None:
    """Compile (or load from the disk cache) both kernels on tiny inputs of the callers' types."""
    s = np.array([[[0.0, 0.0, 1000.0], [1000.0, 0.0, 1000.0]]])
    az = np.array([[0.7, 2.3]])
    el = np.array([[-0.5, -0.5]])
    sg = np.full((1, 2), 0.01)
    mask = np.ones((1, 2), np.bool_)
    for prior, pairs in ((None, None), (np.zeros((1, 3)), 10)):
        anlse(s, az, el, sg, sg, mask, prior, pairs, 1.0, 20, 2000.0, 1e-6)
    surface_fix(s, az, el, sg, sg, mask, np.array([[500.0, 500.0, 0.0]]), np.zeros(1), 10.0,
                10, 0.5, 1e-6)  # fmt: skip
