"""The one place where frames and angle conventions are converted.

Frames
------
* **Geodetic**: WGS-84 latitude/longitude in degrees, altitude in metres above the ellipsoid.
* **Local ENU** (the paper's and the pipeline's frame): metres about a :class:`GeodeticOrigin`,
  x = east, y = north, z = up, on the plane tangent to the ellipsoid at the origin.
* **Local NED** (MAVLink ``LOCAL_POSITION_NED``, ``vx/vy/vz`` of ``GLOBAL_POSITION_INT``):
  x = north, y = east, z = down.

Angles
------
* **Paper** heading/azimuth psi: radians, counter-clockwise from +x (east), wrapped to (-pi, pi].
* **Compass** heading / NED bearing: clockwise from north, wrapped to [0, 360) deg or [0, 2 pi) rad.
  The two are related by ``psi = pi/2 - compass``.

Naming: a function whose name ends in ``_deg`` takes and/or returns the *compass* side in
degrees (the paper side is always radians); the plain versions are radians on both sides.
Every function is vectorised: scalars or arrays broadcast and come back as ``float`` or arrays.
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.mission import GeodeticOrigin

FloatArray = NDArray[np.float64]

# WGS-84 defining constants
WGS84_A_M = 6378137.0  # semi-major axis
WGS84_F = 1.0 / 298.257223563  # flattening
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)  # semi-minor axis
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)  # second eccentricity squared

_TWO_PI = 2.0 * math.pi


def _out(x: FloatArray) -> float | FloatArray:
    """A 0-d result as a Python float, anything else as an array."""
    return float(x) if np.ndim(x) == 0 else x


# ---- angle wrapping ----------------------------------------------------------------------------
@overload
def wrap_pi(angle_rad: float) -> float: ...
@overload
def wrap_pi(angle_rad: ArrayLike) -> float | FloatArray: ...
def wrap_pi(angle_rad: ArrayLike) -> float | FloatArray:
    """Wrap radians into (-pi, pi]."""
    if type(angle_rad) is float:  # one Python float: the same operations without numpy
        r1 = math.pi - (math.pi - angle_rad) % _TWO_PI  # Python's % is np.mod for floats
        return r1 + _TWO_PI if r1 <= -math.pi else r1
    a = np.asarray(angle_rad, dtype=float)
    r = math.pi - np.mod(math.pi - a, _TWO_PI)
    r = np.where(r <= -math.pi, r + _TWO_PI, r)  # np.mod may round up to exactly 2 pi
    return _out(r)


@overload
def wrap_2pi(angle_rad: float) -> float: ...
@overload
def wrap_2pi(angle_rad: ArrayLike) -> float | FloatArray: ...
def wrap_2pi(angle_rad: ArrayLike) -> float | FloatArray:
    """Wrap radians into [0, 2 pi)."""
    if type(angle_rad) is float:
        r1 = angle_rad % _TWO_PI
        return r1 - _TWO_PI if r1 >= _TWO_PI else r1
    r = np.mod(np.asarray(angle_rad, dtype=float), _TWO_PI)
    return _out(np.where(r >= _TWO_PI, r - _TWO_PI, r))


@overload
def wrap_360(angle_deg: float) -> float: ...
@overload
def wrap_360(angle_deg: ArrayLike) -> float | FloatArray: ...
def wrap_360(angle_deg: ArrayLike) -> float | FloatArray:
    """Wrap degrees into [0, 360)."""
    if type(angle_deg) is float:
        r1 = angle_deg % 360.0
        return r1 - 360.0 if r1 >= 360.0 else r1
    r = np.mod(np.asarray(angle_deg, dtype=float), 360.0)
    return _out(np.where(r >= 360.0, r - 360.0, r))


# ---- headings and bearings ---------------------------------------------------------------------
@overload
def compass_to_paper(compass_rad: float) -> float: ...
@overload
def compass_to_paper(compass_rad: ArrayLike) -> float | FloatArray: ...
def compass_to_paper(compass_rad: ArrayLike) -> float | FloatArray:
    """Compass heading (rad, clockwise from north) -> paper psi (rad, CCW from east, (-pi, pi])."""
    if type(compass_rad) is float:
        return wrap_pi(0.5 * math.pi - compass_rad)
    return wrap_pi(0.5 * math.pi - np.asarray(compass_rad, dtype=float))


@overload
def paper_to_compass(psi_rad: float) -> float: ...
@overload
def paper_to_compass(psi_rad: ArrayLike) -> float | FloatArray: ...
def paper_to_compass(psi_rad: ArrayLike) -> float | FloatArray:
    """Paper psi (rad, CCW from east) -> compass heading (rad, clockwise from north, [0, 2 pi))."""
    if type(psi_rad) is float:
        return wrap_2pi(0.5 * math.pi - psi_rad)
    return wrap_2pi(0.5 * math.pi - np.asarray(psi_rad, dtype=float))


@overload
def compass_deg_to_paper(compass_deg: float) -> float: ...
@overload
def compass_deg_to_paper(compass_deg: ArrayLike) -> float | FloatArray: ...
def compass_deg_to_paper(compass_deg: ArrayLike) -> float | FloatArray:
    """Compass heading in degrees -> paper psi in radians, (-pi, pi]."""
    if type(compass_deg) is float:
        return wrap_pi(math.radians(90.0 - compass_deg))  # np.deg2rad: the same product
    return wrap_pi(np.deg2rad(90.0 - np.asarray(compass_deg, dtype=float)))


@overload
def paper_to_compass_deg(psi_rad: float) -> float: ...
@overload
def paper_to_compass_deg(psi_rad: ArrayLike) -> float | FloatArray: ...
def paper_to_compass_deg(psi_rad: ArrayLike) -> float | FloatArray:
    """Paper psi in radians -> compass heading in degrees, [0, 360)."""
    if type(psi_rad) is float:
        return wrap_360(90.0 - math.degrees(psi_rad))  # np.rad2deg: the same product
    return wrap_360(90.0 - np.rad2deg(np.asarray(psi_rad, dtype=float)))


# A sensor's azimuth reported as an NED bearing (clockwise from north) relates to the paper's
# azimuth theta (eq. 11, CCW from east) exactly as a heading does, so the compass conversions
# above serve both; elevation is the same in both.


# ---- vehicle state ------------------------------------------------------------------------------
def interpolate_state(
    p0: FloatArray, psi0: float, v0: float, p1: FloatArray, psi1: float, v1: float, f: float
) -> tuple[FloatArray, float, float]:
    """A vehicle's state the fraction ``f`` of the way from state 0 to state 1.

    Positions (ENU m) and speeds (m/s) are linear in f; the paper heading (rad) turns along the
    shorter arc, across +-pi when that is shorter, and is wrapped to (-pi, pi].
    """
    p = p0 + f * (p1 - p0)
    dpsi = float(wrap_pi(psi1 - psi0))
    return p, float(wrap_pi(psi0 + f * dpsi)), v0 + f * (v1 - v0)


# ---- vectors -----------------------------------------------------------------------------------
def ned_to_enu(v: ArrayLike) -> FloatArray:
    """NED vector(s) (..., 3) -> ENU: (n, e, d) -> (e, n, -d). Positions or velocities."""
    a = np.asarray(v, dtype=float)
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def enu_to_ned(v: ArrayLike) -> FloatArray:
    """ENU vector(s) (..., 3) -> NED: (e, n, u) -> (n, e, -u)."""
    a = np.asarray(v, dtype=float)
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


# ---- WGS-84 ------------------------------------------------------------------------------------
def geodetic_to_ecef(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """WGS-84 geodetic (deg, deg, m above the ellipsoid) -> ECEF (m), exact."""
    lat = np.deg2rad(np.asarray(lat_deg, dtype=float))
    lon = np.deg2rad(np.asarray(lon_deg, dtype=float))
    h = np.asarray(alt_m, dtype=float)
    sl, cl = np.sin(lat), np.cos(lat)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sl * sl)  # prime-vertical radius
    x = (n + h) * cl * np.cos(lon)
    y = (n + h) * cl * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * sl
    return x, y, z


def ecef_to_geodetic(
    x: ArrayLike, y: ArrayLike, z: ArrayLike, iterations: int = 4
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ECEF (m) -> WGS-84 geodetic (deg, deg, m), Bowring's iteration on the parametric latitude.

    One iteration is already millimetre-accurate for terrestrial heights; four reach the
    floating-point floor. The height uses h = p cos(lat) + z sin(lat) - a sqrt(1 - e^2 sin^2 lat),
    which is well conditioned at the poles and the equator alike.
    """
    xa = np.asarray(x, dtype=float)
    ya = np.asarray(y, dtype=float)
    za = np.asarray(z, dtype=float)
    p = np.hypot(xa, ya)
    lon = np.arctan2(ya, xa)
    beta = np.arctan2(za, (1.0 - WGS84_F) * p)
    lat = beta
    for _ in range(iterations):
        sb, cb = np.sin(beta), np.cos(beta)
        lat = np.arctan2(za + WGS84_EP2 * WGS84_B_M * sb**3, p - WGS84_E2 * WGS84_A_M * cb**3)
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
    sl = np.sin(lat)
    h = p * np.cos(lat) + za * sl - WGS84_A_M * np.sqrt(1.0 - WGS84_E2 * sl * sl)
    return np.rad2deg(lat), np.rad2deg(lon), h


class LocalFrame:
    """Local ENU tangent frame (x east, y north, z up; metres) about a WGS-84 origin.

    Exact geodetic -> ECEF -> ENU and back (no flat-earth approximation), vectorised: inputs
    broadcast against each other; 0-d results come back as Python floats.
    """

    def __init__(self, origin: GeodeticOrigin) -> None:
        self.origin = origin
        lat = math.radians(origin.lat_deg)
        lon = math.radians(origin.lon_deg)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        # rows: east, north, up unit vectors in ECEF
        self._rot: FloatArray = np.array(
            [[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]]
        )
        ox, oy, oz = geodetic_to_ecef(origin.lat_deg, origin.lon_deg, origin.alt_m)
        self._ecef0: FloatArray = np.array([float(ox), float(oy), float(oz)])
        # the same numbers as Python floats, for one point at a time (_scalar_to_enu)
        self._r = tuple(tuple(float(v) for v in row) for row in self._rot)
        self._o = (float(ox), float(oy), float(oz))

    @overload
    def to_enu(
        self, lat_deg: float, lon_deg: float, alt_m: float
    ) -> tuple[float, float, float]: ...
    @overload
    def to_enu(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
    ) -> tuple[float | FloatArray, float | FloatArray, float | FloatArray]: ...
    def to_enu(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
    ) -> tuple[float | FloatArray, float | FloatArray, float | FloatArray]:
        """WGS-84 (deg, deg, m above the ellipsoid) -> local ENU (x, y, z) in metres."""
        if type(lat_deg) is float and type(lon_deg) is float and type(alt_m) is float:
            return self._scalar_to_enu(lat_deg, lon_deg, alt_m)
        ex, ey, ez = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        d = np.stack(np.broadcast_arrays(ex, ey, ez), axis=-1) - self._ecef0
        enu = d @ self._rot.T
        return _out(enu[..., 0]), _out(enu[..., 1]), _out(enu[..., 2])

    @overload
    def to_geodetic(self, x: float, y: float, z: float) -> tuple[float, float, float]: ...
    @overload
    def to_geodetic(
        self, x: ArrayLike, y: ArrayLike, z: ArrayLike
    ) -> tuple[float | FloatArray, float | FloatArray, float | FloatArray]: ...
    def to_geodetic(
        self, x: ArrayLike, y: ArrayLike, z: ArrayLike
    ) -> tuple[float | FloatArray, float | FloatArray, float | FloatArray]:
        """Local ENU (m) -> WGS-84 (lat deg, lon deg, alt m above the ellipsoid)."""
        if type(x) is float and type(y) is float and type(z) is float:
            return self._scalar_to_geodetic(x, y, z)
        enu = np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, z))), -1)
        ecef = enu @ self._rot + self._ecef0
        lat, lon, h = ecef_to_geodetic(ecef[..., 0], ecef[..., 1], ecef[..., 2])
        return _out(lat), _out(lon), _out(h)

    # One point as Python floats: the same formulas as geodetic_to_ecef / ecef_to_geodetic and
    # the same rotation, in the math module instead of ~40 numpy calls on 0-d arrays (a daemon
    # converts every GLOBAL_POSITION_INT and every setpoint's altitude one at a time). They agree
    # with the array path to a few ulp (tests/test_frames.py).
    def _scalar_to_enu(
        self, lat_deg: float, lon_deg: float, h: float
    ) -> tuple[float, float, float]:
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sl, cl = math.sin(lat), math.cos(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * sl * sl)
        ox, oy, oz = self._o
        dx = (n + h) * cl * math.cos(lon) - ox
        dy = (n + h) * cl * math.sin(lon) - oy
        dz = (n * (1.0 - WGS84_E2) + h) * sl - oz
        (a, b, c), (d, e, f), (g, i, j) = self._r
        return a * dx + b * dy + c * dz, d * dx + e * dy + f * dz, g * dx + i * dy + j * dz

    def _scalar_to_geodetic(
        self, x: float, y: float, z: float, iterations: int = 4
    ) -> tuple[float, float, float]:
        (a, b, c), (d, e, f), (g, i, j) = self._r
        ox, oy, oz = self._o
        ex = x * a + y * d + z * g + ox
        ey = x * b + y * e + z * i + oy
        ez = x * c + y * f + z * j + oz
        p = math.hypot(ex, ey)
        lon = math.atan2(ey, ex)
        beta = math.atan2(ez, (1.0 - WGS84_F) * p)
        lat = beta
        for _ in range(iterations):
            sb, cb = math.sin(beta), math.cos(beta)
            lat = math.atan2(ez + WGS84_EP2 * WGS84_B_M * sb**3, p - WGS84_E2 * WGS84_A_M * cb**3)
            beta = math.atan2((1.0 - WGS84_F) * math.sin(lat), math.cos(lat))
        sl = math.sin(lat)
        hgt = p * math.cos(lat) + ez * sl - WGS84_A_M * math.sqrt(1.0 - WGS84_E2 * sl * sl)
        return math.degrees(lat), math.degrees(lon), hgt

    def to_enu_array(self, lla: ArrayLike) -> FloatArray:
        """(..., 3) array of (lat deg, lon deg, alt m) -> (..., 3) ENU metres."""
        a = np.asarray(lla, dtype=float)
        return np.stack(
            [np.asarray(c, float) for c in self.to_enu(a[..., 0], a[..., 1], a[..., 2])], -1
        )

    def to_geodetic_array(self, enu: ArrayLike) -> FloatArray:
        """(..., 3) ENU metres -> (..., 3) array of (lat deg, lon deg, alt m)."""
        a = np.asarray(enu, dtype=float)
        out = self.to_geodetic(a[..., 0], a[..., 1], a[..., 2])
        return np.stack([np.asarray(c, float) for c in out], -1)
