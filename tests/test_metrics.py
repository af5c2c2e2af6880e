"""Metrics on constructed logs with known answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gcs.metrics import (
    RunLog,
    aasd_deviation_rad,
    aasd_rad,
    aggregate,
    armse_m,
    asd_m,
    error_percentiles_m,
    hard_threat_incursions,
    incursion_events,
    min_separation_m,
    path_length_m,
    pttr,
    run_metrics,
    steps_above_gth,
    ttlr,
)

R_SF = 500.0


def make_log(uav_pos: np.ndarray, tgt: np.ndarray, assignment: np.ndarray, **kw: object) -> RunLog:
    """A log with the given (K, S, 3) UAV and (K, N, 3) target positions; the rest neutral."""
    k, s, _ = uav_pos.shape
    n = tgt.shape[1]
    base: dict[str, object] = dict(
        time_s=np.arange(k, dtype=np.float64) * 3.0,
        uav_position_m=uav_pos,
        uav_heading_rad=np.zeros((k, s)),
        uav_speed_mps=np.full((k, s), 30.0),
        target_true_m=tgt,
        target_estimate_m=tgt.copy(),
        target_predicted_m=tgt.copy(),
        assignment=assignment,
        case=np.full((k, s), 4),
        n_sensors=np.full((k, n), s),
        detected=np.ones((k, s, n), bool),
        soft_threat=np.zeros((k, s)),
        g_th=1.1,
        hard_incursion=np.zeros((k, s), bool),
        standoff_m=R_SF,
        true_trajectories=False,
    )
    base.update(kw)
    return RunLog(**base)  # type: ignore[arg-type]


def ring(k: int, az_deg: list[float], alt: list[float], centre=(1000.0, 2000.0)) -> np.ndarray:
    """(K, S, 3): UAVs parked at R_sf from ``centre`` at the given azimuths and altitudes."""
    a = np.radians(az_deg)
    p = np.stack(
        [centre[0] + R_SF * np.cos(a), centre[1] + R_SF * np.sin(a), np.asarray(alt, float)], -1
    )
    return np.broadcast_to(p, (k, len(az_deg), 3)).copy()


def parked(az_deg: list[float], k: int = 10) -> RunLog:
    s = len(az_deg)
    alt = [500.0 + 250.0 * i for i in range(s)]
    tgt = np.broadcast_to(np.array([1000.0, 2000.0, 0.0]), (k, 1, 3)).copy()
    return make_log(ring(k, az_deg, alt), tgt, np.zeros((k, s), int))


def test_parked_at_standoff_gives_asd_rsf_and_pttr_one() -> None:
    log = parked([10.0, 100.0, 230.0])
    assert asd_m(log) == pytest.approx(R_SF, rel=1e-12)  # horizontal, whatever the altitude
    assert pttr(log) == 1.0


def test_pttr_threshold_and_unassigned() -> None:
    k = 4
    tgt = np.zeros((k, 1, 3))
    uav = np.zeros((k, 2, 3))
    uav[:, 0, 0] = [0.0, 1.8 * R_SF, 1.8 * R_SF + 1.0, 5000.0]  # in, in (boundary), out, out
    uav[:, 1, 0] = 100.0
    asg = np.zeros((k, 2), int)
    asg[:, 1] = [-1, -1, 0, 0]  # UAV 2 unallocated for two steps
    log = make_log(uav, tgt, asg)
    assert pttr(log) == pytest.approx((2 / 4 + 2 / 4) / 2)
    # ASD skips unallocated steps: UAV 2 -> 100
    asd1 = np.mean([0.0, 1.8 * R_SF, 1.8 * R_SF + 1.0, 5000.0])
    assert asd_m(log) == pytest.approx((asd1 + 100.0) / 2)


@pytest.mark.parametrize(
    ("az", "expected"),
    [
        ([0.0, 90.0], 0.0),
        ([350.0, 80.0], 0.0),  # across the wrap
        ([0.0, 270.0], 0.0),  # gap 270 = -90
        ([0.0, 180.0], math.pi / 2),
        ([30.0, 30.0], math.pi / 2),
        ([0.0, 120.0, 240.0], 0.0),
        ([15.0, 135.0, 255.0, 0.0][:3], 0.0),
        ([0.0, 90.0, 180.0, 270.0], 0.0),
    ],
)
def test_aasd_known_geometries(az: list[float], expected: float) -> None:
    assert aasd_rad(parked(az)) == pytest.approx(expected, abs=1e-12)


def test_aasd_three_uneven() -> None:
    # gaps 90, 90, 180 vs ideal 120: |-30|, |-30|, |60| -> mean 40 deg
    assert aasd_deviation_rad(np.radians([0.0, 90.0, 180.0])) == pytest.approx(math.radians(40.0))
    assert math.isnan(aasd_deviation_rad([1.0]))


def test_aasd_is_nan_with_single_followers() -> None:
    k = 3
    tgt = np.zeros((k, 2, 3))
    tgt[:, 1, 0] = 5000.0
    uav = ring(k, [0.0, 90.0], [500.0, 700.0], centre=(0.0, 0.0))
    log = make_log(uav, tgt, np.tile([0, 1], (k, 1)))
    assert math.isnan(aasd_rad(log))


def test_path_length_and_ttlr() -> None:
    k = 11
    uav = np.zeros((k, 2, 3))
    uav[:, 0, 0] = np.arange(k) * 30.0  # 300 m east
    uav[:, 1, 1] = np.arange(k) * 40.0  # 400 m north
    uav[:, 1, 2] = 1000.0
    tgt = np.zeros((k, 1, 3))
    log = make_log(uav, tgt, np.zeros((k, 2), int))
    assert path_length_m(log) == pytest.approx(700.0)
    half_uav = uav.copy()
    half_uav[:, :, :2] *= 0.5
    half = make_log(half_uav, tgt, np.zeros((k, 2), int))
    assert path_length_m(half) == pytest.approx(350.0)
    assert ttlr(log, log) == pytest.approx(1.0)
    assert ttlr([log], [half]) == pytest.approx(2.0)
    assert ttlr([log, half], [half, half], paired=True) == pytest.approx(1.5)
    assert ttlr([log, half], [half]) == pytest.approx(525.0 / 350.0)


def test_incursions_counted() -> None:
    k = 8
    log = parked([0.0, 90.0], k=k)
    h = np.zeros((k, 2), bool)
    h[2:4, 0] = True  # one entry, two samples
    h[6, 0] = True  # second entry
    h[0, 1] = True  # starts inside: an entry
    log.hard_incursion = h
    assert hard_threat_incursions(log) == 4
    assert incursion_events(log) == 3


def test_steps_above_gth_and_min_separation() -> None:
    k = 5
    log = parked([0.0, 90.0], k=k)
    g = np.zeros((k, 2))
    g[1, 0] = 1.1  # equal counts
    g[3, 1] = 2.0
    g[4, 1] = 1.0999
    log.soft_threat = g
    assert steps_above_gth(log) == 2
    # two UAVs 90 deg apart on the R_sf circle, 250 m apart vertically
    expected = math.hypot(R_SF * math.sqrt(2.0), 250.0)
    assert min_separation_m(log) == pytest.approx(expected)


def test_armse_and_percentiles() -> None:
    k = 4
    tgt = np.zeros((k, 2, 3))
    est = tgt.copy()
    est[:, 0, 0] = [3.0, 4.0, np.nan, 0.0]
    est[2, 0] = np.nan
    est[:, 0, 2] = [4.0, 3.0, np.nan, 0.0]  # 3-D errors 5, 5, -, 0
    est[:, 1] = np.nan  # never estimated
    log = make_log(
        np.zeros((k, 1, 3)) + [0, 0, 500.0], tgt, np.zeros((k, 1), int), target_estimate_m=est
    )
    a = armse_m(log)
    assert a[0] == pytest.approx(math.sqrt(50.0 / 3.0))
    assert math.isnan(a[1])
    pct = error_percentiles_m(log)
    assert pct[0, 0] == pytest.approx(5.0)
    assert np.all(np.isnan(pct[1]))


def test_save_load_round_trip(tmp_path) -> None:
    rng = np.random.default_rng(1)
    k, s, n = 7, 3, 2
    est = rng.normal(size=(k, n, 3))
    est[0] = np.nan
    log = make_log(
        rng.normal(size=(k, s, 3)),
        rng.normal(size=(k, n, 3)),
        rng.integers(-1, n, size=(k, s)),
        target_estimate_m=est,
        detected=rng.random((k, s, n)) > 0.5,
        hard_incursion=rng.random((k, s)) > 0.8,
        soft_threat=rng.random((k, s)),
        true_trajectories=True,
        g_th=0.9,
    )
    p = tmp_path / "run.log"  # no .npz suffix: saved exactly here
    log.save(p)
    back = RunLog.load(p)
    for name in log.__dataclass_fields__:
        a, b = getattr(log, name), getattr(back, name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape, name
            np.testing.assert_array_equal(a, b)
        else:
            assert type(a) is type(b) and a == b, name


def test_shape_validation() -> None:
    with pytest.raises(ValueError, match="assignment"):
        make_log(np.zeros((3, 2, 3)), np.zeros((3, 1, 3)), np.zeros((3, 3), int))


def test_run_metrics_and_aggregate_are_json() -> None:
    a = parked([0.0, 90.0])
    b = parked([0.0, 180.0])
    b.target_estimate_m[:] = np.nan
    rows = [run_metrics(x, np.radians(1.0), np.radians(1.0)) for x in (a, b)]
    ref = [run_metrics(a)]
    json.dumps(rows, allow_nan=False)
    assert rows[1]["armse_m"] == [None]
    row = aggregate(rows, ref, noise_deg=1.0, alpha=0.9)
    json.dumps(row, allow_nan=False)
    assert row["runs"] == 2 and row["noise_deg"] == 1.0 and row["alpha"] == 0.9
    assert row["armse_m"] == [0.0]  # the run without estimates is skipped
    assert row["aasd_rad"] == pytest.approx(math.pi / 4)
    assert row["asd_m"] == pytest.approx(R_SF)
    assert row["pttr"] == 1.0
    assert row["ttlr"] is None  # parked: zero reference length
    assert row["hard_threat_incursions"] == 0
    assert row["min_separation_m"] == pytest.approx(min(r["min_separation_m"] for r in rows))
    assert len(row["crb_m"]) == 1 and row["crb_m"][0] > 0.0
    for key in ("armse_median_m", "armse_p95_m", "steps_above_gth"):
        assert key in row


def test_standoff_error_aasd_on_station_and_horizontal_separation() -> None:
    """Two steps, one target at the origin, two followers: step 0 at 400 m and 700 m (errors 100
    and 200 m) 90 deg apart, step 1 one of them 2 km out (off station) and 30 deg apart; the
    followers at one point horizontally, 300 m apart vertically, at step 1."""
    from gcs.metrics import aasd_on_station_rad, min_horizontal_separation_m, standoff_error_m

    uav = np.array(
        [
            [[400.0, 0.0, 500.0], [0.0, 700.0, 800.0]],
            [[2000.0, 0.0, 500.0], [2000.0, 0.0, 800.0]],
        ]
    )
    uav[1, 1, :2] = [2000.0 * np.cos(np.radians(30)), 2000.0 * np.sin(np.radians(30))]
    uav[1, 0, :2] = [600.0, 0.0]
    tgt = np.zeros((2, 1, 3))
    log = make_log(uav, tgt, np.zeros((2, 2), np.int64))
    # UAV 0: |400-500|, |600-500| -> 100; UAV 1: |700-500|, |2000-500| -> 850; mean 475
    assert standoff_error_m(log) == pytest.approx(475.0)
    # only step 0 is on station (both within 900 m): deviation |90 - 90| = 0
    assert aasd_on_station_rad(log) == pytest.approx(0.0, abs=1e-12)
    assert aasd_rad(log) == pytest.approx(np.radians(60.0) / 2)
    assert min_horizontal_separation_m(log) == pytest.approx(np.hypot(400.0, 700.0), rel=1e-12)
    same = uav.copy()
    same[1, 1, :2] = same[1, 0, :2]
    assert min_horizontal_separation_m(make_log(same, tgt, np.zeros((2, 2), np.int64))) == 0.0
