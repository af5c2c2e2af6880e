"""How far the bound is from a real path: the witness beside the bound and the run.

    python bench/achievable.py --mission missions/paper-4uav.yaml [--cell-m 50] [--guidance ring]

With the allocation of a true-states run of the given guidance, prints the run's PTTR, the
PTTR of the best real path of the strict programme :func:`gcs.tools.bound.witness` (centre to
centre at most v_max dt apart, hills grown by the bound's margin + half a step + a cell; no
minimum speed or turn limit: a lower estimate of what the bound relaxes to, not of a following
law) and the bound of ``standoff-gcs bound``. The relaxed optimum lies between the last two;
their distance is the bound's remaining slack. Per-UAV figures and CPU seconds of each.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from gcs.metrics import pttr
from gcs.mission_file import load_mission
from gcs.tools.bound import compute_bound, true_states_run, witness


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", required=True)
    ap.add_argument("--cell-m", type=float, default=50.0, help="the witness's cell (50 m)")
    ap.add_argument("--bound-cell-m", type=float, default=100.0, help="the bound's (100 m)")
    ap.add_argument("--guidance", default=None, help="paper or ring (default: the mission's)")
    args = ap.parse_args()
    m = load_mission(args.mission, include_truth=True)
    if args.guidance is not None:
        m = replace(m, params=replace(m.params, guidance=args.guidance))
    log = true_states_run(m, 1)
    t = time.process_time()
    w = witness(m, log, args.cell_m)
    tw = time.process_time() - t
    t = time.process_time()
    b = compute_bound(m, log, args.bound_cell_m)
    tb = time.process_time() - t

    def per(x: object) -> str:
        return " ".join(f"{v:.4f}" for v in x)  # type: ignore[attr-defined]

    print(f"{m.name} ({m.params.guidance} allocation): run PTTR {pttr(log):.4f}")
    print(
        f"  witness ({args.cell_m:g} m): {w.pttr:.4f} (per UAV {per(w.per_uav_pttr)}), {tw:.1f} s"
    )
    print(
        f"  bound ({b.cell_m:g}/{b.fine_m:g} m): {b.pttr:.4f} (per UAV {per(b.per_uav_pttr)}), "
        f"{tb:.1f} s"
    )


if __name__ == "__main__":
    main()
