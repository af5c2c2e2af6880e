"""Compiled kernels (numba) for the pipeline's small-array hot loops, numpy kept as reference.

At a few UAVs a pipeline step is bound by numpy's per-call overhead and by tables far larger
than what is read from them, not by arithmetic. The loops below do the same arithmetic as the
numpy code they replace, element by element, compiled once (``cache=True``: the machine code
is kept next to this module, or in numba's user cache, so a new process loads it in
milliseconds).

The numpy implementations stay where they were (``*_reference`` in each stage's module) and
are what the kernels are tested against (tests/test_kernels.py). They run instead when numba
is not installed or the environment says ``STANDOFF_KERNELS=numpy`` (read once, at the edge:
:mod:`gcs.kernel_config`); :func:`enabled` tells which, :func:`use_kernels` switches at run
time (e.g. in a test). The kernels keep numpy's operation order, so results agree to rounding:
numba's ``exp`` is the C library's and numpy's its own SIMD version, which differ in the last
bit now and then; on the recorded closed loops (paper-4uav seeds 0-2, large-12uav seed 0) the
metrics came out identical.

Frame and units: as the calling stages (radians, seconds, metres).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numpy.typing import NDArray

from gcs import kernel_config
from gcs.pipeline.anlse_kernels import bearing_jacobian_row

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
enabled = kernel_config.enabled
use_kernels = kernel_config.use_kernels
_jit = kernel_config.jit


# ---- the first-order lag with a rate limit (gcs.pipeline.response) -----------------------------
@_jit
def _lag1(e: float, t: float, tau: float, up: float, down: float) -> float:
    """One element of :func:`gcs.pipeline.response.lag_change_reference`, same operations."""
    if e != e or t != t:  # NaN in, NaN out (tested quietly: no floating-point flag raised)
        return e + t
    a = abs(e)
    rate = up if e >= 0.0 else down
    knee = rate * tau
    e_s = knee if knee < a else a  # np.minimum(a, knee), NaN a propagating
    t_sat = (a - e_s) / rate
    if t <= t_sat:
        d = rate * t
    else:
        x = t - t_sat
        if x < 0.0:  # np.maximum(x, 0), NaN propagating
            x = 0.0
        d = a - e_s * math.exp(-x / tau)
    if e > 0.0:
        return d
    if e < 0.0:
        return -d
    if e == 0.0:
        return 0.0 * d
    return e  # NaN


@_jit
def _lag1_ex(e: float, t: float, tau: float, up: float, down: float, ex: float) -> float:
    """:func:`_lag1` given ``ex`` = math.exp(-t / tau): where the error needs no saturated
    phase (t_sat = 0, so x = t) the exponential is that one, the same bits; the response
    learner's grids share it along a row (one exp per tau, not per grid point)."""
    if e != e or t != t:
        return e + t
    a = abs(e)
    rate = up if e >= 0.0 else down
    knee = rate * tau
    e_s = knee if knee < a else a
    t_sat = (a - e_s) / rate
    if t <= t_sat:
        d = rate * t
    else:
        x = t - t_sat
        if x < 0.0:
            x = 0.0
        d = a - e_s * (ex if x == t else math.exp(-x / tau))
    if e > 0.0:
        return d
    if e < 0.0:
        return -d
    if e == 0.0:
        return 0.0 * d
    return e


@_jit
def _lag_flat(
    e: FloatArray, t: FloatArray, tau: FloatArray, up: FloatArray, down: FloatArray, out: FloatArray
) -> None:
    for i in range(out.size):
        out[i] = _lag1(e[i], t[i], tau[i], up[i], down[i])


def lag_change(
    error: FloatArray, t_s: FloatArray | float, tau_s: FloatArray, up: FloatArray, down: FloatArray
) -> FloatArray:
    """:func:`gcs.pipeline.response.lag_change_reference` compiled, the arguments broadcast as
    numpy's. (A loop over the broadcast arrays, not a numba ufunc: numba compiled the ufunc in
    every process, 0.5 s of each evaluate and worker start, where a jitted loop loads from
    the disk cache.)"""
    args = np.broadcast_arrays(*(np.asarray(x, np.float64) for x in (error, t_s, tau_s, up, down)))
    out = np.empty(args[0].shape)
    e, t, tau, u, d = (np.array(a, np.float64, order="C").reshape(-1) for a in args)  # writeable
    _lag_flat(e, t, tau, u, d, out.reshape(-1))
    return out


@_jit
def _table_entry(e: float, t: float, tau: float, up: float, down: float, neg: bool) -> float:
    """Entry of lag_error_for's tables: d_up = lag(e) + 1e-9 e, d_dn = -lag(-e) + 1e-9 e."""
    if neg:
        return -_lag1(-e, t, tau, up, down) + 1e-9 * e
    return _lag1(e, t, tau, up, down) + 1e-9 * e


@_jit
def _lag_error_rows(
    c: FloatArray,
    t: float,
    tau: FloatArray,
    up: FloatArray,
    down: FloatArray,
    cap: FloatArray,
    frac: FloatArray,
) -> FloatArray:
    """np.interp of |c| (S, K) in row s's table (errors frac * cap[s]), evaluated lazily: the
    bisection computes only the ~log2(len(frac)) table entries it looks at (numpy's
    ``arr_interp`` rules: below the table its first error, above its last, on an entry that
    entry's error, NaN in NaN out). An entry depends only on its index (per row and sign), so
    the table's ends and the entries of the last bisection's path, by depth, are kept and
    read again where the next one visits the same index (a row's bisections of nearby values
    share their first levels: the same values, a fraction of the exponentials)."""
    n_s, n_k = c.shape
    n = frac.size
    out = np.empty((n_s, n_k))
    depth = 1
    while (1 << depth) < n:
        depth += 1
    path_i = np.empty((2, depth + 1), np.int64)  # per sign: the index visited at each depth
    path_x = np.empty((2, depth + 1))  # ... and its entry
    ends = np.empty((2, 2))  # per sign: the entries at 0 and n - 1
    for s in range(n_s):
        cp, ts, us, ds = cap[s], tau[s], up[s], down[s]
        path_i[:, :] = -1
        have_ends = np.zeros(2, np.bool_)
        for k in range(n_k):
            x0 = c[s, k]
            neg = not (x0 >= 0.0)
            x = abs(x0)
            if x != x:
                out[s, k] = x0
                continue
            g = 1 if neg else 0
            e_lo = frac[0] * cp
            e_hi = frac[n - 1] * cp
            if not have_ends[g]:
                ends[g, 0] = _table_entry(e_lo, t, ts, us, ds, neg)
                ends[g, 1] = _table_entry(e_hi, t, ts, us, ds, neg)
                have_ends[g] = True
            x_lo, x_hi = ends[g, 0], ends[g, 1]
            if x < x_lo:
                r = e_lo
            elif x > x_hi:
                r = e_hi
            elif x == x_hi:
                r = e_hi
            else:
                lo, hi = 0, n - 1  # table[lo] <= x < table[hi]
                d = 0
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    e_m = frac[mid] * cp
                    if path_i[g, d] == mid:
                        x_m = path_x[g, d]
                    else:
                        x_m = _table_entry(e_m, t, ts, us, ds, neg)
                        path_i[g, d] = mid
                        path_x[g, d] = x_m
                    d += 1
                    if x_m <= x:
                        lo, x_lo, e_lo = mid, x_m, e_m
                    else:
                        hi, x_hi, e_hi = mid, x_m, e_m
                if x_lo == x:
                    r = e_lo
                else:
                    slope = (e_hi - e_lo) / (x_hi - x_lo)
                    r = slope * (x - x_lo) + e_lo
                    if r != r:
                        r = slope * (x - x_hi) + e_hi
                        if r != r and e_lo == e_hi:
                            r = e_lo
            out[s, k] = -r if neg else r
    return out


def lag_error_rows(
    change: FloatArray,
    t_s: float,
    tau_s: FloatArray,
    up: FloatArray,
    down: FloatArray,
    cap: FloatArray,
    frac: FloatArray,
) -> FloatArray:
    """:func:`gcs.pipeline.response.lag_error_for_reference`'s table look-up, compiled:
    ``change`` (S, ...) one row per UAV, the per-row parameters (S,), ``frac`` the table's
    fractions of the cap (np.linspace(0, 1, table))."""
    c = np.asarray(change, np.float64)
    flat = np.ascontiguousarray(c.reshape(c.shape[0], -1))
    out = _lag_error_rows(flat, float(t_s), tau_s, up, down, cap, frac)
    return out.reshape(c.shape)  # type: ignore[no-any-return]


# ---- response learning's grids (gcs.pipeline.response.ResponseLearner.update) -----------------
@_jit
def _sse_heading(
    sse: FloatArray,
    rows: NDArray[np.intp],
    e: FloatArray,
    dt: FloatArray,
    v_mean: FloatArray,
    obs: FloatArray,
    sd: FloatArray,
    g_tau: FloatArray,
    g_alat: FloatArray,
    lam: float,
) -> FloatArray:
    """lam sse + ((lag(e, dt, tau_i, w_j, w_j) - obs) / sd)^2 over the (R, G, G) grid,
    w_j = a_lat_j / v_mean (the operations of the numpy update, per element)."""
    _, n_i, n_j = sse.shape
    out = sse.copy()
    ex = np.empty(n_i)  # exp(-dt / tau_i), shared by the row's unsaturated grid points
    for r in range(rows.size):
        u = rows[r]
        t = dt[r]
        for i in range(n_i):
            ex[i] = math.exp(-t / g_tau[i])
        for j in range(n_j):
            w = g_alat[j] / v_mean[r]
            for i in range(n_i):
                x = (_lag1_ex(e[r], t, g_tau[i], w, w, ex[i]) - obs[r]) / sd[r]
                out[u, i, j] = lam * sse[u, i, j] + x * x
    return out


@_jit
def _sse_speed(
    sse: FloatArray,
    rows: NDArray[np.intp],
    e: FloatArray,
    dt: FloatArray,
    obs: FloatArray,
    sd: FloatArray,
    g_tau: FloatArray,
    g_acc: FloatArray,
    lam: float,
) -> FloatArray:
    """lam sse + ((lag(e, dt, tau_i, a_j, a_k) - obs) / sd)^2 over the (R, G, G, G) grid. The
    lag reads a_j (up) for e >= 0 and a_k (down) otherwise, so each row's G^2 distinct
    predictions are computed once and spread over the other axis."""
    n_s, n_i, n_j, n_k = sse.shape
    out = np.empty_like(sse)
    learned = np.zeros(n_s, np.bool_)
    for r in range(rows.size):
        learned[rows[r]] = True
    for u in range(n_s):  # the grids that learn nothing are copied, the others written once
        if not learned[u]:
            out[u] = sse[u]
    pred = np.empty((n_i, max(n_j, n_k)))
    for r in range(rows.size):
        u = rows[r]
        pos = e[r] >= 0.0
        n_m = n_j if pos else n_k
        t = dt[r]
        for i in range(n_i):
            ex = math.exp(-t / g_tau[i])  # (shared by the unsaturated a grid points)
            for m in range(n_m):
                a = g_acc[m]
                x = (_lag1_ex(e[r], t, g_tau[i], a, a, ex) - obs[r]) / sd[r]
                pred[i, m] = x * x
        # (the branch on the sign hoisted out of the inner loops: same sums, element by element)
        for i in range(n_i):
            if pos:
                for j in range(n_j):
                    x2 = pred[i, j]
                    for k in range(n_k):
                        out[u, i, j, k] = lam * sse[u, i, j, k] + x2
            else:
                for j in range(n_j):
                    for k in range(n_k):
                        out[u, i, j, k] = lam * sse[u, i, j, k] + pred[i, k]
    return out


def sse_heading(
    sse: FloatArray,
    rows: NDArray[np.intp],
    e: FloatArray,
    dt: FloatArray,
    v_mean: FloatArray,
    obs: FloatArray,
    sd: FloatArray,
    g_tau: FloatArray,
    g_alat: FloatArray,
    lam: float,
) -> FloatArray:
    """The heading grids' SSE (S, G, G) after ``ResponseLearner.update``'s update of the UAVs
    ``rows`` (R,) (their samples (R,) in the other arguments), compiled: a new array."""
    return _sse_heading(sse, rows, e, dt, v_mean, obs, sd, g_tau, g_alat, float(lam))  # type: ignore[no-any-return]


def sse_speed(
    sse: FloatArray,
    rows: NDArray[np.intp],
    e: FloatArray,
    dt: FloatArray,
    obs: FloatArray,
    sd: FloatArray,
    g_tau: FloatArray,
    g_acc: FloatArray,
    lam: float,
) -> FloatArray:
    """The speed grids' SSE (S, G, G, G) after ``ResponseLearner.update``'s update of the UAVs
    ``rows`` (R,), compiled: a new array."""
    return _sse_speed(sse, rows, e, dt, obs, sd, g_tau, g_acc, float(lam))  # type: ignore[no-any-return]


# ---- the tracker's iterated EKF (gcs.pipeline.tracker.BearingTracker._iekf) ------------------
@_jit
def _wrap_pi(a: float) -> float:
    """bearings.wrap_pi of one angle: pi - mod(pi - a, 2 pi), numpy's (Python's) float mod."""
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@_jit
def _iekf_rows(
    xp: FloatArray,
    pp: FloatArray,
    x0: FloatArray,
    sensor: FloatArray,
    az: FloatArray,
    el: FloatArray,
    sig_az: FloatArray,
    sig_el: FloatArray,
    mask: NDArray[np.bool_],
    iterations: int,
    step_tol: float,
    sigma_floor: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The numpy ``_iekf`` for R rows, loop by loop: the rows iterate together and stop when
    every row's position step is below ``step_tol`` (as the batched numpy loop does)."""
    n_r, n_j = mask.shape
    nx = xp.shape[1]
    # R^-1 diagonal (bearing_weights): 1 / max(sigma, floor)^2, a NaN sigma counting as 1 rad
    w = np.zeros((n_r, n_j, 2))
    for r in range(n_r):
        for j in range(n_j):
            if mask[r, j]:
                sa, se = sig_az[r, j], sig_el[r, j]
                sa = 1.0 if sa != sa else max(sa, sigma_floor)
                se = 1.0 if se != se else max(se, sigma_floor)
                w[r, j, 0] = 1.0 / (sa * sa)
                w[r, j, 1] = 1.0 / (se * se)
    pinv = np.empty_like(pp)
    for r in range(n_r):
        pinv[r] = np.linalg.inv(pp[r])
    xi = x0.copy()
    info = pinv.copy()
    jac = np.zeros((n_j, 2, 3))
    res = np.zeros((n_j, 2))
    for _ in range(iterations):
        worst = 0.0
        for r in range(n_r):
            for j in range(n_j):
                dx = xi[r, 0] - sensor[r, j, 0]
                dy = xi[r, 1] - sensor[r, j, 1]
                dz = xi[r, 2] - sensor[r, j, 2]
                hor = math.hypot(dx, dy)
                bearing_jacobian_row(dx, dy, dz, jac, j)
                if mask[r, j]:
                    res[j, 0] = _wrap_pi(az[r, j] - math.atan2(dy, dx))
                    res[j, 1] = el[r, j] - math.atan2(dz, hor)
                else:
                    res[j, 0] = 0.0
                    res[j, 1] = 0.0
            a = pinv[r].copy()
            g = np.zeros(nx)
            for i in range(nx):
                acc = 0.0
                for k in range(nx):
                    acc += pinv[r, i, k] * (xi[r, k] - xp[r, k])
                g[i] = -acc
            for i in range(3):
                for k in range(3):
                    acc = 0.0
                    for j in range(n_j):
                        for c in range(2):
                            acc += jac[j, c, i] * w[r, j, c] * jac[j, c, k]
                    a[i, k] += acc
                acc = 0.0
                for j in range(n_j):
                    for c in range(2):
                        acc += jac[j, c, i] * w[r, j, c] * res[j, c]
                g[i] += acc
            info[r] = a
            step = np.linalg.solve(a, g)
            for i in range(nx):
                xi[r, i] += step[i]
            n2 = math.sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2])
            if n2 > worst or n2 != n2:
                worst = n2
        if worst < step_tol:
            break
    nis = np.empty(n_r)
    cov = np.empty_like(pp)
    for r in range(n_r):
        chi = 0.0
        cnt = 0
        for j in range(n_j):
            if mask[r, j]:
                dx = xi[r, 0] - sensor[r, j, 0]
                dy = xi[r, 1] - sensor[r, j, 1]
                dz = xi[r, 2] - sensor[r, j, 2]
                r0 = _wrap_pi(az[r, j] - math.atan2(dy, dx))
                r1 = el[r, j] - math.atan2(dz, math.hypot(dx, dy))
                chi += r0 * r0 * w[r, j, 0] + r1 * r1 * w[r, j, 1]
                cnt += 1
        nis[r] = chi / max(2.0 * cnt, 1.0)
        ci = np.linalg.inv(info[r])
        cov[r] = 0.5 * (ci + ci.T)
    return xi, cov, nis


def iekf_rows(
    xp: FloatArray,
    pp: FloatArray,
    x0: FloatArray,
    sensor: FloatArray,
    az: FloatArray,
    el: FloatArray,
    sig_az: FloatArray,
    sig_el: FloatArray,
    mask: NDArray[np.bool_],
    iterations: int,
    step_tol: float,
    sigma_floor: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:meth:`gcs.pipeline.tracker.BearingTracker._iekf` compiled: x (R, 5), P (R, 5, 5) and
    the mean NIS per real bearing (R,). Sums run in a fixed order and the 5x5 systems through
    LAPACK, so the result matches numpy's to rounding (not bit for bit)."""
    c = np.ascontiguousarray
    return _iekf_rows(  # type: ignore[no-any-return]
        c(xp), c(pp), c(x0), c(sensor), c(az), c(el), c(sig_az), c(sig_el), c(mask),
        int(iterations), float(step_tol), float(sigma_floor),
    )  # fmt: skip


# ---- association's costs (gcs.pipeline.association.SequentialAssociator._costs) -------------
@_jit
def _association_terms(
    sensor: FloatArray,
    sid: NDArray[np.int64],
    start: NDArray[np.int64],
    az: FloatArray,
    el: FloatArray,
    sa: FloatArray,
    se: FloatArray,
    pred: FloatArray,
    cov: FloatArray,
    r0: FloatArray,
    pd_const: FloatArray,
    gate2: float,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """The geometric part of ``_costs`` with a covariance: per detection d and target n the
    squared Mahalanobis distance m2, its gate, the variances (var_az, var_el), and per sensor
    j and target n eq. 12's Pd (or the sensor's constant, where finite) and whether any of the
    sensor's detections gates to the target. Same operations, in numpy's order, per element."""
    n_j, n_n, n_d = sensor.shape[0], pred.shape[0], az.size
    az_hat = np.empty((n_j, n_n))
    el_hat = np.empty((n_j, n_n))
    ang_az2 = np.empty((n_j, n_n))
    ang_el2 = np.empty((n_j, n_n))
    pd = np.empty((n_j, n_n))
    for j in range(n_j):
        for n in range(n_n):
            d0 = pred[n, 0] - sensor[j, 0]
            d1 = pred[n, 1] - sensor[j, 1]
            d2 = pred[n, 2] - sensor[j, 2]
            h_xy = math.hypot(d0, d1)
            az_hat[j, n] = math.atan2(d1, d0)
            el_hat[j, n] = math.atan2(d2, h_xy)
            horiz = max(h_xy, 1.0)
            rng = max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1.0)
            c, s = d0 / horiz, d1 / horiz
            pxx, pxy, pyy = cov[n, 0, 0], cov[n, 0, 1], cov[n, 1, 1]
            across = s * s * pxx - 2 * s * c * pxy + c * c * pyy
            along = c * c * pxx + 2 * s * c * pxy + s * s * pyy
            ang_az2[j, n] = max(across, 0.0) / (horiz * horiz)
            q = d2 / (rng * rng)
            ang_el2[j, n] = max(along, 0.0) * (q * q)
            pc = pd_const[j]
            pd[j, n] = pc if math.isfinite(pc) else math.exp(-rng / r0[j])
    m2 = np.empty((n_d, n_n))
    gate = np.empty((n_d, n_n), np.bool_)
    var_az = np.empty((n_d, n_n))
    var_el = np.empty((n_d, n_n))
    for i in range(n_d):
        j = sid[i]
        for n in range(n_n):
            va = sa[i] * sa[i] + ang_az2[j, n]
            ve = se[i] * se[i] + ang_el2[j, n]
            ra = _wrap_pi(az[i] - az_hat[j, n])
            re = el[i] - el_hat[j, n]
            x = ra * ra / va + re * re / ve
            m2[i, n] = x
            gate[i, n] = x <= gate2
            var_az[i, n] = va
            var_el[i, n] = ve
    gated = np.zeros((n_j, n_n), np.bool_)
    for j in range(n_j):
        stop = start[j + 1] if j + 1 < n_j else n_d
        for i in range(start[j], stop):
            for n in range(n_n):
                if gate[i, n]:
                    gated[j, n] = True
    return m2, gate, var_az, var_el, pd, gated


def association_terms(
    sensor: FloatArray,
    sid: NDArray[np.int64],
    start: NDArray[np.int64],
    az: FloatArray,
    el: FloatArray,
    sa: FloatArray,
    se: FloatArray,
    pred: FloatArray,
    cov: FloatArray,
    r0: FloatArray,
    pd_const: FloatArray | None,
    gate_sigma: float,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """The compiled geometric part of the association's costs (:func:`_association_terms`)."""
    c = np.ascontiguousarray
    pc = np.full(sensor.shape[0], np.nan) if pd_const is None else c(pd_const, np.float64)
    return _association_terms(  # type: ignore[no-any-return]
        c(sensor, np.float64), c(sid, np.int64), c(start, np.int64), c(az, np.float64),
        c(el, np.float64), c(sa, np.float64), c(se, np.float64), c(pred, np.float64),
        c(cov, np.float64), c(r0, np.float64), pc, float(gate_sigma) ** 2,
    )  # fmt: skip


_WARM = False


def warm_up() -> None:
    """Compile (or load from the disk cache) every kernel now, once per process, on tiny
    inputs of the types the stages pass: the first real step then runs at full speed (a
    real-time loop must not pay a compilation in flight). A no-op with the kernels off."""
    global _WARM
    if _WARM or not enabled():
        return
    from gcs import threat_kernels
    from gcs.pipeline import anlse_kernels

    # (fusion_kernels, which chains kernels of this module, is warmed by the pipeline)
    anlse_kernels.warm_up()

    f1, f2, f3 = np.ones(1), np.ones((1, 1)), np.ones((1, 3))
    rows = np.zeros(1, np.intp)
    i64 = np.zeros(1, np.int64)
    lag_change(f1, 1.0, f1, f1, f1)
    frac = np.linspace(0.0, 1.0, 3)
    frac.flags.writeable = False  # as response's cached fractions
    lag_error_rows(f2, 1.0, f1, f1, f1, f1, frac)
    g2 = np.ones(2)  # grids as long as the SSE arrays' axes (no read past their ends)
    sse_heading(np.zeros((1, 2, 2)), rows, f1, f1, f1, f1, f1, g2, g2, 0.9)
    sse_speed(np.zeros((1, 2, 2, 2)), rows, f1, f1, f1, f1, g2, g2, 0.9)
    cov = np.eye(5)[None] * 100.0
    x5 = np.zeros((1, 5))
    iekf_rows(x5, cov, x5, f3[:, None, :] * 1000.0, f2, f2, f2 * 0.01, f2 * 0.01,
              np.ones((1, 1), np.bool_), 2, 0.5, 1e-6)  # fmt: skip
    association_terms(f3 * 1000.0, i64, i64, f1, f1, f1, f1, np.zeros((1, 3)),
                      np.eye(2)[None], f1 * 1000.0, f1, 5.0)  # fmt: skip
    learned_penetration(f3, f1, f1 * 20.0, f2, f1, (f1, f1, f1, f1, f1), np.array([0.5, 1.0]), 2,
                        None, (f1, f1 * 0.0, f3, f3 * 100.0), 10.0)  # fmt: skip
    threat_kernels.clearance_bisection(f3, rows, f1, f1, f3, f3 * 100.0, f1 * -10.0, f1, 2)
    threat_kernels.segment_blocked(f3, f3 * 2.0, f3 * 0.0, np.eye(3)[None], f1, np.ones((4, 1)))
    _WARM = True


# ---- the guidance's flown-path safety check under the learned response ----------------------
@_jit
def _arange(start: float, stop: float, step: float) -> FloatArray:
    """np.arange(start, stop, step) with numpy's own values: ceil((stop - start) / step)
    samples, the second start + step, the i-th start + i ((start + step) - start)."""
    n = int(math.ceil((stop - start) / step))
    out = np.empty(max(n, 0))
    if n > 0:
        out[0] = start
    if n > 1:
        out[1] = start + step
        d = out[1] - start
        for i in range(2, n):
            out[i] = start + i * d
    return out


@_jit
def _sincos_small(f: float) -> tuple[float, float]:
    """(sin f, cos f) for |f| <= 0.3 by their Taylor series to f^13 / f^14 (truncation below
    1e-19): a few multiplications where the C library's sin and cos cost ~20 ns each."""
    f2 = f * f
    s = 1.0 - f2 / 110.0 * (1.0 - f2 / 156.0)
    s = 1.0 - f2 / 6.0 * (1.0 - f2 / 20.0 * (1.0 - f2 / 42.0 * (1.0 - f2 / 72.0 * s)))
    c = 1.0 - f2 / 90.0 * (1.0 - f2 / 132.0 * (1.0 - f2 / 182.0))
    c = 1.0 - f2 / 2.0 * (1.0 - f2 / 12.0 * (1.0 - f2 / 30.0 * (1.0 - f2 / 56.0 * c)))
    return f * s, c


@_jit
def _nmin(a: float, b: float) -> float:
    """np.minimum of two floats (NaN propagating)."""
    if a != a or b != b:
        return a + b
    return a if a < b else b


@_jit
def _nmax(a: float, b: float) -> float:
    """np.maximum of two floats (NaN propagating)."""
    if a != a or b != b:
        return a + b
    return a if a > b else b


@_jit
def _learned_penetration(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    err_h: FloatArray,
    err_v: FloatArray,
    tau_h: FloatArray,
    w: FloatArray,
    tau_v: FloatArray,
    a_up: FloatArray,
    a_dn: FloatArray,
    times: FloatArray,
    h: float,
    substeps: int,
    wind: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    margin: float,
    signs: bool,
) -> FloatArray:
    """max over the path samples and the given hills of the margin-grown F (S, C), for paths
    flown as :func:`gcs.pipeline.case_guidance.response_paths` flies them (midpoint rule,
    running sums in order) and drifted by ``wind`` (S, 2) times the sample time.

    The heading lag (:func:`_lag1` with up = down = w) is a ramp at rate w until t_sat, then
    an exponential decay of what is left, e_s exp(-(t - t_sat) / tau). Its sines and cosines
    are taken without one sin and cos per sample (they were most of the cost near a hill):
    on the ramp the heading turns by the same angle every substep (a rotation), in the decay
    it is (psi + a) -+ e_s E_j with E_j geometric (exp(-h / tau) a substep), whose small
    angles' sin and cos are their series (:func:`_sincos_small`). Agrees with the numpy
    reference to rounding (1e-14 in F; tests/test_kernels.py). Each row is :func:`_pen_row`.

    ``signs``: only as far as keep_safe reads it, a value < 0 for the clear candidates (the
    largest F evaluated), the same values of every candidate of a UAV with none clear
    (keep_safe takes the least there), and for the others of a UAV with a clear one a value
    >= 0 (or NaN) as soon as their path meets a hill (the rest of it not flown: keep_safe
    reads only its sign there). The same choice, at a fraction of the paths near a hill."""
    n_s, n_c = err_h.shape
    out = np.empty((n_s, n_c))
    step = np.empty(times.size * substeps)
    for s in range(n_s):
        args = (out, step, p, psi, v, (err_h, err_v), (tau_h, w, tau_v, a_up, a_dn), times, h)
        hills = (substeps, wind, (cos_yaw, sin_yaw, centre, axes), margin)
        if not (signs and _pen_row(s, True, *args, *hills)):
            # every path in full (no clear candidate: keep_safe's least penetration needs all)
            _pen_row(s, False, *args, *hills)
    return out


@_jit
def _sincos_fast(f: float) -> tuple[float, float]:
    """:func:`_sincos_small` (|f| <= 0.3) with its divisions by constants as
    multiplications by their reciprocals: within a few ulp of it, in a fraction of the time
    (its thirteen chained divisions were a third of a flown path's cost)."""
    f2 = f * f
    s = 1.0 - f2 * (1.0 / 110.0) * (1.0 - f2 * (1.0 / 156.0))
    s = 1.0 - f2 * (1.0 / 6.0) * (
        1.0 - f2 * (1.0 / 20.0) * (1.0 - f2 * (1.0 / 42.0) * (1.0 - f2 * (1.0 / 72.0) * s))
    )
    c = 1.0 - f2 * (1.0 / 90.0) * (1.0 - f2 * (1.0 / 132.0) * (1.0 - f2 * (1.0 / 182.0)))
    c = 1.0 - f2 * (1.0 / 2.0) * (
        1.0 - f2 * (1.0 / 12.0) * (1.0 - f2 * (1.0 / 30.0) * (1.0 - f2 * (1.0 / 56.0) * c))
    )
    return f * s, c


# |F| at or below this in the hard check's fast pass: the candidate decided again with the
# exact arithmetic (the fast paths' F are within ~1e-14 of the exact ones')
_F_BAND = 1e-9


@_jit
def _pen_row(
    s: int,
    early: bool,
    out: FloatArray,
    step: FloatArray,
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    err: tuple[FloatArray, FloatArray],
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    times: FloatArray,
    h: float,
    substeps: int,
    wind: FloatArray,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    margin: float,
) -> bool:
    """Row ``s`` of :func:`_learned_penetration` into ``out`` (the paper's and the ring's hard
    check share it); ``early``: each candidate's path flown only until it first meets
    F >= 0 (or NaN), the value then that F, and a hill's F not evaluated again while the path
    (at most its run: the lengths of its steps and the wind's drift) stays within half the
    distance by which the last evaluated sample cleared the hill's grown section at the UAV's
    height (F < 0 there by a margin far above rounding: a clear path's value is then the
    largest F evaluated, < 0), first with the decay's sines and cosines by
    :func:`_sincos_fast`, then, where a sample's |F| <= _F_BAND leaves it undecided, again with
    the exact ones; a path whose every hill is skipped for the rest of it (the run at its end
    within each hill's next evaluation) is not flown further, its value that of flying it to
    the end. Returns whether any candidate stays clear. ``err`` = (err_h, err_v),
    ``model`` and ``hills`` as :func:`_learned_penetration`'s."""
    err_h, err_v = err
    tau_h, w, tau_v, a_up, a_dn = model
    cos_yaw, sin_yaw, centre, axes = hills
    n_c = err_h.shape[1]
    n_m = centre.shape[0]
    n_j = times.size * substeps
    clear = False
    tau, rate = tau_h[s], w[s]
    q = math.exp(-h / tau)
    for j in range(n_j):
        mid = (j + 0.5) * h
        step[j] = (v[s] + _lag1(err_v[s], mid, tau_v[s], a_up[s], a_dn[s])) * h
    w_run = math.hypot(wind[s, 0], wind[s, 1]) * h  # the wind's drift a substep, at most
    next_eval = np.empty(n_m)  # (early) the run at which each hill's F is evaluated again
    run_end = 0.0  # (early) the run at the path's end, summed as the loop below sums it
    for j in range(n_j):
        run_end += abs(step[j]) * (1.0 + 1e-9) + w_run
    for c in range(n_c):
        for attempt in range(2):  # early: the fast pass, then (undecided) the exact
            fast = early and attempt == 0
            undecided = False
            next_eval[:] = 0.0
            run = 0.0
            e = err_h[s, c]
            a = abs(e)
            knee = rate * tau
            e_s = knee if knee < a else a  # _lag1's constants of this candidate
            t_sat = (a - e_s) / rate
            sgn = 1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0)
            if e != e or not (tau > 0.0) or not (rate > 0.0):
                sgn = np.nan  # (NaN in, NaN out, as _lag1)
            # the ramp: heading psi + sgn w t
            ch = math.cos(psi[s] + sgn * rate * 0.5 * h)
            sh = math.sin(psi[s] + sgn * rate * 0.5 * h)
            cd, sd = math.cos(sgn * rate * h), math.sin(sgn * rate * h)
            # the decay: heading hh - sgn e_s E, hh = psi + sgn a
            hh = psi[s] + sgn * a
            c_h, s_h = math.cos(hh), math.sin(hh)
            ramp = True
            left = 0.0
            best = -np.inf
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
                        sf, cf = _sincos_fast(f) if fast else _sincos_small(f)
                    else:
                        sf, cf = math.sin(f), math.cos(f)
                    cj = c_h * cf + s_h * sf
                    sj = s_h * cf - c_h * sf
                x += step[j] * cj
                y += step[j] * sj
                run += abs(step[j]) * (1.0 + 1e-9) + w_run
                if (j + 1) % substeps != 0:
                    continue
                t = times[j // substeps]
                px = x + p[s, 0] + wind[s, 0] * t
                py = y + p[s, 1] + wind[s, 1] * t
                for m in range(n_m):
                    if early and run < next_eval[m]:
                        continue  # still well clear of this hill
                    dx, dy, dz = px - centre[m, 0], py - centre[m, 1], p[s, 2] - centre[m, 2]
                    u = cos_yaw[m] * dx + sin_yaw[m] * dy
                    vv = -sin_yaw[m] * dx + cos_yaw[m] * dy
                    a0 = u / (axes[m, 0] + margin)
                    a1 = vv / (axes[m, 1] + margin)
                    a2 = dz / (axes[m, 2] + margin)
                    f = 1.0 - a0 * a0 - a1 * a1 - a2 * a2
                    if fast and abs(f) <= _F_BAND:
                        undecided = True  # too near the hill's edge for the fast path to tell
                        break
                    if f > best or f != f:
                        best = f
                    if early and f < 0.0:
                        # the section at this height: normalised radius r; the sample at rho > r
                        # lies at least (rho - r) min(a, b) metres outside it
                        r2 = 1.0 - a2 * a2
                        if r2 < 0.0:
                            next_eval[m] = np.inf  # above or below the grown hill: never in it
                        else:
                            rho = math.sqrt(a0 * a0 + a1 * a1)
                            gap = 0.5 * (rho - math.sqrt(r2))
                            if gap * (2.0 * math.sqrt(r2) + gap) > 1e-9 * (1.0 + rho * rho):
                                near_ax = _nmin(axes[m, 0], axes[m, 1]) + margin
                                next_eval[m] = run + gap * near_ax
                if undecided or (early and not (best < 0.0)):
                    break  # this path meets a hill: not clear, whatever the rest of it does
                if early:
                    far = True  # every hill's F skipped for the rest of the path: clear
                    for m in range(n_m):
                        if not (next_eval[m] > run_end):
                            far = False
                            break
                    if far:
                        break
            if not undecided:
                break
        out[s, c] = best
        clear = clear or best < 0.0
    return clear


@_jit
def _near_rows(near: BoolArray) -> NDArray[np.int64]:
    """The rows of ``near`` (S, M) with any True, in order (np.flatnonzero(near.any(1)))."""
    rows = np.empty(near.shape[0], np.int64)
    n_r = 0
    for s in range(near.shape[0]):
        for m in range(near.shape[1]):
            if near[s, m]:
                rows[n_r] = s
                n_r += 1
                break
    return rows[:n_r]


@_jit
def _hard_pen(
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
    wind: FloatArray,
    near: BoolArray,
    times: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    margin: float,
) -> FloatArray:
    """CaseGuidance._path_penetration's learned branch (:func:`learned_penetration`) on the
    UAVs near a hill (rows of ``near`` (S, M1) with any), against the hills near any of them;
    -1 (clear) for the others: (S, C) max margin-grown F of each candidate's flown path, as
    far as keep_safe reads it (:func:`_learned_penetration`'s ``signs``)."""
    n, n_m = near.shape
    n_c = err_x.shape[1] - 1
    out = np.full((n, n_c), -1.0)
    rows = _near_rows(near)
    n_r = rows.size
    if n_r == 0:
        return out
    cols = np.empty(n_m, np.int64)
    n_k = 0
    for m in range(n_m):
        for j in range(n_r):
            if near[rows[j], m]:
                cols[n_k] = m
                n_k += 1
                break
    rows, cols = rows[:n_r], cols[:n_k]
    err_h = np.empty((n_r, n_c))
    w = np.empty(n_r)
    wnd = np.zeros((n_r, 2))
    for j in range(n_r):
        s = rows[j]
        err_h[j, :] = err_x[s, :n_c]
        w[j] = a_lat[s] / _nmax(v[s], 1.0)  # ResponseModel.turn_rate_radps
        if wind.shape[0]:
            wnd[j, 0], wnd[j, 1] = wind[s, 0], wind[s, 1]
    pen = _learned_penetration(
        p[rows], psi[rows], v[rows], err_h, err_v[rows], tau_h[rows], w, tau_v[rows],
        a_up[rows], a_dn[rows], times, times[0] / 2, 2, wnd, cos_yaw[cols], sin_yaw[cols],
        centre[cols], axes[cols], margin, True,
    )  # fmt: skip
    for j in range(n_r):
        out[rows[j], :] = pen[j, :]
    return out


def learned_penetration(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    err_h: FloatArray,
    err_v: FloatArray,
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    times: FloatArray,
    substeps: int,
    wind: FloatArray | None,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    margin_m: float,
) -> FloatArray:
    """The learned-response branch of ``CaseGuidance._path_penetration`` compiled: (S, C) max F
    of each candidate's path. ``model`` = (tau_h, w = turn-rate limit at v, tau_v, a_up, a_dn)
    per UAV (S,); ``times`` (T,) equally spaced from their spacing; ``hills`` = (cos yaw, sin
    yaw, centres (M, 3), semi-axes (M, 3)) of the hills looked at."""
    c = np.ascontiguousarray
    n = p.shape[0]
    wnd = np.zeros((n, 2)) if wind is None else c(wind, np.float64)
    tau_h, w, tau_v, a_up, a_dn = (c(x, np.float64) for x in model)
    cy, sy, centre, axes = (c(x, np.float64) for x in hills)
    return _learned_penetration(  # type: ignore[no-any-return]
        c(p, np.float64), c(psi, np.float64), c(v, np.float64), c(err_h, np.float64),
        c(err_v, np.float64), tau_h, w, tau_v, a_up, a_dn, c(times, np.float64),
        float(times[0]) / substeps, int(substeps), wnd, cy, sy, centre, axes, float(margin_m),
        False,
    )  # fmt: skip
