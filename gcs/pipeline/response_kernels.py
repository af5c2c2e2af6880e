"""The response learner's update and model in one compiled pass (numba), numpy kept as reference.

:meth:`gcs.pipeline.response.ResponseLearner.update` followed by ``model`` read and wrote the
(S, G, G, G) speed grid three times a step: the update's new grid written from the old one,
then the model's argmin and a_dn profile read back from it and the prior penalty. Here the
model's minima are taken while each learned UAV's new grid is written (one read of the old
grid and the penalty, one write), and the UAVs that learned nothing this step keep last step's
model, carried beside the state (their grids did not change, so neither did their minima).

The arithmetic is that of the kernels it chains (:func:`gcs.pipeline.kernels._sse_heading`,
``_sse_speed``, :func:`gcs.pipeline.guidance_kernels._response_model`), element by element in
the same order, so the grids and the model are bit-identical to theirs (and to the numpy
reference they are tested against; tests/test_response_kernels.py).

Frames and units: as :mod:`gcs.pipeline.response` (paper headings rad, airspeed m/s, s).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.kernel_config import jit
from gcs.pipeline.guidance_kernels import _argmin_flat, _nan_to_num, _nmax, _nmin, _wrap
from gcs.pipeline.kernels import _lag1_ex

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@jit
def _speed_pick(a: FloatArray, b: FloatArray, chi2: float, prof: FloatArray) -> tuple[int, int]:
    """``_response_model``'s speed part for one UAV: the flat argmin of a + b and the least
    a_dn index whose profile is within chi2 of the least (-1: chi2 <= 0); one read pass."""
    n_d = prof.size
    for d in range(n_d):
        prof[d] = np.inf
    bad = False
    for o in range(0, a.size, n_d):
        for d in range(n_d):
            x = a[o + d] + b[o + d]
            p = prof[d]
            prof[d] = x if x < p else p
            bad |= x != x
    best = np.inf
    for d in range(n_d):
        if prof[d] < best:
            best = prof[d]
    k_best = 0  # the first entry equal to the least (every entry +inf: 0)
    if best != np.inf and not bad:
        for k in range(a.size):
            if a[k] + b[k] == best:
                k_best = k
                break
    return _pick_tail(a, b, chi2, prof, bad, best, k_best)


@jit
def _pick_tail(
    a: FloatArray, b: FloatArray, chi2: float, prof: FloatArray, bad: bool, best: float, k: int
) -> tuple[int, int]:
    """(argmin, brake index) from the profile and the running minimum of a pass (NaN rules as
    ``_response_model``'s: np.argmin's first NaN, no a_dn within chi2)."""
    if bad:
        return _argmin_flat(a, b), (0 if chi2 > 0.0 else -1)
    ib = -1
    if chi2 > 0.0:
        top = best + chi2  # (best is the profile's least)
        ib = 0
        for d in range(prof.size):
            if prof[d] <= top:
                ib = d
                break
    return k, ib


@jit
def _response_step(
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
    valid: BoolArray,
    learn: bool,
    lam: float,
    max_gap: float,
    sd_h: tuple[float, float, float],
    sd_v: tuple[float, float, float],
    g_tau_h: FloatArray,
    g_alat: FloatArray,
    g_tau_v: FloatArray,
    g_acc: FloatArray,
    zh: FloatArray,
    zv: FloatArray,
    chi2: float,
    prev: FloatArray,
    prev_ok: bool,
) -> tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray
]:
    n = psi1.size
    n_th, n_al = sse_h.shape[1], sse_h.shape[2]
    _, n_i, n_j, n_k = sse_v.shape
    ok = np.empty(n, np.bool_)
    use_h = np.zeros(n, np.bool_)
    use_v = np.zeros(n, np.bool_)
    e_h = np.zeros(n)
    e_v = np.zeros(n)
    dt_ = np.ones(n)
    vm = np.ones(n)
    obs_h = np.zeros(n)
    obs_v = np.zeros(n)
    sdh = np.ones(n)
    sdv = np.ones(n)
    new_nh, new_nv = n_h.copy(), n_v.copy()
    any_h = False
    any_v = False
    for s in range(n):  # (_response_update's sample selection, per UAV)
        ok[s] = valid[s] and math.isfinite(psi1[s]) and math.isfinite(v1[s])
        dt = time_s - last_t[s]
        h = ok[s] and math.isfinite(dt) and dt > 1e-3 and dt <= max_gap
        h = h and math.isfinite(last_h[s]) and math.isfinite(last_v[s])
        if not (learn and h):
            continue
        dt_[s] = dt
        psi0 = last_h[s]
        v0 = last_v[s]
        vm[s] = _nmax(0.5 * (v0 + v1[s]), 1.0)
        e = _wrap(_nan_to_num(cmd_h[s]) - psi0)
        if math.isfinite(cmd_h[s]) and abs(e) >= sd_h[2]:
            use_h[s], e_h[s], any_h = True, e, True
            obs_h[s] = _wrap(psi1[s] - psi0)
            sdh[s] = sd_h[0] + sd_h[1] * abs(e)
            new_nh[s] += 1.0
        e = _nan_to_num(cmd_v[s]) - v0
        if math.isfinite(cmd_v[s]) and abs(e) >= sd_v[2]:
            use_v[s], e_v[s], any_v = True, e, True
            obs_v[s] = v1[s] - v0
            sdv[s] = sd_v[0] + sd_v[1] * abs(e)
            new_nv[s] += 1.0
    vals = np.empty((6, n))  # tau_h, a_lat, tau_v, a_up, a_dn, brake
    # ---- heading (S, G, G): _sse_heading's rows, then the argmin of the UAVs whose grid moved
    out_h = sse_h
    if any_h:
        out_h = sse_h.copy()
        ex = np.empty(n_th)
        for u in range(n):
            if not use_h[u]:
                continue
            t = dt_[u]
            for i in range(n_th):
                ex[i] = math.exp(-t / g_tau_h[i])
            for j in range(n_al):
                w = g_alat[j] / vm[u]
                for i in range(n_th):
                    x = (_lag1_ex(e_h[u], t, g_tau_h[i], w, w, ex[i]) - obs_h[u]) / sdh[u]
                    out_h[u, i, j] = lam * sse_h[u, i, j] + x * x
    for u in range(n):
        if use_h[u] or not prev_ok:
            ih = _argmin_flat(out_h[u].ravel(), zh[u].ravel())
            vals[0, u] = g_tau_h[ih // n_al]
            vals[1, u] = g_alat[ih % n_al]
        else:
            vals[0, u] = prev[0, u]
            vals[1, u] = prev[1, u]
    # ---- speed (S, G, G, G): each learned UAV's grid written and its minima taken in one pass
    out_v = sse_v
    if any_v:
        out_v = np.empty_like(sse_v)
    prof = np.empty(n_k)
    pred = np.empty((n_i, max(n_j, n_k)))
    for u in range(n):
        iv = -1
        ib = -1
        if use_v[u]:
            pos = e_v[u] >= 0.0
            n_m = n_j if pos else n_k
            t = dt_[u]
            for i in range(n_i):
                ex1 = math.exp(-t / g_tau_v[i])
                for m in range(n_m):
                    a = g_acc[m]
                    x = (_lag1_ex(e_v[u], t, g_tau_v[i], a, a, ex1) - obs_v[u]) / sdv[u]
                    pred[i, m] = x * x
            src = sse_v[u].ravel()
            dst = out_v[u].ravel()
            zz = zv[u].ravel()
            for d in range(n_k):
                prof[d] = np.inf
            bad = False
            for i in range(n_i):  # (branch-free inner loops: the sign's branch hoisted out)
                for j in range(n_j):
                    o = (i * n_j + j) * n_k
                    if pos:
                        x2 = pred[i, j]
                        for k in range(n_k):
                            y = lam * src[o + k] + x2
                            dst[o + k] = y
                            x = y + zz[o + k]
                            p = prof[k]
                            prof[k] = x if x < p else p
                            bad |= x != x
                    else:
                        for k in range(n_k):
                            y = lam * src[o + k] + pred[i, k]
                            dst[o + k] = y
                            x = y + zz[o + k]
                            p = prof[k]
                            prof[k] = x if x < p else p
                            bad |= x != x
            best = np.inf
            for d in range(n_k):
                if prof[d] < best:
                    best = prof[d]
            k_best = 0  # the first entry equal to the least (every entry +inf: 0)
            if best != np.inf and not bad:
                for k in range(dst.size):
                    if dst[k] + zz[k] == best:
                        k_best = k
                        break
            iv, ib = _pick_tail(dst, zz, chi2, prof, bad, best, k_best)
        else:
            if any_v:
                out_v[u] = sse_v[u]
            if not prev_ok:
                iv, ib = _speed_pick(sse_v[u].ravel(), zv[u].ravel(), chi2, prof)
        if iv < 0:  # nothing learned, last step's model stands
            for r in range(2, 6):
                vals[r, u] = prev[r, u]
            continue
        vals[2, u] = g_tau_v[iv // (n_j * n_k)]
        vals[3, u] = g_acc[(iv // n_k) % n_j]
        a_dn = g_acc[iv % n_k]
        vals[4, u] = a_dn
        vals[5, u] = a_dn if ib < 0 else _nmin(g_acc[ib], a_dn)
    t_out = np.empty(n)
    h_out = np.empty(n)
    v_out = np.empty(n)
    for s in range(n):
        t_out[s] = time_s if ok[s] else np.nan
        h_out[s] = psi1[s] if ok[s] else np.nan
        v_out[s] = v1[s] if ok[s] else np.nan
    return out_h, out_v, new_nh, new_nv, t_out, h_out, v_out, vals


def response_step(
    state: tuple[FloatArray, ...],
    telemetry: tuple[float, FloatArray, FloatArray, BoolArray],
    params: tuple[bool, float, float, tuple[float, float, float], tuple[float, float, float]],
    grids: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    penalty: tuple[FloatArray, FloatArray],
    brake_chi2: float,
    prev: FloatArray | None,
) -> tuple[FloatArray, ...]:
    """``ResponseLearner.update`` then ``model`` in one compiled call (bit-identical).

    ``state`` = (sse_h, sse_v, last time, heading, speed, commanded heading, speed, heading
    samples, speed samples); ``telemetry`` = (time s, heading rad, airspeed m/s, valid) (S,);
    ``params`` = (learn, forgetting, max gap s, heading (sd, relative sd, least error), speed
    (the same)); ``grids`` = (tau_h, a_lat, tau_v, acceleration) grid values; ``penalty`` the
    prior's (zh, zv); ``prev`` the (6, S) model of the given grids (None: unknown, every UAV's
    minima are taken). Returns the new (sse_h, sse_v, heading samples, speed samples, last
    time, heading, speed) and the (6, S) model of the new grids: rows tau_h, a_lat, tau_v,
    a_up, a_dn, brake. The SSE grids are new arrays where they learned, the given ones
    otherwise."""
    c = np.ascontiguousarray
    st = tuple(c(x, np.float64) for x in state)
    time_s, heading, speed, valid = telemetry
    learn, lam, gap, sd_h, sd_v = params
    n = st[2].shape[0]
    pv = np.zeros((6, n)) if prev is None else c(prev, np.float64)
    kernel: Any = _response_step
    return kernel(  # type: ignore[no-any-return]
        *st, float(time_s), c(heading, np.float64), c(speed, np.float64), c(valid, np.bool_),
        bool(learn), float(lam), float(gap), _floats3(sd_h), _floats3(sd_v),
        *(c(g, np.float64) for g in grids), c(penalty[0], np.float64), c(penalty[1], np.float64),
        float(brake_chi2), pv, prev is not None,
    )  # fmt: skip


def _floats3(x: tuple[float, float, float]) -> tuple[float, float, float]:
    return float(x[0]), float(x[1]), float(x[2])


_WARM = False


def warm_up() -> None:
    """Compile (or load from the disk cache) :func:`response_step` on tiny inputs, once per
    process (a no-op with the kernels off)."""
    global _WARM
    from gcs import kernel_config

    if _WARM or not kernel_config.enabled():
        return
    f1 = np.ones(1)
    frac = np.linspace(0.0, 1.0, 2)
    b1 = np.ones(1, np.bool_)
    pen = (np.zeros((1, 2, 2)), np.zeros((1, 2, 2, 2)))
    for prev in (None, np.ones((6, 1))):
        state = (np.zeros((1, 2, 2)), np.zeros((1, 2, 2, 2)), f1 * 0.0, f1, f1 * 20.0, f1 * 2.0,
                 f1 * 25.0, f1 * 0.0, f1 * 0.0)  # fmt: skip
        response_step(state, (1.0, f1, f1 * 21.0, b1), (True, 0.97, 10.0, (0.01, 0.1, 0.01),
                      (0.1, 0.1, 0.2)), (frac, frac, frac, frac), pen, 4.0, prev)  # fmt: skip
    _WARM = True
