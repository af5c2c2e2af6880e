"""The association stage's single compiled call (SequentialAssociator._fused, fusion_kernels.
association_all) against the general path (kernels stage by stage, scipy's assignment): every
field of the result equal, on scans with ambiguous detections (sensors left to the 2-D
assignment), clutter, malformed and empty scans, and the cases it hands back to the general
path."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.mission_file import load_mission
from gcs.pipeline import association, kernels
from gcs.pipeline.association import SequentialAssociator
from gcs.threats import ThreatMap
from gcs.types import BearingScan

pytestmark = pytest.mark.skipif(not kernels.enabled(), reason="STANDOFF_KERNELS=numpy")

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def threats() -> ThreatMap:
    return ThreatMap.from_mission(load_mission(ROOT / "missions" / "paper-4uav.yaml"))


def _equal(a: Any, b: Any) -> None:
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            _equal(getattr(a, f.name), getattr(b, f.name))
        return
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.shape == b.shape and a.dtype == b.dtype
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
        return
    assert a == b


def _case(seed: int) -> tuple[tuple[BearingScan, ...], dict[str, Any]]:
    """4 UAVs' scans of 3 targets, two of them close together (so that detections gate to
    both: the sensor's assignment is not forced), with noise, clutter and a bad detection."""
    rng = np.random.default_rng(seed)
    n_s, n_n = 4, 3
    sensor = np.column_stack([rng.normal(0.0, 4000.0, (n_s, 2)), rng.uniform(300.0, 1500.0, n_s)])
    pred = np.column_stack([rng.normal(0.0, 3000.0, (n_n, 2)), np.zeros(n_n)])
    pred[1, :2] = pred[0, :2] + rng.normal(0.0, 60.0, 2)  # a close pair
    scans = []
    for s in range(n_s):
        m = int(rng.integers(0, 5))
        d = pred[rng.integers(0, n_n, m)] - sensor[s]
        az = np.arctan2(d[:, 1], d[:, 0]) + rng.normal(0.0, 0.01, m)
        el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])) + rng.normal(0.0, 0.01, m)
        clutter = rng.random(m) < 0.25
        az[clutter] = rng.uniform(-np.pi, np.pi, int(clutter.sum()))
        sig = np.full(m, 0.01)
        if m and rng.random() < 0.3:
            sig[0] = 0.0  # an exact bearing: the sigma floor
        if m and rng.random() < 0.3:
            el[-1] = np.nan  # malformed: dropped and counted
        scans.append(BearingScan(s, 1.0, sensor[s].copy(), az, el, sig, sig.copy()))
    unc = rng.uniform(50.0, 600.0, n_n)
    cov = np.zeros((n_n, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = unc**2, (0.5 * unc) ** 2
    cov[:, 0, 1] = cov[:, 1, 0] = 0.2 * unc**2
    kw = dict(
        predicted_m=pred,
        predicted_unc_m=unc,
        r0_m=np.full(n_s, 8000.0),
        predicted_cov_m2=cov,
        clutter_density=None if seed % 2 else np.full(n_s, 0.005),
        p_detect=None if seed % 3 else np.where(rng.random(n_s) < 0.5, 0.9, np.nan),
    )
    return tuple(scans), kw


def _both(scans: tuple[BearingScan, ...], threats: ThreatMap, kw: dict[str, Any]) -> Any:
    a = SequentialAssociator()
    out = []
    for fused in (False, True):
        was = association.FUSED
        association.FUSED = fused
        try:
            out.append(
                a(
                    scans,
                    kw["predicted_m"],
                    kw["predicted_unc_m"],
                    kw["r0_m"],
                    threats,
                    predicted_cov_m2=kw["predicted_cov_m2"],
                    clutter_density=kw["clutter_density"],
                    p_detect=kw["p_detect"],
                )  # fmt: skip
            )
        finally:
            association.FUSED = was
    return out


def test_fused_association_is_the_general_path(threats: ThreatMap) -> None:
    solved = 0  # sensors whose assignment went to the solver
    for seed in range(60):
        scans, kw = _case(seed)
        ref, got = _both(scans, threats, kw)
        _equal(ref, got)
        sizes = [sc.azimuth_rad.size for sc in scans]
        solved += sum(n >= 2 for n in sizes)
    assert solved > 20


def test_solver_sensors_are_exercised(threats: ThreatMap, monkeypatch: Any) -> None:
    """The general path calls scipy's solver on these cases (some sensors are not forced),
    so the comparison above covers the compiled solver too."""
    calls = []
    real = association.linear_sum_assignment

    def spy(cost: Any) -> Any:
        calls.append(cost.shape)
        return real(cost)

    monkeypatch.setattr(association, "linear_sum_assignment", spy)
    for seed in range(60):
        scans, kw = _case(seed)
        _both(scans, threats, kw)
    assert len(calls) > 10


def test_handed_back_cases(threats: ThreatMap) -> None:
    """No well-formed detection, a scan at a non-finite position, unequal arrays: the general
    path's result (or its error)."""
    scans, kw = _case(3)
    empty = tuple(dataclasses.replace(sc, azimuth_rad=np.full(sc.azimuth_rad.size, np.nan))
                  for sc in scans)  # fmt: skip
    ref, got = _both(empty, threats, kw)
    _equal(ref, got)
    lost = (dataclasses.replace(scans[0], sensor_position_m=np.full(3, np.nan)), *scans[1:])
    ref, got = _both(lost, threats, kw)
    _equal(ref, got)
    assert got.dropped["malformed"] >= scans[0].azimuth_rad.size
    last = (*scans[:-1], dataclasses.replace(scans[-1], uav_index=-1))  # numpy's last UAV
    ref, got = _both(last, threats, kw)
    _equal(ref, got)
    beyond = (*scans[:-1], dataclasses.replace(scans[-1], uav_index=9))
    with pytest.raises(IndexError):
        _both(beyond, threats, kw)
    bad = (dataclasses.replace(scans[1], elevation_rad=np.zeros(7)), *scans[1:])
    with pytest.raises(ValueError, match="differ in length"):
        _both(bad, threats, kw)


def test_pipeline_warms_the_fused_kernels_up() -> None:
    """After Pipeline() the closed loop adds no specialisation of the fused association or
    response kernel (each is compiled or loaded once, before the first step)."""
    import math

    from gcs.pipeline import fusion_kernels, response_kernels
    from gcs.pipeline.pipeline import Pipeline
    from gcs.tools.closed_loop import run_closed_loop

    mission = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    Pipeline(mission)
    dispatchers: list[Any] = [fusion_kernels._association_all, response_kernels._response_step]
    before = [len(d.signatures) for d in dispatchers]
    assert all(n >= 1 for n in before)
    run_closed_loop(mission, 0, noise_sigma_rad=math.radians(1.0), steps=40)
    assert [len(d.signatures) for d in dispatchers] == before
