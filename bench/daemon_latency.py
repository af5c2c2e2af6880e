"""Benchmark: the daemon's latency and the frame rate it sustains, over real loopback UDP.

Runs ``standoff-gcs demo`` (daemon and emulator as two processes) at a few speedups and reads the
daemon's own per-step record (``gcs_log.npz``):

* latency: from the arrival of a scan's last BEARING_REPORT (the daemon's receive time) to the
  moment the step's last setpoint left the socket, p50 and p99 over the steps; the pipeline's
  share (``pipeline_ms``) is shown apart;
* frames per second: (frames received + frames sent by the daemon) / the wall time of the flight
  (first to last step, scaled by K / (K - 1)).
  With ``--speedup 0`` the emulator runs in lockstep as fast as the daemon lets it, so that row is
  the rate the daemon sustains when it is the bottleneck.

    .venv/bin/python bench/daemon_latency.py [--mission M] [--duration 300] [--speedups 50 200 0]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs.daemon.runner import load_gcs_log  # noqa: E402
from gcs.tools.demo import run_demo  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--mission", default=str(ROOT / "missions" / "paper-4uav.yaml"))
    ap.add_argument("--duration", type=float, default=300.0, help="mission seconds per run")
    ap.add_argument("--speedups", type=float, nargs="+", default=[50.0, 200.0, 0.0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise-deg", type=float, default=1.0)
    args = ap.parse_args()
    rows = []
    for speedup in args.speedups:
        with tempfile.TemporaryDirectory() as tmp:
            run_demo(
                args.mission,
                tmp,
                speedup=speedup,
                duration_s=args.duration,
                seed=args.seed,
                noise_deg=args.noise_deg,
                lockstep=True,
                show_progress=False,
            )
            gcs, meta = load_gcs_log(Path(tmp) / "gcs_log.npz")
        c = meta["counters"]
        lat_ms = np.asarray(gcs["latency_s"], float) * 1e3
        pipe_ms = np.asarray(gcs["pipeline_ms"], float)
        frames = c["link"]["rx_frames"] + c["link"]["tx_frames"]
        # over the flight itself (first to last step), not the daemon's start-up wait
        w = np.asarray(gcs["wall_s"], float)
        wall = float(w[-1] - w[0]) * len(w) / max(len(w) - 1, 1)
        rows.append(
            (
                "max" if speedup <= 0 else f"{speedup:g}x",
                len(lat_ms),
                np.percentile(lat_ms, 50),
                np.percentile(lat_ms, 99),
                np.percentile(pipe_ms, 50),
                np.percentile(pipe_ms, 99),
                frames / wall,
                c["link"]["rx_frames"] / wall,
                len(lat_ms) / wall,
                int(np.count_nonzero(~np.asarray(gcs["complete"], bool))),
            )
        )
    head = (
        "speedup",
        "steps",
        "lat p50 ms",
        "lat p99 ms",
        "pipe p50 ms",
        "pipe p99 ms",
        "frames/s",
        "rx/s",
        "steps/s",
        "incomplete",
    )
    print(" | ".join(f"{h:>11}" for h in head))
    for r in rows:
        print(" | ".join(f"{v:>11}" if isinstance(v, str | int) else f"{v:>11.1f}" for v in r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
