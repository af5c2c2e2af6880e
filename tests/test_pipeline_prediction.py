"""Second-order trajectory approximation (Sec. III-C, eq. 22-27) and its product changes.

Frame: local ENU metres, seconds of mission time.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs.pipeline.prediction import QuadraticPredictor, TrackHistory

P0 = np.array([1000.0, -400.0, 0.0])
V0 = np.array([12.0, 5.0, 0.0])
A0 = np.array([-0.15, 0.1, 0.0])
DT = 3.0


def _quad(t: float | np.ndarray, t0: float = 0.0) -> np.ndarray:
    tau = np.asarray(t, float)[..., None] - t0
    return P0 + V0 * tau + 0.5 * A0 * tau**2


def _history(times: np.ndarray, positions: np.ndarray, pred: QuadraticPredictor, n_tgt: int = 1):
    hist = TrackHistory.start(np.zeros((n_tgt, 3)), pred.window)
    for t, p in zip(times, positions, strict=True):
        hist = pred.update(hist, float(t), np.atleast_2d(p), np.full(n_tgt, 10.0))
    return hist


def test_quadratic_fit_recovers_p0_v0_a0() -> None:
    """Eq. 22-25: least squares on an exact quadratic returns its p0, v0, a0 about the newest
    sample (tau centred there), horizontally; z is the window mean (surface targets)."""
    pred = QuadraticPredictor()
    times = np.arange(0.0, 20 * DT, DT)  # more samples than the window: the ring keeps L = 15
    pos = _quad(times)
    pos[:, 2] = 5.0 + np.arange(times.size) % 3  # height noise the fit must not follow
    hist = _history(times, pos, pred)
    t_ref, p0, v0, a0, resid = pred.fit(hist)
    t_new = times[-1]
    assert t_ref[0] == t_new
    np.testing.assert_allclose(p0[0, :2], _quad(t_new)[:2], atol=1e-6)
    np.testing.assert_allclose(v0[0, :2], (V0 + A0 * t_new)[:2], atol=1e-7)
    np.testing.assert_allclose(a0[0, :2], A0[:2], atol=1e-9)
    assert resid[0] < 1e-6
    # z pinned to the mean height of the L samples in the window, no vertical rate
    assert p0[0, 2] == pytest.approx(pos[-pred.window :, 2].mean())
    assert v0[0, 2] == 0.0 and a0[0, 2] == 0.0


def test_prediction_at_next_step_equals_the_quadratic() -> None:
    """Eq. 26-27: a target seen now is predicted at t_{k+1} by the fitted quadratic and its
    derivative."""
    pred = QuadraticPredictor()
    times = np.arange(0.0, 10 * DT, DT)
    hist = _history(times, _quad(times), pred)
    t_k = times[-1]
    out = pred.predict(hist, t_k, t_k + DT)
    assert out.seen_recently[0]
    np.testing.assert_allclose(out.position_m[0, :2], _quad(t_k + DT)[:2], atol=1e-6)
    np.testing.assert_allclose(out.velocity_mps[0, :2], (V0 + A0 * (t_k + DT))[:2], atol=1e-7)
    assert out.velocity_mps[0, 2] == 0.0
    v = out.velocity_mps[0]
    assert out.heading_rad[0] == pytest.approx(np.arctan2(v[1], v[0]))


def test_one_sample_fits_a_constant() -> None:
    """Fewer than three samples: one sample gives p0 with v0 = a0 = 0 (a constant)."""
    pred = QuadraticPredictor()
    hist = _history(np.array([6.0]), P0[None], pred)
    _, p0, v0, a0, _ = pred.fit(hist)
    np.testing.assert_allclose(p0[0], P0)
    assert not v0.any() and not a0.any()
    out = pred.predict(hist, 6.0, 9.0)
    np.testing.assert_allclose(out.position_m[0], P0)


def test_two_samples_fit_a_line() -> None:
    """Two samples: the line through them (a0 = 0), extrapolated to t_{k+1}."""
    pred = QuadraticPredictor()
    p_a, p_b = np.array([0.0, 0.0, 0.0]), np.array([30.0, -15.0, 0.0])
    hist = _history(np.array([0.0, 3.0]), np.stack([p_a, p_b]), pred)
    _, p0, v0, a0, _ = pred.fit(hist)
    np.testing.assert_allclose(p0[0], p_b, atol=1e-9)
    np.testing.assert_allclose(v0[0], [10.0, -5.0, 0.0], atol=1e-9)
    assert not a0.any()
    out = pred.predict(hist, 3.0, 6.0)
    np.testing.assert_allclose(out.position_m[0], [60.0, -30.0, 0.0], atol=1e-9)


def test_unseen_target_coasts_at_constant_velocity_and_uncertainty_grows() -> None:
    """Product change to eq. 26: not seen this step -> constant velocity from the last fit,
    no acceleration, and an uncertainty that grows with the time since the newest estimate."""
    pred = QuadraticPredictor()
    times = np.arange(0.0, 10 * DT, DT)
    hist = _history(times, _quad(times), pred)
    t_last = times[-1]
    _, p0, v0, _, _ = pred.fit(hist)
    seen = pred.predict(hist, t_last, t_last + DT)
    prev_unc = seen.uncertainty_m[0]
    for gap_steps in (1, 2, 5):
        t_k = t_last + gap_steps * DT
        out = pred.predict(hist, t_k, t_k + DT)
        assert not out.seen_recently[0]
        tau = t_k + DT - t_last
        np.testing.assert_allclose(out.position_m[0], p0[0] + v0[0] * tau, atol=1e-6)
        np.testing.assert_allclose(out.velocity_mps[0], v0[0], atol=1e-9)  # no acceleration
        # the quadratic would be elsewhere: the coast is really not the eq. 26 extrapolation
        assert np.linalg.norm(out.position_m[0, :2] - _quad(t_k + DT)[:2]) > 1.0
        assert out.uncertainty_m[0] > prev_unc
        prev_unc = out.uncertainty_m[0]


def test_coasting_speed_is_bounded() -> None:
    """A fast last fit does not make a hidden target run away: |v| <= speed_max while coasting."""
    pred = QuadraticPredictor(speed_max_mps=45.0)
    times = np.arange(0.0, 4 * DT, DT)
    pos = np.stack([np.array([100.0, 0.0, 0.0]) * t for t in times])  # 100 m/s
    hist = _history(times, pos, pred)
    t_k = times[-1] + 2 * DT
    out = pred.predict(hist, t_k, t_k + DT)
    assert np.linalg.norm(out.velocity_mps[0]) == pytest.approx(45.0)
    tau = t_k + DT - times[-1]
    np.testing.assert_allclose(out.position_m[0], pos[-1] + [45.0 * tau, 0.0, 0.0], atol=1e-6)


def test_stopped_target_heading_is_held() -> None:
    """Eq. 32 needs the target heading; a stopped target has none, so the last trusted one is
    kept (docs/method.md, "Departures": a stopped target keeps its heading)."""
    pred = QuadraticPredictor(stopped_speed_mps=2.0)
    times = np.arange(0.0, 6 * DT, DT)
    rng = np.random.default_rng(0)
    pos = np.array([500.0, 500.0, 0.0]) + np.c_[rng.normal(0.0, 0.3, (times.size, 2)), np.zeros(6)]
    hist = _history(times, pos, pred)
    hist = replace(hist, heading_rad=np.array([0.7]))
    out = pred.predict(hist, times[-1], times[-1] + DT)
    assert np.linalg.norm(out.velocity_mps[0]) < 2.0
    assert out.heading_rad[0] == 0.7
    # a moving target's heading is the velocity's, not the held one
    moving = _history(times, _quad(times), pred)
    moving = replace(moving, heading_rad=np.array([0.7]))
    out_m = pred.predict(moving, times[-1], times[-1] + DT)
    v = out_m.velocity_mps[0]
    assert out_m.heading_rad[0] == pytest.approx(np.arctan2(v[1], v[0]))


def test_never_estimated_target_uses_initial_position() -> None:
    """Targets known at mission start (Sec. III-A) are predicted at their rough start position."""
    pred = QuadraticPredictor()
    init = np.array([[3000.0, 17000.0, 0.0], [0.0, 4000.0, 0.0]])
    hist = TrackHistory.start(init, pred.window)
    out = pred.predict(hist, 0.0, DT)
    np.testing.assert_allclose(out.position_m, init)
    assert not out.velocity_mps.any()
    assert (out.uncertainty_m == pred.initial_uncertainty_m).all()
