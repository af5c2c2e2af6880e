"""False detections, the detection model and the field of regard: emulator, mission file, CLI."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs.mission import Mission
from gcs.mission_file import MissionError, load_mission
from gcs.threats import ThreatMap
from gcs.tools.evaluate import with_sensor
from gcs.tools.scenarios import uav_spec
from sim_vehicles.sensor import BearingSensorModel
from sim_vehicles.world import World

PAPER = Path(__file__).resolve().parent.parent / "missions" / "paper-4uav.yaml"


def _mission(**sensor: object) -> Mission:
    m = load_mission(PAPER, include_truth=True)
    return replace(m, uavs=tuple(replace(u, **sensor) for u in m.uavs))  # type: ignore[arg-type]


def _model(m: Mission, seed: int = 0) -> BearingSensorModel:
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)]
    return BearingSensorModel(
        m, ThreatMap.build((), ()), rngs[0], detection_rng=rngs[1], shuffle_rng=rngs[2],
        clutter_rng=rngs[3],
    )  # fmt: skip


def test_false_alarms_are_poisson_uniform_over_the_field_of_regard() -> None:
    m = _mission(false_alarms_per_scan=2.0, for_el_min_rad=-math.pi / 2, for_el_max_rad=0.0)
    sm = _model(m)
    uav = np.array([[0.0, 0.0, 1000.0]] * 4)
    far = np.array([[1e9, 0.0, 0.0], [0.0, 1e9, 0.0]])  # never detected (exp(-r / r0) ~ 0)
    counts, az, el = [], [], []
    for k in range(2000):
        scans, det = sm.scan(3.0 * k, uav, far)
        assert not det.any()
        counts += [sc.azimuth_rad.size for sc in scans]
        az += [a for sc in scans for a in sc.azimuth_rad]
        el += [e for sc in scans for e in sc.elevation_rad]
    c = np.array(counts)
    assert abs(c.mean() - 2.0) < 0.05 and abs(c.var() - 2.0) < 0.15  # Poisson: mean = var
    assert np.min(el) >= -math.pi / 2 and np.max(el) <= 0.0
    assert abs(np.mean(el) + math.pi / 4) < 0.02 and abs(np.mean(az)) < 0.05
    assert np.max(az) <= math.pi and np.min(az) > -math.pi


def test_constant_p_detect_and_field_of_regard() -> None:
    m = _mission(p_detect=0.3, max_range_m=5000.0)
    sm = _model(m)
    uav = np.array([[0.0, 0.0, 1000.0]] * 4)
    tgt = np.array([[2000.0, 0.0, 0.0], [8000.0, 0.0, 0.0]])  # inside / outside the range
    pd = sm.detection_probability(uav, tgt)
    np.testing.assert_allclose(pd[:, 0], 0.3)
    np.testing.assert_allclose(pd[:, 1], 0.0)
    dets = np.array([sm.scan(3.0 * k, uav, tgt)[1] for k in range(3000)])
    assert abs(dets[..., 0].mean() - 0.3) < 0.02 and not dets[..., 1].any()
    # elevation band: a sensor that looks only up sees no surface target
    up = _model(_mission(for_el_min_rad=0.1, for_el_max_rad=1.0))
    assert (up.detection_probability(uav, tgt[:1]) == 0.0).all()


def test_a_clutter_free_mission_draws_what_it_drew_before_clutter_existed() -> None:
    """The fourth (clutter) stream is untouched without false alarms: same scans as a model
    built without it; with false alarms the true detections are still all there."""
    m = _mission()
    a = _model(m)
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(0).spawn(3)]
    b = BearingSensorModel(
        m, ThreatMap.build((), ()), rngs[0], detection_rng=rngs[1], shuffle_rng=rngs[2]
    )
    uav = np.array([[0.0, 0.0, 1000.0], [500.0, 0, 800], [0, 900.0, 700], [1, 2, 600.0]])
    tgt = np.array([[2000.0, 100.0, 0.0], [300.0, 3000.0, 0.0]])
    for k in range(20):
        sa, _ = a.scan(3.0 * k, uav, tgt)
        sb, _ = b.scan(3.0 * k, uav, tgt)
        for x, y in zip(sa, sb, strict=True):
            np.testing.assert_array_equal(x.azimuth_rad, y.azimuth_rad)
    c = _model(_mission(false_alarms_per_scan=3.0))
    a2 = _model(m)
    for k in range(20):
        sc, dc = c.scan(3.0 * k, uav, tgt)
        s0, d0 = a2.scan(3.0 * k, uav, tgt)
        np.testing.assert_array_equal(dc, d0)
        for x, y in zip(sc, s0, strict=True):
            assert set(y.azimuth_rad.tolist()) <= set(x.azimuth_rad.tolist())


def test_world_scans_carry_clutter_without_identity() -> None:
    m = _mission(false_alarms_per_scan=4.0)
    w = World(m, seed=3, noise_sigma_rad=math.radians(1.0))
    inp = w.observe()
    n_det = sum(sc.azimuth_rad.size for sc in inp.scans)
    assert n_det > int(w.last_detected.sum())  # more detections than true ones
    assert all(sc.sigma_az_rad.size == sc.azimuth_rad.size for sc in inp.scans)


def _yaml_with(tmp_path: Path, **sensor: object) -> Path:
    raw = yaml.safe_load(PAPER.read_text())
    raw["fleet"]["defaults"]["sensor"].update(sensor)
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


def test_mission_file_sensor_keys(tmp_path: Path) -> None:
    m = load_mission(
        _yaml_with(
            tmp_path, false_alarms_per_scan=2.5, p_detect=0.7, for_el_min_deg=-80.0,
            for_el_max_deg=-5.0, max_range_km=12.0,
        )
    )  # fmt: skip
    u = m.uavs[0]
    assert u.false_alarms_per_scan == 2.5 and u.p_detect == 0.7
    assert math.isclose(u.for_el_min_rad, math.radians(-80.0))
    assert math.isclose(u.for_el_max_rad, math.radians(-5.0)) and u.max_range_m == 12000.0
    d = load_mission(PAPER).uavs[0]  # defaults: the paper's ideal sensor
    assert d.false_alarms_per_scan == 0.0 and d.p_detect is None and d.max_range_m == math.inf
    assert d.for_el_min_rad == -math.pi / 2 and d.for_el_max_rad == math.pi / 2
    # a generated UAV (scenarios.uav_spec) has the same defaults
    g = uav_spec("g", 1, (0.0, 0.0, 500.0), 0.0)
    assert g.false_alarms_per_scan == 0.0 and g.p_detect is None


@pytest.mark.parametrize(
    ("sensor", "expect"),
    [
        ({"p_detect": 1.5}, "sensor.p_detect: 1.5 is outside [0, 1]"),
        ({"false_alarms_per_scan": -1}, "sensor.false_alarms_per_scan: -1 is below 0"),
        ({"for_el_min_deg": 10, "for_el_max_deg": 0}, "expected for_el_min_deg < for_el_max_deg"),
        ({"for_el_max_deg": 100}, "sensor.for_el_max_deg: 100 is above 90"),
        ({"max_range_km": 0}, "sensor.max_range_km: 0 is not above 0"),
    ],
)
def test_mission_file_sensor_errors(tmp_path: Path, sensor: dict, expect: str) -> None:
    p = _yaml_with(tmp_path, **sensor)
    with pytest.raises(MissionError) as info:
        load_mission(p)
    assert str(info.value).startswith(f"{p}: fleet.defaults.sensor."), str(info.value)
    assert expect in str(info.value), str(info.value)


def test_evaluate_sensor_overrides() -> None:
    m = load_mission(PAPER, include_truth=True)
    m2 = with_sensor(m, 35.0, 2.0)
    assert all(u.r0_m == 35000.0 and u.false_alarms_per_scan == 2.0 for u in m2.uavs)
    assert with_sensor(m) is m
    with pytest.raises(ValueError, match="--r0-km"):
        with_sensor(m, 0.0)
    with pytest.raises(ValueError, match="--false-alarms"):
        with_sensor(m, None, -1.0)
