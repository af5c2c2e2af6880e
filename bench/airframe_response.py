"""The arduplane airframe against the kinematic one, with and without response learning.

A fifth configuration flies ``arduplane-envelope``
(:data:`sim_vehicles.airframe.ARDUPLANE_ENVELOPE`): ArduPlane's roll and TECS limits with
near-ideal loops, the same guidance and learning. What the arduplane airframe loses against it
is the autopilot's lag (and what the ground station makes of it); what the envelope loses
against ``kinematic`` is the airframe's physics (bank-limited turns, the energy-rate limits on
the airspeed), which no ground station can win back.

Flies the offline closed loop (the same as ``standoff-gcs evaluate``, estimated trajectories
only: no true-trajectory reference runs) ``--runs`` times per configuration with run r's seed
``seed * 100003 + r`` (evaluate's) and prints, per configuration, PTTR (mean and sample sd over
the runs), ASD (m), hard-threat incursions (total), the least hard-threat clearance (m, minimum
over runs; ``ThreatMap.hard_clearance_m``, the margin sense) and the steps above G_TH (total).

    python bench/airframe_response.py --mission missions/paper-4uav.yaml --runs 10 [--guidance ring]

``--configs arduplane:on,kinematic:on`` flies only those; ``--json OUT`` keeps every finished
run in OUT (JSON lines) and ``--resume`` flies only the runs missing there.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from gcs.metrics import jsonable, run_metrics
from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.response import ResponseLearner
from gcs.tools.closed_loop import run_closed_loop
from gcs.tools.evaluate import run_seed

CONFIGS = (
    ("kinematic", True),
    ("arduplane", True),
    ("arduplane", False),
    ("kinematic", False),
    ("arduplane-envelope", True),
)


def _configs(text: str | None) -> tuple[tuple[str, bool], ...]:
    if not text:
        return CONFIGS
    out = []
    for item in text.split(","):
        af, _, learn = item.partition(":")
        if learn not in ("on", "off"):
            raise SystemExit(f"--configs: {item!r}: expected AIRFRAME:on|off")
        out.append((af, learn == "on"))
    return tuple(out)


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
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--configs", default=None, help="AIRFRAME:on|off,... (default: all five)")
    ap.add_argument("--json", default=None, metavar="OUT", help="keep finished runs here")
    ap.add_argument("--resume", action="store_true", help="with --json: fly only missing runs")
    ap.add_argument(
        "--guidance", choices=("paper", "ring"), default=None, help="override algorithm.guidance"
    )
    a = ap.parse_args()
    sigma = math.radians(a.noise_deg)
    configs = _configs(a.configs)
    jobs = [
        (a.mission, af, learn, run_seed(a.seed, r), sigma, a.guidance)
        for af, learn in configs
        for r in range(a.runs)
    ]
    done: dict[str, dict[str, Any]] = {}
    if a.json and a.resume and os.path.exists(a.json):
        with open(a.json) as f:
            for line in f:
                row = json.loads(line)
                done[row["key"]] = row["metrics"]
    elif a.json:
        open(a.json, "w").close()

    def key(job: tuple[str, str, bool, int, float, str | None]) -> str:
        base = f"{job[0]}|{job[1]}|{job[2]}|{job[3]}|{job[4]:.9g}"
        return base if job[5] is None else f"{base}|{job[5]}"

    todo = [j for j in jobs if key(j) not in done]
    with ProcessPoolExecutor(a.workers) as pool:
        for job, row in zip(todo, pool.map(_one, todo), strict=True):
            done[key(job)] = row
            if a.json:
                with open(a.json, "a") as f:
                    f.write(json.dumps({"key": key(job), "metrics": jsonable(row)}) + "\n")
    rows = [done[key(j)] for j in jobs]
    guid = a.guidance or "the mission's"
    print(
        f"{a.mission}: {a.runs} runs per configuration, sigma {a.noise_deg:g} deg, seed {a.seed}, "
        f"{guid} guidance"
    )
    print(
        "airframe            learning  PTTR mean (sd)   ASD mean (sd) m  incursions"
        "  least clear (m)  >G_TH"
    )
    for i, (af, learn) in enumerate(configs):
        part = rows[i * a.runs : (i + 1) * a.runs]
        pttr = np.array([r["pttr"] for r in part], float)
        asd = np.array([r["asd_m"] for r in part], float)
        inc = sum(int(r["hard_threat_incursions"]) for r in part)
        clear = min(float(r["min_hard_clearance_m"]) for r in part)
        gth = sum(int(r["steps_above_gth"]) for r in part)
        sd = pttr.std(ddof=1) if pttr.size > 1 else float("nan")
        asd_sd = asd.std(ddof=1) if asd.size > 1 else float("nan")
        print(
            f"{af:19s} {'on' if learn else 'off':8s}  {pttr.mean():.3f} ({sd:.3f})"
            f"   {asd.mean():6.0f} ({asd_sd:4.0f})  {inc:10d}  {clear:15.1f}  {gth:5d}"
        )
        print("   per run PTTR", " ".join(f"{x:.3f}" for x in pttr))


if __name__ == "__main__":
    main()
