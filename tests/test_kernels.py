"""The compiled kernels (gcs.pipeline.kernels) against the numpy reference they replace."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from gcs.pipeline import kernels, response
from gcs.pipeline.response import ResponseLearner

pytestmark = pytest.mark.skipif(not kernels.enabled(), reason="STANDOFF_KERNELS=numpy")


def _close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-13) -> None:
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(a, b, rtol=rtol, atol=1e-15)


def test_lag_change_matches_reference() -> None:
    rng = np.random.default_rng(1)
    e = rng.normal(0.0, 2.0, (4, 24, 24))
    e[0, 0, :3] = [0.0, np.nan, -0.0]
    tau = rng.uniform(0.05, 30.0, (1, 24, 1))
    up = rng.uniform(0.1, 5.0, (4, 1, 24))
    down = rng.uniform(0.1, 5.0, (4, 1, 24))
    t = rng.uniform(0.0, 6.0, (4, 1, 1))
    _close(
        kernels.lag_change(e, t, tau, up, down), response.lag_change_reference(e, t, tau, up, down)
    )


@pytest.mark.parametrize("cols", [61, 1])
def test_lag_error_for_matches_reference(cols: int) -> None:
    rng = np.random.default_rng(cols)
    change = rng.normal(0.0, 0.5, (5, cols))
    change[0, 0], change[1, 0], change[2, 0], change[3, 0] = 0.0, 5.0, -5.0, np.nan
    tau = rng.uniform(0.05, 5.0, 5)
    w = rng.uniform(0.05, 0.5, 5)
    cap = rng.uniform(0.0, 3.0, 5)
    cap[4] = 0.0  # a zero cap: an all-zero table
    ref = response.lag_error_for_reference(change, 3.0, tau, w, 2 * w, cap)
    before = kernels.use_kernels(True)
    try:
        got = response.lag_error_for(change, 3.0, tau, w, 2 * w, cap)
    finally:
        kernels.use_kernels(before)
    _close(got, ref, rtol=1e-12)
    # and the inverse inverts: the change of the error found is the change asked (inside reach)
    reach = response.lag_change_reference(np.broadcast_to(cap[:, None], change.shape), 3.0,
                                          tau[:, None], w[:, None], 2 * w[:, None])  # fmt: skip
    inside = np.abs(change) < 0.9 * reach
    back = response.lag_change_reference(got, 3.0, tau[:, None], w[:, None], 2 * w[:, None])
    np.testing.assert_allclose(back[inside], change[inside], atol=1e-3)


@pytest.mark.parametrize("seed", range(4))
def test_lag_error_rows_shared_bisection_is_each_query_alone(seed: int) -> None:
    """kernels._lag_error_rows keeps a row's table ends and its last bisection's entries and
    reads them again: bit for bit what each value's bisection alone gives (one column a call,
    nothing shared), on sorted rows (the guidance's candidate grid, most sharing), random
    ones, both signs, NaN and out-of-table values, a zero cap and NaN or zero parameters."""
    from gcs.pipeline.response import _fractions

    rng = np.random.default_rng(seed)
    s, k = 8, 61
    change = rng.normal(0.0, 0.6, (s, k))
    change[:4] = np.sort(change[:4], axis=1)
    change[1] = np.linspace(-0.8, 0.8, k)
    change[4, :3] = np.nan, 9.0, -9.0
    tau, up, down = rng.uniform(0.05, 5.0, s), rng.uniform(0.05, 0.5, s), rng.uniform(0.05, 0.5, s)
    cap = rng.uniform(0.5, 3.0, s)
    cap[5] = 0.0  # an all-zero table
    tau[6], up[7] = np.nan, 0.0  # NaN and degenerate tables
    frac = _fractions(513)
    got = kernels._lag_error_rows(change, 3.0, tau, up, down, cap, frac)
    alone = np.column_stack([
        kernels._lag_error_rows(np.ascontiguousarray(change[:, j : j + 1]), 3.0, tau, up, down,
                                cap, frac)[:, 0]
        for j in range(k)
    ])  # fmt: skip
    assert np.array_equal(got, alone, equal_nan=True)
    assert np.isfinite(got[:4]).all() and (got[1, :30] < 0.0).all()


def test_response_update_matches_reference() -> None:
    """A learner fed the same telemetry learns the same grids with and without the kernels."""
    rng = np.random.default_rng(3)
    n = 4
    learner = ResponseLearner(
        np.full(n, 2.0), np.full(n, 6.0), np.full(n, 3.0), np.full(n, 1.0), np.full(n, 1.5)
    )
    states = []
    for on in (False, True):
        before = kernels.use_kernels(on)
        try:
            st = learner.start()
            psi, v = np.zeros(n), np.full(n, 25.0)
            for k in range(12):
                st = learner.update(st, 3.0 * k, psi, v, np.ones(n, bool))
                cmd_h, cmd_v = psi + rng.normal(0, 0.6, n), v + rng.normal(0, 3.0, n)
                cmd_v[0] = v[0]  # one UAV without a speed sample
                st = learner.sent(st, cmd_h, cmd_v)
                psi = psi + 0.5 * (cmd_h - psi)
                v = v + 0.4 * (cmd_v - v)
            states.append(st)
        finally:
            kernels.use_kernels(before)
        rng = np.random.default_rng(3)
    ref, got = states
    _close(got.sse_h, ref.sse_h, rtol=1e-12)
    _close(got.sse_v, ref.sse_v, rtol=1e-12)
    assert ref.sse_v.any() and ref.sse_h.any()


def test_switch_runs_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the kernels off the stages call the numpy reference, not the kernel."""
    calls: list[int] = []
    monkeypatch.setattr(kernels, "lag_change", lambda *a: calls.append(1) or np.zeros(1))
    before = kernels.use_kernels(False)
    try:
        response.lag_change(np.ones(1), 1.0, np.ones(1), np.ones(1), np.ones(1))
    finally:
        kernels.use_kernels(before)
    assert calls == []
    response.lag_change(np.ones(1), 1.0, np.ones(1), np.ones(1), np.ones(1))
    assert calls == [1]


def test_hard_clearance_kernel_is_bit_identical() -> None:
    """The compiled bisection of ThreatMap.hard_clearance_m gives the numpy loop's bits."""
    from pathlib import Path

    from gcs.mission_file import load_mission
    from gcs.threats import ThreatMap

    root = Path(__file__).resolve().parent.parent
    tm = ThreatMap.from_mission(load_mission(root / "missions" / "paper-4uav.yaml"))
    rng = np.random.default_rng(5)
    centre = tm.hard_center_m[rng.integers(0, tm.n_hard, 400)]
    pts = centre + rng.normal(0.0, 900.0, (400, 3)) * np.array([1.0, 1.0, 0.2])
    pts = pts.reshape(20, 20, 3)
    before = kernels.use_kernels(False)
    try:
        ref = tm.hard_clearance_m(pts)
        kernels.use_kernels(True)
        got = tm.hard_clearance_m(pts)
    finally:
        kernels.use_kernels(before)
    assert np.array_equal(got, ref)
    assert (ref < 1000.0).any() and (ref < 0.0).any()  # near and inside points were drawn


def test_iekf_kernel_matches_reference() -> None:
    """The compiled iterated EKF against the numpy one, a padded bearing and a far start
    included."""
    from gcs.pipeline.anlse import AssociatedBearings
    from gcs.pipeline.tracker import BearingTracker

    rng = np.random.default_rng(2)
    r, j = 4, 4
    tgt = rng.uniform(-3000.0, 3000.0, (r, 3))
    tgt[:, 2] = 0.0
    sen = tgt[:, None, :] + rng.uniform(-2000.0, 2000.0, (r, j, 3))
    sen[..., 2] = 1000.0
    d = tgt[:, None, :] - sen
    az = np.arctan2(d[..., 1], d[..., 0]) + rng.normal(0.0, 0.01, (r, j))
    el = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1]))
    mask = np.ones((r, j), bool)
    mask[1, 3] = mask[2, 2:] = False
    sig = np.full((r, j), 0.0175)
    sig[3, 0] = np.nan  # counts as 1 rad
    z = AssociatedBearings(sen, az, el, sig, sig.copy(), mask)
    xp = np.zeros((r, 5))
    xp[:, :3] = tgt + rng.normal(0.0, 150.0, (r, 3))
    xp[:, 2] = 0.0
    pp = np.stack([np.diag([1e4, 1e4, 100.0, 25.0, 25.0])] * r)
    x0 = xp.copy()
    x0[0, :2] += 900.0  # one row started far off: more iterations
    tr = BearingTracker()
    ref = tr._iekf_reference(xp, pp, x0, z)
    before = kernels.use_kernels(True)
    try:
        got = tr._iekf(xp, pp, x0, z)
    finally:
        kernels.use_kernels(before)
    for a, b in zip(got, ref, strict=True):
        _close(a, b, rtol=1e-9)
    assert np.abs(ref[0][:, :2] - tgt[:, :2]).max() < 300.0  # it did converge near the targets


def test_segment_blocked_kernel_matches_reference() -> None:
    """The compiled line-of-sight test gives numpy's answer on segments near and through the
    hills (end points inside included)."""
    from pathlib import Path

    from gcs.mission_file import load_mission
    from gcs.threats import ThreatMap

    root = Path(__file__).resolve().parent.parent
    tm = ThreatMap.from_mission(load_mission(root / "missions" / "paper-4uav.yaml"))
    rng = np.random.default_rng(7)
    centre = tm.hard_center_m[rng.integers(0, tm.n_hard, 3000)]
    a = centre + rng.normal(0.0, 2500.0, (3000, 3)) * np.array([1.0, 1.0, 0.1])
    b = centre + rng.normal(0.0, 2500.0, (3000, 3)) * np.array([1.0, 1.0, 0.1])
    a[:, 2] = np.abs(a[:, 2]) + 800.0  # sensors aloft, targets on the ground
    b[:, 2] = 0.0
    before = kernels.use_kernels(False)
    try:
        ref = tm.segment_blocked(a.reshape(30, 100, 3), b.reshape(30, 100, 3))
        kernels.use_kernels(True)
        got = tm.segment_blocked(a.reshape(30, 100, 3), b.reshape(30, 100, 3))
    finally:
        kernels.use_kernels(before)
    assert got.shape == (30, 100)
    assert np.array_equal(got, ref)
    assert 0.05 < ref.mean() < 0.95  # both answers occur


def test_association_kernel_matches_reference() -> None:
    """The association (costs through the compiled geometry) assigns every detection as the
    numpy one does over a clutter-heavy closed loop, and expects the same detections."""
    import math
    from pathlib import Path

    from gcs.mission_file import load_mission
    from gcs.pipeline.pipeline import Pipeline
    from sim_vehicles.world import World

    root = Path(__file__).resolve().parent.parent
    mission = load_mission(root / "missions" / "hard-clutter.yaml", include_truth=True)
    world = World(mission, seed=3, noise_sigma_rad=math.radians(1.0))
    pipe = Pipeline(mission)
    compared = 0
    for _ in range(25):
        inp = world.observe()
        prior = pipe.prior(inp.time_s)
        args = (inp.scans, prior.position_m, prior.uncertainty_m, pipe.r0_m, pipe.threats)
        kw = {
            "predicted_cov_m2": pipe.tracker.association_cov(prior),
            "clutter_density": pipe.clutter_density,
            "p_detect": pipe.p_detect,
        }
        results = []
        for on in (False, True):
            before = kernels.use_kernels(on)
            try:
                results.append(pipe.associator(*args, **kw))
            finally:
                kernels.use_kernels(before)
        ref, got = results
        np.testing.assert_array_equal(got.assigned_to, ref.assigned_to)
        np.testing.assert_array_equal(got.bearings.mask, ref.bearings.mask)
        _close(got.expected_detections, ref.expected_detections, rtol=1e-12)
        compared += int(ref.detections.shape[0])
        world.advance(pipe.step(inp).commands)
    assert compared > 100


def test_a_built_threat_map_is_warm_for_read_only_segments() -> None:
    """Building a map compiles its kernels, and segments of any layout (read-only, broadcast,
    strided) reuse that one specialisation: the sensors-only emulator's read-only arrays used to
    compile a second one in flight, stalling its first scans past their clock estimates."""
    from pathlib import Path

    from gcs import threat_kernels
    from gcs.mission_file import load_mission
    from gcs.threats import ThreatMap

    root = Path(__file__).resolve().parent.parent
    tm = ThreatMap.from_mission(load_mission(root / "missions" / "paper-4uav.yaml"))
    before = len(threat_kernels._blocked.signatures)
    assert before >= 1  # warmed by the build
    a = tm.hard_center_m[:3] + np.array([-3000.0, 0.0, 900.0])
    b = tm.hard_center_m[:3] + np.array([3000.0, 0.0, 0.0])
    a.flags.writeable = False
    b.flags.writeable = False
    got = tm.segment_blocked(a, b)
    tm.segment_blocked(a[0], b)  # broadcast
    tm.segment_blocked(np.repeat(a, 2, axis=0)[::2], b)  # strided
    assert len(threat_kernels._blocked.signatures) == before
    assert got.any()  # through the hills: the kernel ran and found them


def test_warm_up_compiles_every_signature_the_steps_use() -> None:
    """After Pipeline() the closed loop adds no kernel specialisation: no step compiles."""
    import math
    from pathlib import Path

    from gcs import threat_kernels
    from gcs.mission_file import load_mission
    from gcs.pipeline import anlse_kernels, fusion_kernels
    from gcs.pipeline.pipeline import Pipeline
    from gcs.tools.closed_loop import run_closed_loop

    root = Path(__file__).resolve().parent.parent
    mission = load_mission(root / "missions" / "paper-4uav.yaml", include_truth=True)
    Pipeline(mission)
    names = ("_lag_error_rows", "_sse_heading", "_sse_speed", "_iekf_rows",
             "_association_terms")  # fmt: skip
    dispatchers = [getattr(kernels, n) for n in names]
    dispatchers += [threat_kernels._bisect, threat_kernels._blocked]
    dispatchers += [fusion_kernels._track_predict, fusion_kernels._association_costs,
                    fusion_kernels._forced, fusion_kernels._pack,
                    fusion_kernels._wind_update, fusion_kernels._association_core,
                    fusion_kernels._fuse_rows]  # fmt: skip
    dispatchers += [anlse_kernels._anlse, anlse_kernels._surface_fix, kernels._learned_penetration]
    before = [len(d.signatures) for d in dispatchers]
    assert all(n >= 1 for n in before)  # warmed up
    run_closed_loop(mission, 0, noise_sigma_rad=math.radians(1.0), steps=40)
    assert [len(d.signatures) for d in dispatchers] == before


@pytest.mark.parametrize("windy", [False, True])
def test_learned_path_penetration_matches_reference(windy: bool) -> None:
    """The safety check's paths under the learned response and their F, compiled, against
    response_paths + grown_f_xy."""
    from pathlib import Path

    from gcs.mission_file import load_mission
    from gcs.pipeline.case_guidance import CaseGuidance, UavLimits
    from gcs.pipeline.response import ResponseModel
    from gcs.threats import ThreatMap

    root = Path(__file__).resolve().parent.parent
    tm = ThreatMap.from_mission(load_mission(root / "missions" / "paper-4uav.yaml"))
    rng = np.random.default_rng(11)
    s, c = 5, 61
    p = np.zeros((s, 3))
    p[:, :2] = tm.hard_center_m[rng.integers(0, tm.n_hard, s), :2] + rng.normal(0, 900, (s, 2))
    p[:, 2] = 1000.0
    psi, v = rng.uniform(-np.pi, np.pi, s), rng.uniform(20.0, 35.0, s)
    delta = np.linspace(-0.6, 0.6, c)[None, :] * np.ones((s, 1))
    err_h = rng.normal(0.0, 1.0, (s, c))
    err_v = rng.normal(0.0, 3.0, s)
    model = ResponseModel(
        rng.uniform(0.5, 5.0, s), rng.uniform(2.0, 8.0, s), rng.uniform(1.0, 5.0, s),
        rng.uniform(0.5, 2.0, s), rng.uniform(0.5, 2.0, s), rng.uniform(0.5, 2.0, s),
    )  # fmt: skip
    lim = UavLimits(*(np.full(s, x) for x in (15.0, 40.0, -2.0, 2.0, -0.3, 0.3)))
    wind = rng.normal(0.0, 8.0, (s, 2)) if windy else None
    g = CaseGuidance()
    outs = []
    for on in (False, True):
        before = kernels.use_kernels(on)
        try:
            outs.append(g._path_penetration(p, psi, v, delta, lim, tm, (model, err_h, err_v), wind))
        finally:
            kernels.use_kernels(before)
    ref, got = outs
    assert ref is not None and got is not None
    _close(got, ref, rtol=1e-9)
    assert (ref >= 0.0).any() and (ref < 0.0).any()  # some paths enter a hill, some do not


def test_track_predict_kernel_matches_reference() -> None:
    """Tracks of every status, updated or never, stamped or not, with wide and tight
    covariances (the reach cap binding or not) and fast and slow velocities: the compiled
    prediction and predict_reference agree to rounding."""
    from dataclasses import replace

    from gcs.pipeline.tracker import BearingTracker

    rng = np.random.default_rng(5)
    tracker = BearingTracker()
    capped = 0
    for _ in range(60):
        n = 7
        a = rng.normal(size=(n, 5, 5))
        cov = a @ a.transpose(0, 2, 1) * rng.choice([1.0, 1e2, 1e5, 1e7])
        x = rng.normal(0.0, 1000.0, (n, 5))
        x[:, 3:] = rng.normal(0.0, 40.0, (n, 2))
        x[0, 3:] = 0.5  # below the stopped speed: heading held
        stamp = np.where(rng.random(n) < 0.3, np.nan, rng.uniform(0.0, 10.0, n))
        last = np.where(rng.random(n) < 0.3, np.nan, rng.uniform(0.0, 10.0, n))
        st = replace(  # (from start(): whatever fields a TrackState gains, they are set)
            tracker.start(x[:, :3]), x=x, cov=cov, status=rng.integers(0, 4, n),
            last_update_s=last, last_sigma_m=rng.uniform(10.0, 3000.0, n),
            heading_rad=rng.normal(size=n), time_s=stamp, surface_m=rng.normal(0.0, 50.0, n),
        )  # fmt: skip
        t = float(rng.uniform(10.0, 500.0))
        ref = tracker.predict_reference(st, t)
        got = tracker.predict(st, t)
        for f in ("x", "cov", "position_m", "velocity_mps", "uncertainty_m", "heading_rad"):
            _close(getattr(got, f), getattr(ref, f), rtol=1e-12)
        capped += int((ref.uncertainty_m < np.sqrt(cov[:, 0, 0] + cov[:, 1, 1]) * 0.999).sum())
    assert capped > 0  # the reach cap was exercised


def test_association_forced_and_pack_kernels_match_reference() -> None:
    """Random gates (detections gating to 0, 1 or 2 targets, costs tied with a miss), random
    sensor layouts: the compiled forced-assignment test and the J-tuple scatter give the numpy
    code's results exactly."""
    from gcs.pipeline.association import _FORBIDDEN, SequentialAssociator

    rng = np.random.default_rng(9)
    n_forced = 0
    for _ in range(300):
        n_j, n_n = int(rng.integers(1, 5)), int(rng.integers(1, 5))
        per = rng.integers(1, 4, n_j)
        start = np.concatenate([[0], np.cumsum(per)[:-1]]).astype(np.int64)
        sid = np.repeat(np.arange(n_j), per).astype(np.int64)
        gate = rng.random((sid.size, n_n)) < 0.35
        cost = np.where(gate, rng.normal(0.0, 3.0, gate.shape).round(1), _FORBIDDEN)
        miss = rng.normal(0.0, 3.0, (n_j, n_n)).round(1)
        miss[sid[:1], :] = np.where(gate[:1], cost[:1], miss[sid[:1], :])  # ties
        args = (cost, gate, miss, sid, start)
        before = kernels.use_kernels(False)
        try:
            ref = SequentialAssociator._forced(*args)
        finally:
            kernels.use_kernels(before)
        got = SequentialAssociator._forced(*args)
        for a, b in zip(ref, got, strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b)
        n_forced += int(ref[0].sum())
        # the scatter of the pairs made, as __call__ hands them over (scan order)
        tgt, det = ref[2], ref[1]
        rows = rng.normal(size=(sid.size, 8))
        out_ref, mask_ref = SequentialAssociator._pack_reference(n_n, tgt, det, rows)
        from gcs.pipeline import fusion_kernels

        out, mask = fusion_kernels.association_pack(n_n, tgt, det, rows)
        assert np.array_equal(out, out_ref) and np.array_equal(mask, mask_ref)
    assert 0 < n_forced


@pytest.mark.parametrize("false_alarms", [0.0, 3.0])
def test_association_kernels_match_reference_in_closed_loop(false_alarms: float) -> None:
    """The associator with its kernels (geometry, costs, forced assignments, scatter) and with
    the numpy reference, on the scans of a closed loop among hills, clean and cluttered: the same
    assignments and J-tuples, the expected detection counts to rounding."""
    import math
    from dataclasses import replace
    from pathlib import Path

    from gcs.mission_file import load_mission
    from gcs.pipeline.pipeline import Pipeline
    from sim_vehicles.world import World

    root = Path(__file__).resolve().parent.parent
    m = load_mission(root / "missions" / "paper-4uav.yaml", include_truth=True)
    m = replace(m, uavs=tuple(replace(u, false_alarms_per_scan=false_alarms) for u in m.uavs))
    world, pipe = World(m, seed=2, noise_sigma_rad=math.radians(1.0)), Pipeline(m)
    n_det = 0
    for _ in range(60):
        inp = world.observe()
        prior = pipe.tracker.predict(pipe.state.track, inp.time_s)
        args = (inp.scans, prior.position_m, prior.uncertainty_m, pipe.r0_m, pipe.threats)
        kw = {
            "predicted_cov_m2": pipe.tracker.association_cov(prior),
            "clutter_density": pipe.clutter_density,
            "p_detect": pipe.p_detect,
        }
        before = kernels.use_kernels(False)
        try:
            ref = pipe.associator(*args, **kw)
        finally:
            kernels.use_kernels(before)
        got = pipe.associator(*args, **kw)
        assert np.array_equal(ref.assigned_to, got.assigned_to)
        assert np.array_equal(ref.sensor_index, got.sensor_index)
        assert np.array_equal(ref.detections, got.detections)
        assert (ref.n_unassociated, ref.dropped) == (got.n_unassociated, got.dropped)
        for f in ("sensor_m", "azimuth_rad", "elevation_rad", "sigma_az_rad", "mask"):
            assert np.array_equal(getattr(ref.bearings, f), getattr(got.bearings, f))
        _close(got.expected_detections, ref.expected_detections, rtol=1e-12)
        n_det += ref.n_detections
        world.advance(pipe.step(inp).commands)
    assert n_det > 60


@pytest.mark.parametrize("telemetry", ["triangle", "climb", "reported", "none"])
def test_wind_update_kernel_matches_reference(telemetry: str) -> None:
    """Several steps of the wind filter, first samples, turns, inactive UAVs, NaN and broken
    telemetry, with and without climb rates and the autopilot's own reports: the compiled
    update and update_reference agree to rounding, NaN for NaN."""
    from gcs.pipeline.wind import WindEstimator
    from gcs.types import FleetState

    rng = np.random.default_rng(len(telemetry))
    est = WindEstimator(6)
    ref = got = est.start()
    for k in range(12):
        psi = rng.uniform(-np.pi, np.pi, 6)
        psi[0] = 0.3 + 0.01 * k  # nearly straight
        spd = rng.uniform(15.0, 40.0, 6)
        gv = rng.normal(0.0, 30.0, (6, 2))
        gv[1, 0] = np.nan if k % 3 == 0 else gv[1, 0]
        gv[2] = 500.0  # beyond max_wind: refused
        rep = None
        if telemetry == "reported":
            rep = np.where(rng.random((6, 1)) < 0.5, rng.normal(0.0, 5.0, (6, 2)), np.nan)
        fleet = FleetState(
            float(3 * k), np.zeros((6, 3)), psi, spd, rng.random(6) < 0.8,
            None if telemetry == "none" else gv, rep,
            rng.normal(0.0, 3.0, 6) if telemetry == "climb" else None,
        )  # fmt: skip
        active = np.asarray(fleet.active)
        before = kernels.use_kernels(False)
        try:
            ref = est.update(ref, fleet, active)
        finally:
            kernels.use_kernels(before)
        got = est.update(got, fleet, active)
        for f in ("time_s", "wind_mps", "heading_rad"):
            _close(getattr(got, f), getattr(ref, f), rtol=1e-12)
    if telemetry != "none":
        assert np.isfinite(ref.wind_mps).any()


@pytest.mark.parametrize("mission_name", ["paper-4uav", "hard-weak"])
def test_tracker_update_tail_kernel_is_bit_identical(mission_name: str) -> None:
    """BearingTracker.step with its compiled tail (speed bound, quality, lost declaration,
    status) and with the numpy reference, on every step of closed loops (a clean one and one
    with weak detection and clutter, where tracks are declared lost): the same new state,
    bit for bit, and the same updated mask."""
    import math
    from dataclasses import fields
    from pathlib import Path

    from gcs.mission_file import load_mission
    from gcs.pipeline import tracker as trk
    from gcs.tools.closed_loop import run_closed_loop

    root = Path(__file__).resolve().parent.parent
    m = load_mission(root / "missions" / f"{mission_name}.yaml", include_truth=True)
    calls: list[tuple[Any, ...]] = []
    orig = trk.BearingTracker.step

    def spy(self: Any, *a: Any, **k: Any) -> Any:
        calls.append((self, a, k))
        return orig(self, *a, **k)

    trk.BearingTracker.step = spy  # type: ignore[method-assign]
    try:
        run_closed_loop(m, 100005, noise_sigma_rad=math.radians(2.0), steps=200)
    finally:
        trk.BearingTracker.step = orig  # type: ignore[method-assign]

    def iekf_compiled(self: Any, xp: Any, pp: Any, x0: Any, z: Any) -> Any:
        # the Gauss-Newton kernel on both sides (it agrees with numpy to rounding only; its own
        # tests compare it), so that only the tail differs between the two runs
        return kernels.iekf_rows(
            xp, pp, x0, z.sensor_m, z.azimuth_rad, z.elevation_rad, z.sigma_az_rad,
            z.sigma_el_rad, z.mask, self.iterations, self.step_tol_m, trk._SIGMA_FLOOR_RAD,
        )  # fmt: skip

    from gcs.pipeline import fusion_kernels

    declared = [0]
    tail = fusion_kernels.update_tail

    def tail_spy(*a: Any) -> Any:
        out = tail(*a)
        declared[0] += int(out[-1].sum())
        return out

    statuses = set()
    for self, a, k in calls:
        before = kernels.use_kernels(False)
        iekf = trk.BearingTracker._iekf
        trk.BearingTracker._iekf = iekf_compiled  # type: ignore[method-assign]
        try:
            ref, ref_upd = orig(self, *a, **k)
        finally:
            trk.BearingTracker._iekf = iekf  # type: ignore[method-assign]
            kernels.use_kernels(before)
        fusion_kernels.update_tail = tail_spy  # type: ignore[assignment]
        try:
            got, got_upd = orig(self, *a, **k)
        finally:
            fusion_kernels.update_tail = tail  # type: ignore[assignment]
        assert np.array_equal(ref_upd, got_upd)
        for f in fields(ref):
            assert np.array_equal(getattr(ref, f.name), getattr(got, f.name), equal_nan=True), f
        statuses.update(int(s) for s in ref.status)
    assert len(calls) == 200
    assert {trk.CONFIRMED, trk.TENTATIVE} <= statuses
    if mission_name == "hard-weak":  # the lost declaration's branch ran (2 tracks measured)
        assert trk.COASTING in statuses and declared[0] >= 1
