"""Draw docs/ring_guidance.png: the ring guidance against the paper's around a stopped target and
through a waypoint turn (missions/paper-4uav.yaml, true target states, alpha 1).

    python bench/ring_picture.py [--out docs/ring_guidance.png]

Left: target 2 stops at about (13.3, 5.8) km from 700 s to 900 s; its followers orbit it on the
ring (ring) or loop about slots tied to the held heading (paper). Right: target 1's turn at the
waypoint (16, 26) km; the paper's slots jump with the heading, the ring keeps its phase.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Ellipse  # noqa: E402

from gcs.metrics import RunLog  # noqa: E402
from gcs.mission_file import load_mission  # noqa: E402
from gcs.tools.closed_loop import run_closed_loop  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WINDOWS = {  # (target, t0, t1, title)
    "stop": (1, 690.0, 900.0, "target 2 stopped (690-900 s)"),
    "turn": (0, 440.0, 600.0, "target 1 through a waypoint turn (440-600 s)"),
}


def _panel(ax: plt.Axes, log: RunLog, mission: object, key: str, label: str) -> None:
    n, t0, t1 = WINDOWS[key][:3]
    k = (log.time_s >= t0) & (log.time_s <= t1)
    tgt = log.target_true_m[k, n, :2]
    for h in mission.hard_threats:  # type: ignore[attr-defined]
        ax.add_patch(
            Ellipse(
                h.center_m[:2], 2 * h.semi_axes_m[0], 2 * h.semi_axes_m[1],
                angle=float(np.degrees(h.yaw_rad)), color="sienna", alpha=0.25,
            )
        )  # fmt: skip
    ax.plot(tgt[:, 0], tgt[:, 1], "k.-", ms=3, lw=1, label="target")
    ax.add_patch(Circle(tuple(tgt[-1]), 500.0, fill=False, ls=":", color="k", lw=0.8))
    uavs = np.flatnonzero((log.assignment[k] == n).any(axis=0))
    for s in uavs:
        xy = log.uav_position_m[k, s, :2]
        ax.plot(xy[:, 0], xy[:, 1], lw=1.2, label=f"uav{s + 1} ({label})")
    ax.set_aspect("equal")
    pad = 900.0
    allx = np.concatenate([tgt[:, 0], log.uav_position_m[k][:, uavs, 0].ravel()])
    ally = np.concatenate([tgt[:, 1], log.uav_position_m[k][:, uavs, 1].ravel()])
    ax.set_xlim(allx.min() - pad, allx.max() + pad)
    ax.set_ylim(ally.min() - pad, ally.max() + pad)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "ring_guidance.png"))
    args = ap.parse_args()
    mission = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    logs = {}
    for g in ("paper", "ring"):
        m = replace(mission, params=replace(mission.params, guidance=g, alpha=1.0))
        logs[g], _ = run_closed_loop(m, 1, noise_sigma_rad=0.0, true_trajectories=True)
    fig, axes = plt.subplots(2, 2, figsize=(11, 10))
    for col, key in enumerate(("stop", "turn")):
        for row, g in enumerate(("paper", "ring")):
            ax = axes[row, col]
            _panel(ax, logs[g], mission, key, g)
            ax.set_title(f"{g}: {WINDOWS[key][3]}", fontsize=10)
            ax.legend(fontsize=7, loc="best")
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
    fig.suptitle("paper-4uav, true target states: paper guidance (top) and ring guidance (bottom)")
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
