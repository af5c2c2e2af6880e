"""Permanent losses, time lost, availability and errors of one mission over consecutive seeds.

    python bench/seed_sweep.py [--mission missions/hard-weak.yaml] [--noise-deg 2]
        [--seed 100003] [--runs 20] [--json OUT]

World seeds ``seed`` .. ``seed + runs - 1`` at alpha as in the mission, one JSON line per run,
then the totals. Run it with ``PYTHONPATH`` set to another tree (a ``git archive`` of an older
revision) to compare before and after on the same seeds (README, "Tracks are recursive").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from gcs.metrics import (
    availability,
    error_percentiles_m,
    hard_threat_incursions,
    identity_swaps,
    permanent_losses,
    track_lost_s,
)
from gcs.mission_file import load_mission
from gcs.tools.closed_loop import run_closed_loop


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--mission", default="missions/hard-weak.yaml")
    p.add_argument("--noise-deg", type=float, default=2.0)
    p.add_argument("--seed", type=int, default=100003)
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--json", default=None)
    a = p.parse_args()
    m = load_mission(Path(a.mission), include_truth=True)
    rows = []
    for s in range(a.seed, a.seed + a.runs):
        log, _ = run_closed_loop(m, seed=s, noise_sigma_rad=float(np.deg2rad(a.noise_deg)))
        pct = error_percentiles_m(log)
        row = {
            "seed": s,
            "permanent_losses": permanent_losses(log),
            "lost_s": track_lost_s(log).tolist(),
            "availability": availability(log).tolist(),
            "median_m": pct[:, 0].tolist(),
            "p95_m": pct[:, -1].tolist(),
            "swaps": identity_swaps(log),
            "incursions": hard_threat_incursions(log),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    lost = np.array([r["lost_s"] for r in rows])
    av = np.array([r["availability"] for r in rows])
    med = np.array([r["median_m"] for r in rows])
    print(
        f"{m.name} {a.noise_deg:g} deg, seeds {a.seed}..{a.seed + a.runs - 1}: permanent losses "
        f"{sum(r['permanent_losses'] for r in rows)} in "
        f"{sum(r['permanent_losses'] > 0 for r in rows)} runs, mean lost s "
        f"{lost.mean(0).round(1).tolist()}, mean availability {av.mean(0).round(3).tolist()}, "
        f"median of medians {np.median(med, 0).round(1).tolist()} m"
    )
    if a.json:
        Path(a.json).write_text(json.dumps(rows))


if __name__ == "__main__":
    main()
