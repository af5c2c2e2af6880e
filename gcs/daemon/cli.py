"""``standoff-gcs run``: the ground-station daemon on a MAVLink endpoint.

Example::

    standoff-gcs run --mission missions/paper-4uav.yaml --mavlink udpin:0.0.0.0:14550 --out run1

Writes ``run1/flight.tlog`` (every frame in and out) and ``run1/gcs_log.npz`` (per step); exits
0 within 2 s on SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "run",
        help="run the ground-station daemon",
        description="Fly the mission's fleet over MAVLink: discover the vehicles, fuse their "
        "bearing reports and send guided setpoints once per step.",
    )
    p.add_argument("--mission", required=True, help="mission YAML")
    p.add_argument("--mavlink", required=True, help="endpoint, e.g. udpin:0.0.0.0:14550")
    p.add_argument("--out", default=None, help="folder for flight.tlog and gcs_log.npz")
    p.add_argument("--duration", type=float, default=None, help="stop after this mission time (s)")
    p.add_argument("--alpha", type=float, default=None, help="override the mission's alpha")
    p.add_argument("--engage", action="store_true", help="switch every vehicle to GUIDED at start")
    p.add_argument("--scan-timeout", type=float, default=0.5, help="wall s to wait for all scans")
    p.add_argument("--progress", action="store_true", help="print 'progress T K' per step")
    p.add_argument(
        "--zenoh-config", default=None, help="publish the status feed with this Zenoh JSON5 config"
    )
    p.add_argument(
        "--zenoh-connect", action="append", default=[], help="Zenoh endpoint to connect (repeat)"
    )
    p.add_argument("--no-feed", action="store_true", help="do not publish the status feed")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gcs.daemon.runner import Daemon, DaemonConfig, mission_with_alpha
    from gcs.mission_file import MissionError, load_mission

    try:
        mission = mission_with_alpha(load_mission(args.mission, include_truth=False), args.alpha)
    except MissionError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    cfg = DaemonConfig(
        mavlink_url=args.mavlink,
        out_dir=args.out,
        duration_s=args.duration,
        engage=args.engage,
        scan_timeout_s=args.scan_timeout,
        progress=args.progress,
    )
    try:
        daemon = Daemon(mission, cfg)
    except (OSError, ValueError) as exc:
        print(f"standoff-gcs: cannot open {args.mavlink}: {exc}", file=sys.stderr)
        return 2

    if not args.no_feed and (args.zenoh_config or args.zenoh_connect):
        from gcs.daemon.feed import attach_feed

        try:
            attach_feed(daemon, args.zenoh_config, args.zenoh_connect)
        except Exception as exc:
            print(f"standoff-gcs: status feed not started: {exc}", file=sys.stderr)
            daemon.link.close()
            return 2

    def handler(signum: int, frame: Any) -> None:
        daemon.stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    rc = daemon.run()
    c = daemon.counters()
    print(
        f"standoff-gcs: stopped after {c['steps']} steps; setpoints {c['setpoints']}, "
        f"rejected {c['rejected']}",
        file=sys.stderr,
    )
    return rc
