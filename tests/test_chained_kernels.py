"""The chained kernels (one compiled call where a stage made several) against the separate
kernels they chain: bit for bit, on random states near paper-4uav's hills and air defences.

- ``guidance_kernels.learned_front``: CaseGuidance.reachable, _look_ahead and _table1;
- ``guidance_kernels.learned_back``: closest_admissible and CaseGuidance.learned_command;
- ``fusion_kernels.association_core``: SequentialAssociator._costs and _forced;
- ``fusion_kernels.fuse_rows``: BearingTracker.step's fusion block as its numpy glue ran it
  around ``kernels.iekf_rows`` (guard, the manoeuvre's second pass, the NIS test).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.mission_file import load_mission
from gcs.pipeline import case_guidance as cg
from gcs.pipeline import fusion_kernels, guidance_kernels, kernels
from gcs.pipeline.association import _SIGMA_FLOOR_RAD, SequentialAssociator
from gcs.pipeline.case_guidance import CaseGuidance
from gcs.pipeline.response import _fractions
from gcs.threats import ThreatMap
from tests.test_guidance_kernels import _state

pytestmark = pytest.mark.skipif(not kernels.enabled(), reason="STANDOFF_KERNELS=numpy")

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def threats() -> ThreatMap:
    return ThreatMap.from_mission(load_mission(ROOT / "missions" / "paper-4uav.yaml"))


def _equal(a: Any, b: Any) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype
    assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f")


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("windy", [False, True])
def test_learned_front_and_back_are_the_separate_kernels(
    threats: ThreatMap, seed: int, windy: bool
) -> None:
    st = _state(threats, seed)
    g = CaseGuidance(alpha=0.8, g_th=0.5)  # a low G_TH: some look-ahead points trigger it
    p, psi, v, lim, model = st["p"], st["psi"], st["v"], st["lim"], st["model"]
    wind = st["wind"] if windy else None
    grid, v_lo, v_hi = g.reachable(v, lim, model)
    look = g._look_ahead(p, psi, v, grid, threats, wind)
    bounds = (v_lo, v_hi, v_lo - v, v_hi - v)
    case, desired, adm, speed = g._table1(
        p, psi, v, bounds, *look, st["dummy"], st["dummy_vel"], wind, model
    )
    f_grid, f_v_lo, f_cand, *f_rest = g._learned_front(
        p, psi, v, lim, model, st["dummy"], st["dummy_vel"], threats, wind
    )
    for name in ("delta_rad", "lo_rad", "hi_rad", "spacing_rad", "look_rates_radps"):
        _equal(getattr(grid, name), getattr(f_grid, name))
    _equal(grid.look_time_s, f_grid.look_time_s)
    _equal(v_lo, f_v_lo)
    _equal(look[0], f_cand)
    for a, b in zip((case, desired, adm, speed), f_rest, strict=True):
        _equal(a, b)
    assert len(set(case.tolist())) > 1  # more than one of Table 1's cases taken
    # the back: the closest admissible heading and its commands
    delta = grid.delta_rad
    heading, change, _, _ = cg.closest_admissible(psi, look[0], delta, adm, desired, grid)
    h_ref, s_ref = g.learned_command(psi, v, change, speed, lim, model)
    h_got, s_got = guidance_kernels.learned_back(
        psi, look[0], delta, adm, desired, (grid.lo_rad, grid.hi_rad, grid.spacing_rad), v,
        speed, cg._model_arrays(model), (lim.speed_min_mps, lim.speed_max_mps), g.dt_s,
        g.max_command_rad, _fractions(513),
    )  # fmt: skip
    _equal(h_ref, h_got)
    _equal(s_ref, s_got)


@pytest.mark.parametrize("seed", range(8))
def test_association_core_is_the_separate_kernels(threats: ThreatMap, seed: int) -> None:
    """J sensors with 1-4 detections each (true bearings with noise, and clutter) against N
    predicted targets, some behind hills."""
    rng = np.random.default_rng(seed)
    n_j, n_n = 4, 3
    sensor = np.column_stack(
        [rng.normal(0.0, 4000.0, (n_j, 2)), rng.uniform(300.0, 1500.0, n_j)]
    )  # fmt: skip
    pred = np.column_stack([rng.normal(0.0, 4000.0, (n_n, 2)), np.zeros(n_n)])
    per = rng.integers(1, 5, n_j)
    sid = np.repeat(np.arange(n_j), per).astype(np.int64)
    start = np.concatenate([[0], np.cumsum(per)[:-1]]).astype(np.int64)
    d = pred[rng.integers(0, n_n, sid.size)] - sensor[sid]
    az = np.arctan2(d[:, 1], d[:, 0]) + rng.normal(0.0, 0.01, sid.size)
    el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])) + rng.normal(0.0, 0.01, sid.size)
    clutter = rng.random(sid.size) < 0.3
    az[clutter] = rng.uniform(-np.pi, np.pi, clutter.sum())
    sig = np.full(sid.size, 0.01)
    sig[0] = 0.0  # an exact bearing: the sigma floor
    raw = {"azimuth_rad": az, "elevation_rad": el, "sigma_az_rad": sig, "sigma_el_rad": sig}
    unc = rng.uniform(50.0, 600.0, n_n)
    cov = np.zeros((n_n, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = unc**2, (0.5 * unc) ** 2
    cov[:, 0, 1] = cov[:, 1, 0] = 0.2 * unc**2
    r0 = np.full(n_j, 8000.0)
    lam = None if seed % 2 else np.full(n_j, 0.005)
    pdc = None if seed % 3 else np.where(rng.random(n_j) < 0.5, 0.9, np.nan)
    a = SequentialAssociator()
    ref = a._costs(sensor, sid, start, raw, pred, unc, r0, threats, cov, lam, pdc, None)
    forced = a._forced(ref[0], ref[1], ref[2], sid, start)
    reach, box = threats._segment_box
    floor = _SIGMA_FLOOR_RAD
    got = fusion_kernels.association_core(
        sensor, sid, start, (az, el, np.maximum(sig, floor), np.maximum(sig, floor)), pred, cov,
        r0, pdc, a.gate_sigma, (threats.hard_center_m, threats.hard_shape_inv, reach, box), lam,
        (a.masked_pd, a.min_pd, a.max_pd), 1e9,
    )  # fmt: skip
    for x, y in zip((*ref, *forced), got, strict=True):
        _equal(x, y)
    assert got[1].any() and not got[1].all()  # some detections gate, some do not


def _glue(
    x: np.ndarray, cov: np.ndarray, fuse: np.ndarray, fix: tuple[Any, ...], unc: np.ndarray,
    z: tuple[np.ndarray, ...], q: np.ndarray, prm: tuple[Any, ...],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """BearingTracker.step's fusion block as the numpy glue ran it around kernels.iekf_rows."""
    guard_ratio, iters, tol, floor, man_nis, out_nis = prm
    x, cov, updated = x.copy(), cov.copy(), np.zeros(x.shape[0], bool)
    fix_m, fix_cov, fix_ok = fix
    rows = np.nonzero(fuse)[0]
    fix_sig = np.sqrt(np.abs(fix_cov[rows, 0, 0]) + np.abs(fix_cov[rows, 1, 1]))
    guard = fix_ok[rows] & (unc[rows] > guard_ratio * fix_sig)
    x0 = x[rows].copy()
    x0[guard, :3] = fix_m[rows][guard]
    zr = tuple(a[rows] for a in z)
    xs, cs, nis = kernels.iekf_rows(x[rows], cov[rows], x0, *zr, iters, tol, floor)
    man = nis > man_nis
    if man.any():
        zm = tuple(a[man] for a in zr)
        xm, cm, nm = kernels.iekf_rows(x[rows[man]], cov[rows[man]] + q, x0[man], *zm, iters,
                                       tol, floor)  # fmt: skip
        xs[man], cs[man], nis[man] = xm, cm, nm
    good = nis <= out_nis
    x[rows[good]] = xs[good]
    cov[rows[good]] = cs[good]
    updated[rows[good]] = True
    return x, cov, updated


@pytest.mark.parametrize("seed", range(6))
def test_fuse_rows_is_the_glue_around_the_iekf(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, n_j = 6, 4
    truth = np.column_stack([rng.normal(0.0, 3000.0, (n, 2)), np.zeros(n)])
    x = np.column_stack([truth + rng.normal(0.0, 150.0, (n, 3)), rng.normal(0.0, 5.0, (n, 2))])
    cov = np.zeros((n, 5, 5))
    for i in range(n):
        a = rng.normal(0.0, 1.0, (5, 5))
        cov[i] = a @ a.T + np.diag([150.0**2, 150.0**2, 20.0**2, 25.0, 25.0])
    sensor = np.column_stack(
        [rng.normal(0.0, 5000.0, (n * n_j, 2)), rng.uniform(300.0, 1500.0, n * n_j)]
    ).reshape(n, n_j, 3)  # fmt: skip
    d = truth[:, None, :] - sensor
    az = np.arctan2(d[..., 1], d[..., 0]) + rng.normal(0.0, 0.01, (n, n_j))
    el = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])) + rng.normal(0.0, 0.01, (n, n_j))
    az[1, :] += 0.3  # a manoeuvre (NIS high: the second pass), maybe refused
    az[2, 0] += 2.0  # an outlier
    sig = np.full((n, n_j), 0.01)
    mask = rng.random((n, n_j)) < 0.8
    mask[:, :2] = True
    z = (sensor, az, el, sig, sig.copy(), mask)
    fuse = np.ones(n, bool)
    fuse[3] = False
    fix_m = truth + rng.normal(0.0, 20.0, (n, 3))
    fix_cov = np.tile(np.eye(3) * 400.0, (n, 1, 1))
    fix_cov[4] = np.nan  # no fix
    fix_ok = rng.random(n) < 0.7
    unc = np.sqrt(cov[:, 0, 0] + cov[:, 1, 1])
    q = np.diag([80.0**2, 80.0**2, 0.0, 9.0, 9.0])
    prm = (3.0 if seed % 2 else 0.5, 5, 0.5, 1e-4, 3.0, 9.0)
    ref = _glue(x, cov, fuse, (fix_m, fix_cov, fix_ok), unc, z, q, prm)
    xk, ck, uk = x.copy(), cov.copy(), np.zeros(n, bool)
    rows, nis = fusion_kernels.fuse_rows(xk, ck, uk, fuse, (fix_m, fix_cov, fix_ok), unc, z, q, prm)
    _equal(rows, np.nonzero(fuse)[0].astype(np.intp))
    for a, b in zip(ref, (xk, ck, uk), strict=True):
        _equal(a, b)
    assert not np.array_equal(xk, x)  # something was fused
    assert (nis > 3.0).any()  # the manoeuvre's second pass ran


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("wind_kind", ["none", "wind", "zero"])
@pytest.mark.parametrize("safety", [True, False])
def test_learned_guidance_is_the_piecewise_stage(
    threats: ThreatMap, seed: int, wind_kind: str, safety: bool
) -> None:
    """guidance_kernels.learned_guidance (CaseGuidance.__call__ under the learned response in
    one call, its hard check flying each path only until it meets a hill where its UAV has a
    clear candidate) against the piecewise kernels (case_guidance.FUSED = False): the same
    commands, cases and unsafe flags bit for bit; with a UAV inside a hill (no safe heading:
    Case 1 at v_lo), UAVs beside hills (some paths clear, some not), inactive UAVs and UAVs
    near no hill; in still air, in wind (a NaN estimate read as 0, an infinite one as the
    largest float) and in an all-zero wind (still air)."""
    st = _state(threats, seed)
    g = CaseGuidance(alpha=0.8, g_th=0.5, safety_filter=safety)
    p, psi, v, lim, model = st["p"], st["psi"], st["v"], st["lim"], st["model"]
    rng = np.random.default_rng(100 + seed)
    k = rng.integers(0, threats.n_hard, 3)
    p[2] = threats.hard_center_m[k[0]]  # inside a hill
    for row, m in zip((3, 4), k[1:], strict=True):  # beside one at its height, heading past it
        out = threats.hard_reach_m[m] + g.margin_m + rng.uniform(50.0, 150.0)
        ang = rng.uniform(-np.pi, np.pi)
        p[row, :2] = threats.hard_center_m[m, :2] + out * np.array([np.cos(ang), np.sin(ang)])
        p[row, 2] = threats.hard_center_m[m, 2]
        psi[row] = ang + np.pi / 2.0
    p[5, :2] = threats.hard_center_m[:, :2].max(axis=0) + 30_000.0  # far from every hill
    active = np.ones(p.shape[0], bool)
    active[0] = False  # (the UAV without a task)
    wind = {"none": None, "wind": st["wind"], "zero": np.zeros((p.shape[0], 2))}[wind_kind]
    if wind_kind == "wind":
        wind[1, 0], wind[5, 1] = np.nan, np.inf
    args = (p, psi, v, lim, st["dummy"], st["dummy_vel"], threats, active, model, wind)
    before = cg.FUSED
    try:
        cg.FUSED = False
        ref = g(*args)
        cg.FUSED = True
        got = g(*args)
    finally:
        cg.FUSED = before
    for name in ("heading_rad", "speed_mps", "case", "unsafe"):
        _equal(getattr(ref, name), getattr(got, name))
    assert np.isnan(got.heading_rad[0]) and got.case[0] == 0
    if safety:
        assert got.unsafe[2] and got.case[2] == 1  # no safe heading inside the hill
        # beside the hills: some candidates' paths clear, others not (the early exit taken)
        grid, _, _ = g.reachable(v, lim, model)
        speed = np.full(v.shape, 25.0)
        pen = g.hard_penetration(p, psi, v, speed, grid.delta_rad, lim, threats, model, wind)
        assert pen is not None
        mixed = (pen < 0.0).any(axis=1) & (pen >= 0.0).any(axis=1)
        assert mixed.any()
    else:
        assert not got.unsafe.any()
