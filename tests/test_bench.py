"""Smoke test of ``standoff-gcs bench --quick``: it runs and writes every key (no timings)."""

from __future__ import annotations

import json
from pathlib import Path

from gcs.cli import main


def test_bench_quick_writes_all_keys(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    for key in ("cases", "peers", "ours", "loop", "sim", "max_pairs"):
        assert key in res
    assert [(c["uavs"], c["targets"]) for c in res["cases"]] == [
        (4, 2),
        (16, 4),
        (64, 16),
        (256, 64),
    ]
    stages = {"association", "anlse", "prediction", "allocation", "dummy_targets", "guidance"}
    for c in res["cases"]:
        for key in ("uavs", "targets", "step_ms_p50", "step_ms_p99", "stages", "peak_mib"):
            assert key in c
        assert set(c["stages"]) == stages
    assert "armse_m" in res["ours"]
    assert "stonesoup" in res["peers"]
