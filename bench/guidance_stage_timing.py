"""The guidance stage alone, ring against paper, at 4x2 (missions/paper-4uav.yaml, 1 deg, seed 1).

    python bench/guidance_stage_timing.py [--guidance paper,ring] [--replays 15]

Flies one closed-loop run per guidance, records every step's ``GuidanceInput`` and replays each
one ``--replays`` times through the same stage (a pure function of its input); each step's
least time is the noise-filtered figure. Prints p50 / p99 / mean over the steps (ms).
"""

from __future__ import annotations

import argparse
import copy
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.mission_file import load_mission
from gcs.pipeline import guidance_stage, ring_guidance
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.response import ResponseLearner
from gcs.tools.closed_loop import run_closed_loop

ROOT = Path(__file__).resolve().parents[1]


def stage_times(guidance: str, replays: int) -> tuple[int, np.ndarray]:
    """(steps, least time of each step after the first, ms) of the named guidance stage."""
    cls: Any = ring_guidance.RingGuidance if guidance == "ring" else guidance_stage.PaperGuidance
    recorded: list[tuple[Any, Any]] = []
    original = cls.__call__

    def record(self: Any, inp: Any) -> Any:
        recorded.append((self, copy.deepcopy(inp)))
        return original(self, inp)

    m = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    m = replace(m, params=replace(m.params, guidance=guidance))
    cls.__call__ = record
    try:
        pipe = Pipeline(m, response=ResponseLearner.from_mission(m, True))
        run_closed_loop(m, 1, noise_sigma_rad=math.radians(1.0), pipeline=pipe)
    finally:
        cls.__call__ = original
    best = np.full(len(recorded), np.inf)
    for _ in range(replays):
        for k, (stage, inp) in enumerate(recorded):
            t0 = time.perf_counter()
            stage(inp)
            best[k] = min(best[k], time.perf_counter() - t0)
    return len(recorded), best[1:] * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--guidance", default="paper,ring")
    ap.add_argument("--replays", type=int, default=15)
    args = ap.parse_args()
    for g in args.guidance.split(","):
        n, ms = stage_times(g, args.replays)
        print(
            f"{g} stage, {n} steps, least of {args.replays}: p50 {np.percentile(ms, 50):.3f} ms, "
            f"p99 {np.percentile(ms, 99):.3f} ms, mean {ms.mean():.3f} ms"
        )


if __name__ == "__main__":
    main()
