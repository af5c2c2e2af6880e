"""How much of the bound is its relaxation: the bound's dynamic programme run without it.

    python bench/achievable.py --mission missions/paper-4uav.yaml [--cell-m 50] [--guidance ring]

``standoff-gcs bound`` relaxes every step so that it stays a true upper bound (a step may reach
v_max dt + 2 h, distances and hill margins are relaxed by h, h = cell / sqrt 2). This runs the
same backward programme for PTTR the other way round: hills grown by the margin + half a cell,
a step's reach v_max dt + half a cell, "following" only within 1.8 R_sf less half a cell, with
the allocation of a true-states run of the given guidance. It is not a bound (minimum speed,
turn rate and lags are still dropped), an estimate of what a following law could reach.
Prints the per-UAV and mean PTTR.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
from scipy import ndimage

from gcs.metrics import PTTR_FACTOR
from gcs.mission_file import load_mission
from gcs.threats import ThreatMap
from gcs.tools.bound import true_states_run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", required=True)
    ap.add_argument("--cell-m", type=float, default=50.0)
    ap.add_argument("--guidance", default=None, help="paper or ring (default: the mission's)")
    args = ap.parse_args()
    m = load_mission(args.mission, include_truth=True)
    if args.guidance is not None:
        m = replace(m, params=replace(m.params, guidance=args.guidance))
    log = true_states_run(m, 1)
    cell, p = args.cell_m, m.params
    tgt = log.target_true_m[..., :2]
    starts = np.array([u.position_m for u in m.uavs], float)
    lo = np.minimum(tgt.reshape(-1, 2).min(0), starts[:, :2].min(0)) - 2000.0
    hi = np.maximum(tgt.reshape(-1, 2).max(0), starts[:, :2].max(0)) + 2000.0
    gx, gy = np.meshgrid(
        np.arange(lo[0], hi[0], cell), np.arange(lo[1], hi[1], cell), indexing="ij"
    )
    threats = ThreatMap.from_mission(m)
    reach_m = PTTR_FACTOR * p.standoff_m - 0.5 * cell
    out = []
    for s, u in enumerate(m.uavs):
        a = log.assignment[:, s]
        free = np.ones(gx.shape, bool)
        if threats.n_hard:
            z = np.asarray(u.position_m[2], float)
            f = threats.grown_f_xy(np.stack([gx, gy], -1), z, p.threat_margin_m + 0.5 * cell)
            free = ~(f >= 0.0).any(axis=-1)
        rad = (u.speed_max_mps * p.dt_s + 0.5 * cell) / cell
        ax = np.arange(-int(rad), int(rad) + 1)
        foot = np.hypot(ax[:, None], ax[None, :]) <= rad + 1e-9
        v = np.zeros(gx.shape, np.float32)
        for k in range(log.n_steps - 1, -1, -1):
            if k < log.n_steps - 1:
                v = ndimage.maximum_filter(v, footprint=foot, mode="nearest")
            if 0 <= a[k] < log.n_targets:
                t = tgt[k, a[k]]
                v = v + (np.hypot(gx - t[0], gy - t[1]) <= reach_m)
            v = np.where(free, v, -1e9).astype(np.float32)
        i = int(round((u.position_m[0] - lo[0]) / cell))
        j = int(round((u.position_m[1] - lo[1]) / cell))
        out.append(float(v[i, j]) / log.n_steps)
    per = " ".join(f"{x:.4f}" for x in out)
    print(f"{m.name}: unrelaxed DP, {cell:g} m cells: PTTR {np.mean(out):.4f} (per UAV {per})")


if __name__ == "__main__":
    main()
