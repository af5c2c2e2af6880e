"""The compiled fixes (gcs.pipeline.anlse_kernels) against the numpy reference they replace."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.pipeline import anlse_kernels, kernels, tracker
from gcs.pipeline.anlse import Anlse, AnlseResult, AssociatedBearings
from gcs.pipeline.bearings import bearing

pytestmark = pytest.mark.skipif(not kernels.enabled(), reason="STANDOFF_KERNELS=numpy")


def _batch(rng: np.random.Generator, n: int, j: int, sigma: float) -> AssociatedBearings:
    """N targets on the ground, each seen by J sensors (some padding), noisy bearings; one
    target with its sensors in line (the rays' closest approach) and one with a sensor's ray
    pointing away (an unusable pair)."""
    tgt = np.c_[rng.uniform(-3000, 3000, (n, 2)), np.zeros(n)]
    sens = np.concatenate(
        [rng.uniform(-6000, 6000, (n, j, 2)), rng.uniform(300, 1500, (n, j, 1))], -1
    )
    sens[0, :, 1] = tgt[0, 1]  # in line with target 0 (horizontal rays coincide)
    sens[0, :, 0] = tgt[0, 0] - 1000.0 * (1 + np.arange(j))
    az, el = bearing(sens, tgt[:, None, :])
    az = az + rng.normal(0.0, sigma, az.shape)
    el = el + rng.normal(0.0, sigma, el.shape)
    if n > 1:
        az[1, 0] += np.pi  # one ray points away from its target
    sig = np.full((n, j), sigma)
    sig[-1, 0] = np.nan  # a NaN sigma counts as 1 rad
    mask = rng.uniform(size=(n, j)) > 0.2
    mask[:, :2] = True
    if n > 2:
        mask[2, 1:] = False  # one bearing only: no estimate
    return AssociatedBearings(sens, az, el, sig, sig.copy(), mask)


def _same(got: AnlseResult, ref: AnlseResult, rtol: float = 1e-9) -> None:
    for f in ("position_m", "covariance_m2"):
        a, b = getattr(got, f), getattr(ref, f)
        assert np.array_equal(np.isnan(a), np.isnan(b)), f
        np.testing.assert_allclose(a, b, rtol=rtol, atol=1e-9, err_msg=f)
    np.testing.assert_array_equal(got.runs, ref.runs)
    np.testing.assert_array_equal(got.converged, ref.converged)
    assert got.iterations == ref.iterations


@pytest.mark.parametrize(
    "j, max_pairs, with_prior",
    [
        (4, None, False),
        (6, None, True),
        (12, 10, True),
        (12, 3, True),
        (12, 10, False),
        (5, 1, True),
    ],
)
def test_anlse_kernel_matches_reference(j: int, max_pairs: int | None, with_prior: bool) -> None:
    rng = np.random.default_rng(j * 7 + (max_pairs or 0))
    z = _batch(rng, 6, j, np.deg2rad(1.0))
    prior = None
    if with_prior:
        prior = np.c_[rng.uniform(-3000, 3000, (6, 2)), np.zeros(6)]
        prior[3] = np.nan  # a target without a prior: its first J' real sensors
    est = Anlse(max_pairs=max_pairs)
    got, ref = est(z, prior), est.reference(z, prior)
    assert np.isfinite(ref.position_m).all(axis=1).sum() >= 4  # the batch has real fixes
    assert np.isnan(ref.position_m[2]).all()
    _same(got, ref)


@pytest.mark.parametrize("eps_m, iterations", [(1e-9, 2), (0.0, 5), (1.0, 200), (1e-3, 20)])
def test_anlse_kernel_keeps_the_stopping_rules(eps_m: float, iterations: int) -> None:
    """Runs stopped by the cap (not converged), a zero tolerance, the far-divergence check (L_max
    rho > 1e6 m): counts and iterations as the batched numpy loop's."""
    rng = np.random.default_rng(5)
    z = _batch(rng, 5, 5, np.deg2rad(3.0))
    est = Anlse(eps_m=eps_m, max_iterations=iterations, rho_m=1e4)
    got, ref = est(z), est.reference(z)
    _same(got, ref)
    if iterations == 2:
        assert not ref.converged.any()


def test_the_stage_runs_the_kernels_where_enabled(monkeypatch: pytest.MonkeyPatch) -> None:
    """Anlse() and surface_fix call the kernels where enabled and the reference where not (a
    kernel never called could not fail the comparisons above)."""
    calls: list[str] = []
    for name in ("anlse", "surface_fix"):
        real = getattr(anlse_kernels, name)

        def spy(*a: object, _real: object = real, _name: str = name) -> object:
            calls.append(_name)
            return _real(*a)  # type: ignore[operator]

        monkeypatch.setattr(anlse_kernels, name, spy)
    z = _batch(np.random.default_rng(9), 4, 5, np.deg2rad(1.0))
    fix = Anlse()(z).position_m
    tracker.surface_fix(z, fix, np.zeros(4), 10.0)
    assert calls == ["anlse", "surface_fix"]
    before = kernels.use_kernels(False)
    try:
        Anlse()(z)
        tracker.surface_fix(z, fix, np.zeros(4), 10.0)
    finally:
        kernels.use_kernels(before)
    assert calls == ["anlse", "surface_fix"]


@pytest.mark.parametrize("sigma_deg", [0.3, 1.0, 4.0])
def test_surface_fix_kernel_matches_reference(sigma_deg: float) -> None:
    rng = np.random.default_rng(int(sigma_deg * 10))
    z = _batch(rng, 6, 5, np.deg2rad(sigma_deg))
    res = Anlse().reference(z)
    fix = res.position_m + rng.normal(0.0, 200.0, res.position_m.shape)  # start off the fix
    surface = rng.uniform(-20.0, 20.0, 6)
    ref = tracker.surface_fix_reference(z, fix, surface, 10.0)
    got = tracker.surface_fix(z, fix, surface, 10.0)
    assert np.isfinite(ref[0]).all(axis=1).sum() >= 4
    # the rows iterate together until all have stopped, so a row that has converged takes
    # further sub-micrometre steps whose acceptance (cost not raised) is decided by rounding:
    # the points agree to a few micrometres, their covariances to 1e-8 relative (measured
    # 1.1e-5 m on a 4 deg fix whose cost is flat, 2.3e-9), not to the last bit; on the recorded
    # closed-loop fixes (4x2, paper-4uav, large-12uav) all three agreed within 3e-13
    tol = (dict(atol=1e-4, rtol=1e-8), dict(rtol=1e-7, atol=1e-9), dict(rtol=1e-8, atol=1e-12))
    for a, b, t in zip(got, ref, tol, strict=True):
        assert np.array_equal(np.isnan(a), np.isnan(b))
        np.testing.assert_allclose(a, b, **t)  # type: ignore[arg-type]
    # one iteration (before any row has converged): the same to rounding
    for a, b in zip(
        tracker.surface_fix(z, fix, surface, 10.0, iterations=1),
        tracker.surface_fix_reference(z, fix, surface, 10.0, iterations=1),
        strict=True,
    ):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)
