"""``standoff-gcs evaluate``: the Monte Carlo grid (paper Sec. IV-C, Tables 3-4) on a tiny grid."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.cli import main
from gcs.metrics import run_metrics
from gcs.mission_file import load_mission
from gcs.tools.closed_loop import run_closed_loop, with_alpha
from gcs.tools.evaluate import (
    evaluate_grid,
    parse_float_list,
    run_seed,
    table_columns,
    table_rows,
)

ROOT = Path(__file__).resolve().parent.parent
MISSION = str(ROOT / "missions" / "paper-4uav.yaml")
TIMING_KEYS = {"step_ms_p50", "step_ms_p99"}  # wall-clock measurements, not reproducible

ROW_KEYS = {
    "noise_deg",
    "alpha",
    "runs",
    "armse_m",
    "armse_median_m",
    "armse_p95_m",
    "crb_m",
    "ttlr",
    "asd_m",
    "aasd_rad",
    "pttr",
    "hard_threat_incursions",
    "steps_above_gth",
    "min_separation_m",
    "step_ms_p50",
    "step_ms_p99",
}


def _tiny(tmp_path: Path, name: str, *extra: str) -> dict[str, Any]:
    out = tmp_path / name
    rc = main(
        [
            "evaluate",
            "--mission",
            MISSION,
            "--runs",
            "2",
            "--steps",
            "40",
            "--noise-deg",
            "0,1",
            "--alpha",
            "0.8",
            "--seed",
            "3",
            "--quiet",
            "--json",
            str(out),
            *extra,
        ]
    )
    assert rc == 0
    text = out.read_text()
    # strict JSON: no NaN / Infinity tokens
    data = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    return data


def _stable_rows(data: dict[str, Any]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in data["rows"]]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _tiny(tmp_path_factory.mktemp("eval"), "a.json", "--workers", "2")


def test_json_shape_and_ttlr(tiny: dict[str, Any]) -> None:
    assert tiny["mission"] == "paper-4uav"
    assert tiny["seed"] == 3 and tiny["runs"] == 2
    assert isinstance(tiny["wall_s"], float)
    rows = tiny["rows"]
    assert len(rows) == 2  # 2 noise levels x 1 alpha
    assert [(r["noise_deg"], r["alpha"]) for r in rows] == [(0.0, 0.8), (1.0, 0.8)]
    for r in rows:
        assert ROW_KEYS <= set(r)
        assert r["runs"] == 2
        assert len(r["armse_m"]) == 2 and len(r["crb_m"]) == 2  # paper-4uav: 2 targets
        assert r["hard_threat_incursions"] == 0
    true_row, est_row = rows
    # noise 0 = true trajectories: ARMSE/CRB meaningless (null), TTLR 1 by definition
    assert true_row["armse_m"] == [None, None] and true_row["crb_m"] == [None, None]
    assert true_row["ttlr"] == pytest.approx(1.0)
    # noise 1 deg: TTLR against the true-trajectory runs with the same alpha and seeds
    assert est_row["ttlr"] is not None and math.isfinite(est_row["ttlr"])
    assert est_row["ttlr"] > 0.5
    assert all(v is not None and v > 0 for v in est_row["armse_m"])
    # 2 reference runs + 2 estimated runs, each flown once
    assert tiny["runs_flown"] == 4


def test_rows_pool_the_runs_as_flown_alone(tiny: dict[str, Any]) -> None:
    """Each cell is the mean over its runs of the metrics of that run flown on its own (seed
    ``run_seed(3, r)``), not something evaluate computes differently."""
    mission = with_alpha(load_mission(MISSION, include_truth=True), 0.8)
    sigma = math.radians(1.0)
    per_run = []
    for r in range(2):
        log, _ = run_closed_loop(mission, run_seed(3, r), noise_sigma_rad=sigma, steps=40)
        per_run.append(run_metrics(log, sigma, sigma))
    est_row = tiny["rows"][1]
    for key in ("pttr", "asd_m", "aasd_rad"):
        assert est_row[key] == pytest.approx(np.mean([m[key] for m in per_run]), rel=1e-12), key
    assert est_row["hard_threat_incursions"] == sum(m["hard_threat_incursions"] for m in per_run)


def test_same_seed_same_numbers(tiny: dict[str, Any], tmp_path: Path) -> None:
    again = _tiny(tmp_path, "b.json", "--workers", "2")
    assert _stable_rows(again) == _stable_rows(tiny)


def test_workers_do_not_change_numbers(tiny: dict[str, Any], tmp_path: Path) -> None:
    one = _tiny(tmp_path, "c.json", "--workers", "1")
    assert one["workers"] == 1
    assert _stable_rows(one) == _stable_rows(tiny)


def test_reference_runs_flown_without_noise_zero() -> None:
    """TTLR needs the true-trajectory runs even when noise 0 is not in the grid."""
    res = evaluate_grid(MISSION, [1.0], [0.8, 1.0], runs=1, seed=3, workers=1, steps=20)
    assert len(res["rows"]) == 2
    assert all(r["noise_deg"] == 1.0 for r in res["rows"])
    assert all(r["ttlr"] is not None for r in res["rows"])
    assert res["runs_flown"] == 4  # 2 alphas x (1 reference + 1 estimated)


def test_seed_derivation_pairs_runs() -> None:
    assert run_seed(1, 0) != run_seed(1, 1) != run_seed(2, 0)
    assert run_seed(1, 5) == run_seed(1, 5)


def test_table_printed_with_headers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = _tiny(tmp_path, "d.json", "--workers", "1")
    out = capsys.readouterr().out
    for h in table_columns(2):
        assert h in out, h
    assert "wall time" in out and "p50" in out and "p99" in out
    # every row of the JSON is printed, its cells in the columns' order
    for cells in table_rows(data):
        pattern = r"\s+".join(re.escape(c) for c in cells if c)
        assert re.search(pattern, out), cells


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--alpha", "1.5"], "--alpha"),
        (["--alpha", "0"], "--alpha"),
        (["--alpha", "0.8,x"], "--alpha"),
        (["--noise-deg", "-1"], "--noise-deg"),
        (["--noise-deg", "1,,2"], "--noise-deg"),
        (["--runs", "0"], "--runs"),
        (["--runs", "two"], "--runs"),
    ],
)
def test_bad_arguments_exit_2(
    args: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["evaluate", "--mission", MISSION, "--quiet", *args])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert needle in err
    assert len(err.splitlines()) == 1
    assert "Traceback" not in err


def test_bad_mission_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    rc = main(["evaluate", "--mission", str(bad), "--runs", "1", "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "Traceback" not in err
    rc = main(["evaluate", "--mission", str(tmp_path / "missing.yaml"), "--quiet"])
    assert rc == 2


def test_parse_float_list() -> None:
    assert parse_float_list("0, 0.5,1", "--x") == [0.0, 0.5, 1.0]
    for bad in ("", "a", "1,", "nan", "inf"):
        with pytest.raises(ValueError, match="--x"):
            parse_float_list(bad, "--x")


def test_dask_local_cluster_gives_the_same_numbers(tiny: dict[str, Any]) -> None:
    """The same tiny grid on a Dask LocalCluster of 2 worker processes (OS-chosen ports)."""
    res = evaluate_grid(
        MISSION, [0.0, 1.0], [0.8], runs=2, seed=3, workers=2, steps=40, scheduler="local"
    )
    assert res["scheduler"] == "local" and res["runs_flown"] == 4
    assert _stable_rows(res) == _stable_rows(tiny)


def test_a_grid_resumes_from_its_journal(tiny: dict[str, Any], tmp_path: Path) -> None:
    """Kill a grid after two runs (and mid-line): --resume flies only the two missing runs and
    gives the same numbers as the grid flown in one go."""
    out = tmp_path / "g.json"
    first = _tiny(tmp_path, "g.json", "--workers", "1")
    journal = tmp_path / "g.runs.jsonl"
    lines = journal.read_text().splitlines()
    assert first["runs_flown"] == 4 and len(lines) == 4
    journal.write_text("\n".join(lines[:2]) + "\n" + lines[2][:40])  # two runs and a torn line
    again = _tiny(tmp_path, "g.json", "--workers", "1", "--resume")
    assert (again["runs_flown"], again["runs_resumed"]) == (2, 2)
    assert _stable_rows(again) == _stable_rows(tiny)
    assert out.is_file()
    # another grid (other steps) in the same journal is not taken for this one
    other = evaluate_grid(
        MISSION, [1.0], [0.8], runs=2, seed=3, workers=1, steps=20, journal=journal, resume=True
    )
    assert other["runs_resumed"] == 0


def test_resume_needs_json_and_a_bad_scheduler_is_exit_2(
    capsys: pytest.CaptureFixture[str],
) -> None:
    base = ["evaluate", "--mission", MISSION, "--runs", "1", "--steps", "5", "--quiet"]
    assert main([*base, "--resume"]) == 2
    assert "--resume needs --json" in capsys.readouterr().err
    assert main([*base, "--scheduler", "tcp://127.0.0.1:1", "--noise-deg", "1"]) == 2
    err = capsys.readouterr().err
    assert "--scheduler tcp://127.0.0.1:1: cannot run the grid there" in err
    assert "Traceback" not in err
