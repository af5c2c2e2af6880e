"""The response learner's fused update-and-model kernel (gcs.pipeline.response_kernels) against
the separate update and model kernels it replaces and the numpy reference: the grids, every
state field and the model after every step, bit for bit."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from gcs import kernel_config
from gcs.pipeline import response
from gcs.pipeline.response import ResponseLearner, ResponseModel, ResponseState, model_cache

N = 5
FIELDS = ("sse_h", "sse_v", "last_time_s", "last_heading_rad", "last_speed_mps",
          "cmd_heading_rad", "cmd_speed_mps", "samples_h", "samples_v")  # fmt: skip
MODEL = ("heading_tau_s", "lateral_accel_mps2", "speed_tau_s", "accel_up_mps2",
         "accel_down_mps2", "brake_accel_mps2")  # fmt: skip


def _fly(learner: ResponseLearner, poison: bool) -> list[tuple[ResponseState, ResponseModel]]:
    """Ten steps with invalid UAVs, missing commands, a telemetry gap, commands too small to
    learn from, UAVs that learn nothing for a while (their model carried) and, with
    ``poison``, a NaN planted in a grid (np.argmin's first-NaN rule)."""
    rng = np.random.default_rng(9)
    st = learner.start()
    psi, v = np.zeros(N), np.full(N, 25.0)
    out = []
    for k in range(10):
        valid = np.ones(N, bool)
        valid[1] = k % 3 != 0
        t = 3.0 * k + (20.0 if k == 6 else 0.0)  # a gap past max_gap_s
        heading = psi.copy()
        heading[2] = np.nan if k == 4 else heading[2]
        st = learner.update(st, t, heading, v, valid)
        if poison and k == 5:
            grid = st.sse_v.copy()
            grid[0, 1, 2, 3] = np.nan
            st = ResponseState(st.sse_h, grid, *(getattr(st, f) for f in FIELDS[2:]))
        out.append((st, learner.model(st)))
        cmd_h, cmd_v = psi + rng.normal(0, 0.6, N), v + rng.normal(0, 3.0, N)
        cmd_h[3], cmd_v[3] = np.nan, np.nan  # no command sent
        cmd_h[4] = psi[4] + 1e-4  # below min_heading_error_rad
        if k in (2, 3, 7):
            cmd_v[0] = v[0]  # UAV 0's speed learns nothing: its model is carried
        st = learner.sent(st, cmd_h, cmd_v)
        psi, v = psi + 0.5 * (cmd_h - psi), v + 0.4 * (cmd_v - v)
        psi[3], v[3] = 0.1 * k, 25.0
    return out


def _run(learner: ResponseLearner, kernels: bool, fused: bool, poison: bool) -> list[Any]:
    before = kernel_config.use_kernels(kernels)
    was = response.FUSED_MODEL
    response.FUSED_MODEL = fused
    try:
        return _fly(learner, poison)
    finally:
        response.FUSED_MODEL = was
        kernel_config.use_kernels(before)


def _identical(a: Any, b: Any) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert np.array_equal(a, b, equal_nan=True)
    assert np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("poison", [False, True])
@pytest.mark.parametrize("chi2", [4.0, 0.0])
@pytest.mark.parametrize("learn", [True, False])
def test_fused_update_and_model_are_the_separate_kernels(
    learn: bool, chi2: float, poison: bool
) -> None:
    rng = np.random.default_rng(3)
    learner = ResponseLearner(
        *(rng.uniform(0.5, 4.0, N) for _ in range(5)), learn=learn, brake_chi2=chi2
    )
    apart = _run(learner, True, False, poison)
    fused = _run(learner, True, True, poison)
    for (sa, ma), (sf, mf) in zip(apart, fused, strict=True):
        for name in FIELDS:
            _identical(getattr(sa, name), getattr(sf, name))
        for name in MODEL:
            _identical(getattr(ma, name), getattr(mf, name))
    # the fused path took its model from the cache, there on every state but the poisoned one
    assert sum(model_cache(s) is None for s, _ in fused) == (1 if poison else 0)
    if learn:
        assert (fused[-1][0].samples_v > 0).any()


def test_fused_model_is_the_numpy_reference() -> None:
    rng = np.random.default_rng(4)
    learner = ResponseLearner(*(rng.uniform(0.5, 4.0, N) for _ in range(5)))
    ref = _run(learner, False, False, False)
    fused = _run(learner, True, True, False)
    for (sr, mr), (sf, mf) in zip(ref, fused, strict=True):
        for name in ("sse_h", "sse_v"):  # (the numpy exp: to rounding, as the update kernel)
            np.testing.assert_allclose(getattr(sf, name), getattr(sr, name), rtol=1e-12)
        for name in MODEL:
            _identical(getattr(mr, name), getattr(mf, name))


def test_a_stale_cache_is_not_used() -> None:
    """A state whose grids were replaced after the update (not the arrays the cache was taken
    from) gets its model recomputed from the grids, not the cached one."""
    rng = np.random.default_rng(5)
    learner = ResponseLearner(*(rng.uniform(0.5, 4.0, N) for _ in range(5)))
    st, _ = _run(learner, True, True, False)[-1]
    cache = model_cache(st)
    assert cache is not None
    grid = st.sse_v.copy()
    grid[:, 7, 3, 11] = -1e6  # a new clear minimum everywhere
    moved = ResponseState(st.sse_h, grid, *(getattr(st, f) for f in FIELDS[2:]))
    object.__setattr__(moved, "_model_cache", cache)  # the old grids' cache, now stale
    got = learner.model(moved)
    np.testing.assert_array_equal(got.speed_tau_s, learner._g_tau_v[7])
    np.testing.assert_array_equal(got.accel_up_mps2, learner._g_acc[3])


def test_the_cache_is_no_state_field() -> None:
    """A checkpoint stores every field of the state as an array: the cache is none of them, and
    a state rebuilt from its fields (as a restore does) has none and learns on correctly."""
    import dataclasses

    rng = np.random.default_rng(6)
    learner = ResponseLearner(*(rng.uniform(0.5, 4.0, N) for _ in range(5)))
    st, model = _run(learner, True, True, False)[-1]
    assert model_cache(st) is not None
    assert [f.name for f in dataclasses.fields(st)] == list(FIELDS)
    restored = ResponseState(*(getattr(st, f).copy() for f in FIELDS))
    assert model_cache(restored) is None
    again = learner.model(restored)
    for name in MODEL:
        _identical(getattr(model, name), getattr(again, name))
