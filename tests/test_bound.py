"""The dynamic-programme bound (standoff-gcs bound): a true bound, and tight where it can be."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from gcs.metrics import RunLog, aasd_rad, pttr, standoff_error_m
from gcs.mission import HardThreat
from gcs.mission_file import load_mission
from gcs.tools.bound import compute_bound
from gcs.tools.closed_loop import run_closed_loop
from tests.test_guidance_stage import small_mission

ROOT = Path(__file__).resolve().parent.parent


def _still_run(mission, steps: int) -> RunLog:  # type: ignore[no-untyped-def]
    log, _ = run_closed_loop(mission, 1, noise_sigma_rad=0.0, true_trajectories=True, steps=steps)
    return log


def test_bound_of_a_straight_approach_lies_between_exact_and_relaxed_speed() -> None:
    """One UAV 3 km from a stopped target, 40 steps: flying straight at 50 m/s it is within
    1.8 R_sf = 900 m after (3000 - 900) / 150 = 14 steps, so PTTR <= 26 / 40 is the exact best
    (and the bound may not be below it); the relaxation (reach 150 + 2 h per step, score
    relaxed by h) can at most claim (3000 - 900 - 71) / 291 -> 7 steps."""
    m = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)])
    log = _still_run(m, 40)
    b = compute_bound(m, log, 100.0)
    assert 26 / 40 - 1e-9 <= b.pttr <= 34 / 40 + 1e-9, b.pttr
    assert pttr(log) <= b.pttr + 1e-9
    assert standoff_error_m(log) >= b.standoff_error_m - 1e-9


def test_a_hill_in_the_way_lowers_the_bound() -> None:
    hill = HardThreat("wall", (-1500.0, 0.0, 0.0), (300.0, 2500.0, 2000.0))
    m0 = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)])
    m1 = small_mission("ring", [(-3000.0, 0.0, 500.0)], [(0.0, 0.0)], hard=(hill,))
    log = _still_run(m0, 40)
    b0, b1 = compute_bound(m0, log, 100.0), compute_bound(m1, log, 100.0)
    assert b1.pttr < b0.pttr - 0.05
    assert b1.standoff_error_m > b0.standoff_error_m


@pytest.mark.parametrize("guidance", ["paper", "ring"])
def test_closed_loop_never_beats_the_bound(guidance: str) -> None:
    """paper-4uav, its first 60 steps with true states: every metric on its side of the bound."""
    from dataclasses import replace

    m = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    m = replace(m, params=replace(m.params, guidance=guidance))
    log = _still_run(m, 60)
    b = compute_bound(m, log, 100.0)
    assert pttr(log) <= b.pttr + 1e-9
    assert standoff_error_m(log) >= b.standoff_error_m - 1e-9
    assert aasd_rad(log) >= b.aasd_rad - 1e-9
    assert 0.0 < b.pttr < 1.0 and b.standoff_error_m > 0.0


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
    assert main(["bound", "--mission", str(mpath), "--cell-m", "0"]) == 2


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
