"""The guidance side's compiled kernels (gcs.pipeline.guidance_kernels) against the numpy
reference they replace: each piece on random states near paper-4uav's hills and air defences,
the whole case guidance, the response model, and that Pipeline() warms every kernel up."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.mission_file import load_mission
from gcs.pipeline import case_guidance as cg
from gcs.pipeline import guidance_kernels, kernels
from gcs.pipeline.case_guidance import CaseGuidance, UavLimits
from gcs.pipeline.response import ResponseLearner, ResponseModel
from gcs.threats import ThreatMap
from tests.kernel_compare import both, same

pytestmark = pytest.mark.skipif(not kernels.enabled(), reason="STANDOFF_KERNELS=numpy")

ROOT = Path(__file__).resolve().parent.parent
S, C = 6, 61


_both = both


def _same(ref: Any, got: Any, rtol: float = 0.0) -> None:
    """Equal structure; floats within rtol (0: bit-identical, else atol 1e-12), NaN where NaN."""
    same(ref, got, rtol, atol=1e-12)


@pytest.fixture(scope="module")
def threats() -> ThreatMap:
    return ThreatMap.from_mission(load_mission(ROOT / "missions" / "paper-4uav.yaml"))


def _state(tm: ThreatMap, seed: int) -> dict[str, Any]:
    """UAVs near hills and air defences (some inside both), at the hills' heights."""
    rng = np.random.default_rng(seed)
    p = np.zeros((S, 3))
    near_hill = tm.hard_center_m[rng.integers(0, tm.n_hard, S), :2]
    near_soft = tm.soft_center_m[rng.integers(0, tm.soft_intensity.size, S)]
    p[:, :2] = np.where(rng.random((S, 1)) < 0.5, near_hill, near_soft)
    p[:, :2] += rng.normal(0.0, 1500.0, (S, 2))
    p[:, 2] = rng.uniform(200.0, 1500.0, S)
    dummy = p[:, :2] + rng.normal(0.0, 800.0, (S, 2))
    dummy[0] = np.nan  # a UAV without a task
    dummy[1] = p[1, :2] + 50.0  # within r_TH: Case 4
    dummy_vel = rng.normal(0.0, 8.0, (S, 3))
    dummy_vel[0] = np.nan
    model = ResponseModel(
        rng.uniform(0.5, 5.0, S), rng.uniform(2.0, 8.0, S), rng.uniform(1.0, 5.0, S),
        rng.uniform(0.5, 2.0, S), rng.uniform(0.5, 2.0, S), rng.uniform(0.3, 2.0, S),
    )  # fmt: skip
    lim = UavLimits(*(np.full(S, x) for x in (15.0, 40.0, -2.0, 2.0, -0.3, 0.3)))
    return {
        "p": p,
        "psi": rng.uniform(-np.pi, np.pi, S),
        "v": rng.uniform(18.0, 35.0, S),
        "dummy": dummy,
        "dummy_vel": dummy_vel,
        "model": model,
        "lim": lim,
        "wind": rng.normal(0.0, 6.0, (S, 2)),
    }


@pytest.mark.parametrize("seed", range(6))
def test_reachable_under_the_learned_response(threats: ThreatMap, seed: int) -> None:
    st = _state(threats, seed)
    g = CaseGuidance()
    ref, got = _both(lambda: g.reachable(st["v"], st["lim"], st["model"]))
    (grid_r, *vr), (grid_k, *vk) = ref, got
    for name in ("delta_rad", "lo_rad", "hi_rad", "spacing_rad", "look_rates_radps"):
        _same(getattr(grid_r, name), getattr(grid_k, name), 1e-13)
    _same(grid_r.look_time_s, grid_k.look_time_s, 1e-13)
    _same(tuple(vr), tuple(vk), 1e-13)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("windy", [False, True])
def test_look_ahead(threats: ThreatMap, seed: int, windy: bool) -> None:
    """Candidates, V_a, psi_a (where Case 1 can read it), psi_min and the soft trigger."""
    st = _state(threats, seed)
    g = CaseGuidance(g_th=0.5)  # a low threshold: some look-ahead points trigger it
    grid = st["lim"].turn_grid(g.dt_s, g._frac)
    wind = st["wind"] if windy else None
    ref, got = _both(lambda: g._look_ahead(st["p"], st["psi"], st["v"], grid, threats, wind))
    cand_r, va_r, psi_a_r, psi_min_r, trig_r = ref
    cand_k, va_k, psi_a_k, psi_min_k, trig_k = got
    _same(cand_r, cand_k, 1e-15)
    _same(va_r, va_k)
    _same(psi_a_r, psi_a_k, 1e-12)
    _same(psi_min_r, psi_min_k, 1e-12)
    _same(trig_r, trig_k)


def test_look_ahead_sees_hills_and_air_defences(threats: ThreatMap) -> None:
    """The cases above exercise what they compare: V_a restricts and soft threats trigger."""
    g = CaseGuidance(g_th=0.5)
    restricted = triggered = 0
    for seed in range(8):
        st = _state(threats, seed)
        grid = st["lim"].turn_grid(g.dt_s, g._frac)
        _, va, _, _, trig = g._look_ahead(st["p"], st["psi"], st["v"], grid, threats, None)
        restricted += int((~va).any(axis=1).sum())
        triggered += int(trig.sum())
    assert restricted > 0 and triggered > 0


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("windy", [False, True])
@pytest.mark.parametrize("learned", [False, True])
def test_table1(threats: ThreatMap, seed: int, windy: bool, learned: bool) -> None:
    st = _state(threats, seed)
    g = CaseGuidance(g_th=0.5, alpha=0.8)
    rng = np.random.default_rng(100 + seed)
    grid = st["lim"].turn_grid(g.dt_s, g._frac)
    v = st["v"]
    cand = cg.wrap_pi(st["psi"][:, None] + grid.delta_rad)
    in_va = rng.random((S, C)) < 0.7
    in_va[1], in_va[2] = True, False  # Case 4 (dummy within r_TH), Case 1
    trig = rng.random(S) < 0.5
    trig[1], trig[3] = False, True
    bounds = (v - 5.0, v + 5.0, np.full(S, -6.0), np.full(S, 6.0))
    psi_a, psi_min = rng.uniform(-np.pi, np.pi, S), rng.uniform(-np.pi, np.pi, S)
    wind, model = st["wind"] if windy else None, st["model"] if learned else None
    args = (st["p"], st["psi"], v, bounds, cand, in_va, psi_a, psi_min, trig, st["dummy"],
            st["dummy_vel"], wind, model)  # fmt: skip
    ref, got = _both(lambda: g._table1(*args))
    _same(ref[0], got[0])  # the case
    _same(ref[1], got[1], 1e-12)  # the desired heading
    _same(ref[2], got[2])  # the admissible set
    _same(ref[3], got[3], 1e-12)  # the speed
    assert {1, 4} <= set(ref[0].tolist())


def test_keep_safe_and_closest_admissible_are_bit_identical() -> None:
    rng = np.random.default_rng(5)
    n = 40
    pen = rng.normal(0.0, 1.0, (n, C))
    pen[0] = np.abs(pen[0]) + 0.1  # nothing safe: the least penetration
    pen[1, :] = 0.5
    pen[1, 7] = 0.2  # ... with one least value
    pen[2, 3] = np.nan
    adm = rng.random((n, C)) < 0.3
    adm[4] = False  # nothing admissible
    ref, got = _both(lambda: cg.keep_safe(adm, pen))
    _same(ref, got)
    assert ref[1][0] and not ref[1][3]
    lim = UavLimits(*(np.full(n, x) for x in (15.0, 40.0, -2.0, 2.0, -0.3, 0.3)))
    grid = lim.turn_grid(3.0, np.linspace(0.0, 1.0, C))
    psi = rng.uniform(-np.pi, np.pi, n)
    cand = cg.wrap_pi(psi[:, None] + grid.delta_rad)
    desired = psi + rng.normal(0.0, 1.0, n)
    desired[5] = psi[5] + 0.3 * grid.delta_rad[5, 40]  # reachable: taken exactly
    desired[6] = np.nan
    ref, got = _both(lambda: cg.closest_admissible(psi, cand, grid.delta_rad, adm, desired, grid))
    _same(ref, got)
    assert ref[3].any() and not ref[3].all()


@pytest.mark.parametrize("seed", range(4))
def test_commands(threats: ThreatMap, seed: int) -> None:
    """Turn planning (heading errors over the grid and the speed command), both entries."""
    st = _state(threats, seed)
    g = CaseGuidance()
    grid, _, _ = g.reachable(st["v"], st["lim"], st["model"])
    rng = np.random.default_rng(seed)
    speed = st["v"] + rng.normal(0.0, 4.0, S)
    ref, got = _both(lambda: g.commands(st["v"], speed, grid.delta_rad, st["lim"], st["model"]))
    _same(ref, got, 1e-12)
    change = grid.delta_rad[:, 17]
    ref, got = _both(
        lambda: g.learned_command(st["psi"], st["v"], change, speed, st["lim"], st["model"])
    )
    _same(ref, got, 1e-12)


@pytest.mark.parametrize("chi2", [4.0, 0.0])
def test_response_model_is_bit_identical(chi2: float) -> None:
    rng = np.random.default_rng(7)
    n = 5
    learner = ResponseLearner(*(rng.uniform(0.5, 4.0, n) for _ in range(5)), brake_chi2=chi2)
    st = learner.start()
    st.sse_h[:] = rng.exponential(3.0, st.sse_h.shape)
    st.sse_v[:] = rng.exponential(3.0, st.sse_v.shape)
    st.sse_v[1, 3, 4, 5] = -50.0  # a clear minimum
    st.sse_v[2] = st.sse_v[2].min()  # ties everywhere: the first
    st.sse_h[3, 2, 2] = np.nan  # NaN: np.argmin's first NaN
    st.sse_v[4, 0, 1, 2] = np.nan
    ref, got = _both(lambda: learner.model(st))
    for name in ("heading_tau_s", "lateral_accel_mps2", "speed_tau_s", "accel_up_mps2",
                 "accel_down_mps2", "brake_accel_mps2"):  # fmt: skip
        _same(getattr(ref, name), getattr(got, name))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("windy", [False, True])
@pytest.mark.parametrize("learned", [False, True])
def test_case_guidance_matches_reference(
    threats: ThreatMap, seed: int, windy: bool, learned: bool
) -> None:
    """The whole stage, safety filter included, gives the reference's commands."""
    st = _state(threats, seed)
    g = CaseGuidance(alpha=0.8, g_th=0.9)
    active = np.ones(S, bool)
    active[-1] = False

    model, wind = st["model"] if learned else None, st["wind"] if windy else None

    def run() -> cg.GuidanceResult:
        return g(st["p"], st["psi"], st["v"], st["lim"], st["dummy"], st["dummy_vel"], threats,
                 active, model, wind)  # fmt: skip

    ref, got = _both(run)
    _same(ref.case, got.case)
    _same(ref.unsafe, got.unsafe)
    _same(ref.heading_rad, got.heading_rad, 1e-11)
    _same(ref.speed_mps, got.speed_mps, 1e-11)


def test_pipeline_warms_the_guidance_kernels_up() -> None:
    """After Pipeline() the closed loop adds no specialisation of a guidance kernel."""
    from gcs.pipeline.pipeline import Pipeline
    from gcs.tools.closed_loop import run_closed_loop

    mission = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    # the paper guidance, whose stages these kernels are (the ring's: test_ring_kernels.py)
    mission = replace(mission, params=replace(mission.params, guidance="paper"))
    Pipeline(mission)
    names = ("_learned_reach", "_look_ahead", "_table1", "_keep_safe", "_closest",
             "_response_values", "_commands", "_dummy_plan", "_response_update",
             "_near_hills", "_allocation_costs", "_allocation_result",
             "_learned_front", "_learned_back", "_learned_guidance")  # fmt: skip
    dispatchers = [getattr(guidance_kernels, n) for n in names]
    before = [len(d.signatures) for d in dispatchers]
    assert all(n >= 1 for n in before)  # warmed up
    run_closed_loop(mission, 0, noise_sigma_rad=math.radians(1.0), steps=40)
    assert [len(d.signatures) for d in dispatchers] == before


# ---- numba's disk cache in a read-only install ------------------------------------------------
def test_kernels_import_and_cache_where_no_cache_directory_is_writable(tmp_path: Path) -> None:
    """Where numba finds no writable cache location (as in a read-only install with a read-only
    home: simulated by allowing only NUMBA_CACHE_DIR's locator, pointed at an unwritable path),
    the import does not fail: the cache moves to the temporary directory, and is written."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator",
               NUMBA_CACHE_DIR="/proc/standoff-no-cache", TMPDIR=str(tmp_path))  # fmt: skip
    code = (
        "import numpy as np\n"
        "from gcs import kernel_config\n"
        "from gcs.pipeline import kernels\n"
        "print(kernel_config.CACHE_FALLBACK)\n"
        "print(float(kernels.lag_change(np.ones(1), 1.0, np.ones(1), np.ones(1), np.ones(1))[0]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600, check=False)  # fmt: skip
    assert out.returncode == 0, out.stderr
    where, value = out.stdout.split()
    assert where == str(tmp_path / f"standoff-numba-{os.getuid()}")
    assert abs(float(value) - (1.0 - math.exp(-1.0))) < 1e-12
    assert any(p.suffix == ".nbc" for p in Path(where).rglob("*"))  # the machine code was kept
    assert "cannot write its disk cache" in out.stderr  # and the move was logged


def test_kernels_compile_uncached_without_any_writable_directory(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from gcs import kernel_config

    monkeypatch.setattr(kernel_config, "CACHE_FALLBACK", None)
    monkeypatch.setattr(kernel_config, "_fallback_cache_dir", lambda: None)
    asked: list[bool] = []

    def make(cache: bool) -> str:
        asked.append(cache)
        if cache:
            raise RuntimeError("cannot cache function 'f': no locator available for file 'x'")
        return "compiled"

    assert kernel_config._cached(make, "f") == "compiled"
    assert asked == [True, False] and kernel_config.CACHE_FALLBACK == "off"
    with pytest.raises(RuntimeError, match="something else"):  # other errors are not hidden
        kernel_config._cached(
            lambda cache: (_ for _ in ()).throw(RuntimeError("something else")), "g"
        )


@pytest.mark.parametrize("seed", range(10))
def test_dummy_targets_match_reference(threats: ThreatMap, seed: int) -> None:
    """Formation points, velocities and turns of 1-3 (and, through the numpy code, 4) followers
    per target around paper-4uav's hills and air defences, some formations turned before."""
    from gcs.pipeline.dummy_targets import DummyTargetPlanner

    rng = np.random.default_rng(seed)
    n_tgt = 4
    target = np.zeros((n_tgt, 3))
    target[:, :2] = tm_pick(threats, rng, n_tgt) + rng.normal(0.0, 400.0, (n_tgt, 2))
    vel = rng.normal(0.0, 5.0, (n_tgt, 3))
    heading = rng.uniform(-np.pi, np.pi, n_tgt)
    sizes = [1, 2, 3, 4 if seed % 3 == 0 else 0]
    assign = np.concatenate([np.full(k, n) for n, k in enumerate(sizes)]).astype(np.int64)
    assign = np.concatenate([assign, [-1, n_tgt]])  # one idle UAV, one beyond the targets
    rng.shuffle(assign)
    uav = np.zeros((assign.size, 3))
    uav[:, :2] = rng.normal(0.0, 3000.0, (assign.size, 2)) + target[0, :2]
    uav[:, 2] = rng.uniform(300.0, 1200.0, assign.size)
    prev = np.where(rng.random(n_tgt) < 0.4, np.deg2rad(rng.choice([-30.0, 20.0, 90.0])), 0.0)
    for planner in (DummyTargetPlanner(g_th=0.6), DummyTargetPlanner(threat_margin_m=0.0),
                    DummyTargetPlanner(avoid_threats=False)):  # fmt: skip
        ref, got = _both(lambda p=planner: p(uav, assign, target, vel, heading, threats, prev))
        _same(ref.position_m, got.position_m, 1e-12)
        _same(ref.velocity_mps, got.velocity_mps)
        _same(ref.offset_rad, got.offset_rad)


def tm_pick(tm: ThreatMap, rng: np.random.Generator, n: int) -> np.ndarray:
    """n points at hills or air defences, at random."""
    hills = tm.hard_center_m[rng.integers(0, tm.n_hard, n), :2]
    soft = tm.soft_center_m[rng.integers(0, tm.soft_intensity.size, n)]
    return np.where(rng.random((n, 1)) < 0.5, hills, soft)


def test_dummy_targets_cases_turn_formations(threats: ThreatMap) -> None:
    """The cases above exercise the turn search: some formations turn, some stay."""
    from gcs.pipeline.dummy_targets import DummyTargetPlanner

    turned = stayed = 0
    for seed in range(10):
        rng = np.random.default_rng(seed)
        target = np.zeros((4, 3))
        target[:, :2] = tm_pick(threats, rng, 4) + rng.normal(0.0, 400.0, (4, 2))
        assign = np.array([0, 1, 1, 2, 2, 2, 3], np.int64)
        uav = np.zeros((7, 3))
        uav[:, 2] = 500.0
        out = DummyTargetPlanner(g_th=0.6)(uav, assign, target, np.zeros((4, 3)), np.zeros(4),
                                           threats, np.zeros(4))  # fmt: skip
        turned += int((out.offset_rad != 0.0).sum())
        stayed += int((out.offset_rad == 0.0).sum())
    assert turned > 0 and stayed > 0


@pytest.mark.parametrize("learn", [True, False])
def test_response_update_state_matches_reference(learn: bool) -> None:
    """Every field of the learned state after steps with invalid UAVs, missing commands, a
    telemetry gap and commands too small to learn from."""
    n = 5
    learner = ResponseLearner(*(np.full(n, x) for x in (2.0, 6.0, 3.0, 1.0, 1.5)), learn=learn)

    def fly() -> list[Any]:
        rng = np.random.default_rng(9)
        st = learner.start()
        psi, v = np.zeros(n), np.full(n, 25.0)
        out = []
        for k in range(10):
            valid = np.ones(n, bool)
            valid[1] = k % 3 != 0
            t = 3.0 * k + (20.0 if k == 6 else 0.0)  # a gap past max_gap_s
            heading = psi.copy()
            heading[2] = np.nan if k == 4 else heading[2]
            st = learner.update(st, t, heading, v, valid)
            out.append(st)
            cmd_h, cmd_v = psi + rng.normal(0, 0.6, n), v + rng.normal(0, 3.0, n)
            cmd_h[3], cmd_v[3] = np.nan, np.nan  # no command sent
            cmd_h[4] = psi[4] + 1e-4  # below min_heading_error_rad
            st = learner.sent(st, cmd_h, cmd_v)
            psi, v = psi + 0.5 * (cmd_h - psi), v + 0.4 * (cmd_v - v)
            psi[3], v[3] = 0.1 * k, 25.0
        return out

    ref, got = _both(fly)
    for a, b in zip(ref, got, strict=True):
        for name in ("sse_h", "sse_v"):
            _same(getattr(a, name), getattr(b, name), 1e-12)
        for name in ("last_time_s", "last_heading_rad", "last_speed_mps", "cmd_heading_rad",
                     "cmd_speed_mps", "samples_h", "samples_v"):  # fmt: skip
            _same(getattr(a, name), getattr(b, name))
    assert (ref[-1].samples_h > 0).any() == learn


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("windy", [False, True])
@pytest.mark.parametrize("learned", [False, True])
def test_near_hills(threats: ThreatMap, seed: int, windy: bool, learned: bool) -> None:
    st = _state(threats, seed)
    g = CaseGuidance()
    model, wind = st["model"] if learned else None, st["wind"] if windy else None
    ref, got = _both(lambda: g._near_hills(st["p"], st["v"], threats, model, wind))
    _same(ref, got)
    assert ref[0].any() and not ref[0].all()


def test_wrap_is_wrap_pi_bit_for_bit() -> None:
    from gcs.pipeline.bearings import wrap_pi

    rng = np.random.default_rng(2)
    x = np.concatenate([rng.uniform(-20.0, 20.0, 4000), rng.uniform(-4.0, 4.0, 4000)])
    x = np.concatenate([x, [np.pi, -np.pi, 0.0, -0.0, 2 * np.pi, -2 * np.pi, 1e300,
                            np.nextafter(np.pi, 0.0), np.nextafter(-np.pi, 0.0)]])  # fmt: skip
    got = np.array([guidance_kernels._wrap(float(a)) for a in x])
    ref = wrap_pi(x)
    assert np.array_equal(got, ref) and np.array_equal(np.signbit(got), np.signbit(ref))


@pytest.mark.parametrize("seed", range(12))
def test_allocation_matches_reference(seed: int) -> None:
    """K-coverage with free UAVs, inactive UAVs and degraded coverage (fewer UAVs than N K)."""
    from gcs.pipeline.allocation import KCoverageAllocator

    rng = np.random.default_rng(seed)
    n_uav, n_tgt, k = int(rng.integers(1, 13)), int(rng.integers(1, 5)), int(rng.integers(1, 4))
    uav = rng.normal(0.0, 2000.0, (n_uav, 3))
    tgt = rng.normal(0.0, 2000.0, (n_tgt, 3))
    active = rng.random(n_uav) < 0.8
    ref, got = _both(lambda: KCoverageAllocator(coverage_k=k)(uav, tgt, active))
    _same(ref.target, got.target)
    _same(ref.covered, got.covered)
    assert ref.cost_m == got.cost_m
