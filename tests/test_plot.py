"""The figures render to non-blank PNGs, also with NaN-heavy estimates."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread
from numpy.typing import NDArray

from gcs.metrics import RunLog
from gcs.mission import HardThreat, SoftThreat
from gcs.plot import plot_bench, plot_errors, plot_trajectories
from gcs.threats import ThreatMap

FloatArray = NDArray[np.float64]

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def synthetic_log(nan_fraction: float = 0.1, seed: int = 0) -> RunLog:
    rng = np.random.default_rng(seed)
    k, s, n = 120, 4, 2
    t = np.arange(k, dtype=np.float64) * 3.0
    tgt = np.zeros((k, n, 3))
    tgt[:, 0, 0] = 3000.0 + 20.0 * t
    tgt[:, 0, 1] = 17000.0 - 8.0 * t
    tgt[:, 1, 0] = 0.0 + 15.0 * t
    tgt[:, 1, 1] = 4000.0 + 10.0 * t
    uav = np.zeros((k, s, 3))
    for i in range(s):
        a = 0.02 * t + i * math.pi / 2
        uav[:, i, :2] = tgt[:, i % n, :2] + 500.0 * np.stack([np.cos(a), np.sin(a)], -1)
        uav[:, i, 2] = 500.0 + 250.0 * i
    est = tgt + rng.normal(scale=30.0, size=tgt.shape)
    est[rng.random((k, n)) < nan_fraction] = np.nan
    pred = np.vstack([np.full((1, n, 3), np.nan), est[:-1]])
    return RunLog(
        time_s=t,
        uav_position_m=uav,
        uav_heading_rad=np.zeros((k, s)),
        uav_speed_mps=np.full((k, s), 30.0),
        target_true_m=tgt,
        target_estimate_m=est,
        target_predicted_m=pred,
        assignment=np.tile(np.arange(s) % n, (k, 1)),
        case=np.full((k, s), 4),
        n_sensors=np.full((k, n), 2),
        detected=np.ones((k, s, n), bool),
        soft_threat=np.zeros((k, s)),
        g_th=1.0,
        hard_incursion=np.zeros((k, s), bool),
        standoff_m=500.0,
        true_trajectories=False,
    )


def threat_map() -> ThreatMap:
    hard = (
        HardThreat("hill", (5000.0, 12000.0, 0.0), (1500.0, 800.0, 1200.0), yaw_rad=0.5),
        HardThreat("ridge", (2000.0, 8000.0, 0.0), (700.0, 700.0, 600.0)),
    )
    soft = (
        SoftThreat("sam1", (6000.0, 6000.0), np.diag([1.0e6, 2.0e6])),
        SoftThreat("sam2", (3000.0, 14000.0), np.array([[1.5e6, 3e5], [3e5, 1.0e6]]), 1.2),
    )
    return ThreatMap.build(hard, soft)


def assert_png_not_blank(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > 10_000
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert float(np.var(img[..., :3])) > 1e-3
    assert np.mean(np.all(img[..., :3] > 0.98, axis=-1)) < 0.99  # not (almost) all white


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """Every Figure the plot functions save, kept so a test can check what was drawn."""
    import gcs.plot as plot_module

    saved: list[Any] = []
    real = plot_module._save

    def keep(fig: Any, path: Any) -> None:
        saved.append(fig)
        real(fig, path)

    monkeypatch.setattr(plot_module, "_save", keep)
    return saved


def _lines_km(ax: Any) -> list[FloatArray]:
    return [np.column_stack([ln.get_xdata(), ln.get_ydata()]) for ln in ax.get_lines()]


def _drawn(lines: list[FloatArray], xy_km: FloatArray) -> bool:
    return any(ln.shape == xy_km.shape and np.allclose(ln, xy_km, equal_nan=True) for ln in lines)


@pytest.mark.parametrize("altitude", [None, 800.0])
def test_plot_trajectories_draws_every_path_and_threat(
    tmp_path: Path, altitude: float | None, figures: list[Any]
) -> None:
    p = tmp_path / "map.png"
    log, tm = synthetic_log(), threat_map()
    plot_trajectories(log, tm, str(p), title="test", uav_altitude_m=altitude)
    assert_png_not_blank(p)
    (fig,) = figures
    ax = fig.axes[0]
    lines = _lines_km(ax)
    for s in range(log.n_uavs):  # each UAV's path, in km
        assert _drawn(lines, log.uav_position_m[:, s, :2] / 1000.0), f"UAV {s + 1}"
    for n in range(log.n_targets):  # each target's true path and its estimates
        assert _drawn(lines, log.target_true_m[:, n, :2] / 1000.0), f"target {n + 1}"
        est = log.target_estimate_m[:, n, :2]
        assert _drawn(lines, est[np.isfinite(est).all(axis=1)] / 1000.0), f"estimates {n + 1}"
    # the hill and the ridge: filled sections, plus dashed footprints when drawn at altitude
    filled = [e for e in ax.patches if e.get_fill()]
    footprints = [e for e in ax.patches if not e.get_fill()]
    assert len(filled) == (2 if altitude is None else 1)  # the ridge (600 m) is below 800 m
    assert len(footprints) == (0 if altitude is None else 2)
    assert len(ax.collections) >= 2  # soft-threat contours and the bold G_TH line
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "UAV 1" in labels and "target 2 true" in labels
    assert ax.get_title() == "test" and ax.get_xlabel() == "x east (km)"


def test_plot_errors_draws_each_targets_error(tmp_path: Path, figures: list[Any]) -> None:
    p = tmp_path / "err.png"
    log = synthetic_log()
    plot_errors(log, p)
    assert_png_not_blank(p)
    (fig,) = figures
    assert len(fig.axes) == log.n_targets
    err = np.linalg.norm(log.target_estimate_m - log.target_true_m, axis=-1)
    for i, ax in enumerate(fig.axes):
        y = np.asarray(ax.get_lines()[0].get_ydata(), float)
        np.testing.assert_allclose(y, err[:, i], equal_nan=True)
        ok = np.isfinite(err[:, i])
        rmse = float(np.sqrt(np.mean(err[ok, i] ** 2)))
        assert ax.get_title().startswith(f"target {i + 1}: RMSE {rmse:.0f} m")


def test_nan_heavy_and_empty_estimates_do_not_crash(tmp_path: Path, figures: list[Any]) -> None:
    log = synthetic_log(nan_fraction=0.95)
    log.target_estimate_m[:, 1] = np.nan  # one target never estimated
    plot_trajectories(log, threat_map(), tmp_path / "map.png")
    plot_errors(log, tmp_path / "err.png")
    assert_png_not_blank(tmp_path / "map.png")
    assert_png_not_blank(tmp_path / "err.png")
    err_fig = figures[-1]
    assert err_fig.axes[1].get_title() == "target 2: no estimate"
    # the never-estimated target's missing steps are all marked along the bottom
    marks = err_fig.axes[1].get_lines()[-1]
    assert len(marks.get_xdata()) == log.n_steps


def test_no_threats(tmp_path: Path, figures: list[Any]) -> None:
    p = tmp_path / "bare.png"
    plot_trajectories(synthetic_log(), ThreatMap.build((), ()), p)
    assert_png_not_blank(p)
    ax = figures[0].axes[0]
    assert not ax.patches and not ax.collections  # nothing drawn for threats that are not there


def test_plot_bench_renders(tmp_path: Path) -> None:
    """The bench figure: stage shares per case and step time against fleet size."""
    stages = ("association", "anlse", "prediction", "allocation", "dummy_targets", "guidance")
    cases = [
        {
            "uavs": s,
            "targets": n,
            "step_ms_p50": 0.3 * s,
            "step_ms_p99": 0.4 * s,
            "stages": {st: (i + 1) * 0.01 * s for i, st in enumerate(stages)},
            "step_ms_p99_replay_min": 0.35 * s if s == 4 else None,
        }
        for s, n in ((4, 2), (16, 4), (64, 16), (256, 64))
    ]
    p = tmp_path / "bench.png"
    plot_bench(cases, p, {4: 2.0, 64: 50.0, 256: 250.0}, title="bench")
    assert_png_not_blank(p)


def test_large_fleet_map_fits_its_legend(tmp_path: Path) -> None:
    """64 UAVs and 16 targets: one legend entry per kind, so the layout fits (no warning)."""
    import warnings

    from gcs.tools.closed_loop import run_closed_loop
    from gcs.tools.scenarios import generated_mission

    m = generated_mission(64, 16, seed=0)
    log, _ = run_closed_loop(m, 1, noise_sigma_rad=np.deg2rad(1.0), steps=4)
    p = tmp_path / "big.png"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot_trajectories(log, ThreatMap.from_mission(m), p, "64x16")
    assert_png_not_blank(p)
