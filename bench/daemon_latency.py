"""Benchmark: the daemon's report-to-setpoint latency, phase by phase, over real loopback UDP.

Two modes:

* default (``--case 4x2``): :func:`gcs.tools.bench.bench_loop` on the generated 4x2 mission
  (``standoff-gcs bench``'s loop case: daemon and emulator as two processes, lockstep, the
  daemon pinned to the last CPU) for ``--duration`` mission seconds at ``--speedup``; prints
  p50/p99 of the latency and, per phase (:mod:`gcs.daemon.phases`: wait, read, dispatch,
  ready, build, pipeline, send), the wall and the loop thread's CPU ms. The CPU figures hold on
  a loaded machine; the wall p99 does not (the load average is printed before and after).
  ``--json OUT`` keeps the figures.
* ``--mission M --speedups 50 200 0``: the older table (latency and frames per second at a few
  speedups of ``standoff-gcs demo`` on a mission file).

Report-to-setpoint is defined in :mod:`gcs.daemon.phases`: from the loop turn that received the
step's last report to the step's last setpoint leaving the socket; the ``rx_queue`` row is how
long that turn's first datagram had waited in the socket before (the kernel's receive stamp), and
``from_arrival`` the two together (trees that log it).

``--guidance paper|ring`` flies that guidance law; ``--turn-datagrams 0`` (one loop turn for
every datagram waiting, as before issue 16's work) and ``--gc auto`` (Python's own garbage
collector) fly the daemon without those changes (through its environment, ``STANDOFF_DAEMON_TURN``
and ``STANDOFF_DAEMON_GC``); ``--rt-priority P`` flies it under the real-time FIFO scheduler
(``STANDOFF_DAEMON_RT``; a tree without that option ignores it). ``PYTHONPATH=TREE`` times
another tree (e.g. a ``git archive`` of main) with this script: run it from outside both trees
(``cd /tmp``) so the current folder does not shadow TREE.

    .venv/bin/python bench/daemon_latency.py [--duration 1200] [--speedup 20] [--json OUT]
    cd /tmp && PYTHONPATH=TREE python REPO/bench/daemon_latency.py --guidance paper
    .venv/bin/python bench/daemon_latency.py --mission M [--duration 300] [--speedups 50 200 0]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if not os.environ.get("PYTHONPATH"):  # PYTHONPATH=TREE times another tree with this script
    sys.path.insert(0, str(ROOT))

import gcs.tools.bench as bench  # noqa: E402
from gcs.daemon.phases import format_phases  # noqa: E402
from gcs.daemon.runner import load_gcs_log  # noqa: E402
from gcs.tools.demo import run_demo  # noqa: E402


def loop_case(args: argparse.Namespace) -> int:
    if args.turn_datagrams is not None:  # the daemon child reads them (gcs.daemon.cli)
        os.environ["STANDOFF_DAEMON_TURN"] = str(args.turn_datagrams)
    if args.gc is not None:
        os.environ["STANDOFF_DAEMON_GC"] = args.gc
    if args.rt_priority is not None:  # a tree without --rt-priority ignores it
        os.environ["STANDOFF_DAEMON_RT"] = str(args.rt_priority)
    n_uavs, n_targets = (int(x) for x in args.case.split("x"))
    bench.LOOP_CASES = ((n_uavs, n_targets, args.speedup, args.duration),)  # type: ignore[assignment]
    if hasattr(bench, "LOOP_PIN_EMULATOR"):
        bench.LOOP_PIN_EMULATOR = not args.emulator_anywhere
    load0 = os.getloadavg()
    g = {} if args.guidance is None else {"guidance": args.guidance}
    res = bench.bench_loop(args.max_pairs, pin=not args.no_pin, **g)[args.case]
    load1 = os.getloadavg()
    res["load_avg_start"], res["load_avg_end"] = load0, load1
    if "not_measured" in res:
        print(res["not_measured"])
        return 1
    print(
        f"{args.case}, {res['steps']} steps, speedup {args.speedup:g}, load "
        f"{load0[0]:.1f} -> {load1[0]:.1f}: report-to-setpoint p50 {res['latency_ms_p50']:.3f} "
        f"ms, p99 {res['latency_ms_p99']:.3f} ms (pipeline p50 {res['pipeline_ms_p50']:.3f}, "
        f"p99 {res['pipeline_ms_p99']:.3f}); incomplete steps {res['incomplete_steps']}"
    )
    if res.get("phases"):
        print(format_phases(res["phases"]))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1, default=float) + "\n")
    return 0


def speedup_table(args: argparse.Namespace) -> int:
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--case", default="4x2", help="generated mission UAVSxTARGETS (default 4x2)")
    ap.add_argument("--duration", type=float, default=None, help="mission seconds (1200 / 300)")
    ap.add_argument("--speedup", type=float, default=20.0, help="the loop case's speedup")
    ap.add_argument("--max-pairs", type=int, default=10)
    ap.add_argument("--no-pin", action="store_true", help="do not pin the daemon to a CPU")
    ap.add_argument(
        "--emulator-anywhere",
        action="store_true",
        help="let the emulator share the daemon's CPU (before: it was not kept off it)",
    )
    ap.add_argument("--guidance", choices=("paper", "ring"), default=None, help="guidance law")
    ap.add_argument("--turn-datagrams", type=int, default=None, help="daemon: datagrams a turn")
    ap.add_argument("--gc", choices=("idle", "auto"), default=None, help="daemon: gc policy")
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="daemon: real-time FIFO priority (standoff-gcs run --rt-priority; needs root)",
    )
    ap.add_argument("--json", default=None, help="write the loop case's figures here")
    ap.add_argument("--mission", default=None, help="the speedup table on this mission file")
    ap.add_argument("--speedups", type=float, nargs="+", default=[50.0, 200.0, 0.0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise-deg", type=float, default=1.0)
    args = ap.parse_args()
    if args.mission is not None:
        args.duration = 300.0 if args.duration is None else args.duration
        return speedup_table(args)
    args.duration = 1200.0 if args.duration is None else args.duration
    return loop_case(args)


if __name__ == "__main__":
    sys.exit(main())
