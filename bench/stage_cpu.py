"""CPU time per step of each pipeline stage and of the emulator's world, in closed loop.

    python bench/stage_cpu.py [MISSION] [REPEATS]     (defaults: missions/paper-4uav.yaml 3)

Flies REPEATS whole runs of MISSION (sigma 1 deg, seeds 0..REPEATS-1) through
:func:`gcs.tools.closed_loop.run_closed_loop`, with the main stage and world methods wrapped to
add up their ``time.thread_time`` (CPU of this thread: other processes' load does not count,
though their cache traffic does), and prints for each the least over the runs, in ms per step.
Each wrapper costs about a microsecond, so the totals are slightly inflated. Run it with
``PYTHONPATH`` set to another tree (a ``git archive`` of an older revision, run from outside the
repository) to time that tree with the same script.
"""

from __future__ import annotations

import functools
import importlib
import math
import os
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

TIMED = (
    ("gcs.pipeline.pipeline", "Pipeline.step"),
    ("gcs.pipeline.pipeline", "Pipeline._fuse"),
    ("gcs.pipeline.association", "SequentialAssociator.__call__"),
    ("gcs.pipeline.tracker", "BearingTracker.predict"),
    ("gcs.pipeline.tracker", "BearingTracker.step"),
    ("gcs.pipeline.anlse", "Anlse.__call__"),
    ("gcs.pipeline.estimate_gate", "EstimateGate.plausible"),
    ("gcs.pipeline.allocation", "KCoverageAllocator.__call__"),
    ("gcs.pipeline.response", "ResponseLearner.update"),
    ("gcs.pipeline.response", "ResponseLearner.model"),
    ("gcs.pipeline.wind", "WindEstimator.update"),
    ("gcs.pipeline.guidance_stage", "PaperGuidance.__call__"),
    ("sim_vehicles.world", "World.observe"),
    ("sim_vehicles.sensor", "BearingSensorModel.scan"),
    ("sim_vehicles.targets", "TargetMotion.position"),
    ("sim_vehicles.world", "World.advance"),
    ("sim_vehicles.kinematics", "FleetKinematics.step"),
    ("gcs.tools.closed_loop", "run_closed_loop"),
)

_cpu: dict[str, float] = defaultdict(float)


def _wrap(module: str, qual: str) -> None:
    owner: Any = importlib.import_module(module)
    *path, name = qual.split(".")
    for part in path:
        owner = getattr(owner, part)
    f: Callable[..., Any] = getattr(owner, name)

    @functools.wraps(f)
    def timed(*a: Any, **k: Any) -> Any:
        t0 = time.thread_time()
        try:
            return f(*a, **k)
        finally:
            _cpu[qual] += time.thread_time() - t0

    setattr(owner, name, timed)


def main(mission_path: str, repeats: int) -> None:
    for module, qual in TIMED:
        _wrap(module, qual)
    import gcs.tools.closed_loop as cl
    from gcs.mission_file import load_mission

    m = load_mission(mission_path, include_truth=True)
    sigma = math.radians(1.0)
    cl.run_closed_loop(m, 0, noise_sigma_rad=sigma, steps=10)  # warm-up
    best: dict[str, float] = {}
    n_steps = 0
    for seed in range(repeats):
        _cpu.clear()
        log, _ = cl.run_closed_loop(m, seed, noise_sigma_rad=sigma)
        n_steps = len(log.time_s)
        for q, v in _cpu.items():
            best[q] = min(best.get(q, math.inf), v)
    print(f"{m.name}: {n_steps} steps, least of {repeats} runs, load {os.getloadavg()}")
    print("CPU ms per step (thread_time)")
    for _, q in TIMED:
        if q in best:
            print(f"  {q:36s} {1e3 * best[q] / n_steps:7.3f}")
    print(f"  whole run (run_closed_loop): {best['run_closed_loop']:.3f} s")


if __name__ == "__main__":
    main(
        sys.argv[1] if len(sys.argv) > 1 else "missions/paper-4uav.yaml",
        int(sys.argv[2]) if len(sys.argv) > 2 else 3,
    )
