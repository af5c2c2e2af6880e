"""The arduplane airframe against the kinematic one, with and without response learning.

Flies the offline closed loop (the same as ``standoff-gcs evaluate``, estimated trajectories
only: no true-trajectory reference runs) ``--runs`` times per configuration with run r's seed
``seed * 100003 + r`` (evaluate's) and prints, per configuration, PTTR (mean and sample sd over
the runs), ASD (m), hard-threat incursions (total), the least hard-threat clearance (m, minimum
over runs; ``ThreatMap.hard_clearance_m``, the margin sense) and the steps above G_TH (total).

    python bench/airframe_response.py --mission missions/paper-4uav.yaml --runs 10 [--guidance ring]
"""

from __future__ import annotations

import argparse
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from gcs.metrics import run_metrics
from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.response import ResponseLearner
from gcs.tools.closed_loop import run_closed_loop
from gcs.tools.evaluate import run_seed

CONFIGS = (("kinematic", True), ("arduplane", True), ("arduplane", False), ("kinematic", False))


def _one(args: tuple[str, str, bool, int, float, str | None]) -> dict[str, Any]:
    path, airframe, learn, seed, sigma, guidance = args
    m = load_mission(path, include_truth=True)
    if guidance is not None:
        m = replace(m, params=replace(m.params, guidance=guidance))
    pipe = Pipeline(m, response=ResponseLearner.from_mission(m, learn))
    log, _ = run_closed_loop(m, seed, noise_sigma_rad=sigma, airframe=airframe, pipeline=pipe)
    return run_metrics(log, sigma, sigma)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mission", required=True)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise-deg", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--guidance", choices=("paper", "ring"), default=None, help="override algorithm.guidance"
    )
    a = ap.parse_args()
    sigma = math.radians(a.noise_deg)
    jobs = [
        (a.mission, af, learn, run_seed(a.seed, r), sigma, a.guidance)
        for af, learn in CONFIGS
        for r in range(a.runs)
    ]
    with ProcessPoolExecutor(a.workers) as pool:
        rows = list(pool.map(_one, jobs))
    guid = a.guidance or "the mission's"
    print(
        f"{a.mission}: {a.runs} runs per configuration, sigma {a.noise_deg:g} deg, seed {a.seed}, "
        f"{guid} guidance"
    )
    print("airframe   learning  PTTR mean (sd)   ASD (m)  incursions  least clear (m)  >G_TH")
    for i, (af, learn) in enumerate(CONFIGS):
        part = rows[i * a.runs : (i + 1) * a.runs]
        pttr = np.array([r["pttr"] for r in part], float)
        asd = np.mean([r["asd_m"] for r in part])
        inc = sum(int(r["hard_threat_incursions"]) for r in part)
        clear = min(float(r["min_hard_clearance_m"]) for r in part)
        gth = sum(int(r["steps_above_gth"]) for r in part)
        sd = pttr.std(ddof=1) if pttr.size > 1 else float("nan")
        print(
            f"{af:10s} {'on' if learn else 'off':8s}  {pttr.mean():.3f} ({sd:.3f})"
            f"   {asd:7.0f}  {inc:10d}  {clear:15.1f}  {gth:5d}"
        )
        print("   per run PTTR", " ".join(f"{x:.3f}" for x in pttr))


if __name__ == "__main__":
    main()
