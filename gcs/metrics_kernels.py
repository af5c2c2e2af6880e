"""Compiled kernels (numba) for the evaluator's per-run metrics, numpy kept as the reference.

A grid of 600 paper-4uav runs spent about 0.12 s a run outside the closed loop, most of it in
two per-step Python loops over a run's 434 steps: the posterior CRB recursion
(:func:`gcs.crb.pcrb_for_log`, some 20 numpy calls on 5x5 matrices a step) and the AASD
deviations (:func:`gcs.metrics.aasd_per_target_rad`, :func:`gcs.metrics.aasd_on_station_rad`,
a sort and a few calls per step and target). The loops below do the same arithmetic per step.
The AASD deviations come out bit for bit (the azimuths are numpy's, computed before the call;
the means over steps stay numpy's); the PCRB's 5x5 products and inverses are summed in a fixed
order and solved by LAPACK where numpy's matmul calls BLAS, so it agrees to rounding
(tests/test_metrics_kernels.py).

``STANDOFF_KERNELS=numpy`` runs the numpy code instead (:mod:`gcs.kernel_config`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.kernel_config import jit

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


@jit
def _pcrb(
    t: FloatArray,
    uav: FloatArray,
    target: FloatArray,
    detected: BoolArray,
    w: FloatArray,
    d0: FloatArray,
    accel_psd: float,
    surface_sigma: float,
    surface_tau: float,
) -> FloatArray:
    k_n, s_n, n_n = detected.shape
    info = np.zeros((n_n, 5, 5))
    for n in range(n_n):
        for i in range(5):
            info[n, i, i] = 1.0 / d0[i] ** 2
    bound = np.full((k_n, n_n), np.nan)
    eye = np.eye(5)
    f = np.eye(5)
    q = np.zeros((5, 5))
    fp = np.empty((5, 5))
    m = np.empty((5, 5))
    acc = np.empty((3, 3))
    h = np.empty((s_n, 2, 3))
    use = np.empty(s_n, np.bool_)
    for i in range(k_n):
        if i > 0:
            dt = t[i] - t[i - 1]
            f[:] = eye
            f[0, 3] = dt
            f[1, 4] = dt
            q[:] = 0.0
            for a, b in ((0, 3), (1, 4)):
                q[a, a] = accel_psd * dt**3 / 3.0
                q[a, b] = accel_psd * dt**2 / 2.0
                q[b, a] = q[a, b]
                q[b, b] = accel_psd * dt
            decay = math.exp(-abs(dt) / surface_tau)
            f[2, 2] = decay
            q[2, 2] = surface_sigma**2 * (1.0 - decay * decay)
            for n in range(n_n):
                p = np.linalg.solve(info[n], eye)  # inv(info), numpy's way (gesv on I)
                for r in range(5):
                    for c in range(5):
                        x = 0.0
                        for k in range(5):
                            x += f[r, k] * p[k, c]
                        fp[r, c] = x
                for r in range(5):
                    for c in range(5):
                        x = 0.0
                        for k in range(5):
                            x += fp[r, k] * f[c, k]
                        m[r, c] = q[r, c] + x
                info[n] = np.linalg.solve(m, eye)
        for n in range(n_n):
            for s in range(s_n):
                dx = target[i, n, 0] - uav[i, s, 0]
                dy = target[i, n, 1] - uav[i, s, 1]
                dz = target[i, n, 2] - uav[i, s, 2]
                h2 = max(dx * dx + dy * dy, 1e-12)  # bearings.bearing_jacobian
                hh = math.sqrt(h2)
                r2 = h2 + dz * dz
                hr2 = hh * r2
                h[s, 0, 0] = -dy / h2
                h[s, 0, 1] = dx / h2
                h[s, 0, 2] = 0.0
                h[s, 1, 0] = -dx * dz / hr2
                h[s, 1, 1] = -dy * dz / hr2
                h[s, 1, 2] = hh / r2
                ok = detected[i, s, n]
                for a in range(2):
                    for c in range(3):
                        ok = ok and math.isfinite(h[s, a, c])
                use[s] = ok
            for r in range(3):
                for c in range(3):
                    x = 0.0
                    for s in range(s_n):
                        for a in range(2):
                            hr = h[s, a, r] if use[s] else 0.0
                            hc = h[s, a, c] if use[s] else 0.0
                            x += hr * w[s, a] * hc
                    acc[r, c] = x
            for r in range(3):
                for c in range(3):
                    info[n, r, c] += acc[r, c]
            cov = np.linalg.solve(info[n], eye)
            tr = cov[0, 0] + cov[1, 1] + cov[2, 2]
            bound[i, n] = math.sqrt(tr) if not tr < 0.0 else 0.0
    return bound


def pcrb_bounds(
    time_s: FloatArray,
    uav_position_m: FloatArray,
    target_true_m: FloatArray,
    detected: BoolArray,
    weights: FloatArray,
    initial_sigma: FloatArray,
    accel_psd: float,
    surface_sigma_m: float,
    surface_tau_s: float,
) -> FloatArray:
    """:func:`gcs.crb._pcrb_per_step_reference`'s recursion compiled: the per-step bound (K, N)
    (m) from the times (K,), UAV and true target positions (K, S, 3) / (K, N, 3), the true
    detections (K, S, N), the bearing weights 1 / sigma^2 (S, 2) and the prior sigmas (5,)."""
    c = np.ascontiguousarray
    kernel: Any = _pcrb
    return kernel(  # type: ignore[no-any-return]
        c(time_s, np.float64), c(uav_position_m, np.float64), c(target_true_m, np.float64),
        c(detected, np.bool_), c(weights, np.float64), c(initial_sigma, np.float64),
        float(accel_psd), float(surface_sigma_m), float(surface_tau_s),
    )  # fmt: skip


@jit
def _aasd_steps(
    assignment: IntArray,
    azimuth: FloatArray,
    too_far: BoolArray,
    n_targets: int,
) -> tuple[FloatArray, BoolArray, bool]:
    """Per step and target (K, N): metrics.aasd_deviation_rad of the followers' azimuths (NaN
    with fewer than 2), and whether every follower is on station (not ``too_far``)."""
    k_n, s_n = assignment.shape
    exact = True  # False: a step with 8 or more followers, or a NaN azimuth (see aasd_steps)
    dev = np.full((k_n, n_targets), np.nan)
    station = np.zeros((k_n, n_targets), np.bool_)
    phi = np.empty(s_n)
    two_pi = 2.0 * np.pi
    for k in range(k_n):
        for n in range(n_targets):
            m = 0
            near = True
            for s in range(s_n):
                if assignment[k, s] == n:
                    if azimuth[k, s] != azimuth[k, s]:
                        exact = False
                    x = azimuth[k, s] % two_pi  # np.mod (Python's float modulo)
                    j = m  # insertion: ascending, as np.sort
                    while j > 0 and phi[j - 1] > x:
                        phi[j] = phi[j - 1]
                        j -= 1
                    phi[j] = x
                    m += 1
                    if too_far[k, s]:
                        near = False
            if m < 2:
                continue
            station[k, n] = near
            if m == 2:
                g = phi[1] - phi[0]
                dev[k, n] = abs(min(g, two_pi - g) - np.pi / 2.0)
                continue
            if m >= 8:
                exact = False  # (numpy's mean sums 8 or more terms pairwise)
            ideal = two_pi / m
            tot = 0.0
            for i in range(m):
                gap = phi[i + 1] - phi[i] if i + 1 < m else two_pi - (phi[m - 1] - phi[0])
                tot = abs(gap - ideal) if i == 0 else tot + abs(gap - ideal)
            dev[k, n] = tot / m
    return dev, station, exact


def aasd_steps(
    assignment: IntArray, azimuth_rad: FloatArray, too_far: BoolArray, n_targets: int
) -> tuple[FloatArray, BoolArray, bool]:
    """The AASD deviation of each step and target (K, N) (NaN: fewer than 2 followers) and
    whether all its followers were on station, from the assignment (K, S), each UAV's azimuth
    from its target's true position (K, S) and whether it was beyond 1.8 R_sf of it (K, S).
    The third value is False where the result may differ from numpy's in the last bit (a step
    with 8 or more followers of one target, or a NaN azimuth): the caller then runs numpy's."""
    c = np.ascontiguousarray
    kernel: Any = _aasd_steps
    return kernel(  # type: ignore[no-any-return]
        c(assignment, np.int64),
        c(azimuth_rad, np.float64),
        c(too_far, np.bool_),
        int(n_targets),
    )
