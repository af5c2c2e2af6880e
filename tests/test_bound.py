"""The dynamic-programme bound (standoff-gcs bound): a true bound, and tight where it can be."""

from __future__ import annotations

import json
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
)
from gcs.mission import HardThreat, Mission
from gcs.mission_file import load_mission
from gcs.threats import ThreatMap
from gcs.tools.bound import (
    _free_cells,
    _Grid,
    _reach_rects,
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
    """One UAV 3 km from a stopped target, 40 steps: flying straight at 50 m/s it is within
    1.8 R_sf = 900 m after (3000 - 900) / 150 = 14 steps, so 26 / 40 is the exact best (the
    witness path finds it, and the bound may not be below it). The reach from the start (c)
    makes the bound exact; without it the grid's slack accumulates over the approach (the
    one-step programme claims 29 / 40)."""
    m = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)])
    log = _still_run(m, 40)
    b = compute_bound(m, log, 100.0)
    plain = compute_bound(m, log, 100.0, fine_m=100.0, use_start=False)
    assert b.pttr == pytest.approx(26 / 40)
    assert plain.pttr >= 28 / 40  # the accumulated slack: what (c) removes
    assert witness(m, log, 50.0).pttr == pytest.approx(26 / 40)
    with pytest.raises(ValueError, match="cell_m"):
        witness(m, log, 200.0)  # a cell wider than a step: no path could move
    assert pttr(log) <= b.pttr + 1e-9
    assert standoff_error_m(log) >= b.standoff_error_m - 1e-9
    assert b.standoff_error_m > plain.standoff_error_m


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
    within 7 of 90 steps of the witness (the plain programme was 10 away)."""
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
    assert b.pttr - w.pttr <= 7 / 90 + 1e-9 < plain.pttr - w.pttr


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
    (hill clearance) held, and the witness path no better than the bound either."""
    from dataclasses import replace

    m = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    m = replace(m, params=replace(m.params, guidance=guidance))
    log, _ = run_closed_loop(
        m, seed, noise_sigma_rad=np.radians(noise_deg), true_trajectories=noise_deg == 0.0
    )
    b = compute_bound(m, log, 200.0)
    assert b.fine_m == 50.0
    assert min_hard_clearance_m(log) >= b.margin_m
    assert pttr(log) <= b.pttr + 1e-9
    assert standoff_error_m(log) >= b.standoff_error_m - 1e-9
    assert aasd_rad(log) >= b.aasd_rad - 1e-9
    assert 0.0 < b.pttr < 1.0 and b.standoff_error_m > 0.0
    if noise_deg == 0.0 and guidance == "ring":
        assert witness(m, log, 100.0).pttr <= b.pttr + 1e-9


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
    assert main(["bound", "--mission", str(mpath), "--cell-m", "0"]) == 2
    assert main(["bound", "--mission", str(mpath), "--margin-m", "-5"]) == 2
    assert main(["bound", "--mission", str(mpath), "--fine-m", "nan"]) == 2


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
