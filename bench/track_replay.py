"""Replay one closed-loop run and print one target's track step by step (a tracker post-mortem).

    python bench/track_replay.py [--mission missions/hard-weak.yaml] [--seed 100004]
        [--noise-deg 2] [--target 2] [--from-s 0] [--to-s 1e9]

The pipeline's association, re-acquisition and tracking stages are wrapped (same calls, same
numbers) to record, per step: the track's status before -> after, the prediction's horizontal
sigma, the prediction's and the new state's errors against the truth, the velocity, the quality
score and expected detections, the bearings fused, whether a fix was accepted, the detections
that lie within 4 sigma of the true target (and which UAV made them, and what association did
with them: -1 left over), and the re-acquisition's chosen rows and gate radius. This is how the
hard-weak seed-100004 loss was found (README, "Tracks are recursive").
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from gcs.metrics import availability, error_percentiles_m, permanent_losses, track_lost_s
from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.tracker import STATUS
from gcs.tools.closed_loop import run_closed_loop


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--mission", default="missions/hard-weak.yaml")
    p.add_argument("--seed", type=int, default=100004)
    p.add_argument("--noise-deg", type=float, default=2.0)
    p.add_argument("--target", type=int, default=2, help="1-based target index")
    p.add_argument("--from-s", type=float, default=0.0)
    p.add_argument("--to-s", type=float, default=1e9)
    a = p.parse_args()
    n = a.target - 1
    m = load_mission(Path(a.mission), include_truth=True)
    pipe = Pipeline(m)
    rec: list[dict[str, Any]] = []
    assoc0, re0, trk0 = pipe.associator, pipe.reacquirer, pipe.tracker

    def associate(*args: Any, **kw: Any) -> Any:
        r = assoc0(*args, **kw)
        rec.append({"pred": args[1].copy(), "unc": args[2].copy(), "assoc": r, "re": None})
        return r

    def reacquire(det: Any, free: Any, targets: Any, pm: Any, rad: Any) -> Any:
        z, rows = re0(det, free, targets, pm, rad)
        rec[-1]["re"] = (targets.copy(), rows.copy(), rad.copy())
        return z, rows

    class Tracker:
        def __getattr__(self, k: str) -> Any:
            return getattr(trk0, k)

        def step(self, *args: Any, **kw: Any) -> Any:
            new, upd = trk0.step(*args, **kw)
            rec[-1].update(before=args[0], new=new, upd=upd, fix_ok=args[6])
            return new, upd

    pipe.associator = associate  # type: ignore[assignment]
    pipe.reacquirer = reacquire  # type: ignore[assignment]
    pipe.tracker = Tracker()  # type: ignore[assignment]
    log, _ = run_closed_loop(m, seed=a.seed, noise_sigma_rad=float(np.deg2rad(a.noise_deg)),
                             pipeline=pipe)  # fmt: skip
    print(f"{m.name} seed {a.seed} {a.noise_deg:g} deg: permanent losses {permanent_losses(log)}, "
          f"lost s {track_lost_s(log)}, availability {availability(log).round(3)}, "
          f"median {error_percentiles_m(log)[:, 0].round(1)}")  # fmt: skip
    for k, r in enumerate(rec):
        t = log.time_s[k]
        if not (a.from_s <= t <= a.to_s) or "new" not in r:
            continue
        tru = log.target_true_m[k, n]
        new, before = r["new"], r["before"]
        det = r["assoc"].detections
        true_rows: list[int] = []
        if det.size:
            d = tru[None, :] - det[:, :3]
            az = np.arctan2(d[:, 1], d[:, 0])
            el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
            m2 = (np.angle(np.exp(1j * (det[:, 3] - az))) / det[:, 5]) ** 2
            m2 += ((det[:, 4] - el) / det[:, 6]) ** 2
            true_rows = np.nonzero(m2 < 16.0)[0].tolist()
        re = ""
        if r["re"] is not None and n in r["re"][0]:
            i = list(r["re"][0]).index(n)
            rows = r["re"][1][i]
            re = f" reacq rows {rows[rows >= 0].tolist()} radius {r['re'][2][n]:.0f}"
        x = new.x[n]
        mask = r["assoc"].bearings.mask
        print(
            f"t={t:6.0f} {STATUS[before.status[n]][:4]}->{STATUS[new.status[n]][:4]} "
            f"unc={r['unc'][n]:6.0f} err_pred={np.hypot(*(r['pred'][n, :2] - tru[:2])):6.0f} "
            f"err={np.hypot(*(x[:2] - tru[:2])):6.0f} v=({x[3]:5.1f},{x[4]:5.1f}) "
            f"q={new.quality[n]:5.2f} exp={r['assoc'].expected_detections[n]:.2f} "
            f"fused={int(mask[n].sum()) if mask.size else 0} fix_ok={bool(r['fix_ok'][n])} "
            f"true_rows={true_rows} uav={det[true_rows, 7].astype(int).tolist()} "
            f"assigned={r['assoc'].assigned_to[true_rows].tolist()}{re}"
        )


if __name__ == "__main__":
    main()
