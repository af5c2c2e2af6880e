"""gcs.frames: WGS-84 <-> local ENU, compass <-> paper angles, NED <-> ENU vectors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.frames import (
    LocalFrame,
    compass_deg_to_paper,
    compass_to_paper,
    ecef_to_geodetic,
    enu_to_ned,
    geodetic_to_ecef,
    interpolate_state,
    ned_to_enu,
    paper_to_compass,
    paper_to_compass_deg,
    wrap_pi,
)
from gcs.mission import GeodeticOrigin

ORIGIN = GeodeticOrigin(lat_deg=47.3977, lon_deg=8.5456, alt_m=488.0)
FRAME = LocalFrame(ORIGIN)


def fl(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


# ---- geodetic <-> ENU ----------------------------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(
    dlat=fl(-0.5, 0.5),
    dlon=fl(-0.5, 0.5),
    alt=fl(-500.0, 10_000.0),
)
def test_geodetic_round_trip_near(dlat: float, dlon: float, alt: float) -> None:
    lat, lon = ORIGIN.lat_deg + dlat, ORIGIN.lon_deg + dlon
    x, y, z = FRAME.to_enu(lat, lon, alt)
    lat2, lon2, alt2 = FRAME.to_geodetic(x, y, z)
    assert lat2 == pytest.approx(lat, abs=1e-9)
    assert lon2 == pytest.approx(lon, abs=1e-9)
    assert alt2 == pytest.approx(alt, abs=1e-4)


@settings(max_examples=300, deadline=None)
@given(
    lat=fl(-89.9, 89.9),
    lon=fl(-180.0, 180.0),
    alt=fl(-1000.0, 100_000.0),
)
def test_geodetic_round_trip_far(lat: float, lon: float, alt: float) -> None:
    x, y, z = FRAME.to_enu(lat, lon, alt)
    lat2, lon2, alt2 = FRAME.to_geodetic(x, y, z)
    assert lat2 == pytest.approx(lat, abs=1e-8)
    dlon = (float(lon2) - lon + 180.0) % 360.0 - 180.0
    assert dlon == pytest.approx(0.0, abs=1e-8)
    assert alt2 == pytest.approx(alt, abs=1e-3)


@settings(max_examples=300, deadline=None)
@given(
    x=fl(-50_000.0, 50_000.0),
    y=fl(-50_000.0, 50_000.0),
    z=fl(-500.0, 5_000.0),
)
def test_enu_round_trip(x: float, y: float, z: float) -> None:
    lat, lon, alt = FRAME.to_geodetic(x, y, z)
    x2, y2, z2 = FRAME.to_enu(lat, lon, alt)
    assert x2 == pytest.approx(x, abs=1e-5)
    assert y2 == pytest.approx(y, abs=1e-5)
    assert z2 == pytest.approx(z, abs=1e-5)


def test_origin_is_zero() -> None:
    x, y, z = FRAME.to_enu(ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m)
    assert (x, y, z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    assert isinstance(x, float)


def test_known_points() -> None:
    eq = LocalFrame(GeodeticOrigin(0.0, 0.0, 0.0))
    x, y, z = eq.to_enu(1.0, 0.0, 0.0)  # one degree of latitude north at the equator
    assert abs(x) < 1e-6
    # the meridian arc is 110 574 m; on the tangent plane that is ~ arc (1 - theta^2 / 6)
    assert y == pytest.approx(110_574.0 * (1.0 - math.radians(1.0) ** 2 / 6.0), abs=5.0)
    assert z < 0.0  # the surface drops below the tangent plane
    x, y, z = eq.to_enu(0.0, 0.001, 0.0)  # east of the origin is +x
    assert x == pytest.approx(111.319, abs=0.01)
    assert abs(y) < 1e-6
    # at 47.4 deg north, 1 deg of latitude is ~111.2 km north and longitude shrinks with cos(lat)
    x, y, _ = FRAME.to_enu(ORIGIN.lat_deg + 0.01, ORIGIN.lon_deg, ORIGIN.alt_m)
    assert abs(x) < 1e-3 and y == pytest.approx(1112.0, rel=2e-3)
    x, y, _ = FRAME.to_enu(ORIGIN.lat_deg, ORIGIN.lon_deg + 0.01, ORIGIN.alt_m)
    assert x == pytest.approx(1113.2 * math.cos(math.radians(ORIGIN.lat_deg)), rel=3e-3)
    assert abs(y) < 0.1  # only the curvature term (metres at most)
    _, _, z = FRAME.to_enu(ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m + 100.0)
    assert z == pytest.approx(100.0, abs=1e-6)


def test_ecef_known() -> None:
    x, y, z = geodetic_to_ecef(0.0, 0.0, 0.0)
    assert (float(x), float(y), float(z)) == pytest.approx((6378137.0, 0.0, 0.0))
    x, y, z = geodetic_to_ecef(90.0, 0.0, 0.0)
    assert float(z) == pytest.approx(6356752.314245, abs=1e-3)
    lat, _, h = ecef_to_geodetic(0.0, 0.0, 6356752.314245 + 10.0)
    assert float(lat) == pytest.approx(90.0) and float(h) == pytest.approx(10.0, abs=1e-6)


def test_vectorised() -> None:
    lat = ORIGIN.lat_deg + np.linspace(-0.1, 0.1, 7)
    lon = ORIGIN.lon_deg + np.linspace(0.1, -0.1, 7)
    x, y, z = FRAME.to_enu(lat, lon, 500.0)
    assert np.shape(x) == (7,)
    for i in range(7):
        xi, yi, zi = FRAME.to_enu(lat[i], lon[i], 500.0)
        assert np.asarray(x)[i] == pytest.approx(xi)
        assert np.asarray(y)[i] == pytest.approx(yi)
        assert np.asarray(z)[i] == pytest.approx(zi)
    enu = np.column_stack([x, y, z])
    back = FRAME.to_geodetic_array(enu)
    assert back.shape == (7, 3)
    np.testing.assert_allclose(back[:, 0], lat, atol=1e-10)
    np.testing.assert_allclose(FRAME.to_enu_array(back), enu, atol=1e-5)


# ---- headings ------------------------------------------------------------------------------------
def test_compass_known() -> None:
    assert compass_deg_to_paper(0.0) == pytest.approx(math.pi / 2)  # north
    assert compass_deg_to_paper(90.0) == pytest.approx(0.0)  # east
    assert compass_deg_to_paper(180.0) == pytest.approx(-math.pi / 2)  # south
    assert abs(compass_deg_to_paper(270.0)) == pytest.approx(math.pi)  # west, wraps
    assert compass_deg_to_paper(270.0) == pytest.approx(math.pi)  # (-pi, pi] picks +pi
    assert paper_to_compass_deg(math.pi / 2) == pytest.approx(0.0)
    assert paper_to_compass_deg(0.0) == pytest.approx(90.0)
    assert paper_to_compass_deg(math.pi) == pytest.approx(270.0)
    assert paper_to_compass_deg(-math.pi) == pytest.approx(270.0)
    assert paper_to_compass_deg(-math.pi / 2) == pytest.approx(180.0)
    assert paper_to_compass(0.0) == pytest.approx(math.pi / 2)
    assert compass_to_paper(math.pi) == pytest.approx(-math.pi / 2)
    # an NED bearing converts as a compass heading does
    assert compass_deg_to_paper(45.0) == pytest.approx(math.pi / 4)
    assert paper_to_compass_deg(3 * math.pi / 4) == pytest.approx(315.0)


@settings(max_examples=500, deadline=None)
@given(c=fl(-720.0, 720.0))
def test_compass_round_trip(c: float) -> None:
    psi = compass_deg_to_paper(c)
    assert -math.pi < psi <= math.pi
    back = paper_to_compass_deg(psi)
    assert 0.0 <= back < 360.0
    diff = (back - c + 180.0) % 360.0 - 180.0
    assert diff == pytest.approx(0.0, abs=1e-9)
    # the relation itself: psi = 90 deg - compass, on the circle
    assert math.cos(psi) == pytest.approx(math.sin(math.radians(c)), abs=1e-12)
    assert math.sin(psi) == pytest.approx(math.cos(math.radians(c)), abs=1e-12)


@settings(max_examples=500, deadline=None)
@given(psi=fl(-10.0, 10.0))
def test_paper_round_trip(psi: float) -> None:
    c = paper_to_compass(psi)
    assert 0.0 <= c < 2 * math.pi
    back = compass_to_paper(c)
    assert -math.pi < back <= math.pi
    assert wrap_pi(back - psi) == pytest.approx(0.0, abs=1e-9)


def test_wrap_pi() -> None:
    a = np.array([0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 2 * math.pi, -1e-18, 7.0])
    w = np.asarray(wrap_pi(a))
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    np.testing.assert_allclose(w[:6], [0.0, math.pi, math.pi, math.pi, math.pi, 0.0], atol=1e-12)
    assert w[7] == pytest.approx(7.0 - 2 * math.pi)
    assert isinstance(wrap_pi(1.0), float)


def test_vectorised_headings() -> None:
    c = np.array([0.0, 90.0, 180.0, 270.0])
    np.testing.assert_allclose(
        compass_deg_to_paper(c), [math.pi / 2, 0.0, -math.pi / 2, math.pi], atol=1e-12
    )


# ---- vectors -------------------------------------------------------------------------------------
def test_ned_enu() -> None:
    v_ned = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]])
    v_enu = ned_to_enu(v_ned)
    np.testing.assert_array_equal(v_enu, [[2.0, 1.0, -3.0], [5.0, -4.0, 6.0]])
    np.testing.assert_array_equal(enu_to_ned(v_enu), v_ned)
    # a velocity due north in NED is +y in ENU, and its course matches the compass heading
    v = ned_to_enu([10.0, 0.0, 0.0])
    assert math.atan2(v[1], v[0]) == pytest.approx(compass_deg_to_paper(0.0))


def test_interpolate_state_linear_and_shorter_heading_arc() -> None:
    """Position and speed linear in f; heading along the shorter arc, across +-pi."""
    p0, p1 = np.array([0.0, 100.0, 500.0]), np.array([40.0, -20.0, 520.0])
    p, psi, v = interpolate_state(p0, 0.2, 20.0, p1, 0.6, 30.0, 0.25)
    np.testing.assert_allclose(p, [10.0, 70.0, 505.0])
    assert psi == pytest.approx(0.3) and v == pytest.approx(22.5)
    # 170 deg -> -170 deg turns 20 deg through 180, not 340 deg back through 0
    _, psi, _ = interpolate_state(p0, np.deg2rad(170.0), 20.0, p1, np.deg2rad(-170.0), 20.0, 0.75)
    assert psi == pytest.approx(np.deg2rad(-175.0))
    _, psi, _ = interpolate_state(p0, np.deg2rad(170.0), 20.0, p1, np.deg2rad(-170.0), 20.0, 0.25)
    assert psi == pytest.approx(np.deg2rad(175.0))
    # the ends
    p, psi, v = interpolate_state(p0, 1.0, 20.0, p1, -1.0, 30.0, 1.0)
    np.testing.assert_allclose(p, p1)
    assert psi == pytest.approx(-1.0) and v == pytest.approx(30.0)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-89.5, 89.5),
    st.floats(-179.9, 179.9),
    st.floats(-30000, 30000),
    st.floats(-30000, 30000),
    st.floats(-500, 8000),
)
def test_one_point_as_floats_is_the_array_path(
    olat: float, olon: float, x: float, y: float, z: float
) -> None:
    """Python floats take the math-module path (issue 16: a daemon converts one point at a
    time), arrays the numpy one: the same numbers to a few ulp, both ways."""
    frame = LocalFrame(GeodeticOrigin(olat, olon, 300.0))
    lat, lon, h = frame.to_geodetic(x, y, z)
    assert all(type(v) is float for v in (lat, lon, h))
    ref = [float(v) for v in frame.to_geodetic(np.array(x), np.array(y), np.array(z))]
    assert lat == pytest.approx(ref[0], abs=1e-12)
    assert lon == pytest.approx(ref[1], abs=1e-12)
    assert h == pytest.approx(ref[2], abs=1e-8)  # ~1 ulp of the ECEF metres
    enu = frame.to_enu(lat, lon, h)
    assert all(type(v) is float for v in enu)
    ref_enu = [float(v) for v in frame.to_enu(np.array(lat), np.array(lon), np.array(h))]
    np.testing.assert_allclose(enu, ref_enu, rtol=0, atol=1e-9)
    np.testing.assert_allclose(enu, (x, y, z), rtol=0, atol=1e-6)


_EDGES = [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi, 180.0, 360.0, -360.0, 1e300]
_EDGES += [math.nan, math.inf, -math.inf, *(k * math.pi / 2 for k in range(-12, 13))]


@pytest.mark.parametrize(
    "name",
    [
        "wrap_pi",
        "wrap_2pi",
        "wrap_360",
        "compass_to_paper",
        "paper_to_compass",
        "compass_deg_to_paper",
        "paper_to_compass_deg",
    ],
)
def test_angle_of_one_python_float_is_the_numpy_one_bit_for_bit(name: str) -> None:
    """A Python float skips numpy (issue 16: the daemon turns one heading at a time) with the
    very same operations: equal to the 0-d array path bit for bit, signed zeros and NaN too."""
    import warnings

    import gcs.frames as frames

    f = getattr(frames, name)
    rng = np.random.default_rng(7)
    vals = [*rng.normal(0.0, 10.0, 3000), *rng.normal(0.0, 1e6, 300), *_EDGES]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy on inf
        for v in (float(x) for x in vals):
            got, ref = f(v), float(f(np.array(v)))
            assert type(got) is float
            assert np.array_equal(np.array(got), np.array(ref), equal_nan=True), (v, got, ref)
            assert math.copysign(1.0, got) == math.copysign(1.0, ref) or math.isnan(got)
