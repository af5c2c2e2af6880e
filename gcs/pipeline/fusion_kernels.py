"""Compiled kernels (numba) for the fusion side of a step, numpy kept as the reference.

:func:`track_predict` is :meth:`gcs.pipeline.tracker.BearingTracker.predict_reference` (the CV
propagation with the surface height's Gauss-Markov decay, the reach cap and a lost track's
spread) as one loop over the tracks: at a few targets the numpy version is some 70 calls on
(N, 5, 5) arrays, twice a step. Same operations in numpy's order, except that the 5x5 products
F P F^T are summed in a fixed order where numpy's matmul calls BLAS, so the result agrees to
rounding, not bit for bit (tests/test_kernels.py).

The numpy code runs instead with ``STANDOFF_KERNELS=numpy`` (:mod:`gcs.kernel_config`).

Frame and units: as :mod:`gcs.pipeline.tracker` (local ENU metres, seconds).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs import kernel_config
from gcs.kernel_config import jit
from gcs.pipeline.assignment import lsa
from gcs.pipeline.kernels import _association_terms, _iekf_rows
from gcs.threat_kernels import segment_hits

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_NX = 5


@jit
def _bound_scale(vx: float, vy: float, vmax: float) -> float:
    """tracker._bound_speed's factor: vmax / |v| where |v| > vmax, else 1."""
    sp = math.sqrt(vx * vx + vy * vy)
    return vmax / max(sp, 1e-12) if sp > vmax else 1.0


@jit
def _track_predict(
    x: FloatArray,
    cov: FloatArray,
    status: IntArray,
    last_update: FloatArray,
    last_sigma: FloatArray,
    heading: FloatArray,
    state_time: FloatArray,
    surface: FloatArray,
    time_s: float,
    accel_psd: float,
    surface_sigma: float,
    surface_tau: float,
    speed_max: float,
    stopped_speed: float,
    lost_status: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    n = x.shape[0]
    xo = np.empty((n, _NX))
    co = np.empty((n, _NX, _NX))
    pos = np.empty((n, 3))
    vel = np.zeros((n, 3))
    unc = np.empty(n)
    hdg = np.empty(n)
    f = np.zeros((_NX, _NX))
    q = np.zeros((_NX, _NX))
    fp = np.empty((_NX, _NX))
    c2 = np.empty((_NX, _NX))
    s2 = surface_sigma * surface_sigma
    for r in range(n):
        dt = time_s - state_time[r] if math.isfinite(state_time[r]) else 0.0
        # _propagate: x and P through F, plus Q
        for i in range(_NX):
            xo[r, i] = x[r, i]
        xo[r, 0] += x[r, 3] * dt
        xo[r, 1] += x[r, 4] * dt
        decay = math.exp(-abs(dt) / surface_tau)
        xo[r, 2] = surface[r] + decay * (x[r, 2] - surface[r])
        for i in range(_NX):
            for j in range(_NX):
                f[i, j] = 1.0 if i == j else 0.0
                q[i, j] = 0.0
        f[0, 3] = dt
        f[1, 4] = dt
        f[2, 2] = decay
        for i, j in ((0, 3), (1, 4)):
            q[i, i] = accel_psd * dt**3.0 / 3.0
            q[i, j] = accel_psd * dt**2 / 2.0
            q[j, i] = q[i, j]
            q[j, j] = accel_psd * dt
        q[2, 2] = s2 * (1.0 - decay * decay)
        for i in range(_NX):
            for j in range(_NX):
                acc = 0.0
                for k in range(_NX):
                    acc += f[i, k] * cov[r, k, j]
                fp[i, j] = acc
        for i in range(_NX):
            for j in range(_NX):
                acc = 0.0
                for k in range(_NX):
                    acc += fp[i, k] * f[j, k]
                c2[i, j] = acc + q[i, j]
        for i in range(_NX):
            for j in range(_NX):
                co[r, i, j] = 0.5 * (c2[i, j] + c2[j, i])
        # a lost track's height is the surface again
        stale = status[r] == lost_status
        if stale:
            xo[r, 2] = surface[r]
            for i in range(_NX):
                co[r, 2, i] = 0.0
                co[r, i, 2] = 0.0
            co[r, 2, 2] = s2
        # the reach cap on the horizontal block
        updated = math.isfinite(last_update[r])
        age = time_s - last_update[r] if updated else time_s
        reach = (last_sigma[r] + speed_max * max(age, 0.0)) / math.sqrt(2.0)
        cap = max(reach, 1.0)
        sig = math.sqrt(abs(co[r, 0, 0]) + abs(co[r, 1, 1]))
        s = min(1.0, cap / max(sig, 1e-9))
        if s < 1.0:
            for i in range(_NX):
                for j in range(_NX):
                    di = s if i < 2 else 1.0
                    dj = s if j < 2 else 1.0
                    co[r, i, j] = co[r, i, j] * di * dj
        # a lost track's spread covers the reach disc about its last update
        if stale and updated:
            b = _bound_scale(x[r, 3], x[r, 4], speed_max)
            v0, v1 = x[r, 3] * b, x[r, 4] * b
            d = math.sqrt(v0 * v0 + v1 * v1) * age
            want = reach**2 + d**2
            have = co[r, 0, 0] + co[r, 1, 1]
            g = math.sqrt(max(want / max(have, 1e-9), 1.0))
            for i in range(2):
                for j in range(_NX):
                    co[r, i, j] *= g
            for i in range(_NX):
                for j in range(2):
                    co[r, i, j] *= g
        b = _bound_scale(xo[r, 3], xo[r, 4], speed_max)
        vel[r, 0] = xo[r, 3] * b
        vel[r, 1] = xo[r, 4] * b
        speed = math.hypot(vel[r, 0], vel[r, 1])
        hdg[r] = math.atan2(vel[r, 1], vel[r, 0]) if speed >= stopped_speed else heading[r]
        unc[r] = math.sqrt(abs(co[r, 0, 0]) + abs(co[r, 1, 1]))
        for i in range(3):
            pos[r, i] = xo[r, i]
    return xo, co, pos, vel, unc, hdg


def _f64(a: Any) -> FloatArray:
    """C-contiguous writeable float64 (a copy only where needed: one numba specialisation)."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64:
        fl = a.flags
        if fl.c_contiguous and fl.writeable:
            return a
    return np.array(a, np.float64, order="C")


def track_predict(
    x: FloatArray,
    cov: FloatArray,
    status: IntArray,
    last_update_s: FloatArray,
    last_sigma_m: FloatArray,
    heading_rad: FloatArray,
    state_time_s: FloatArray,
    surface_m: FloatArray,
    time_s: float,
    params: tuple[float, float, float, float, float, int],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The tracks (N,) propagated to ``time_s``: x (N, 5), P (N, 5, 5), position and velocity
    (N, 3), horizontal sigma and heading (N,), as ``predict_reference``. ``params`` =
    (accel_psd, surface_sigma_m, surface_tau_s, speed_max_mps, stopped_speed_mps, LOST)."""
    c = _f64
    st = np.array(status, np.int64)  # (a fresh C-contiguous copy)
    kernel: Any = _track_predict
    return kernel(  # type: ignore[no-any-return]
        c(x), c(cov), st, c(last_update_s), c(last_sigma_m), c(heading_rad), c(state_time_s),
        c(surface_m), float(time_s), float(params[0]), float(params[1]), float(params[2]),
        float(params[3]), float(params[4]), int(params[5]),
    )  # fmt: skip


# ---- the end of a tracker update (gcs.pipeline.tracker.BearingTracker.step) -----------------
@jit
def _update_tail(
    x: FloatArray,
    cov: FloatArray,
    updated: NDArray[np.bool_],
    init: NDArray[np.bool_],
    count: IntArray,
    status0: IntArray,
    quality0: FloatArray,
    last_t0: FloatArray,
    last_sig0: FloatArray,
    lost_since0: FloatArray,
    expected: FloatArray,
    has_expected: bool,
    time_s: float,
    speed_max: float,
    fade: float,
    quality_lost: float,
    lost_unc: float,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray, FloatArray, FloatArray,
           IntArray, FloatArray, NDArray[np.bool_]]:  # fmt: skip
    # the status codes are tracker's TENTATIVE, CONFIRMED, COASTING, LOST = 0, 1, 2, 3
    n = x.shape[0]
    upd = updated.copy()
    bad = np.zeros(n, np.bool_)
    quality = quality0.copy()
    last_t = np.empty(n)
    last_sig = np.empty(n)
    status = np.empty(n, np.int64)
    lost_since = np.empty(n)
    for r in range(n):
        b = _bound_scale(x[r, 3], x[r, 4], speed_max)
        x[r, 3] = x[r, 3] * b
        x[r, 4] = x[r, 4] * b
        tentative = status0[r] == 0
        if has_expected:
            got = float(count[r]) if upd[r] and not init[r] else 0.0
            if init[r] or tentative:
                quality[r] = 0.0
            else:
                quality[r] = fade * quality0[r] + got - expected[r]
            if quality[r] < quality_lost and not init[r] and not tentative:
                # declared lost: widen past lost_unc so that only a fix restarts it
                s_now = math.sqrt(abs(cov[r, 0, 0]) + abs(cov[r, 1, 1]))
                f = max(1.0, 1.05 * lost_unc / max(s_now, 1e-9))
                for i in range(2):
                    for j in range(5):
                        cov[r, i, j] *= f
                for i in range(5):
                    for j in range(2):
                        cov[r, i, j] *= f
                upd[r] = False
                quality[r] = 0.0
                bad[r] = True
        sig = math.sqrt(abs(cov[r, 0, 0]) + abs(cov[r, 1, 1]))
        last_t[r] = time_s if upd[r] else last_t0[r]
        last_sig[r] = sig if upd[r] else last_sig0[r]
        if upd[r]:
            status[r] = 1  # CONFIRMED
        elif tentative:
            status[r] = 0
        else:
            status[r] = 3 if sig > lost_unc else 2  # LOST, COASTING
        if status[r] == 3:
            lost_since[r] = lost_since0[r] if status0[r] == 3 else time_s
        else:
            lost_since[r] = np.nan
    return x, cov, upd, quality, last_t, last_sig, status, lost_since, bad


def update_tail(
    x: FloatArray,
    cov: FloatArray,
    flags: tuple[NDArray[np.bool_], NDArray[np.bool_], IntArray],
    prev: tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray],
    expected: FloatArray | None,
    time_s: float,
    params: tuple[float, float, float, float],
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray, FloatArray, FloatArray,
           IntArray, FloatArray, NDArray[np.bool_]]:  # fmt: skip
    """The end of :meth:`gcs.pipeline.tracker.BearingTracker.step` compiled (its numpy is the
    reference): the speed bound, the quality score and a lost declaration, the sigma, the
    time and sigma of the last update, the status and since when lost, the same operations
    in the same order (bit-identical). ``x`` (N, 5) and ``cov`` (N, 5, 5) are updated in place
    (the step's own copies) and returned; ``flags`` = (updated, initiated, bearings count) and
    ``prev`` = (status, quality, last update time, last sigma, lost since) of the tracks (N,);
    ``params`` = (speed_max, quality_fade, quality_lost, lost_unc_m). Returns (x, cov,
    updated, quality, last update time, last sigma, status, lost since, declared lost)."""
    c = _f64
    n = x.shape[0]
    has = expected is not None
    exp_ = c(expected) if expected is not None else np.zeros(n)
    kernel: Any = _update_tail
    return kernel(  # type: ignore[no-any-return]
        c(x), c(cov), np.array(flags[0], np.bool_), np.array(flags[1], np.bool_),
        np.array(flags[2], np.int64), np.array(prev[0], np.int64), c(prev[1]), c(prev[2]),
        c(prev[3]), c(prev[4]), exp_, has, float(time_s), float(params[0]), float(params[1]),
        float(params[2]), float(params[3]),
    )  # fmt: skip


# ---- association (gcs.pipeline.association.SequentialAssociator) -----------------------------
@jit
def _association_costs(
    m2: FloatArray,
    gate: NDArray[np.bool_],
    var_az: FloatArray,
    var_el: FloatArray,
    pd: FloatArray,
    hidden: NDArray[np.bool_],
    sid: IntArray,
    log_lam: FloatArray,
    masked_pd: float,
    min_pd: float,
    max_pd: float,
    forbidden: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    n_j, n_n = pd.shape
    n_d = m2.shape[0]
    pdc = np.empty((n_j, n_n))
    log_pd = np.empty((n_j, n_n))
    miss = np.empty((n_j, n_n))
    expected = np.zeros(n_n)
    two_pi2 = (2.0 * math.pi) ** 2
    for j in range(n_j):
        for n in range(n_n):
            x = masked_pd if hidden[j, n] else pd[j, n]
            x = min(max(x, min_pd), max_pd)  # np.clip
            pdc[j, n] = x
            log_pd[j, n] = math.log(x)
            miss[j, n] = -math.log1p(-x)
    for n in range(n_n):  # pd.sum(axis=0), row after row
        acc = pdc[0, n] if n_j else 0.0
        for j in range(1, n_j):
            acc += pdc[j, n]
        expected[n] = acc
    cost = np.empty((n_d, n_n))
    for d in range(n_d):
        j = sid[d]
        for n in range(n_n):
            if gate[d, n]:
                c = 0.5 * m2[d, n] + 0.5 * math.log(two_pi2 * var_az[d, n] * var_el[d, n])
                c = c - log_pd[j, n]
                if log_lam.size:
                    c = c + log_lam[j]
                cost[d, n] = c
            else:
                cost[d, n] = forbidden
    return cost, miss, expected


def association_costs(
    m2: FloatArray,
    gate: NDArray[np.bool_],
    var_az: FloatArray,
    var_el: FloatArray,
    pd: FloatArray,
    hidden: NDArray[np.bool_],
    sid: IntArray,
    lam: FloatArray | None,
    pd_limits: tuple[float, float, float],
    forbidden: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The tail of ``SequentialAssociator._costs_rest`` compiled: from the squared Mahalanobis
    distances and variances (D, N), the gate (D, N), eq. 12's Pd and the terrain masking (J, N)
    and each detection's sensor ``sid`` (D,): the detection costs (D, N) (``forbidden`` outside
    the gate), the miss costs (J, N) and the expected detections (N,). ``pd_limits`` = (Pd
    where masked, floor, ceiling); ``lam`` the sensors' clutter densities (J,) or None."""
    log_lam = np.zeros(0) if lam is None else np.log(np.asarray(lam, np.float64))
    kernel: Any = _association_costs
    return kernel(  # type: ignore[no-any-return]
        _f64(m2), _bool(gate), _f64(var_az), _f64(var_el), _f64(pd), _bool(hidden),
        _i64(sid), log_lam, float(pd_limits[0]), float(pd_limits[1]), float(pd_limits[2]),
        float(forbidden),
    )  # fmt: skip


@jit
def _forced(
    cost: FloatArray,
    gate: NDArray[np.bool_],
    miss: FloatArray,
    sid: IntArray,
    start: IntArray,
    forbidden: float,
) -> tuple[NDArray[np.bool_], IntArray, IntArray]:
    n_d, n_n = gate.shape
    n_j = start.size
    per_det = np.zeros(n_d, np.int64)
    first = np.zeros(n_d, np.int64)  # np.argmax: the first gated target (0: none)
    for d in range(n_d):
        for n in range(n_n - 1, -1, -1):
            if gate[d, n]:
                per_det[d] += 1
                first[d] = n
    forced = np.zeros(n_j, np.bool_)
    for j in range(n_j):
        stop = start[j + 1] if j + 1 < n_j else n_d
        ok = True
        for d in range(start[j], stop):
            n = first[d]
            tie = per_det[d] == 1 and cost[d, n] == miss[sid[d], n]
            if per_det[d] > 1 or tie:
                ok = False
                break
        if ok:
            for n in range(n_n):
                k = 0
                for d in range(start[j], stop):
                    if gate[d, n]:
                        k += 1
                if k > 1:
                    ok = False
                    break
        forced[j] = ok
    take_d = np.empty(n_d, np.int64)
    take_n = np.empty(n_d, np.int64)
    m = 0
    for d in range(n_d):
        n = first[d]
        c = cost[d, n]
        if per_det[d] == 1 and forced[sid[d]] and c < miss[sid[d], n] and c < forbidden:
            take_d[m] = d
            take_n[m] = n
            m += 1
    return forced, take_d[:m].copy(), take_n[:m].copy()


def association_forced(
    cost: FloatArray,
    gate: NDArray[np.bool_],
    miss: FloatArray,
    sid: IntArray,
    start: IntArray,
    forbidden: float,
) -> tuple[NDArray[np.bool_], IntArray, IntArray]:
    """``SequentialAssociator._forced`` compiled (every sensor owns >= 1 detection, rows
    ``start[j]`` on): the forced sensors (J,) and the (detection, target) pairs they make."""
    kernel: Any = _forced
    return kernel(  # type: ignore[no-any-return]
        _f64(cost), _bool(gate), _f64(miss), _i64(sid), _i64(start), float(forbidden)
    )


@jit
def _association_core(
    sensor: FloatArray,
    sid: IntArray,
    start: IntArray,
    az: FloatArray,
    el: FloatArray,
    sa: FloatArray,
    se: FloatArray,
    pred: FloatArray,
    cov: FloatArray,
    r0: FloatArray,
    pd_const: FloatArray,
    gate2: float,
    centre: FloatArray,
    shape_inv: FloatArray,
    reach: FloatArray,
    box: FloatArray,
    log_lam: FloatArray,
    masked_pd: float,
    min_pd: float,
    max_pd: float,
    forbidden: float,
) -> tuple[
    FloatArray, NDArray[np.bool_], FloatArray, FloatArray, NDArray[np.bool_], IntArray, IntArray
]:
    m2, gate, var_az, var_el, pd, _ = _association_terms(
        sensor, sid, start, az, el, sa, se, pred, cov, r0, pd_const, gate2
    )
    n_j, n_n = pd.shape
    hidden = np.zeros((n_j, n_n), np.bool_)  # every (sensor, target) line of sight
    for j in range(n_j):
        for n in range(n_n):
            hidden[j, n] = segment_hits(
                sensor[j, 0], sensor[j, 1], sensor[j, 2], pred[n, 0], pred[n, 1], pred[n, 2],
                centre, shape_inv, reach, box,
            )  # fmt: skip
    cost, miss, expected = _association_costs(
        m2, gate, var_az, var_el, pd, hidden, sid, log_lam, masked_pd, min_pd, max_pd, forbidden
    )
    forced, take_det, take_tgt = _forced(cost, gate, miss, sid, start, forbidden)
    return cost, gate, miss, expected, forced, take_det, take_tgt


def association_core(
    sensor: FloatArray,
    sid: IntArray,
    start: IntArray,
    bearings: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    pred: FloatArray,
    cov: FloatArray,
    r0: FloatArray,
    pd_const: FloatArray | None,
    gate_sigma: float,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    lam: FloatArray | None,
    pd_limits: tuple[float, float, float],
    forbidden: float,
) -> tuple[
    FloatArray, NDArray[np.bool_], FloatArray, FloatArray, NDArray[np.bool_], IntArray, IntArray
]:
    """``SequentialAssociator._costs`` (with a covariance, no field of regard) and ``_forced``
    in one compiled call, the same kernels chained (:func:`gcs.pipeline.kernels.
    association_terms`, the line-of-sight test of every (sensor, target) pair as
    :meth:`gcs.threats.ThreatMap.segment_blocked` makes it, :func:`association_costs`,
    :func:`association_forced`): bit-identical. ``bearings`` = (azimuth, elevation, sigma_az,
    sigma_el) (D,) each, the sigmas already floored; ``hills`` = (centres, P^-1, reach, box)
    as ``segment_blocked`` takes them. Returns the detection costs (D, N), the gate (D, N),
    the miss costs (J, N), the expected detections (N,), the forced sensors (J,) and the
    (detection, target) pairs they make."""
    az, el, sa, se = (_f64(x) for x in bearings)
    pc = np.full(sensor.shape[0], np.nan) if pd_const is None else _f64(pd_const)
    log_lam = np.zeros(0) if lam is None else np.log(np.asarray(lam, np.float64))
    kernel: Any = _association_core
    return kernel(  # type: ignore[no-any-return]
        _f64(sensor), _i64(sid), _i64(start), az, el, sa, se, _f64(pred), _f64(cov), _f64(r0),
        pc, float(gate_sigma) ** 2, *(_f64(x) for x in hills), log_lam, float(pd_limits[0]),
        float(pd_limits[1]), float(pd_limits[2]), float(forbidden),
    )  # fmt: skip


@jit
def _association_all(
    positions: FloatArray,
    uav: IntArray,
    det4: FloatArray,
    scan_size: IntArray,
    pred: FloatArray,
    cov: FloatArray,
    r0_all: FloatArray,
    pd_all: FloatArray,
    log_lam_all: FloatArray,
    gate2: float,
    centre: FloatArray,
    shape_inv: FloatArray,
    reach: FloatArray,
    box: FloatArray,
    masked_pd: float,
    min_pd: float,
    max_pd: float,
    forbidden: float,
    sigma_floor: float,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray, IntArray, FloatArray, int, int, int, int]:
    n_s = positions.shape[0]
    d0 = det4.shape[1]
    n_tgt = pred.shape[0]
    # ---- the well-formed detections, and the scans that have one (in scan order)
    good = np.empty(d0, np.bool_)
    n_det = 0
    for d in range(d0):
        az, el, sa, se = det4[0, d], det4[1, d], det4[2, d], det4[3, d]
        ok = math.isfinite(az) and math.isfinite(el) and math.isfinite(sa)
        ok = ok and math.isfinite(se) and sa >= 0.0 and se >= 0.0 and abs(el) <= math.pi / 2
        good[d] = ok
        n_det += ok
    empty_f = np.zeros((0, 0, 8))
    if n_det == 0:  # (the caller's numpy path packs the empty result)
        return (empty_f, np.zeros((0, 0), np.bool_), np.zeros((0, 8)), np.zeros(0, np.int64),
                np.zeros(0), 0, 0, d0, 1)  # fmt: skip
    for j in range(n_s):  # a UAV index outside the per-UAV tables: numpy's indexing decides
        u = uav[j]
        if u < 0 or u >= r0_all.size or u >= pd_all.size:
            return (empty_f, np.zeros((0, 0), np.bool_), np.zeros((0, 8)),
                    np.zeros(0, np.int64), np.zeros(0), 0, 0, d0, 3)  # fmt: skip
        if log_lam_all.size and u >= log_lam_all.size:
            return (empty_f, np.zeros((0, 0), np.bool_), np.zeros((0, 8)),
                    np.zeros(0, np.int64), np.zeros(0), 0, 0, d0, 3)  # fmt: skip
    per_scan = np.zeros(n_s, np.int64)
    sc_of = np.empty(n_det, np.int64)
    k = 0
    d = 0
    for j in range(n_s):
        for _ in range(scan_size[j]):
            if good[d]:
                per_scan[j] += 1
                sc_of[k] = j
                k += 1
            d += 1
    n_j = 0
    used = np.empty(n_s, np.int64)
    for j in range(n_s):
        if per_scan[j] > 0:
            used[n_j] = j
            n_j += 1
    used = used[:n_j]
    local = np.full(n_s, -1, np.int64)
    for q in range(n_j):
        local[used[q]] = q
    sid = np.empty(n_det, np.int64)
    for k in range(n_det):
        sid[k] = local[sc_of[k]]
    off = np.zeros(n_j + 1, np.int64)
    for q in range(n_j):
        off[q + 1] = off[q] + per_scan[used[q]]
    sensor = np.empty((n_j, 3))
    uav_index = np.empty(n_j, np.int64)
    r0 = np.empty(n_j)
    pdc = np.empty(n_j)
    log_lam = np.empty(n_j if log_lam_all.size else 0)
    for q in range(n_j):
        j = used[q]
        for c in range(3):
            sensor[q, c] = positions[j, c]
        u = uav[j]
        uav_index[q] = u
        r0[q] = r0_all[u]
        pdc[q] = pd_all[u]
        if log_lam_all.size:
            log_lam[q] = log_lam_all[u]
    det = np.empty((n_det, 4))  # raw [theta, phi, sigma_theta, sigma_phi]
    k = 0
    for d in range(d0):
        if good[d]:
            for c in range(4):
                det[k, c] = det4[c, d]
            k += 1
    az_ = det[:, 0].copy()
    el_ = det[:, 1].copy()
    sa_ = np.empty(n_det)
    se_ = np.empty(n_det)
    for k in range(n_det):  # an exact (sigma 0) bearing still needs a finite variance
        sa_[k] = max(det[k, 2], sigma_floor)
        se_[k] = max(det[k, 3], sigma_floor)
    cost_det, gate, miss, expected, forced, take_det, take_tgt = _association_core(
        sensor, sid, off[:-1], az_, el_, sa_, se_, pred, cov, r0, pdc, gate2, centre,
        shape_inv, reach, box, log_lam, masked_pd, min_pd, max_pd, forbidden,
    )  # fmt: skip
    # ---- the sensors whose assignment is not forced: one 2-D assignment each
    tgt = np.empty(n_det, np.int64)
    pick = np.empty(n_det, np.int64)
    n_pair = take_tgt.size
    tgt[:n_pair] = take_tgt
    pick[:n_pair] = take_det
    for q in range(n_j):
        if forced[q]:
            continue
        a, b = off[q], off[q + 1]
        m = b - a
        cost = np.full((n_tgt, m + n_tgt), forbidden)
        for n in range(n_tgt):
            for c in range(m):
                cost[n, c] = cost_det[a + c, n]
            cost[n, m + n] = miss[q, n]
        rows, cols, status = lsa(cost)
        if status != 0:  # (the caller's path raises scipy's error)
            return (empty_f, np.zeros((0, 0), np.bool_), np.zeros((0, 8)),
                    np.zeros(0, np.int64), np.zeros(0), 0, 0, d0 - n_det, 2)  # fmt: skip
        for r in range(rows.size):
            if cols[r] < m and cost[rows[r], cols[r]] < forbidden:
                tgt[n_pair] = rows[r]
                pick[n_pair] = a + cols[r]
                n_pair += 1
    tgt = tgt[:n_pair]
    pick = pick[:n_pair]
    order = np.argsort(pick, kind="mergesort")  # scan order (each detection once)
    rows_all = np.empty((n_det, 8))
    for k in range(n_det):
        q = sid[k]
        for c in range(3):
            rows_all[k, c] = sensor[q, c]
        for c in range(4):
            rows_all[k, 3 + c] = det[k, c]
        rows_all[k, 7] = uav_index[q]
    assigned = np.full(n_det, -1, np.int64)
    for k in range(n_pair):
        assigned[pick[k]] = tgt[k]
    out, mask = _pack(n_tgt, tgt[order], pick[order], rows_all)
    return out, mask, rows_all, assigned, expected, n_det, n_det - n_pair, d0 - n_det, 0


def association_all(
    positions: FloatArray,
    uav: IntArray,
    det4: FloatArray,
    scan_size: IntArray,
    pred: FloatArray,
    cov: FloatArray,
    per_uav: tuple[FloatArray, FloatArray | None, FloatArray | None],
    gate_sigma: float,
    hills: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    pd_limits: tuple[float, float, float],
    forbidden: float,
    sigma_floor: float,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray, IntArray, FloatArray, int, int, int, int]:
    """``SequentialAssociator.__call__`` from the stacked scans on, in one compiled call
    (with a covariance, no field of regard): the well-formed detections and their scans,
    :func:`association_core`, a 2-D assignment (:func:`gcs.pipeline.assignment.lsa`, scipy's
    algorithm) for each sensor not forced, and the packed J-tuples (:func:`association_pack`).

    ``positions`` (S, 3) and ``uav`` (S,) of every scan, ``det4`` (4, D0) [theta, phi,
    sigma_theta, sigma_phi] of every detection (scan by scan, ``scan_size`` (S,) each);
    ``per_uav`` = (r0, clutter density or None, constant Pd or None) indexed by UAV. Returns
    (the (N, J, 8) tuples, their mask, the (D, 8) detection rows, each one's target, the
    expected detections (N,), D, the unassociated count, the malformed count, status): status
    1 where no detection is well formed, 2 where a 2-D assignment has no finite solution, 3
    where a scan's UAV index is outside the per-UAV tables (the caller's numpy path then gives
    its result or its error)."""
    r0_all, lam_all, pd_all = per_uav
    n_u = int(np.asarray(r0_all).shape[0])
    pdc = np.full(n_u, np.nan) if pd_all is None else _f64(pd_all)
    log_lam = np.zeros(0) if lam_all is None else np.log(np.asarray(lam_all, np.float64))
    kernel: Any = _association_all
    return kernel(  # type: ignore[no-any-return]
        _f64(positions), _i64(uav), _f64(det4), _i64(scan_size), _f64(pred), _f64(cov),
        _f64(r0_all), pdc, log_lam, float(gate_sigma) ** 2, *(_f64(x) for x in hills),
        float(pd_limits[0]), float(pd_limits[1]), float(pd_limits[2]), float(forbidden),
        float(sigma_floor),
    )  # fmt: skip


# ---- the tracker's fusion of the bearings (gcs.pipeline.tracker.BearingTracker.step) ----------
@jit
def _take_rows(
    rows: NDArray[np.intp],
    sensor: FloatArray,
    az: FloatArray,
    el: FloatArray,
    sig_az: FloatArray,
    sig_el: FloatArray,
    mask: NDArray[np.bool_],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """tracker._take: the J-tuples of ``rows`` (copies)."""
    n_r, n_j = rows.size, mask.shape[1]
    s_r = np.empty((n_r, n_j, 3))
    a_r, e_r = np.empty((n_r, n_j)), np.empty((n_r, n_j))
    sa_r, se_r = np.empty((n_r, n_j)), np.empty((n_r, n_j))
    m_r = np.empty((n_r, n_j), np.bool_)
    for r in range(n_r):
        i = rows[r]
        for j in range(n_j):
            for k in range(3):
                s_r[r, j, k] = sensor[i, j, k]
            a_r[r, j], e_r[r, j] = az[i, j], el[i, j]
            sa_r[r, j], se_r[r, j] = sig_az[i, j], sig_el[i, j]
            m_r[r, j] = mask[i, j]
    return s_r, a_r, e_r, sa_r, se_r, m_r


@jit
def _fuse_rows(
    x: FloatArray,
    cov: FloatArray,
    updated: NDArray[np.bool_],
    fuse: NDArray[np.bool_],
    fix_m: FloatArray,
    fix_cov: FloatArray,
    fix_ok: NDArray[np.bool_],
    unc: FloatArray,
    sensor: FloatArray,
    az: FloatArray,
    el: FloatArray,
    sig_az: FloatArray,
    sig_el: FloatArray,
    mask: NDArray[np.bool_],
    q_man: FloatArray,
    guard_ratio: float,
    iterations: int,
    step_tol: float,
    sigma_floor: float,
    maneuver_nis: float,
    outlier_nis: float,
) -> tuple[NDArray[np.intp], FloatArray]:
    nx = x.shape[1]
    rows = np.flatnonzero(fuse)
    n_r = rows.size
    xp = np.empty((n_r, nx))
    pp = np.empty((n_r, nx, nx))
    x0 = np.empty((n_r, nx))
    for r in range(n_r):
        i = rows[r]
        for a in range(nx):
            xp[r, a] = x[i, a]
            x0[r, a] = x[i, a]
            for b in range(nx):
                pp[r, a, b] = cov[i, a, b]
        # guard: prior far wider than the fix -> start the iteration at the fix
        fix_sig = math.sqrt(abs(fix_cov[i, 0, 0]) + abs(fix_cov[i, 1, 1]))
        if fix_ok[i] and unc[i] > guard_ratio * fix_sig:
            for a in range(3):
                x0[r, a] = fix_m[i, a]
    s_r, a_r, e_r, sa_r, se_r, m_r = _take_rows(rows, sensor, az, el, sig_az, sig_el, mask)
    xs, cs, nis = _iekf_rows(
        xp, pp, x0, s_r, a_r, e_r, sa_r, se_r, m_r, iterations, step_tol, sigma_floor
    )
    man = np.flatnonzero(nis > maneuver_nis)
    n_m = man.size
    if n_m:  # redone from a prior widened by an unmodelled manoeuvre
        xm_p = np.empty((n_m, nx))
        wider = np.empty((n_m, nx, nx))
        x0m = np.empty((n_m, nx))
        for k in range(n_m):
            r = man[k]
            for a in range(nx):
                xm_p[k, a] = xp[r, a]
                x0m[k, a] = x0[r, a]
                for b in range(nx):
                    wider[k, a, b] = pp[r, a, b] + q_man[a, b]
        zs, za, ze, zsa, zse, zm = _take_rows(man, s_r, a_r, e_r, sa_r, se_r, m_r)
        xm, cm, nm = _iekf_rows(
            xm_p, wider, x0m, zs, za, ze, zsa, zse, zm, iterations, step_tol, sigma_floor
        )
        for k in range(n_m):
            r = man[k]
            xs[r] = xm[k]
            cs[r] = cm[k]
            nis[r] = nm[k]
    for r in range(n_r):
        if nis[r] <= outlier_nis:
            i = rows[r]
            x[i] = xs[r]
            cov[i] = cs[r]
            updated[i] = True
    return rows, nis


def fuse_rows(
    x: FloatArray,
    cov: FloatArray,
    updated: NDArray[np.bool_],
    fuse: NDArray[np.bool_],
    fix: tuple[FloatArray, FloatArray, NDArray[np.bool_]],
    unc: FloatArray,
    z: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]],
    q_man: FloatArray,
    params: tuple[float, int, float, float, float, float],
) -> tuple[NDArray[np.intp], FloatArray]:
    """The fusion block of ``BearingTracker.step`` compiled, in place on ``x`` (N, 5), ``cov``
    (N, 5, 5) and ``updated`` (N,): the tracks ``fuse`` (N,) start the IEKF at their prior or,
    where the prior is ``guard_ratio`` times wider than the accepted fix, at the fix; those
    whose NIS exceeds ``maneuver_nis`` are redone from the prior widened by ``q_man``; the
    updates with NIS <= ``outlier_nis`` are taken. The same rows go through the same IEKF
    kernel (:func:`gcs.pipeline.kernels.iekf_rows`) as the numpy glue passed them:
    bit-identical. ``fix`` = (fixes (N, 3), their covariances (N, 3, 3), accepted (N,)); ``z``
    the J-tuples (sensor, azimuth, elevation, sigmas, mask); ``params`` = (guard_ratio,
    iterations, step_tol, sigma floor, maneuver_nis, outlier_nis). Returns the fused rows and
    their NIS (for the log)."""
    c = np.ascontiguousarray
    guard_ratio, iterations, step_tol, floor, man_nis, out_nis = params
    kernel: Any = _fuse_rows
    return kernel(  # type: ignore[no-any-return]
        x, cov, updated, _bool(fuse), _f64(fix[0]), _f64(fix[1]), _bool(fix[2]), _f64(unc),
        c(z[0], np.float64), c(z[1], np.float64), c(z[2], np.float64), c(z[3], np.float64),
        c(z[4], np.float64), c(z[5], np.bool_), _f64(q_man), float(guard_ratio), int(iterations),
        float(step_tol), float(floor), float(man_nis), float(out_nis),
    )  # fmt: skip


@jit
def _pack(
    n_tgt: int, tgt: IntArray, det: IntArray, rows: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    counts = np.zeros(n_tgt, np.int64)
    for k in range(tgt.size):
        counts[tgt[k]] += 1
    j_max = 0
    for n in range(n_tgt):
        j_max = max(j_max, counts[n])
    out = np.zeros((n_tgt, j_max, 8))
    out[..., 5:7] = 1.0  # padding sigmas
    out[..., 7] = -1.0  # padding: no UAV
    mask = np.zeros((n_tgt, j_max), np.bool_)
    col = np.zeros(n_tgt, np.int64)
    for k in range(tgt.size):
        t = tgt[k]
        c = col[t]
        for f in range(8):
            out[t, c, f] = rows[det[k], f]
        mask[t, c] = True
        col[t] = c + 1
    return out, mask


def association_pack(
    n_tgt: int, tgt: IntArray, det: IntArray, rows: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``SequentialAssociator._pack``'s scatter compiled: the (N, J, 8) padded J-tuples and
    their mask (N, J), each target's entries in the order of the pairs given."""
    kernel: Any = _pack
    return kernel(int(n_tgt), _i64(tgt), _i64(det), _f64(rows))  # type: ignore[no-any-return]


# ---- the wind estimator (gcs.pipeline.wind.WindEstimator.update) ------------------------------
@jit
def _wind_update(
    t: float,
    psi: FloatArray,
    speed: FloatArray,
    ground: FloatArray,
    climb: FloatArray,
    reported: FloatArray,
    active: NDArray[np.bool_],
    w_time: FloatArray,
    w_wind: FloatArray,
    w_heading: FloatArray,
    tau: float,
    max_wind: float,
    turn_ref: float,
    flags: NDArray[np.bool_],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """flags = (ground velocity given, climb rate given, reported wind given, previous
    headings given); arrays not given are placeholders of the right shape."""
    n = psi.size
    times = np.empty(n)
    wind = np.empty((n, 2))
    heading = np.empty(n)
    fmax = np.finfo(np.float64).max
    for s in range(n):
        # WindEstimator.raw
        r0, r1 = math.nan, math.nan
        if flags[0]:
            va = speed[s]
            if flags[1]:
                vz = climb[s]
                vz = 0.0 if vz != vz else min(max(vz, -fmax), fmax)  # np.nan_to_num
                va = math.sqrt(max(va * va - vz * vz, 0.0))
            r0 = ground[s, 0] - va * math.cos(psi[s])
            r1 = ground[s, 1] - va * math.sin(psi[s])
        rep_ok = flags[2] and math.isfinite(reported[s, 0]) and math.isfinite(reported[s, 1])
        if rep_ok:
            r0, r1 = reported[s, 0], reported[s, 1]
        ok = active[s] and math.isfinite(r0) and math.isfinite(r1)
        ok = ok and math.hypot(r0, r1) <= max_wind
        stamped = math.isfinite(w_time[s])
        first = ok and not stamped
        dt = t - w_time[s] if stamped else 0.0
        gain = 1.0 if first else -math.expm1(-max(dt, 0.0) / tau)
        if flags[3] and not first:
            x = psi[s] - w_heading[s]
            d_psi = abs(math.atan2(math.sin(x), math.cos(x)))  # |angle(exp(1j x))|
            rate = d_psi / max(dt, 1e-9) if (math.isfinite(d_psi) and dt > 0.0) else 0.0
            q = rate / turn_ref
            straight = 1.0 / (1.0 + q * q)
            if rep_ok:
                straight = 1.0
            gain = gain * straight
        if ok:
            for a in range(2):
                old = w_wind[s, a] if math.isfinite(w_wind[s, a]) else 0.0
                raw = r0 if a == 0 else r1
                wind[s, a] = old + gain * (raw - old)
            times[s] = t
        else:
            wind[s, 0], wind[s, 1] = w_wind[s, 0], w_wind[s, 1]
            times[s] = w_time[s]
        heading[s] = psi[s] if (active[s] and math.isfinite(psi[s])) else w_heading[s]
    return times, wind, heading


def wind_update(
    t: float,
    psi: FloatArray,
    speed: FloatArray,
    ground: FloatArray | None,
    climb: FloatArray | None,
    reported: FloatArray | None,
    active: NDArray[np.bool_],
    state: tuple[FloatArray, FloatArray, FloatArray | None],
    params: tuple[float, float, float],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:meth:`gcs.pipeline.wind.WindEstimator.update` compiled: the new (times (S,), winds
    (S, 2), headings (S,)) from the fleet's heading, airspeed, ground velocity, climb rate and
    reported wind (None: not in the telemetry), the active mask and the previous state (time,
    wind, heading: None for a state from before turn weighting). ``params`` = (tau_s,
    max_wind_mps, turn_ref_radps)."""
    n = int(np.shape(psi)[0])
    z1, z2 = np.zeros(n), np.zeros((n, 2))
    prev = state[2]
    flags = np.array([ground is not None, climb is not None, reported is not None,
                      prev is not None])  # fmt: skip
    kernel: Any = _wind_update
    return kernel(  # type: ignore[no-any-return]
        float(t), _f64(psi), _f64(speed), z2 if ground is None else _f64(ground),
        z1 if climb is None else _f64(climb), z2 if reported is None else _f64(reported),
        _bool(active), _f64(state[0]), _f64(state[1]), z1 if prev is None else _f64(prev),
        float(params[0]), float(params[1]), float(params[2]), flags,
    )  # fmt: skip


def _bool(a: Any) -> NDArray[np.bool_]:
    if isinstance(a, np.ndarray) and a.dtype == np.bool_:
        fl = a.flags
        if fl.c_contiguous and fl.writeable:
            return a
    return np.array(a, np.bool_, order="C")


def _i64(a: Any) -> IntArray:
    if isinstance(a, np.ndarray) and a.dtype == np.int64:
        fl = a.flags
        if fl.c_contiguous and fl.writeable:
            return a
    return np.array(a, np.int64, order="C")


_WARM = False


def warm_up() -> None:
    """Compile (or load from the disk cache) the kernels on tiny inputs of the callers' types,
    once per process (a no-op with the kernels off)."""
    global _WARM
    if _WARM or not kernel_config.enabled():
        return
    f1 = np.ones(1)
    track_predict(np.zeros((1, 5)), np.eye(5)[None], np.zeros(1, np.int64), f1, f1, f1, f1, f1,
                  2.0, (0.5, 10.0, 300.0, 45.0, 2.0, 3))  # fmt: skip
    f2, b2, i1 = np.ones((1, 1)), np.ones((1, 1), np.bool_), np.zeros(1, np.int64)
    for lam in (None, f1):
        association_costs(f2, b2, f2, f2, f2 * 0.5, b2, i1, lam, (0.05, 1e-3, 0.999), 1e9)
    association_forced(f2, b2, f2 * 2.0, i1, i1, 1e9)
    hills = (np.zeros((1, 3)), np.eye(3)[None], f1, np.ones((4, 1)))
    zb = (np.zeros((1, 2, 3)), np.ones((1, 2)), np.ones((1, 2)), np.ones((1, 2)), np.ones((1, 2)),
          np.ones((1, 2), np.bool_))  # fmt: skip
    t1 = np.ones(1, np.bool_)
    for nis in (9.0, -1.0):  # (the manoeuvre's second pass too)
        fuse_rows(np.ones((1, 5)), np.eye(5)[None] * 1e4, np.zeros(1, np.bool_), t1,
                  (np.ones((1, 3)), np.eye(3)[None], t1), f1 * 1e3, zb, np.eye(5),
                  (3.0, 2, 0.5, 1e-4, nis, 9.0))  # fmt: skip
    for lam in (None, f1):
        for pdc in (None, f1):
            association_core(np.zeros((1, 3)), i1, i1, (f1, f1 * 0.0, f1, f1), np.ones((1, 3)),
                             np.eye(2)[None], f1, pdc, 5.0, hills, lam, (0.05, 1e-3, 0.999),
                             1e9)  # fmt: skip
    association_pack(1, i1, i1, np.ones((1, 8)))
    det4 = np.array([[0.5], [0.0], [0.01], [0.01]])
    for lam in (None, f1):
        for pdc in (None, f1):
            association_all(np.zeros((1, 3)), i1, det4, i1 + 1, np.ones((1, 3)), np.eye(2)[None],
                            (f1, lam, pdc), 5.0, hills, (0.05, 1e-3, 0.999), 1e9,
                            1e-4)  # fmt: skip
    b1 = np.ones(1, np.bool_)
    wind_update(1.0, f1, f1, f1[:, None] * np.ones(2), None, None, b1, (f1, f1 + f1[:, None], f1),
                (3.0, 60.0, 0.035))  # fmt: skip
    for expected in (None, f1):
        update_tail(np.zeros((1, 5)), np.eye(5)[None], (b1, b1, i1), (i1, f1, f1, f1, f1),
                    expected, 1.0, (45.0, 0.9, -3.0, 500.0))  # fmt: skip
    _WARM = True
