"""The bearing measurement model h(p) of eq. 11 and its Jacobian, as the ground station uses it.

Frame: local ENU metres. Azimuth theta = atan2(dy, dx) counter-clockwise from +x (east), elevation
phi = atan2(dz, horizontal range), both radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


_FMAX = float(np.finfo(np.float64).max)


def nan_to_num(x: FloatArray | float, nan: float = 0.0) -> FloatArray:
    """``np.nan_to_num`` of a float64 array (NaN -> ``nan``, +-inf -> +-max float), same values.

    Three ufunc calls instead of numpy's general version (dtype checks, isposinf, isneginf,
    finfo): at a few UAVs the pipeline is bound by such per-call overhead.
    """
    a = np.asarray(x, dtype=float)
    return np.minimum(np.maximum(np.where(np.isnan(a), nan, a), -_FMAX), _FMAX)


def row_norm(x: FloatArray) -> FloatArray:
    """``np.linalg.norm(x, axis=-1)`` of a float array, the same arithmetic without its checks."""
    out: FloatArray = np.sqrt(np.add.reduce(x * x, axis=-1))
    return out


def wrap_pi(angle: FloatArray | float) -> FloatArray:
    """Wrap angles to (-pi, pi]."""
    a = np.asarray(angle, dtype=float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def bearing(sensor_m: FloatArray, point_m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Azimuth and elevation (eq. 11) of ``point_m`` seen from ``sensor_m``, both (..., 3)."""
    d = np.asarray(point_m, float) - np.asarray(sensor_m, float)
    horiz = np.hypot(d[..., 0], d[..., 1])
    return np.arctan2(d[..., 1], d[..., 0]), np.arctan2(d[..., 2], horiz)


def bearing_jacobian(sensor_m: FloatArray, point_m: FloatArray) -> FloatArray:
    """d(theta, phi)/d(point) (..., 2, 3) of eq. 11, rad/m, broadcast over leading axes."""
    d = np.asarray(point_m, float) - np.asarray(sensor_m, float)
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    h2 = np.maximum(dx * dx + dy * dy, 1e-12)
    h = np.sqrt(h2)
    r2 = h2 + dz * dz
    jac = np.zeros(d.shape[:-1] + (2, 3))
    jac[..., 0, 0] = -dy / h2
    jac[..., 0, 1] = dx / h2
    hr2 = h * r2
    jac[..., 1, 0] = -dx * dz / hr2
    jac[..., 1, 1] = -dy * dz / hr2
    jac[..., 1, 2] = h / r2
    return jac
