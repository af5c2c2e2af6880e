"""The dynamic-programme bound (standoff-gcs bound): a true bound, and tight where it can be."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from gcs.metrics import (
    PTTR_FACTOR,
    RunLog,
    aasd_rad,
    min_hard_clearance_m,
    pttr,
    standoff_error_m,
    steps_above_gth,
)
from gcs.mission import HardThreat, Mission, SoftThreat
from gcs.mission_file import load_mission
from gcs.threats import ThreatMap
from gcs.tools.bound import (
    _free_cells,
    _Grid,
    _reach_rects,
    _soft_free_cells,
    compute_bound,
    path_clearance_m,
    witness,
)
from gcs.tools.closed_loop import run_closed_loop
from tests.test_guidance_stage import small_mission

ROOT = Path(__file__).resolve().parent.parent


def _still_run(mission, steps: int) -> RunLog:  # type: ignore[no-untyped-def]
    log, _ = run_closed_loop(mission, 1, noise_sigma_rad=0.0, true_trajectories=True, steps=steps)
    return log


def test_bound_of_a_straight_approach_is_exact() -> None:
    """One UAV 3 km from a stopped target, heading at it at 30 m/s, 40 steps: accelerating at 3
    m/s^2 to 50 m/s it has flown 50 t - 66.7 m after t = 6.7 s, so it is within 1.8 R_sf = 900
    m after 45 s (15 steps): 25 / 40 is the exact best, and the bound with the start state (c)
    finds it (the witness path too). Without the start speed (v_max at once) it is 26 / 40;
    without the start reach at all the grid's slack accumulates over the approach (the one-step
    programme claims 29 / 40)."""
    m = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)])
    log = _still_run(m, 40)
    b = compute_bound(m, log, 100.0)
    nodyn = compute_bound(m, log, 100.0, dynamics=False)
    plain = compute_bound(m, log, 100.0, fine_m=100.0, use_start=False)
    assert b.pttr == pytest.approx(25 / 40)
    assert nodyn.pttr == pytest.approx(26 / 40)
    assert plain.pttr >= 28 / 40  # the accumulated slack: what (c) removes
    assert witness(m, log, 50.0).pttr == pytest.approx(25 / 40)
    assert witness(m, log, 50.0, dynamics=False).pttr == pytest.approx(26 / 40)
    with pytest.raises(ValueError, match="cell_m"):
        witness(m, log, 200.0)  # a cell wider than a step: no path could move
    assert pttr(log) <= b.pttr + 1e-9
    assert standoff_error_m(log) >= b.standoff_error_m - 1e-9
    assert b.standoff_error_m > nodyn.standoff_error_m > plain.standoff_error_m


def test_start_reach_holds_every_flyable_path() -> None:
    """(c) with the start state: 300 random paths of the kinematic model (turn rate and
    acceleration drawn within the limits every 0.5 s, speed clipped to its range, integrated
    at 10 ms, a steady wind on top) are inside the start reach at every step, and flying
    straight on at full acceleration reaches its far edge (it is tight)."""
    from gcs.tools.bound import _start_reach

    m = small_mission("ring", [(0.0, 0.0, 500.0)], [(5000.0, 0.0)])
    u = m.uavs[0]
    wind = np.array([4.0, -3.0])
    dt, k_steps = 3.0, 12
    sr = _start_reach(u, wind, 0.0, dt, k_steps, True)
    rng = np.random.default_rng(7)
    n, h = 300, 0.01
    psi = np.full(n, u.heading_rad)
    v = np.full(n, u.speed_mps)
    x = np.zeros((n, 2))
    pts = np.zeros((k_steps, n, 2))
    per, hold = int(round(dt / h)), int(round(0.5 / h))
    for i in range(per * (k_steps - 1)):
        if i % hold == 0:
            w = rng.uniform(u.turn_rate_min_radps, u.turn_rate_max_radps, n)
            w[: n // 3] = u.turn_rate_max_radps * rng.choice([-1.0, 1.0], n // 3)
            acc = rng.uniform(u.accel_min_mps2, u.accel_max_mps2, n)
            acc[: n // 4] = u.accel_max_mps2
        if i % per == 0:
            pts[i // per] = x
        v = np.clip(v + acc * h, u.speed_min_mps, u.speed_max_mps)
        psi = psi + w * h
        x = x + h * (v[:, None] * np.stack([np.cos(psi), np.sin(psi)], -1) + wind)
    pts[-1] = x
    for k in range(k_steps):
        for p in pts[k]:
            one = _Grid(np.array([p[0]]), np.array([p[1]]), 0.0)
            assert sr.ok(one, k)[0, 0], (k, p)
    straight = sr.x0 + wind * (k_steps - 1) * dt
    far = sr.dist[k_steps - 1]
    go = np.array([math.cos(u.heading_rad), math.sin(u.heading_rad)])
    edge = _Grid(np.array([straight[0] + (far - 1.0) * go[0]]), np.array([straight[1]]), 0.0)
    assert sr.ok(edge, k_steps - 1)[0, 0]
    back = _Grid(np.array([straight[0] - 0.9 * far * go[0]]), np.array([straight[1]]), 0.0)
    assert not sr.ok(back, k_steps - 1)[0, 0]  # behind the start heading: not in 33 s


def test_segments_between_safe_points_miss_the_hills() -> None:
    """The witness's hill test: 20000 random segments of at most a step between points it
    calls safe never enter the grown hill (sampled every metre), and it calls safe points only
    a few metres outside the grown hill (not half a step)."""
    from gcs.tools.bound import _segment_safe

    hill = HardThreat("h", (0.0, 0.0, 0.0), (900.0, 400.0, 1000.0), yaw_rad=0.6)
    m = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)], hard=(hill,))
    tm = ThreatMap.from_mission(m)
    z, margin, seg = np.asarray(500.0), 90.0, 150.0
    rng = np.random.default_rng(5)
    a = rng.uniform(-1500.0, 1500.0, (200000, 2))
    ang = rng.uniform(0.0, 2 * np.pi, a.shape[0])
    length = seg * np.sqrt(rng.uniform(0.0, 1.0, a.shape[0]))
    b = a + length[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    keep = _segment_safe(tm, a, z, margin, seg) & _segment_safe(tm, b, z, margin, seg)
    a, b = a[keep][:20000], b[keep][:20000]
    near = tm.grown_f_xy(a, z, margin + 60.0)[:, 0] >= 0.0  # the segments that could touch
    assert near.sum() > 300
    tt = np.linspace(0.0, 1.0, 151)[:, None, None]
    f = tm.grown_f_xy(a[None] + tt * (b - a)[None], z, margin)[..., 0]
    assert (f < 0.0).all()
    ring = tm.grown_f_xy(a, z, margin + 8.0)[:, 0] >= 0.0  # within 8 m of the grown hill
    assert ring.any()


def _detour(guidance: str) -> Mission:
    """A 40 m/s target driving under a knoll (1.2 km, hill section 1.2 km + margin at the
    UAV's height, wider than 1.8 R_sf): its follower must go round and catch up."""
    hill = HardThreat("knoll", (3000.0, 0.0, 0.0), (1200.0, 1200.0, 2000.0))
    return small_mission(
        guidance, [(-600.0, 300.0, 500.0)], [(0.0, 0.0)], target_speed_mps=40.0, hard=(hill,)
    )


def test_a_detour_bound_lies_between_real_paths_and_the_plain_programme() -> None:
    """Both guidance laws and the witness path (a real path: checked here) score no better
    than the bound; the fine window (d) and the start reach (c) each tighten it, and it is
    within 3 of 90 steps of the witness (the plain programme is 6 away; before the witness's
    exact hill test it was 7 and 10)."""
    logs = [_still_run(_detour(g), 90) for g in ("ring", "paper")]
    m = _detour("ring")
    b = compute_bound(m, logs[0], 100.0)
    coarse = compute_bound(m, logs[0], 100.0, fine_m=100.0)
    plain = compute_bound(m, logs[0], 100.0, fine_m=100.0, use_start=False)
    for log in logs:
        assert min_hard_clearance_m(log) >= b.margin_m  # the bound's premise holds
        assert pttr(log) <= b.pttr + 1e-9
        assert standoff_error_m(log) >= b.standoff_error_m - 1e-9
    w = witness(m, logs[0], 25.0, trace=True)
    assert w.paths_m is not None
    step = np.hypot(*np.diff(w.paths_m[:, 0], axis=0).T)
    assert step.max() <= m.uavs[0].speed_max_mps * m.params.dt_s + 1e-6
    assert path_clearance_m(m, w.paths_m, b.margin_m) < 0.0  # outside every grown hill
    d = np.hypot(*(w.paths_m[:, 0] - logs[0].target_true_m[:, 0, :2]).T)
    assert np.mean(d <= PTTR_FACTOR * m.params.standoff_m) == pytest.approx(w.pttr)
    assert w.pttr <= b.pttr + 1e-9
    assert b.pttr < coarse.pttr < plain.pttr
    blocked = compute_bound(m, logs[0], 100.0, block=3)  # (f): still a bound
    for log in logs:
        assert pttr(log) <= blocked.pttr + 1e-9
        assert standoff_error_m(log) >= blocked.standoff_error_m - 1e-9
    assert w.pttr <= blocked.pttr + 1e-9
    assert b.pttr - w.pttr <= 3 / 90 + 1e-9 < plain.pttr - w.pttr
    # (g) and the flyable witness: the runs and a flown path under the heading bound, which is
    # no looser than the disc bound
    from gcs.tools.bound import flyable_witness

    head = compute_bound(m, logs[0], 100.0, heading_bins=24)
    for log in logs:
        assert pttr(log) <= head.pttr + 1e-9
    assert head.pttr <= b.pttr + 1e-9
    fw = flyable_witness(m, logs[0], 25.0)
    assert fw.clear and fw.pttr <= head.pttr + 1e-9
    assert fw.pttr >= max(pttr(log) for log in logs) - 2 / 90  # near the laws' real paths


def test_reach_rectangles_are_the_squares_within_reach() -> None:
    """(a): the union of the rectangles is exactly the offsets whose squares lie within rho
    cells (brute force), and a superset when corners are merged."""
    for rho in (0.0, 0.7, 1.5, 3.0, 6.0, 7.3, 24.0):
        r = int(rho) + 3
        ii, jj = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
        want = np.hypot(np.maximum(abs(ii) - 1, 0), np.maximum(abs(jj) - 1, 0)) <= rho + 1e-9
        for cap, exact in ((100, True), (3, False)):
            got = np.zeros_like(want)
            for a, b in _reach_rects(rho, cap):
                got |= (abs(ii) <= a) & (abs(jj) <= b)
            assert (got >= want).all()
            if exact:
                assert (got == want).all(), rho


def test_free_cells_hold_every_point_outside_the_hills() -> None:
    """(c): a cell is forbidden only when every point of it is inside a grown hill (random
    points: a point outside lies in a free cell), and cells deep inside are forbidden."""
    hill = HardThreat("h", (0.0, 0.0, 0.0), (900.0, 400.0, 1000.0), yaw_rad=0.6)
    m = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)], hard=(hill,))
    tm = ThreatMap.from_mission(m)
    grid = _Grid(-1500.0 + 50.0 * np.arange(61), -1500.0 + 50.0 * np.arange(61), 50.0)
    free = _free_cells(tm, grid, 500.0, 90.0)
    pts = np.random.default_rng(3).uniform(-1400.0, 1400.0, (20000, 2))
    out = tm.grown_f_xy(pts, np.asarray(500.0), 90.0)[:, 0] <= 0.0
    i = np.floor((pts[:, 0] + 1525.0) / 50.0).astype(int)
    j = np.floor((pts[:, 1] + 1525.0) / 50.0).astype(int)
    assert free[i[out], j[out]].all()
    assert not free[30, 30] and (~free).sum() > 100


def test_a_hill_in_the_way_lowers_the_bound() -> None:
    hill = HardThreat("wall", (-1500.0, 0.0, 0.0), (300.0, 2500.0, 2000.0))
    m0 = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)])
    m1 = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)], hard=(hill,))
    log = _still_run(m0, 40)
    b0, b1 = compute_bound(m0, log, 100.0), compute_bound(m1, log, 100.0)
    assert b1.pttr < b0.pttr - 0.05
    assert b1.standoff_error_m > b0.standoff_error_m


@pytest.mark.parametrize(
    ("guidance", "noise_deg", "seed"), [("paper", 0.0, 1), ("ring", 0.0, 1), ("ring", 1.0, 2)]
)
def test_closed_loop_never_beats_the_bound(guidance: str, noise_deg: float, seed: int) -> None:
    """paper-4uav, the whole mission (200 m grid, 50 m about the targets, to be quick): every
    metric of the closed loop on its side of the bound with its own allocation, the premise
    (hill clearance) held, and the witness path no better than the bound either. The soft
    rule (h) bounds only a run that kept it (no step at G >= G_TH)."""
    from dataclasses import replace

    m = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    m = replace(m, params=replace(m.params, guidance=guidance))
    log, _ = run_closed_loop(
        m, seed, noise_sigma_rad=np.radians(noise_deg), true_trajectories=noise_deg == 0.0
    )
    b = compute_bound(m, log, 200.0, soft=steps_above_gth(log) == 0)
    assert b.fine_m == 50.0
    assert min_hard_clearance_m(log) >= b.margin_m
    assert pttr(log) <= b.pttr + 1e-9
    assert standoff_error_m(log) >= b.standoff_error_m - 1e-9
    assert aasd_rad(log) >= b.aasd_rad - 1e-9
    assert 0.0 < b.pttr < 1.0 and b.standoff_error_m > 0.0
    if noise_deg == 0.0 and guidance == "ring":
        assert witness(m, log, 100.0).pttr <= b.pttr + 1e-9
        head = compute_bound(m, log, 200.0, heading_bins=24)  # (g): still a bound
        assert pttr(log) <= head.pttr + 1e-9 <= b.pttr + 2e-9


def test_bound_cli_writes_json(tmp_path: Path) -> None:
    m = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)])
    log = _still_run(m, 20)
    path = tmp_path / "run.npz"
    log.save(path)
    from gcs.tools.scenarios import write_mission_yaml

    mpath = write_mission_yaml(m, tmp_path / "m.yaml")
    out = tmp_path / "b.json"
    assert main(["bound", "--mission", str(mpath), "--run-log", str(path), "--json", str(out)]) == 0
    got = json.loads(out.read_text())
    assert got["steps"] == 20 and 0.0 <= got["pttr"] <= 1.0
    assert np.isfinite(got["standoff_error_m"])
    assert got["fine_m"] == 25.0 and got["margin_m"] == pytest.approx(90.0)
    out2 = tmp_path / "b2.json"
    args = ["bound", "--mission", str(mpath), "--run-log", str(path), "--json", str(out2)]
    assert main([*args, "--no-start-state"]) == 0
    assert json.loads(out2.read_text())["pttr"] > got["pttr"]  # accelerating from 30 m/s costs
    assert main(["bound", "--mission", str(mpath), "--cell-m", "0"]) == 2
    assert main(["bound", "--mission", str(mpath), "--margin-m", "-5"]) == 2
    assert main(["bound", "--mission", str(mpath), "--fine-m", "nan"]) == 2
    assert main(["bound", "--mission", str(mpath), "--heading-bins", "1"]) == 2
    assert main(["bound", "--mission", str(mpath), "--heading-window-m", "0"]) == 2
    out3 = tmp_path / "b3.json"
    args3 = ["bound", "--mission", str(mpath), "--run-log", str(path), "--json", str(out3)]
    assert main([*args3, "--heading-bins", "12", "--heading-window-m", "1500", "--flyable"]) == 0
    got3 = json.loads(out3.read_text())
    assert got3["heading_bins"] == 12 and got["heading_bins"] == 0
    assert got3["pttr"] <= got["pttr"] + 1e-9
    assert got3["flyable_clear"] and 0.0 < got3["flyable_pttr"] <= got3["pttr"] + 1e-9
    assert "flyable_pttr" not in got


def test_evaluate_prints_the_distance_to_the_bound(capsys: pytest.CaptureFixture[str]) -> None:
    mission = str(ROOT / "missions" / "paper-4uav.yaml")
    args = ["evaluate", "--mission", mission, "--runs", "1", "--noise-deg", "0", "--alpha", "1"]
    args += ["--steps", "30", "--workers", "1", "--quiet", "--bound", "--bound-cell-m", "200"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "<= bound" in out and "|d-R|" in out
    from gcs.tools.evaluate import evaluate_grid

    res = evaluate_grid(mission, [0.0], [1.0], 1, 1, 1, 30, guidance="paper", bound_cell_m=200.0)
    row = res["rows"][0]
    assert res["guidance"] == "paper"
    assert row["bound_gap"]["pttr"] >= -1e-9
    assert row["bound_gap"]["standoff_error_m"] >= -1e-9
    assert row["bound_gap"]["aasd_rad"] >= -1e-9


# ---- (g): the heading-augmented bound and the flyable witness ---------------------------------


def test_heading_reach_holds_every_flyable_path() -> None:
    """(g): 300 random paths of the kinematic model (airspeed in [v_min, v_max], turn rate and
    acceleration drawn within the limits every 0.5 s, a third at full turn rate, a quarter at
    v_min, a steady wind on top), integrated at 10 ms: every step's move from (cell, heading
    bin) to (cell, bin) is one the relaxation allows; and it is a real restriction: no hovering
    in a cell, no reversal in one step, no step longer than v_max dt + the cells."""
    from gcs.tools.bound_heading import heading_model, step_allowed

    deg = math.pi / 180.0
    g, dt, v_lo, v_hi, om = 25.0, 3.0, 20.0, 50.0, 20.0 * deg
    wind = (4.0, -3.0)
    hm = heading_model(g, dt, v_lo, v_hi, om, 24, wind)
    rng = np.random.default_rng(11)
    n, h, k_steps = 300, 0.01, 12
    psi = rng.uniform(-np.pi, np.pi, n)
    v = rng.uniform(v_lo, v_hi, n)
    x = rng.uniform(-g, g, (n, 2))
    per, hold = int(round(dt / h)), int(round(0.5 / h))
    pts, heads = [x.copy()], [psi.copy()]
    for i in range(per * k_steps):
        if i % hold == 0:
            w = rng.uniform(-om, om, n)
            w[: n // 3] = om * rng.choice([-1.0, 1.0], n // 3)
            acc = rng.uniform(-3.0, 3.0, n)
            acc[n // 3 : n // 3 + n // 4] = -3.0  # down to v_min and held there
        v = np.clip(v + acc * h, v_lo, v_hi)
        psi = psi + w * h
        x = x + h * (v[:, None] * np.stack([np.cos(psi), np.sin(psi)], -1) + wind)
        if (i + 1) % per == 0:
            pts.append(x.copy())
            heads.append(psi.copy())
    cells = [np.floor(p / g + 0.5).astype(int) for p in pts]
    bins = [np.array([hm.bin_of(float(a)) for a in b]) for b in heads]
    checked = 0
    for k in range(k_steps):
        for s in range(n):
            di, dj = cells[k + 1][s] - cells[k][s]
            assert step_allowed(hm, int(bins[k][s]), int(bins[k + 1][s]), int(di), int(dj)), (k, s)
            checked += 1
    assert checked == n * k_steps
    still = heading_model(g, dt, v_lo, v_hi, om, 24)
    assert not step_allowed(still, 0, 0, 0, 0)  # v_min: no hovering
    assert not step_allowed(still, 0, 12, 0, 0) and not step_allowed(still, 0, 12, -4, 0)
    assert not step_allowed(still, 0, 0, -3, 0)  # no step backwards
    assert step_allowed(still, 0, 0, 6, 0) and not step_allowed(still, 0, 0, 8, 0)


def _orbit(guidance: str) -> Mission:
    """A stopped target, R_sf 30 m (1.8 R_sf = 54 m), one UAV 150 m west of it heading east at
    20 m/s with turn rate 5 deg/s and acceleration 0.3 m/s^2 (its least turn radius, 229 m,
    is over four times the PTTR radius)."""
    from dataclasses import replace

    m = small_mission(guidance, [(-150.0, 0.0, 500.0)], [(0.0, 0.0)], standoff_m=30.0)
    deg = math.pi / 180.0
    u = replace(
        m.uavs[0],
        speed_mps=20.0,
        turn_rate_min_radps=-5.0 * deg,
        turn_rate_max_radps=5.0 * deg,
        accel_min_mps2=-0.3,
        accel_max_mps2=0.3,
    )
    return replace(m, uavs=(u,))


def test_turn_limit_binds_about_a_stopped_target() -> None:
    """A case where the turn limit provably binds: with r = 54 m, f(t) = |x - T|^2 has f'' =
    2 (|x'|^2 + (x - T) . x'') >= 2 (v^2 - r (|v'| + v omega)) >= 579 m^2/s^2 while the UAV is
    within r (v >= 20 m/s, |v'| <= 0.3, omega = 5 deg/s; the bracket grows with v), so f,
    convex there, spans at least 579 T^2 / 8 over T seconds inside: no flyable path stays in
    for more than 6.4 s (3 steps) at a time. The disc bound (a) counts 95 of 100 steps in (the
    start reach (c) alone costs 5); the heading bound (g) (72 bins, a 400 m window: measured
    37) is far below it; both laws' runs (1 and 10) and the flyable witness (checked flyable
    here: speeds, turn rates and accelerations within the limits) are at or under it."""
    from gcs.tools.bound import flyable_witness

    k_steps = 100
    logs = [_still_run(_orbit(g), k_steps) for g in ("ring", "paper")]
    m = _orbit("ring")
    disc = compute_bound(m, logs[0], 50.0, fine_m=12.5, window_m=400.0)
    head = compute_bound(m, logs[0], 50.0, fine_m=12.5, window_m=400.0, heading_bins=72)
    assert disc.pttr == pytest.approx(0.95)
    assert head.pttr <= 0.45 and head.heading_bins == 72
    for log in logs:
        assert pttr(log) <= head.pttr + 1e-9
    fw = flyable_witness(m, logs[0], 12.5)
    assert fw.clear  # no hills: nothing to hit
    assert 0.0 < fw.pttr <= head.pttr + 1e-9
    u = m.uavs[0]
    dt = m.params.dt_s
    assert fw.speeds_mps.min() >= u.speed_min_mps - 1e-9
    assert fw.speeds_mps.max() <= u.speed_max_mps + 1e-9
    assert np.abs(np.diff(fw.headings_rad, axis=0)).max() <= u.turn_rate_max_radps * dt + 1e-9
    assert np.abs(np.diff(fw.speeds_mps, axis=0)).max() <= u.accel_max_mps2 * dt + 1e-9
    step = np.hypot(*np.diff(fw.paths_m[:, 0], axis=0).T)
    assert step.min() >= u.speed_min_mps * dt * math.cos(u.turn_rate_max_radps * dt / 2) - 1e-6


def _air_defence_mission(guidance: str = "ring") -> Mission:
    """A stopped target under an air defence (lambda 3, sigma 1 km, G_TH 1.1 at alpha 1): G is
    at least 3 exp(-1/2 (1.04 km / 1 km)^2) = 1.74 over every cell of the 1.8 R_sf disc, so a
    law that keeps every step below G_TH is never within it."""
    sam = SoftThreat("sam", (0.0, 0.0), np.diag([1.0e6, 1.0e6]), 3.0)
    return small_mission(guidance, [(-4000.0, 0.0, 500.0)], [(0.0, 0.0)], soft=(sam,))


def test_soft_free_cells_hold_every_point_below_g_th() -> None:
    """(h): a cell is dropped only when G >= G_TH at every point of it (random points below
    G_TH all lie in kept cells; the cells' corner sums are lower bounds), and cells well inside
    the G_TH contour are dropped."""
    sams = (
        SoftThreat("a", (0.0, 0.0), np.array([[4.0e5, 1.5e5], [1.5e5, 2.0e5]]), 1.6),
        SoftThreat("b", (700.0, -300.0), np.diag([9.0e4, 3.6e5]), 0.9),
    )
    m = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)], soft=sams)
    tm = ThreatMap.from_mission(m)
    grid = _Grid(-1500.0 + 50.0 * np.arange(61), -1500.0 + 50.0 * np.arange(61), 50.0)
    free = _soft_free_cells(tm, grid, 1.1)
    pts = np.random.default_rng(5).uniform(-1500.0, 1500.0, (40000, 2))
    below = tm.soft_g(pts) < 1.1
    i = np.floor((pts[:, 0] + 1525.0) / 50.0).astype(int)
    j = np.floor((pts[:, 1] + 1525.0) / 50.0).astype(int)
    assert free[i[below], j[below]].all()
    centres = np.stack(np.meshgrid(grid.xs, grid.ys, indexing="ij"), -1)
    deep = tm.soft_g(centres) >= 1.3  # well inside: its cells' corners are all above 1.1
    assert deep.sum() > 50 and not free[deep].any()
    assert _soft_free_cells(tm, grid, math.nan).all()  # no G_TH: nothing dropped


def test_an_air_defence_over_the_target_bounds_a_law_that_keeps_g_th() -> None:
    """(h): with the rule the bound, the witness and the flyable witness are all 0 (the disc is
    inside G >= G_TH), without it the UAV reaches the disc; the ring keeps the rule and so lies
    under the soft bound."""
    m = _air_defence_mission()
    log = _still_run(m, 60)
    assert steps_above_gth(log) == 0  # the premise of (h)
    soft = compute_bound(m, log, 100.0)
    free = compute_bound(m, log, 100.0, soft=False)
    assert soft.soft_g_th == pytest.approx(1.1) and math.isnan(free.soft_g_th)
    assert soft.pttr == 0.0 < free.pttr
    assert pttr(log) <= soft.pttr + 1e-9
    assert standoff_error_m(log) >= soft.standoff_error_m - 1e-9
    assert soft.standoff_error_m > free.standoff_error_m
    w = witness(m, log, 50.0, trace=True)
    assert w.pttr == 0.0 and w.paths_m is not None
    tm = ThreatMap.from_mission(m)
    assert (tm.soft_g(w.paths_m[1:]) < 1.1).all()
    assert witness(m, log, 50.0, soft=False).pttr == pytest.approx(free.pttr, abs=2 / 60)
    from gcs.tools.bound import flyable_witness

    fw = flyable_witness(m, log, 50.0)
    assert fw.soft_steps == 0 and fw.pttr == 0.0
    fw_free = flyable_witness(m, log, 50.0, soft=False)
    assert fw_free.soft_steps > 0 and 0.0 < fw_free.pttr <= free.pttr + 1e-9
