"""How far the bound is from a real path: the witness beside the bound and the run.

    python bench/achievable.py --mission missions/paper-4uav.yaml [--cell-m 25] [--guidance ring]
        [--alpha 1] [--fine-m 25] [--no-dynamics] [--run-log RUN.npz] [--margin-m 90]
        [--heading-bins 24] [--heading-window-m 1200] [--no-flyable]

With the allocation of a true-states run of the given guidance (or of ``--run-log``), prints
the run's PTTR, the PTTR of the best real path of the strict programme
:func:`gcs.tools.bound.witness` (centre to centre at most v_max dt apart, no segment into a
hill grown by the bound's margin, inside the bound's start reach; no turn or speed limit after
the start: a member of the set the bound relaxes to, not a following law's path) and the bound
of ``standoff-gcs bound``. The relaxed optimum lies between the last two; their distance is the
bound's remaining slack. With the airframe's own limits (minimum speed, turn rate) the flyable
witness (:func:`gcs.tools.bound.flyable_witness`, a path flown with them, checked clear
of the grown hills) and the heading bound (g) (``--heading-bins``) bracket the flyable optimum.
Per-UAV steps lost (out of 1.8 R_sf) and CPU seconds of each.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from gcs.metrics import PTTR_FACTOR, RunLog, pttr
from gcs.mission_file import load_mission
from gcs.tools.bound import compute_bound, flyable_witness, true_states_run, witness
from gcs.tools.closed_loop import with_alpha


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", required=True)
    ap.add_argument("--cell-m", type=float, default=25.0, help="the witness's cell (25 m)")
    ap.add_argument("--bound-cell-m", type=float, default=100.0, help="the bound's (100 m)")
    ap.add_argument("--fine-m", type=float, default=None, help="the bound's fine cell (25 m)")
    ap.add_argument("--guidance", default=None, help="paper or ring (default: the mission's)")
    ap.add_argument("--alpha", type=float, default=None)
    ap.add_argument("--run-log", default=None, help="a RunLog (.npz) instead of flying one")
    ap.add_argument("--no-dynamics", action="store_true", help="start reach without (c)'s limits")
    ap.add_argument("--margin-m", type=float, default=None, help="hills' growth (0.9 margin)")
    ap.add_argument("--heading-bins", type=int, default=0, help="also the heading bound (g)")
    ap.add_argument("--heading-window-m", type=float, default=None, help="(g)'s window")
    ap.add_argument("--no-flyable", action="store_true", help="skip the flyable witness")
    args = ap.parse_args()
    m = load_mission(args.mission, include_truth=True)
    if args.guidance is not None:
        m = replace(m, params=replace(m.params, guidance=args.guidance))
    if args.alpha is not None:
        m = with_alpha(m, args.alpha)
    log = RunLog.load(args.run_log) if args.run_log else true_states_run(m, 1)
    dyn = not args.no_dynamics
    t = time.process_time()
    w = witness(m, log, args.cell_m, dynamics=dyn, margin_m=args.margin_m)
    tw = time.process_time() - t
    t = time.process_time()
    b = compute_bound(
        m, log, args.bound_cell_m, fine_m=args.fine_m, dynamics=dyn, margin_m=args.margin_m
    )
    tb = time.process_time() - t
    fw, tf = None, 0.0
    if not args.no_flyable:
        t = time.process_time()
        fw = flyable_witness(m, log, args.cell_m, margin_m=args.margin_m)
        tf = time.process_time() - t
    hb, th = None, 0.0
    if args.heading_bins:
        t = time.process_time()
        hb = compute_bound(
            m,
            log,
            args.bound_cell_m,
            fine_m=args.fine_m,
            dynamics=dyn,
            margin_m=args.margin_m,
            heading_bins=args.heading_bins,
            heading_window_m=args.heading_window_m,
        )
        th = time.process_time() - t
    k = log.n_steps
    tg = log.target_true_m[np.arange(k)[:, None], np.clip(log.assignment, 0, None), :2]
    d = np.hypot(*(log.uav_position_m[..., :2] - tg).transpose(2, 0, 1))
    r_in = PTTR_FACTOR * m.params.standoff_m
    run_in = ((d <= r_in) & (log.assignment >= 0)).sum(axis=0)

    def lost(x: object) -> str:
        return " ".join(f"{k - v:.0f}" for v in x)  # type: ignore[attr-defined]

    print(f"{m.name} ({m.params.guidance} allocation, {k} steps): run PTTR {pttr(log):.4f}")
    print(f"  run: steps lost per UAV {lost(run_in)}")
    print(
        f"  witness ({args.cell_m:g} m): {w.pttr:.4f} (lost {lost(w.per_uav_pttr * k)}), "
        f"{tw:.1f} s CPU"
    )
    print(
        f"  bound ({b.cell_m:g}/{b.fine_m:g} m, dynamics {'on' if dyn else 'off'}): {b.pttr:.4f} "
        f"(lost {lost(b.per_uav_pttr * k)}), {tb:.1f} s CPU"
    )
    if fw is not None:
        print(
            f"  flyable witness: {fw.pttr:.4f} (lost {lost(fw.per_uav_pttr * k)}), hills "
            f"{'clear' if fw.clear else 'NOT clear'} (F max {fw.clearance_f:.4f}), {tf:.1f} s CPU"
        )
    if hb is not None:
        print(
            f"  heading bound ({hb.heading_bins} bins): {hb.pttr:.4f} "
            f"(lost {lost(hb.per_uav_pttr * k)}), {th:.1f} s CPU"
        )


if __name__ == "__main__":
    main()
