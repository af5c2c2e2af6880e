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

from gcs.kernel_config import jit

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


def warm_up() -> None:
    """Compile (or load from the disk cache) the kernels on tiny inputs of the callers' types."""
    f1 = np.ones(1)
    track_predict(np.zeros((1, 5)), np.eye(5)[None], np.zeros(1, np.int64), f1, f1, f1, f1, f1,
                  2.0, (0.5, 10.0, 300.0, 45.0, 2.0, 3))  # fmt: skip
