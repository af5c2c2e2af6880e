"""Data association by sequential 2-D assignment (Sec. III-A, eq. 12-14).

Reports carry no target identity: the order of detections within a scan means nothing.
Frame: local ENU metres; azimuth CCW from +x, elevation up.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.pipeline.association import SequentialAssociator
from gcs.pipeline.bearings import bearing
from gcs.threats import ThreatMap
from gcs.types import BearingScan

SENSORS = np.array(
    [
        [0.0, 0.0, 500.0],
        [6000.0, 500.0, 750.0],
        [5500.0, 7000.0, 1000.0],
        [-500.0, 6500.0, 1250.0],
        [3000.0, -2500.0, 1500.0],
    ]
)
TARGETS = np.array([[1000.0, 1500.0, 0.0], [4500.0, 2500.0, 0.0], [2500.0, 5500.0, 0.0]])
SIGMA = np.deg2rad(0.5)
NO_THREATS = ThreatMap.build((), ())


def _truth_bearings(n_sensors: int, n_targets: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Noisy (S, N) azimuth and elevation of every target from every sensor (eq. 11)."""
    rng = np.random.default_rng(seed)
    az, el = bearing(SENSORS[:n_sensors, None, :], TARGETS[None, :n_targets, :])
    return az + rng.normal(0, SIGMA, az.shape), el + rng.normal(0, SIGMA, el.shape)


def _scan(s: int, az: np.ndarray, el: np.ndarray, order: list[int]) -> BearingScan:
    a, e = az[s, order], el[s, order]
    return BearingScan(s, 0.0, SENSORS[s], a, e, np.full(a.size, SIGMA), np.full(a.size, SIGMA))


def _associate(scans: tuple[BearingScan, ...], n_sensors: int, n_targets: int):
    return SequentialAssociator()(
        scans,
        TARGETS[:n_targets].copy(),  # exact predictions p_hat(k|k-1)
        np.full(n_targets, 50.0),
        np.full(n_sensors, 70000.0),
        NO_THREATS,
    )


def _check_truth(res, az: np.ndarray, el: np.ndarray, expected: dict[int, set[int]]) -> None:
    """Every entry of target n's J-tuple is target n's own detection, from a sensor that saw it."""
    b = res.bearings
    for n, sensors in expected.items():
        got = set()
        for j in np.nonzero(b.mask[n])[0]:
            s = int(res.sensor_index[n, j])
            got.add(s)
            assert b.azimuth_rad[n, j] == az[s, n]
            assert b.elevation_rad[n, j] == el[s, n]
            np.testing.assert_array_equal(b.sensor_m[n, j], SENSORS[s])
        assert got == sensors, (n, got, sensors)
        assert b.count[n] == len(sensors)
    assert (res.sensor_index[~b.mask] == -1).all()


@settings(max_examples=60, deadline=None)
@given(data=st.data(), n_sensors=st.integers(3, 5), n_targets=st.integers(2, 3))
def test_assigns_every_detection_regardless_of_order(
    data: st.DataObject, n_sensors: int, n_targets: int
) -> None:
    """Eq. 13 solved sensor by sensor: shuffling the detections within each scan changes
    nothing; every detection goes to its true target."""
    az, el = _truth_bearings(n_sensors, n_targets, seed=data.draw(st.integers(0, 2**16)))
    perm = st.permutations(list(range(n_targets)))
    scans = tuple(_scan(s, az, el, data.draw(perm)) for s in range(n_sensors))
    res = _associate(scans, n_sensors, n_targets)
    _check_truth(res, az, el, {n: set(range(n_sensors)) for n in range(n_targets)})
    assert res.n_detections == n_sensors * n_targets
    assert res.n_unassociated == 0
    assert res.dropped == {"malformed": 0}


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_missed_detections_are_absent(data: st.DataObject) -> None:
    """The dummy "missed" measurement z_s0: a target a sensor did not see gets no entry from it,
    an empty scan contributes nothing, and the rest is still assigned correctly."""
    n_s, n_t = 5, 3
    az, el = _truth_bearings(n_s, n_t, seed=data.draw(st.integers(0, 2**16)))
    seen = {0: [0, 2], 1: [0, 1, 2], 2: [], 3: [1], 4: [0, 1, 2]}  # sensor -> targets it saw
    scans = tuple(_scan(s, az, el, data.draw(st.permutations(seen[s]))) for s in range(n_s))
    res = _associate(scans, n_s, n_t)
    expected = {n: {s for s, ts in seen.items() if n in ts} for n in range(n_t)}
    _check_truth(res, az, el, expected)
    assert not (res.sensor_index == 2).any()
    assert res.n_detections == sum(len(v) for v in seen.values())


def test_all_scans_empty() -> None:
    """No detections at all: every target has J = 0 (no estimate downstream)."""
    scans = tuple(
        BearingScan(s, 0.0, SENSORS[s], np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
        for s in range(3)
    )
    res = _associate(scans, 3, 3)
    assert res.bearings.mask.size == 0 or not res.bearings.mask.any()
    assert res.n_detections == 0


def test_clutter_far_from_every_target_is_not_associated() -> None:
    """A detection outside every target's gate is matched to none (n_unassociated)."""
    az, el = _truth_bearings(3, 2, seed=1)
    scans = list(_scan(s, az, el, [1, 0]) for s in range(3))
    s0 = scans[0]
    off = np.deg2rad(150.0)
    scans[0] = BearingScan(
        0,
        0.0,
        SENSORS[0],
        np.r_[s0.azimuth_rad, off],
        np.r_[s0.elevation_rad, -0.1],
        np.full(3, SIGMA),
        np.full(3, SIGMA),
    )
    res = _associate(tuple(scans), 3, 2)
    _check_truth(res, az, el, {0: {0, 1, 2}, 1: {0, 1, 2}})
    assert res.n_unassociated == 1


def test_malformed_detections_dropped_and_counted() -> None:
    """NaN / inf angles or sigmas, negative sigma and |elevation| > pi/2 are dropped and counted
    in dropped["malformed"]; a scan from a sensor with a NaN position is dropped whole."""
    n_s, n_t = 4, 3
    az, el = _truth_bearings(n_s, n_t, seed=9)
    scans = [_scan(s, az, el, [2, 0, 1]) for s in range(n_s)]
    s1 = scans[1]
    bad_az = np.array([np.nan, 0.3, 0.3, 0.3, 0.3, np.inf])
    bad_el = np.array([-0.1, np.nan, -0.1, -0.1, 2.0, -0.1])
    bad_sa = np.array([SIGMA, SIGMA, np.inf, -SIGMA, SIGMA, SIGMA])
    scans[1] = BearingScan(
        1,
        0.0,
        SENSORS[1],
        np.r_[bad_az[:3], s1.azimuth_rad, bad_az[3:]],
        np.r_[bad_el[:3], s1.elevation_rad, bad_el[3:]],
        np.r_[bad_sa[:3], s1.sigma_az_rad, bad_sa[3:]],
        np.r_[np.full(3, SIGMA), s1.sigma_el_rad, np.full(3, SIGMA)],
    )
    broken = scans[3]
    scans[3] = BearingScan(
        3,
        0.0,
        np.array([np.nan, 0.0, 500.0]),
        broken.azimuth_rad,
        broken.elevation_rad,
        broken.sigma_az_rad,
        broken.sigma_el_rad,
    )
    res = _associate(tuple(scans), n_s, n_t)
    assert res.dropped["malformed"] == 6 + 3
    assert res.n_detections == 3 * n_t
    _check_truth(res, az, el, {n: {0, 1, 2} for n in range(n_t)})
