"""Draw docs/estimation_errors.png: one run's estimation error per target, before and after.

    python bench/estimation_errors.py --before DIR [--mission missions/paper-4uav.yaml]
        [--seed 100003] [--noise-deg 1] [--alpha 1] [--r0-km R] [--false-alarms F]
        [--out docs/estimation_errors.png]

"After" is this checkout's pipeline. "Before" is another source tree (e.g. ``git archive 8f98108
| tar -x -C DIR``: per-scan ANLSE plus the quadratic fit, before the recursive tracker), flown
in a subprocess with DIR first on ``PYTHONPATH`` and handed back as a saved RunLog. Both fly the
same mission, seed and noise in the offline closed loop, so the sensor noise differs only where
the two pipelines fly the UAVs differently. Each panel: the 3-D error ||p_hat - p|| per scan
(log scale, gaps where no estimate), the run's median, p95 and availability in the legend, and
the posterior CRB of the after run's geometry (:func:`gcs.crb.pcrb_for_log`) as a median line.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# flown in the before tree: only APIs that exist there (load_mission, with_alpha, run_closed_loop,
# RunLog.save), mission overrides by dataclasses.replace
_FLY = """
import sys
from dataclasses import replace
import numpy as np
from gcs.mission_file import load_mission
from gcs.tools.closed_loop import run_closed_loop, with_alpha
mission, seed, noise_deg, alpha, r0_km, fa, out = sys.argv[1:8]
m = with_alpha(load_mission(mission, include_truth=True), float(alpha))
if r0_km != "-":
    m = replace(m, uavs=tuple(replace(u, r0_m=float(r0_km) * 1e3) for u in m.uavs))
if fa != "-":
    m = replace(m, uavs=tuple(replace(u, false_alarms_per_scan=float(fa)) for u in m.uavs))
log, _ = run_closed_loop(m, int(seed), noise_sigma_rad=float(np.deg2rad(float(noise_deg))))
log.save(out)
"""


def _fly(tree: Path | None, args: argparse.Namespace, out: Path) -> None:
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(tree) + os.pathsep + env.get("PYTHONPATH", "")
    argv = [
        str(Path(args.mission).resolve()),
        str(args.seed),
        str(args.noise_deg),
        str(args.alpha),
        "-" if args.r0_km is None else str(args.r0_km),
        "-" if args.false_alarms is None else str(args.false_alarms),
        str(out),
    ]
    # run from the tree itself (or a neutral folder): the current directory comes first on
    # sys.path and would otherwise import this checkout's gcs
    cwd = tree if tree is not None else ROOT
    subprocess.run([sys.executable, "-c", _FLY, *argv], check=True, env=env, cwd=cwd)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", type=Path, required=True, help="source tree of the 'before' code")
    ap.add_argument("--mission", default=str(ROOT / "missions" / "paper-4uav.yaml"))
    ap.add_argument("--seed", type=int, default=100003, help="world seed (evaluate's run 0)")
    ap.add_argument("--noise-deg", type=float, default=1.0)
    ap.add_argument("--alpha", type=float, default=1.0)
    ap.add_argument("--r0-km", type=float, default=None)
    ap.add_argument("--false-alarms", type=float, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "estimation_errors.png")
    args = ap.parse_args()

    from gcs.crb import pcrb_for_log
    from gcs.metrics import RunLog, availability, estimation_errors_m

    with tempfile.TemporaryDirectory() as tmp:
        logs = {}
        for name, tree in (("before", args.before.resolve()), ("after", None)):
            path = Path(tmp) / f"{name}.npz"
            _fly(tree, args, path)
            logs[name] = RunLog.load(path)
    after = logs["after"]
    sig = np.deg2rad(args.noise_deg)
    pcrb = pcrb_for_log(after, sig, sig, median=True)
    n = after.n_targets
    fig, axes = plt.subplots(n, 1, figsize=(8.5, 2.8 * n), squeeze=False)
    colours = {"before": "tab:red", "after": "tab:blue"}
    labels = {"before": f"before ({args.before.name})", "after": "after (this tree)"}
    for i in range(n):
        ax = axes[i, 0]
        for name, log in logs.items():
            e = estimation_errors_m(log)[:, i]
            ok = np.isfinite(e)
            med, p95 = np.percentile(e[ok], [50.0, 95.0]) if ok.any() else (np.nan, np.nan)
            av = availability(log)[i]
            ax.semilogy(
                log.time_s,
                np.maximum(e, 0.1),
                "-",
                lw=0.8,
                color=colours[name],
                label=f"{labels[name]}: median {med:.0f} m, p95 {p95:.0f} m, available {av:.0%}",
            )
        ax.axhline(pcrb[i], color="k", ls="--", lw=0.8, label=f"PCRB median {pcrb[i]:.0f} m")
        ax.set_ylabel(f"target {i + 1} error (m)")
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
        ax.legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("mission time (s)")
    over = []
    if args.r0_km is not None:
        over.append(f"r0 {args.r0_km:g} km")
    if args.false_alarms is not None:
        over.append(f"{args.false_alarms:g} false alarms/scan")
    fig.suptitle(
        f"{Path(args.mission).stem}, sigma {args.noise_deg:g} deg, alpha {args.alpha:g}, "
        f"seed {args.seed}"
        + (", " + ", ".join(over) if over else "")
        + ": 3-D estimation error per scan",
        fontsize=9,
    )
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
