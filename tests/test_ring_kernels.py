"""The ring guidance's compiled kernels (gcs.pipeline.ring_kernels) against the numpy reference
they replace: each piece on random formations about targets near paper-4uav's hills and air
defences, the whole stage on the inputs of closed-loop runs (still air, wind, no learned
response), and that building the stage warms every kernel up."""

from __future__ import annotations

import copy
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs import kernel_config
from gcs.mission_file import load_mission
from gcs.pipeline import case_guidance as cg
from gcs.pipeline import ring_guidance as rg
from gcs.pipeline import ring_kernels
from gcs.pipeline.guidance_stage import GuidanceInput
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.response import ResponseLearner, ResponseModel
from gcs.pipeline.ring_guidance import RingGuidance, _Ctx
from gcs.threats import ThreatMap
from gcs.tools.closed_loop import run_closed_loop
from tests.kernel_compare import both, same

pytestmark = pytest.mark.skipif(not kernel_config.enabled(), reason="STANDOFF_KERNELS=numpy")

ROOT = Path(__file__).resolve().parent.parent


_both = both


def _same(ref: Any, got: Any, rtol: float = 0.0) -> None:
    """Equal structure; floats within rtol (0: bit-identical, else atol 1e-9), NaN where NaN."""
    same(ref, got, rtol, atol=1e-9)


@pytest.fixture(scope="module")
def threats() -> ThreatMap:
    return ThreatMap.from_mission(load_mission(ROOT / "missions" / "paper-4uav.yaml"))


def _ctx(tm: ThreatMap, seed: int, k: int, g: int = 5) -> tuple[_Ctx, np.random.Generator]:
    """G targets near hills and air defences (some fast, some stopped), K followers each at
    the hills' heights."""
    rng = np.random.default_rng(seed)
    near_hill = tm.hard_center_m[rng.integers(0, tm.n_hard, g), :2]
    near_soft = tm.soft_center_m[rng.integers(0, tm.soft_intensity.size, g)]
    tgt = np.where(rng.random((g, 1)) < 0.5, near_hill, near_soft) + rng.normal(0, 1500, (g, 2))
    w = rng.normal(0.0, 15.0, (g, 2))
    w[0] = 0.0  # a stopped target
    z = rng.uniform(200.0, 1500.0, (g, k))
    v_min, v_max = np.full((g, k), 20.0), np.full((g, k), 50.0)
    slot_ang = np.sort(rng.uniform(-np.pi, np.pi, (g, k)), axis=1)
    rgd = RingGuidance()
    gap = rgd._hill_gap(tgt, tm)
    return _Ctx(tgt, w, z, v_min, v_max, slot_ang, tm, gap), rng


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("los", [True, False])
def test_score(threats: ThreatMap, seed: int, k: int, los: bool) -> None:
    """Hill, line-of-sight, soft-threat and ring-speed costs of random candidates: the same
    scores (the soft threats' exp may differ in the last bit: within 1e-12)."""
    ctx, rng = _ctx(threats, seed, k)
    phase = rng.uniform(-np.pi, np.pi, (5, 17))
    rate = rng.uniform(-0.1, 0.1, (5, 17))
    rgd = RingGuidance(g_th=0.6)
    near, got = _both(lambda: rgd._score(ctx, phase, rate, los))
    assert (near >= 1000.0).any() and (near < 1000.0).any()  # some hit a hill, some do not
    _same(near, got, 1e-12)
    # without hills or air defences nearby only the ring speed counts: never more
    far = replace(ctx, tgt_m=ctx.tgt_m + 1e6, hill_gap_m=None)
    ref, got = _both(lambda: rgd._score(far, phase, rate, los))
    assert (ref <= near + 1e-9).all() and (ref < near).any()
    _same(ref, got, 1e-12)


def test_score_soft_threats_out_of_reach_make_the_same_decisions() -> None:
    """Many air defences, most far from the targets: the kernel leaves those out of the sum
    by soft_at_least's bound; the decisions (the scores) are the full sum's."""
    rng = np.random.default_rng(3)
    n = 40
    tm = ThreatMap(
        np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0),
        rng.uniform(-30_000, 30_000, (n, 2)), np.tile(np.eye(2) / 1500.0**2, (n, 1, 1)),
        rng.uniform(0.5, 1.5, n),
    )  # fmt: skip
    tgt = tm.soft_center_m[:6] + rng.normal(0, 1500, (6, 2))
    w = np.tile([30.0, 0.0], (6, 1))  # inside the speed limits: only soft threats cost
    ctx = _Ctx(tgt, w, np.full((6, 2), 500.0), np.full((6, 2), 20.0),
               np.full((6, 2), 50.0), np.array([[0.0, np.pi / 2]] * 6), tm)  # fmt: skip
    phase = rng.uniform(-np.pi, np.pi, (6, 19))
    rate = np.zeros((6, 19))
    ref, got = _both(lambda: RingGuidance(g_th=0.8)._score(ctx, phase, rate))
    assert (ref >= 300.0).any() and (ref < 300.0).any()
    _same(ref, got, 1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_hard_hits_and_route_lead(threats: ThreatMap, seed: int) -> None:
    """The route look-ahead's hill test and the detour it starts: the same velocities."""
    ctx, rng = _ctx(threats, seed, 2)
    rgd = RingGuidance()
    pts = ctx.tgt_m[:, None, None, :] + rng.normal(0, 700, (5, 9, 2, 2))
    near = rgd._near_hills(ctx, 5000.0)
    ref, got = _both(lambda: rgd._hard_hits(pts, ctx.z_f, near, threats))
    assert ref.any() and not ref.all()
    _same(ref, got)
    phi = rng.uniform(-np.pi, np.pi, 5)
    omega = rng.uniform(-0.05, 0.05, 5)
    pm = ctx.tgt_m[:, None, :] + rng.normal(0, 1500, (5, 2, 2))
    ff = rng.normal(0, 10, (5, 2, 2))
    vd = rng.normal(0, 20, (5, 2, 2))
    leads = 0
    for shift in np.linspace(0, 2 * np.pi, 8, endpoint=False):
        ref, got = _both(lambda s=shift: rgd._route_lead(ctx, phi + s, omega, pm, ff, vd))
        _same(ref, got, 1e-12)
        leads += int((ref != vd).any())
    assert leads  # some formation was led round a hill


@pytest.mark.parametrize("seed", range(4))
def test_around(threats: ThreatMap, seed: int) -> None:
    """The way round the first hill in the way: the same directions (the hill's extent across
    the line is a matmul in numpy: within 1e-12), straight where no hill is in the way."""
    rng = np.random.default_rng(seed)
    n = 40
    hill = threats.hard_center_m[rng.integers(0, threats.n_hard, n), :2]
    start = hill + rng.normal(0, 2500, (n, 2))
    goal = 2.0 * hill - start + rng.normal(0, 300, (n, 2))  # through the hill, mostly
    goal[:5] = start[:5] + 50.0  # short hops, clear of the hills
    z = rng.uniform(100.0, 900.0, n)
    d = goal - start
    ctx, _ = _ctx(threats, seed, 2)
    ref, got = _both(lambda: RingGuidance()._around(ctx, start, goal, z, d))
    changed = (ref != d).any(axis=1)
    assert changed.any() and not changed.all()
    _same(ref, got, 1e-12)


@pytest.mark.parametrize("weight_m", [0.0, 500.0])
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_phase_fit_and_slots_are_bit_identical(
    threats: ThreatMap, seed: int, k: int, weight_m: float
) -> None:
    ctx, rng = _ctx(threats, seed, k)
    rgd = RingGuidance(phase_weight_m=weight_m)
    pm = ctx.tgt_m[:, None, :] + rng.normal(0, 800, (5, k, 2))
    uav = rng.permutation(5 * k).reshape(5, k).astype(np.int64)
    prev_phi = rng.uniform(-np.pi, np.pi, 5)
    prev_phi[1] = np.nan  # a target without memory
    prev_w = rng.uniform(-0.05, 0.05, 5)
    ref, got = _both(lambda: rgd._phase_fit(pm, ctx.tgt_m, uav, prev_phi, prev_w, k))
    _same(ref, got)
    omega = rng.uniform(-0.06, 0.06, 5)
    tgt_p = ctx.tgt_m + 1.5 * ctx.tgt_w
    args = (prev_phi[[0, 0, 2, 3, 4]], omega, ctx.slot_ang, ctx.tgt_m, tgt_p, ctx.tgt_w, pm,
            ctx.v_max)  # fmt: skip
    ref, got = _both(lambda: rgd._slots(*args))
    _same(ref, got)


def _learned(s: int, rng: np.random.Generator) -> ResponseModel:
    u = rng.uniform
    return ResponseModel(u(0.5, 5.0, s), u(2.0, 8.0, s), u(1.0, 5.0, s), u(0.5, 2.0, s),
                         u(0.5, 2.0, s), u(0.3, 2.0, s))  # fmt: skip


@pytest.mark.parametrize("seed", range(4))
def test_flown_paths_soft_peak_and_separation(threats: ThreatMap, seed: int) -> None:
    """The candidates' paths under a learned response, their soft-threat peak and the
    separation mask between UAVs flying close together."""
    rng = np.random.default_rng(seed)
    s, c = 6, 31
    p = np.zeros((s, 3))
    p[:, :2] = threats.soft_center_m[rng.integers(0, threats.soft_intensity.size)]
    p[:, :2] += rng.normal(0, 120, (s, 2))
    p[:, 2] = 500.0 + 30.0 * rng.random(s)
    p[-1, 2] = 900.0  # vertically separated from the others
    psi = rng.uniform(-np.pi, np.pi, s)
    # UAV 1 head-on 400 m ahead of UAV 0, at its height
    p[1] = p[0] + [400.0 * np.cos(psi[0]), 400.0 * np.sin(psi[0]), 0.0]
    psi[1] = psi[0] + np.pi
    v = rng.uniform(18.0, 35.0, s)
    model = _learned(s, rng)
    delta = np.linspace(-0.6, 0.6, c)[None, :].repeat(s, 0)
    err_h = delta * 1.3
    err_v = rng.normal(0, 3, s)
    t = np.arange(1.0, 15.0 + 1e-9, 1.0)
    ref = cg.response_paths(p, psi, v, err_h, err_v, model, t)
    arrays = (model.heading_tau_s, model.lateral_accel_mps2, model.speed_tau_s,
              model.accel_up_mps2, model.accel_down_mps2)  # fmt: skip
    got = ring_kernels.response_paths(p, psi, v, err_h, err_v, arrays, t)
    _same(ref, got, 1e-12)
    rows = np.array([1, 4])
    part = ring_kernels.response_paths(p, psi, v, err_h, err_v, arrays, t, rows=rows)
    _same(ref[rows], part[rows], 1e-12)

    look = np.arange(s)
    r_, g_ = _both(lambda: rg._soft_peak(threats, ref, p[:, :2], 50.0 * 16.0 + 1.0))
    assert r_.max() > 0.1
    _same(r_, g_, 1e-12)

    rgd = RingGuidance()
    adm = rng.random((s, c)) < 0.7
    adm[0] = False
    peak = r_ * rng.uniform(0.5, 2.0, r_.shape)
    r_, g_ = _both(lambda: rgd._soft_ok(adm, look, peak))
    assert not r_.all()
    _same(r_, g_)

    act = np.ones(s, bool)
    act[2] = False
    both = _both(lambda: rgd._separation_mask(p, psi, v, v, act, lambda rows=None: (ref, t)))
    assert both[0] is not None and not both[0].all()
    _same(both[0], both[1])
    far = p.copy()
    far[:, 0] += np.arange(s) * 1e5  # no pair can meet
    assert _both(lambda: rgd._separation_mask(far, psi, v, v, act, lambda rows=None: (ref, t))) \
        == (None, None)  # fmt: skip


def test_narrow_is_bit_identical() -> None:
    rng = np.random.default_rng(5)
    s, c = 7, 41
    adm = rng.random((s, c)) < 0.6
    mask = rng.random((s, c)) < 0.5
    mask[0] = False  # nothing left: the row keeps its set
    cand = rng.uniform(-np.pi, np.pi, (s, c))
    desired = rng.uniform(-4.0, 4.0, s)
    moved = [np.zeros(s, bool), np.zeros(s, bool)]
    out = []
    for on in (False, True):
        before = kernel_config.use_kernels(on)
        try:
            if on:
                out.append(ring_kernels.narrow(adm, mask, cand, desired, moved[1]))
            else:  # the stage's numpy narrowing
                new = adm & mask
                keep = new.any(axis=1)
                err = np.abs(rg.wrap_pi(cand - desired[:, None]))
                before_i = np.argmin(np.where(adm, err, 9), 1)
                moved[0][~mask[np.arange(s), before_i] & keep] = True
                out.append(np.where(keep[:, None], new, adm))
        finally:
            kernel_config.use_kernels(before)
    _same(out[0], out[1])
    _same(moved[0], moved[1])
    assert moved[0].any() and not moved[0][0]


def _recorded(name: str, steps: int) -> list[tuple[RingGuidance, GuidanceInput]]:
    """The ring stage and its input at every step of a closed-loop run (sigma 1 deg, seed 1)."""
    m = load_mission(ROOT / "missions" / f"{name}.yaml", include_truth=True)
    m = replace(m, params=replace(m.params, guidance="ring"))
    out: list[tuple[RingGuidance, GuidanceInput]] = []
    original = RingGuidance.__call__

    def record(self: RingGuidance, inp: GuidanceInput) -> Any:
        out.append((self, copy.deepcopy(inp)))
        return original(self, inp)

    RingGuidance.__call__ = record  # type: ignore[method-assign]
    try:
        pipe = Pipeline(m, response=ResponseLearner.from_mission(m, True))
        run_closed_loop(m, 1, noise_sigma_rad=math.radians(1.0), steps=steps, pipeline=pipe)
    finally:
        RingGuidance.__call__ = original  # type: ignore[method-assign]
    return out


@pytest.fixture(scope="module")
def recorded() -> list[tuple[RingGuidance, GuidanceInput]]:
    # 235 steps: with the shift-time cost on (the default) the first step a filter moves a
    # heading is 228 (sigma 1 deg, seed 1)
    return _recorded("paper-4uav", 235)


@pytest.mark.parametrize(
    "variant",
    [
        "as flown", "wind", "no learned response", "fast turn off", "phase weight", "phase lead",
        "phase lead once",
    ],
)  # fmt: skip
def test_ring_stage_matches_reference(
    recorded: list[tuple[RingGuidance, GuidanceInput]], variant: str
) -> None:
    """Every step of a closed-loop run (hills, air defences, orbits, waypoint turns) through the
    whole ring stage: the numpy reference's commands, slots and memory."""
    rng = np.random.default_rng(0)
    cases = set()
    for stage, inp in recorded:
        if variant == "wind":
            inp = replace(inp, wind_mps=rng.normal(0.0, 8.0, (inp.position_m.shape[0], 2)))
        elif variant == "no learned response":
            inp = replace(inp, response=None)
        elif variant == "fast turn off":
            stage = replace(stage, fast_turn_check=False)
        elif variant == "phase weight":
            stage = replace(stage, phase_weight_m=500.0)
        elif variant == "phase lead":
            stage = replace(stage, phase_lead_m=100.0, phase_lead_once=False)
        elif variant == "phase lead once":  # (the recorded three-column memory, widened)
            stage = replace(stage, phase_lead_m=25.0, phase_lead_once=True)
        ref, got = _both(lambda i=inp, st=stage: st(i))
        _same(ref.case, got.case)
        _same(ref.memory, got.memory, 1e-12)
        _same(ref.dummy_m, got.dummy_m, 1e-12)
        _same(ref.heading_rad, got.heading_rad, 1e-12)
        _same(ref.speed_mps, got.speed_mps, 1e-12)
        cases |= set(ref.case.tolist())
    assert {3, 4} <= cases and cases & {1, 2}  # approaching, on station, and a filter acting


def test_phase_lead_plans_on_the_fused_kernel(
    recorded: list[tuple[RingGuidance, GuidanceInput]], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``phase_lead_m`` is planned by the fused kernel (ring_kernels.mid_plan) too, on or off
    (the reference tests above hold its results to numpy's)."""
    stage, inp = recorded[-1]
    calls: list[int] = []
    original = ring_kernels.mid_plan

    def counted(*args: Any) -> Any:
        calls.append(1)
        return original(*args)

    monkeypatch.setattr(ring_kernels, "mid_plan", counted)
    stage(inp)
    assert calls == [1]
    replace(stage, phase_lead_m=100.0)(inp)
    replace(stage, phase_lead_m=0.0)(inp)
    assert calls == [1, 1, 1]


def test_phase_lead_once_keeps_a_formed_flag_in_a_fourth_memory_column(
    recorded: list[tuple[RingGuidance, GuidanceInput]],
) -> None:
    """``phase_lead_once``: the stage keeps a fourth memory column, 1 once a target's followers
    were all within R_sf + r_TH of it at once (the weighting then off for good), NaN before;
    a pipeline's three-column memory is widened, its columns kept."""
    stage, inp = recorded[-1]
    once = replace(stage, phase_lead_m=100.0, phase_lead_once=True)
    assert once.memory_width == 4 and stage.memory_width == 3
    out = once(inp)
    assert out.memory.shape == (inp.memory.shape[0], 4)
    p = inp.position_m[:, :2]
    for n in range(out.memory.shape[0]):
        fol = np.flatnonzero(inp.assignment == n)
        d = np.hypot(*(p[fol] - inp.target_position_m[n, :2]).T)
        formed = bool(np.all(d < stage.standoff_m + stage.r_th_m - 150.0))  # (mid-step moves)
        if formed:
            assert out.memory[n, 3] == 1.0
        if np.any(d > stage.standoff_m + stage.r_th_m + 150.0):
            assert np.isnan(out.memory[n, 3])
    assert np.any(out.memory[:, 3] == 1.0)  # step 235: on station
    again = once(replace(inp, memory=out.memory))  # formed stays formed
    assert np.all(again.memory[out.memory[:, 3] == 1.0, 3] == 1.0)


_ASSIGN = ([0, 0, 0, 1], [0, 1, 1, 2], [2, 0, 2, -1], [1, 1, 1, 1], [0, 2, 1, 0])


@pytest.mark.parametrize("seed", range(10))
def test_fused_planning_matches_reference_on_mixed_groups(
    recorded: list[tuple[RingGuidance, GuidanceInput]], seed: int
) -> None:
    """The fused planning kernel (ring_kernels.plan: every target's formation in one call)
    against the numpy _plan_group: groups of 1, 2, 3 and 4 followers in one step, targets near
    hills and air defences (fast, slow, stopped), followers near and far from their slots,
    with and without last step's phase and rotation, shift_time_weight on and off, wind or
    still air: the same slots, memory and commands."""
    rng = np.random.default_rng(seed)
    stage, inp = recorded[int(rng.integers(20, len(recorded)))]
    stage = replace(
        stage, shift_time_weight=40.0 if seed % 2 else 0.0,
        phase_weight_m=500.0 if seed >= 5 else 0.0,
        phase_lead_m=25.0 if seed in (2, 3, 6, 7) else 0.0, phase_lead_once=seed % 2 == 1,
    )  # fmt: skip
    tm = inp.threats
    n_t = 3
    spots = np.concatenate([tm.hard_center_m[:, :2], tm.soft_center_m])
    tgt = spots[rng.integers(0, len(spots), n_t)] + rng.normal(0.0, 900.0, (n_t, 2))
    vel = np.zeros((n_t, 3))
    vel[:, :2] = rng.normal(0.0, 18.0, (n_t, 2))
    vel[0] = 0.0  # a stopped target
    a = np.array(_ASSIGN[seed % len(_ASSIGN)])
    pos = inp.position_m.copy()
    off = rng.uniform(200.0, 2500.0, 4)[:, None] * np.stack(
        [np.cos(ang := rng.uniform(-np.pi, np.pi, 4)), np.sin(ang)], -1
    )
    pos[:, :2] = np.where((a >= 0)[:, None], tgt[np.maximum(a, 0)] + off, pos[:, :2])
    memory = np.full((n_t, 3), np.nan)
    if seed >= 3:
        memory[:, 0] = rng.uniform(-np.pi, np.pi, n_t)
        memory[:, 1] = rng.choice([0.0, 0.04, -0.06], n_t)
        memory[:, 2] = 0.0
    wind = rng.normal(0.0, 6.0, (4, 2)) if seed % 3 == 0 else None
    case_in = replace(
        inp, position_m=pos, assignment=a, target_position_m=np.column_stack([tgt, np.zeros(n_t)]),
        target_velocity_mps=vel, target_heading_rad=np.arctan2(vel[:, 1], vel[:, 0]),
        memory=memory, wind_mps=wind,
    )  # fmt: skip
    ref, got = _both(lambda: stage(case_in))
    _same(ref.memory, got.memory, 1e-12)
    _same(ref.dummy_m, got.dummy_m, 1e-12)
    _same(ref.heading_rad, got.heading_rad, 1e-12)
    _same(ref.speed_mps, got.speed_mps, 1e-12)
    _same(ref.case, got.case)
    assert np.isfinite(ref.memory[np.unique(a[a >= 0]), :3]).all()


def test_building_the_stage_warms_the_ring_kernels_up() -> None:
    """After Pipeline() for a ring mission the closed loop adds no specialisation of a kernel."""
    m = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    m = replace(m, params=replace(m.params, guidance="ring"))
    Pipeline(m)
    names = ("_score", "_hard_hits", "_soft_peak", "_phase_sums", "_slots", "_route_exits",
             "_response_paths", "_separation_rows", "_separation", "_soft_tiers",
             "_narrow", "_wants", "_around", "_plan_rows", "_fly_rows",
             "_chosen", "_filters", "_mid_plan", "_command", "_either_turn")  # fmt: skip
    dispatchers = [getattr(ring_kernels, n) for n in names]
    before = [len(d.signatures) for d in dispatchers]
    assert all(n >= 1 for n in before)
    run_closed_loop(m, 0, noise_sigma_rad=math.radians(1.0), steps=60)
    assert [len(d.signatures) for d in dispatchers] == before


@pytest.mark.parametrize(
    "variant", ["as flown", "wind", "in a hill", "by air defences", "fast turn off"]
)
def test_fused_command_is_bit_identical_to_the_piecewise_kernels(
    recorded: list[tuple[RingGuidance, GuidanceInput]],
    variant: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """ring_kernels.command (RingGuidance._command under the learned response in one call)
    against the piecewise kernels it fuses (reachable, wants, the hard-threat check, the soft
    and separation filters, the choice, the escape side and the commands), every output bit
    for bit: the recorded steps as flown, in wind, with a UAV inside a grown hill (no safe
    heading: case 1) and with the UAVs put beside the air defences (the soft filter moving
    headings, the escape side taken)."""
    rng = np.random.default_rng(1)
    escapes = []
    escape = RingGuidance._escape_heading

    def counted(*a: Any) -> Any:
        escapes.append(1)
        return escape(*a)

    monkeypatch.setattr(RingGuidance, "_escape_heading", staticmethod(counted))
    cases: set[int] = set()
    for stage, inp in recorded[::2]:
        tm = inp.threats
        pos = inp.position_m.copy()
        if variant == "wind":
            inp = replace(inp, wind_mps=rng.normal(0.0, 8.0, (pos.shape[0], 2)))
        elif variant == "in a hill":
            pos[0] = tm.hard_center_m[rng.integers(tm.n_hard)] + rng.normal(0.0, 50.0, 3)
        elif variant == "by air defences":
            spot = tm.soft_center_m[rng.integers(0, tm.soft_intensity.size, pos.shape[0])]
            ang = rng.uniform(-np.pi, np.pi, pos.shape[0])
            pos[:, :2] = spot + rng.uniform(1500.0, 5000.0, (pos.shape[0], 1)) * np.column_stack(
                [np.cos(ang), np.sin(ang)]
            )
        elif variant == "fast turn off":
            stage = replace(stage, fast_turn_check=False)
        inp = replace(inp, position_m=pos)
        out = []
        for fused in (False, True):
            monkeypatch.setattr(ring_kernels, "FUSED_COMMAND", fused)
            out.append(stage(inp))
        ref, got = out
        for name in ("heading_rad", "speed_mps", "case", "dummy_m", "memory"):
            _same(getattr(ref, name), getattr(got, name))
        cases |= set(ref.case.tolist())
    if variant == "in a hill":
        assert 1 in cases
    if variant == "by air defences":
        assert 2 in cases and escapes


@pytest.mark.parametrize("seed", range(4))
def test_hard_check_signs_are_the_full_check_s(threats: ThreatMap, seed: int) -> None:
    """kernels._learned_penetration with ``signs`` (paths flown only until they meet a hill
    where their UAV has a clear candidate, a hill's F skipped while the path stays well clear
    of it) against kernels.learned_penetration (every path in full): the same sign everywhere, the
    same values of every candidate of a UAV with none clear (keep_safe's least penetration),
    so keep_safe chooses the same; with UAVs inside hills, beside them (at their height, above
    and below the grown hill) and clear of them."""
    from gcs.pipeline import kernels

    tm = threats
    rng = np.random.default_rng(seed)
    s, c = 24, 61
    p = np.zeros((s, 3))
    k = rng.integers(0, tm.n_hard, s)
    ang = rng.uniform(-np.pi, np.pi, s)  # beside the grown hill, 50-400 m out, at its height
    out = tm.hard_reach_m[k] + 100.0 + rng.uniform(50.0, 400.0, s)
    p[:, :2] = tm.hard_center_m[k, :2] + out[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    p[:, 2] = tm.hard_center_m[k, 2] + rng.normal(0.0, 100.0, s)
    p[-3:, 2] += np.array([-1.0, 1.0, 1.0]) * (tm.hard_semi_axes_m[k[-3:], 2] + 150.0)
    p[0] = tm.hard_center_m[k[0]]  # inside a hill: no clear candidate
    psi, v = rng.uniform(-np.pi, np.pi, s), rng.uniform(20.0, 35.0, s)
    err_h = np.sort(rng.normal(0.0, 1.0, (s, c)), axis=1)
    err_v = rng.normal(0.0, 3.0, s)
    model = tuple(rng.uniform(lo, hi, s) for lo, hi in ((0.5, 5.0), (0.1, 0.4), (1.0, 5.0),
                                                        (0.5, 2.0), (0.5, 2.0)))  # fmt: skip
    wind = rng.normal(0.0, 8.0, (s, 2)) if seed % 2 else np.zeros((s, 2))
    times = np.arange(0.5, 12.0 + 1e-9, 0.5)
    hills = (*tm.guidance_hills[:2], tm.hard_center_m, tm.hard_semi_axes_m)
    full = kernels.learned_penetration(p, psi, v, err_h, err_v, model, times, 2, wind, hills,
                                       100.0)  # fmt: skip
    got = kernels._learned_penetration(
        p, psi, v, err_h, err_v, *model, times, times[0] / 2, 2, wind, *hills, 100.0, True
    )
    assert np.array_equal(full < 0.0, got < 0.0)
    unsafe = ~(full < 0.0).any(axis=1)
    assert unsafe[0] and not unsafe.all()
    assert ((full >= 0.0) & ~unsafe[:, None]).any()  # a path cut short
    assert np.array_equal(full[unsafe], got[unsafe])
    assert (got[~unsafe] != full[~unsafe]).any()  # (values read only for their sign there)
    ref, got_safe = (
        cg.keep_safe(np.ones((s, c), bool), full),
        cg.keep_safe(np.ones((s, c), bool), got),
    )
    _same(ref, got_safe)


@pytest.mark.parametrize("seed", range(4))
def test_turning_paths_match_the_reference_paths(seed: int) -> None:
    """ring_kernels._turning_paths (the filters' flown paths with the heading's sines and
    cosines by rotation and series) against case_guidance.response_paths (a sin and cos a
    substep): the same positions to 1e-12 relative, on turns that end on the lag's ramp, in
    its decay, no turn and turns wider than the table; only the rows asked for are flown."""
    rng = np.random.default_rng(seed)
    s, c = 6, 41
    p = np.zeros((s, 3))
    p[:, :2] = rng.normal(0.0, 3000.0, (s, 2))
    psi, v = rng.uniform(-np.pi, np.pi, s), rng.uniform(18.0, 45.0, s)
    model = _learned(s, rng)
    err_h = np.linspace(-2.5, 2.5, c)[None, :] * rng.uniform(0.05, 1.0, (s, 1))
    err_h[0, c // 2] = 0.0
    err_v = rng.normal(0.0, 4.0, s)
    t = np.arange(1.0, 20.0 + 1e-9, 1.0)
    ref = cg.response_paths(p, psi, v, err_h, err_v, model, t)
    arrays = (model.heading_tau_s, model.lateral_accel_mps2, model.speed_tau_s,
              model.accel_up_mps2, model.accel_down_mps2)  # fmt: skip
    got = np.full(ref.shape, np.nan)
    rows = np.array([0, 2, 3, 5])
    err_x = np.hstack([err_h, np.zeros((s, 1))])  # (the plan's last column: not flown)
    ring_kernels._turning_paths(got, rows, p, psi, v, err_x, err_v, *arrays, 1.0, t.size, 2)
    _same(ref[rows], got[rows], 1e-12)
    assert np.isnan(got[[1, 4]]).all()


@pytest.mark.parametrize("seed", range(4))
def test_either_turn_is_the_larger_penetration_where_that_leaves_a_clear_heading(
    seed: int,
) -> None:
    """ring_kernels.either_turn against RingGuidance._either_turn's numpy combination: per UAV
    the larger of the two penetrations where some candidate stays clear under both, else the
    learned model's own (the check gives way); rows of each kind are drawn."""
    rng = np.random.default_rng(seed)
    pen = rng.normal(0.0, 1.0, (40, 9))
    pen_f = pen + rng.uniform(0.0, 1.5, pen.shape)  # the fast turn: never clearer here
    pen_f[::5] = pen[::5] - 1.0  # ... except on some rows
    pen[1] = np.abs(pen[1])  # no clear heading at all
    pen[2, 3], pen_f[2] = -0.5, np.abs(pen_f[2])  # clear under the learned turn only
    pen[3, 4], pen_f[3, 4] = -0.5, -0.1  # one heading clear under both
    got = ring_kernels.either_turn(pen, pen_f)
    both = np.maximum(pen, pen_f)
    clear = (both < 0.0).any(axis=1)
    assert not clear[1] and not clear[2] and clear[3]
    np.testing.assert_array_equal(got, np.where(clear[:, None], both, pen))
    np.testing.assert_array_equal(got[2], pen[2])  # the check gives way: the learned turn's
