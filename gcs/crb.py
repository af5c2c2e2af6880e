"""Per-scan Cramer-Rao bound for bearing-only localisation of a stationary point target.

Measurement model (paper eq. 11), sensor j at s_j, target at p, d = p - s_j:
    theta_j = atan2(d_y, d_x)                          azimuth, CCW from +x, noise sigma_az
    phi_j   = atan2(d_z, sqrt(d_x^2 + d_y^2))          elevation, noise sigma_el
with independent zero-mean Gaussian noise. From one scan of J sensors at known positions the
Fisher information of p is FIM = sum_j H_j^T R_j^-1 H_j, H_j the 2x3 Jacobian of (theta_j, phi_j)
with respect to p and R_j = diag(sigma_az^2, sigma_el^2); the CRB is FIM^-1 (m^2). Any unbiased
estimator from that scan has E||p_hat - p||^2 >= trace(CRB), so the bound on the RMS 3-D
position error is sqrt(trace(CRB)) (m); the horizontal bound is sqrt(CRB_xx + CRB_yy).

The bound is "per scan": it ignores the motion model, so it is the right yardstick for a
single-scan estimator such as ANLSE (eq. 18-21), not for a filtered track.

The posterior (recursive) CRB (:func:`pcrb_for_log`, Tichavsky et al.'s recursion for a linear
motion model with additive noise) is the yardstick for a filtered track: state
x = [x, y, z, vx, vy], constant velocity with white acceleration (spectral density q per
horizontal axis, the tracker's model) and the height the surface plus a Gauss-Markov offset
(sd sigma_s, correlation time tau: F_zz = exp(-dt / tau), Q_zz = sigma_s^2 (1 - F_zz^2); the
known surface is an affine term, which changes no information),

    J_k = (Q + F J_{k-1}^-1 F^T)^-1 + sum_{j detecting at k} H_j^T R_j^-1 H_j

with H_j the bearing Jacobian at the TRUE position (zero on the velocity), J_0 the tracker's
initial information. sqrt of the position block's trace of J_k^-1 bounds the RMS 3-D error.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs import kernel_config, metrics_kernels
from gcs.pipeline.bearings import bearing_jacobian as pipeline_bearing_jacobian

FloatArray = NDArray[np.float64]


class RunGeometry(Protocol):
    """What the run-level bounds read of a run: :class:`gcs.metrics.RunLog` has these (a
    protocol, so that this module does not import the metrics that import it)."""

    time_s: FloatArray  # (K,) s
    uav_position_m: FloatArray  # (K, S, 3) ENU m
    target_true_m: FloatArray  # (K, N, 3) ENU m
    target_estimate_m: FloatArray  # (K, N, 3) ENU m, NaN where no estimate
    detected: NDArray[np.bool_]  # (K, S, N) sensor s truly detected target n


_RCOND = 1e-12  # FIM eigenvalue ratio below which the geometry is treated as singular


def bearing_jacobian(sensor_pos: ArrayLike, target: ArrayLike) -> FloatArray:
    """Jacobian of (azimuth, elevation) with respect to the target position.

    Args:
        sensor_pos: (..., J, 3) sensor positions, m.
        target: (..., 3) target position, m (broadcast against the sensor axis).
    Returns:
        (..., J, 2, 3), rad/m: row 0 d theta / d p, row 1 d phi / d p. NaN where a sensor is
        directly above/below the target (azimuth undefined) or coincides with it.
    """
    s = np.asarray(sensor_pos, float)
    p = np.asarray(target, float)[..., None, :]
    jac = pipeline_bearing_jacobian(s, p)  # the one measurement model (eq. 11)
    d = p - s
    jac[(d[..., 0] ** 2 + d[..., 1] ** 2) <= 0.0] = np.nan
    return jac


def fisher_information(
    sensor_pos: ArrayLike,
    target: ArrayLike,
    sigma_az: ArrayLike,
    sigma_el: ArrayLike,
    mask: ArrayLike | None = None,
) -> FloatArray:
    """FIM = sum_j mask_j H_j^T diag(sigma_az_j^-2, sigma_el_j^-2) H_j, (..., 3, 3) in 1/m^2.

    ``sigma_az`` / ``sigma_el`` (rad) are scalars or broadcast against (..., J); ``mask``
    (..., J) bool selects the sensors that measured (default: all). Masked-out or degenerate
    sensors (NaN Jacobian) contribute nothing.
    """
    h = bearing_jacobian(sensor_pos, target)  # (..., J, 2, 3)
    lead = h.shape[:-2]
    m = np.ones(lead, bool) if mask is None else np.broadcast_to(np.asarray(mask, bool), lead)
    saz = np.broadcast_to(np.asarray(sigma_az, float), lead)
    sel = np.broadcast_to(np.asarray(sigma_el, float), lead)
    use = m & np.all(np.isfinite(h), axis=(-2, -1))
    with np.errstate(divide="ignore"):
        w = np.stack([1.0 / saz**2, 1.0 / sel**2], axis=-1)  # (..., J, 2)
    w = np.where(use[..., None], w, 0.0)
    h0 = np.where(use[..., None, None], h, 0.0)
    return np.einsum("...jai,...ja,...jak->...ik", h0, w, h0)


def crb_covariance(
    sensor_pos: ArrayLike,
    target: ArrayLike,
    sigma_az: ArrayLike,
    sigma_el: ArrayLike,
    mask: ArrayLike | None = None,
) -> FloatArray:
    """CRB = FIM^-1, (..., 3, 3) in m^2; all NaN where fewer than 2 sensors or FIM singular.

    Arguments as :func:`fisher_information`.
    """
    h_shape = np.broadcast_shapes(
        np.shape(sensor_pos)[:-1], np.shape(target)[:-1] + (1,)
    )  # (..., J)
    m = np.ones(h_shape, bool) if mask is None else np.broadcast_to(np.asarray(mask, bool), h_shape)
    fim = fisher_information(sensor_pos, target, sigma_az, sigma_el, m)
    fim = 0.5 * (fim + np.swapaxes(fim, -1, -2))
    if not np.all(np.isfinite(fim)):  # infinite information (sigma 0): no meaningful bound
        fim = np.where(np.isfinite(fim), fim, np.nan)
    ok = np.all(np.isfinite(fim), axis=(-2, -1)) & (m.sum(axis=-1) >= 2)
    safe = np.where(ok[..., None, None], fim, np.eye(3))
    w, v = np.linalg.eigh(safe)
    ok &= w[..., 0] > _RCOND * np.maximum(w[..., -1], 0.0)
    ok &= w[..., 0] > 0.0
    winv = np.where(ok[..., None], 1.0 / np.where(w > 0.0, w, 1.0), np.nan)
    cov = np.einsum("...ij,...j,...kj->...ik", v, winv, v)
    return np.where(ok[..., None, None], cov, np.nan)


def crb_rms_m(
    sensor_pos: ArrayLike,
    target: ArrayLike,
    sigma_az: ArrayLike,
    sigma_el: ArrayLike,
    mask: ArrayLike | None = None,
    horizontal: bool = False,
) -> FloatArray:
    """Bound on the RMS position error (m) from one scan, shape (...).

    sqrt(trace(CRB)) (3-D), or sqrt(CRB_xx + CRB_yy) with ``horizontal=True``. NaN where fewer
    than 2 sensors are unmasked or the geometry is singular. Arguments as
    :func:`fisher_information`.
    """
    cov = crb_covariance(sensor_pos, target, sigma_az, sigma_el, mask)
    diag = np.diagonal(cov, axis1=-2, axis2=-1)
    tr = diag[..., :2].sum(axis=-1) if horizontal else diag.sum(axis=-1)
    return np.sqrt(tr)


def crb_for_log(
    log: RunGeometry,
    sigma_az: ArrayLike,
    sigma_el: ArrayLike,
    horizontal: bool = False,
    median: bool = False,
) -> FloatArray:
    """Per-target RMS (``median``: median) of the per-scan CRB over a run (m), shape (N,).

    For target n, with D_n the steps k at which at least 2 sensors truly detected it
    (``log.detected[k, :, n]``) and the pipeline produced an estimate (the steps ARMSE uses),
    and b_n(k) = :func:`crb_rms_m` of those sensors at
    ``log.uav_position_m[k]`` for the true position ``log.target_true_m[k, n]``:
    CRB_n = sqrt(mean_{k in D_n} b_n(k)^2), NaN if D_n is empty (or every bound is singular).
    It is the RMS counterpart of :func:`gcs.metrics.armse_m` (computed over the steps with an
    estimate, which are the steps with >= 2 associated detections). ``sigma_az`` / ``sigma_el``
    (rad) are scalars or per UAV (S,).
    """
    return _rms_or_median(*_crb_per_step(log, sigma_az, sigma_el, horizontal), median)


def _crb_per_step(
    log: RunGeometry, sigma_az: ArrayLike, sigma_el: ArrayLike, horizontal: bool
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`crb_for_log`'s per-step bounds (K, N) and the steps (K, N) it averages over."""
    pos = np.asarray(log.uav_position_m, float)  # (K, S, 3)
    k, s, n = log.detected.shape
    sensors = np.broadcast_to(pos[:, None, :, :], (k, n, s, 3))
    mask = np.swapaxes(np.asarray(log.detected, bool), 1, 2)  # (K, N, S)
    b = crb_rms_m(
        sensors, log.target_true_m, sigma_az, sigma_el, mask=mask, horizontal=horizontal
    )  # (K, N)
    # like for like with ARMSE: only the steps at which the pipeline produced an estimate
    estimated = np.all(np.isfinite(np.asarray(log.target_estimate_m, float)), axis=-1)  # (K, N)
    return b, np.isfinite(b) & estimated


def _rms_or_median(b: FloatArray, have: NDArray[np.bool_], median: bool) -> FloatArray:
    """Per target (column) RMS, or median, of the bounds ``b`` (K, N) over the steps ``have``."""
    n = b.shape[1]
    if median:
        return np.array(
            [np.median(b[have[:, j], j]) if have[:, j].any() else np.nan for j in range(n)]
        )
    cnt = have.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sqrt((np.where(have, b, 0.0) ** 2).sum(axis=0) / cnt)
    return np.where(cnt > 0, out, np.nan)


def bounds_for_log(
    log: RunGeometry, sigma_az: ArrayLike, sigma_el: ArrayLike
) -> dict[str, FloatArray]:
    """``crb_m``, ``crb_median_m``, ``pcrb_m`` and ``pcrb_median_m`` of a run at once: the
    values of :func:`crb_for_log` and :func:`pcrb_for_log` (RMS and median), each bound's
    per-step recursion run once instead of twice (the evaluator's per-run metrics)."""
    crb = _crb_per_step(log, sigma_az, sigma_el, False)
    pcrb = _pcrb_per_step(log, sigma_az, sigma_el)
    return {
        "crb_m": _rms_or_median(*crb, False),
        "crb_median_m": _rms_or_median(*crb, True),
        "pcrb_m": _rms_or_median(*pcrb, False),
        "pcrb_median_m": _rms_or_median(*pcrb, True),
    }


def pcrb_for_log(
    log: RunGeometry,
    sigma_az: ArrayLike,
    sigma_el: ArrayLike,
    *,
    accel_psd: float = 0.5,
    surface_sigma_m: float = 10.0,
    surface_tau_s: float = 300.0,
    initial_sigma_m: tuple[float, float, float] = (2000.0, 2000.0, 10.0),
    initial_speed_sigma_mps: float = 20.0,
    median: bool = False,
) -> FloatArray:
    """Per-target RMS (``median``: median) over a run of the posterior CRB (m), shape (N,).

    The recursion of the module docstring along the true trajectory with the sensors that truly
    detected the target (``log.detected``); the RMS is taken over the steps at which the pipeline
    produced an estimate (as :func:`gcs.metrics.armse_m`). Defaults are the tracker's model
    (:class:`gcs.pipeline.tracker.BearingTracker`). NaN where no step had an estimate.
    """
    bound, have = _pcrb_per_step(
        log, sigma_az, sigma_el, accel_psd, surface_sigma_m, surface_tau_s, initial_sigma_m,
        initial_speed_sigma_mps,
    )  # fmt: skip
    return _rms_or_median(bound, have, median)


def _bearing_weights(sigma_az: ArrayLike, sigma_el: ArrayLike, s: int) -> FloatArray:
    """(S, 2) information weights 1 / sigma^2 (rad^-2) of each sensor's azimuth and elevation
    (a sigma below 1e-6 rad counts as 1e-6)."""
    sa = np.broadcast_to(np.asarray(sigma_az, float), (s,))
    se = np.broadcast_to(np.asarray(sigma_el, float), (s,))
    with np.errstate(divide="ignore"):
        return np.stack([1.0 / np.maximum(sa, 1e-6) ** 2, 1.0 / np.maximum(se, 1e-6) ** 2], -1)


def _pcrb_per_step(
    log: RunGeometry,
    sigma_az: ArrayLike,
    sigma_el: ArrayLike,
    accel_psd: float = 0.5,
    surface_sigma_m: float = 10.0,
    surface_tau_s: float = 300.0,
    initial_sigma_m: tuple[float, float, float] = (2000.0, 2000.0, 10.0),
    initial_speed_sigma_mps: float = 20.0,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`pcrb_for_log`'s per-step bounds (K, N) and the steps (K, N) it averages over;
    the recursion compiled (:func:`gcs.metrics_kernels.pcrb_bounds`) where the kernels are
    enabled, else :func:`_pcrb_per_step_reference`."""
    if not kernel_config.enabled():
        return _pcrb_per_step_reference(
            log, sigma_az, sigma_el, accel_psd, surface_sigma_m, surface_tau_s, initial_sigma_m,
            initial_speed_sigma_mps,
        )  # fmt: skip
    k, s, n = log.detected.shape
    w = _bearing_weights(sigma_az, sigma_el, s)
    d0 = np.array([*initial_sigma_m, initial_speed_sigma_mps, initial_speed_sigma_mps])
    bound = metrics_kernels.pcrb_bounds(
        np.asarray(log.time_s, float).reshape(k), np.asarray(log.uav_position_m, float),
        np.asarray(log.target_true_m, float), np.asarray(log.detected, bool), w, d0,
        accel_psd, surface_sigma_m, surface_tau_s,
    )  # fmt: skip
    estimated = np.all(np.isfinite(np.asarray(log.target_estimate_m, float)), axis=-1)
    return bound, np.isfinite(bound) & estimated


def _pcrb_per_step_reference(
    log: RunGeometry,
    sigma_az: ArrayLike,
    sigma_el: ArrayLike,
    accel_psd: float = 0.5,
    surface_sigma_m: float = 10.0,
    surface_tau_s: float = 300.0,
    initial_sigma_m: tuple[float, float, float] = (2000.0, 2000.0, 10.0),
    initial_speed_sigma_mps: float = 20.0,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`_pcrb_per_step` in numpy (the reference the kernel is tested against)."""
    k, s, n = log.detected.shape
    t = np.asarray(log.time_s, float)
    w = _bearing_weights(sigma_az, sigma_el, s)
    info: FloatArray = np.zeros((n, 5, 5))
    d0 = np.array([*initial_sigma_m, initial_speed_sigma_mps, initial_speed_sigma_mps])
    info[:] = np.diag(1.0 / d0**2)
    bound = np.full((k, n), np.nan)
    for i in range(k):
        if i > 0:
            dt = t[i] - t[i - 1]
            f = np.eye(5)
            f[0, 3] = f[1, 4] = dt
            q = np.zeros((5, 5))
            for a, b in ((0, 3), (1, 4)):
                q[a, a] = accel_psd * dt**3 / 3.0
                q[a, b] = q[b, a] = accel_psd * dt**2 / 2.0
                q[b, b] = accel_psd * dt
            decay = np.exp(-abs(dt) / surface_tau_s)
            f[2, 2] = decay
            q[2, 2] = surface_sigma_m**2 * (1.0 - decay * decay)
            info = np.asarray(np.linalg.inv(q + f @ np.linalg.inv(info) @ f.T), float)
        h = bearing_jacobian(log.uav_position_m[i][None, :, :], log.target_true_m[i])  # (N,S,2,3)
        use = np.swapaxes(log.detected[i], 0, 1) & np.all(np.isfinite(h), axis=(-2, -1))
        h = np.where(use[..., None, None], h, 0.0)
        info[:, :3, :3] += np.einsum("nsai,sa,nsak->nik", h, w, h)
        cov = np.linalg.inv(info)
        bound[i] = np.sqrt(np.clip(np.trace(cov[:, :3, :3], axis1=1, axis2=2), 0.0, None))
    estimated = np.all(np.isfinite(np.asarray(log.target_estimate_m, float)), axis=-1)
    return bound, np.isfinite(bound) & estimated
