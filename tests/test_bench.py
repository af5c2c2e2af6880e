"""Smoke test of ``standoff-gcs bench --quick``: it runs and writes every key (no timings)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from gcs.pipeline.pipeline import STAGES


def test_bench_quick_writes_all_keys(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    png = tmp_path / "bench.png"
    assert main(["bench", "--quick", "--json", str(out), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = json.loads(out.read_text())
    for key in ("cases", "peers", "ours", "loop", "sim", "max_pairs", "throughput"):
        assert key in res
    tp = res["throughput"]
    assert (tp["runs"], tp["steps_per_run"]) == (1, 40)
    assert tp["runs_per_s_per_core"] == pytest.approx(1.0 / tp["s_per_run"])
    assert 0.0 < tp["pipeline_share"] < 1.0
    assert [(c["uavs"], c["targets"]) for c in res["cases"]] == [
        (4, 2),
        (16, 4),
        (64, 16),
        (256, 64),
    ]
    stages = set(STAGES)
    for c in res["cases"]:
        for key in ("uavs", "targets", "step_ms_p50", "step_ms_p99", "stages", "peak_mib"):
            assert key in c
        assert set(c["stages"]) == stages
    four = res["cases"][0]
    assert four["replays"] == 5 and np.isfinite(four["step_ms_p99_replay_min"])
    assert np.isfinite(four["step_ms_p99_replay_min_numpy"])  # the reference beside
    assert all(c["replays"] == 0 and c["step_ms_p99_replay_min"] is None for c in res["cases"][1:])
    assert "pipeline_pinned_cpu" in res["machine"]
    assert "armse_m" in res["ours"]
    # Stone Soup is a test dependency: its peer must really run (12 steps of paper-4uav measured
    # ARMSE 189 m, median 60 m; the bounds are about twice that)
    peer = res["peers"]["stonesoup"]
    assert "not_measured" not in peer, peer
    assert peer["steps"] == res["ours"]["steps"] == 12
    assert 0.0 < peer["armse_m"] < 400.0 and 0.0 < peer["median_error_m"] < 150.0
    assert peer["step_ms_p50"] > 0.0
    assert "not_measured" in res["loop"] and "not_measured" in res["sim"]  # skipped by --quick


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this OS")
def test_pinned_cpu_pins_and_restores() -> None:
    """The pipeline timings run on one CPU; the process's CPU set is given back afterwards."""
    from gcs.tools.bench import pinned_cpu

    before = os.sched_getaffinity(0)
    with pinned_cpu() as cpu:
        assert cpu in before and os.sched_getaffinity(0) == {cpu}
    assert os.sched_getaffinity(0) == before
    with pinned_cpu(enabled=False) as cpu:
        assert cpu is None and os.sched_getaffinity(0) == before


def test_generated_mission_file_round_trips(tmp_path: Path) -> None:
    """write_mission_yaml emits the mission-file schema: load_mission gives the mission back."""
    import dataclasses

    import numpy as np

    from gcs.mission_file import load_mission
    from gcs.tools.scenarios import generated_mission, write_mission_yaml

    m = generated_mission(8, 3, seed=4)
    back = load_mission(write_mission_yaml(m, tmp_path / "m.yaml"), include_truth=True)
    assert back.name == m.name
    for f in dataclasses.fields(m.params):
        a, b = getattr(m.params, f.name), getattr(back.params, f.name)
        if isinstance(a, str):  # algorithm.guidance
            assert a == b, f.name
            continue
        assert (a is None and b is None) or np.isclose(a, b, rtol=1e-12), f.name
    for u, v in zip(m.uavs, back.uavs, strict=True):
        for f in dataclasses.fields(u):
            a, b = getattr(u, f.name), getattr(v, f.name)
            exact = isinstance(a, str) or a is None
            assert a == b if exact else np.allclose(a, b, rtol=1e-12), f.name
    assert m.truth is not None and back.truth is not None
    for t, s in zip(m.truth, back.truth, strict=True):
        assert np.allclose(t.waypoints_m, s.waypoints_m, rtol=1e-12)
        assert np.allclose(t.speeds_mps, s.speeds_mps, rtol=1e-12)
    for h, g in zip(m.hard_threats, back.hard_threats, strict=True):
        assert np.allclose(h.center_m, g.center_m) and np.isclose(h.yaw_rad, g.yaw_rad)
    for s1, s2 in zip(m.soft_threats, back.soft_threats, strict=True):
        assert np.allclose(s1.covariance_m2, s2.covariance_m2, rtol=1e-12)
    assert main(["check", str(tmp_path / "m.yaml")]) == 0


def test_frame_counter_counts_mavlink2_frames() -> None:
    from gcs.tools.bench import _count_frames

    # two MAVLink 2 frames in one datagram: HEARTBEAT (id 0, 9 bytes) and id 33 (28 bytes)
    hb = bytes([0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0]) + bytes(9) + bytes(2)
    gpi = bytes([0xFD, 28, 0, 0, 1, 1, 1, 33, 0, 0]) + bytes(28) + bytes(2)
    counts: dict[int, int] = {}
    assert _count_frames(hb + gpi, counts) == 2
    assert counts == {0: 1, 33: 1}


def test_bench_case_flies_the_guidance_asked_for() -> None:
    from gcs.tools.bench import bench_case

    ring = bench_case(4, 2, 3, 10, guidance="ring")
    paper = bench_case(4, 2, 3, 10, guidance="paper")
    default = bench_case(4, 2, 3, 10)  # the mission's own: the ring, the default
    assert ring["guidance"] == "ring" and paper["guidance"] == "paper"
    assert default["guidance"] == "ring"
    assert ring["steps"] == paper["steps"] == default["steps"] == 3
