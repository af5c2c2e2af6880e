"""CPU time (``time.thread_time``) per pipeline stage and step, compiled kernels against the numpy
reference in the same process, on recorded closed-loop inputs, as JSON on stdout.

    python bench/stage_cpu_replay.py [--case 4x2|large-12uav|paper-4uav] [--replays R] [--profile N]

A closed loop of the case is flown once (world and pipeline, 1 deg noise) and its step inputs
kept; they are then replayed ``R`` times (default 3) through fresh pipelines, alternately with
the kernels on and off (so both see the same load). The pipeline's own step timer
(:class:`gcs.pipeline.stages.StepTimer`, and the guidance stage's planning split) is read with
the thread's CPU clock instead of the wall clock, so time the process spent waiting for a core
on a shared machine is not counted. Per stage: the mean over steps of the least CPU ms over the
replays; per step: p50 / p99 of the least over the replays. ``--profile N`` adds the N
functions of largest cumulative time (cProfile, one kernel replay).

4x2 is :func:`gcs.tools.scenarios.generated_mission` (4, 2) with max_pairs 10 as in
``standoff-gcs bench`` (433 steps); large-12uav and paper-4uav are the mission files (seed 0).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import os
import pstats
import time
import types
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.mission import Mission
from gcs.mission_file import load_mission
from gcs.pipeline import guidance_stage, kernels, stages
from gcs.pipeline.pipeline import STAGES, Pipeline
from gcs.tools.scenarios import generated_mission
from gcs.types import StepInput
from sim_vehicles.world import World

ROOT = Path(__file__).resolve().parents[1]


def _mission(case: str) -> tuple[Mission, int]:
    if case == "4x2":
        m = generated_mission(4, 2, seed=0)
        m = replace(m, params=replace(m.params, max_pairs=10))
        return m, 1
    return load_mission(ROOT / "missions" / f"{case}.yaml", include_truth=True), 0


def _record(m: Mission, seed: int) -> list[StepInput]:
    world = World(m, seed=seed, noise_sigma_rad=math.radians(1.0))
    pipe = Pipeline(m)
    steps = int(round(m.params.duration_s / m.params.dt_s))
    out = []
    for _ in range(steps):
        inp = world.observe()
        out.append(inp)
        world.advance(pipe.step(inp).commands)
    return out


def _replay(m: Mission, inputs: list[StepInput]) -> np.ndarray:
    """(K, stages) CPU ms of each step's stages."""
    pipe = Pipeline(m)
    ms = np.zeros((len(inputs), len(STAGES)))
    for k, inp in enumerate(inputs):
        st = pipe.step(inp).stage_ms
        ms[k] = [st.get(s, 0.0) for s in STAGES]
    return ms


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="4x2")
    ap.add_argument("--replays", type=int, default=3)
    ap.add_argument("--profile", type=int, default=0)
    args = ap.parse_args()
    m, seed = _mission(args.case)
    inputs = _record(m, seed)
    cpu = types.SimpleNamespace(perf_counter=time.thread_time)
    stages.time = cpu  # type: ignore[assignment]
    guidance_stage.time = cpu  # type: ignore[assignment]
    out: dict[str, Any] = {"case": args.case, "steps": len(inputs), "load_avg": os.getloadavg()}
    modes = (True, False) if kernels.enabled() else (False,)
    best = {on: np.full((len(inputs), len(STAGES)), np.inf) for on in modes}
    for _ in range(args.replays):
        for on in modes:
            before = kernels.use_kernels(on)
            try:
                best[on] = np.minimum(best[on], _replay(m, inputs))
            finally:
                kernels.use_kernels(before)
    for on in modes:
        b = best[on][1:]  # step 0 (first-step set-up) left out
        step = b.sum(axis=1)
        out["kernels" if on else "numpy"] = {
            "step_cpu_ms_p50": float(np.percentile(step, 50)),
            "step_cpu_ms_p99": float(np.percentile(step, 99)),
            "step_cpu_ms_mean": float(step.mean()),
            "stages_cpu_ms_mean": {s: float(b[:, i].mean()) for i, s in enumerate(STAGES)},
        }
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        _replay(m, inputs)
        prof.disable()
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(args.profile)
        out["profile"] = buf.getvalue().splitlines()
    out["load_avg_end"] = os.getloadavg()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
