"""``standoff-gcs run``: the ground-station daemon on a MAVLink endpoint.

Example::

    standoff-gcs run --mission missions/paper-4uav.yaml --mavlink udpin:0.0.0.0:14550 --out run1

Writes ``run1/flight.tlog`` (every frame in and out), ``run1/gcs_log.npz`` (per step) and
``run1/checkpoint.npz`` (after every step; started again with the same arguments the daemon
resumes from it) and ``run1/mission.yaml`` (a copy of the mission, for ``standoff-gcs report``);
exits 0 once the mission's duration (or ``--duration``) is flown, and within 2 s on SIGINT or
SIGTERM. ``--log-level``/``--log-json`` choose the log (stderr; :mod:`gcs.logs`).
``--signing-key FILE`` turns on MAVLink 2 signing (required on receive, applied on send); a bad
key file exits 2. ``--cpu N`` pins the daemon to one CPU, as a real-time loop would be;
``--rt-priority P`` runs it under the real-time FIFO scheduler (:func:`set_realtime`).
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import signal
from pathlib import Path
from typing import Any

from gcs.cli_types import output_dir, positive_float
from gcs.link.url import mavlink_url_arg

log = logging.getLogger(__name__)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "run",
        help="run the ground-station daemon",
        description="Fly the mission's fleet over MAVLink: discover the vehicles, fuse their "
        "bearing reports and send guided setpoints once per step.",
    )
    p.add_argument("--mission", required=True, help="mission YAML")
    p.add_argument(
        "--mavlink",
        required=True,
        type=mavlink_url_arg,
        help="endpoint, e.g. udpin:0.0.0.0:14550",
    )
    p.add_argument(
        "--out", default=None, type=output_dir, help="folder for flight.tlog and gcs_log.npz"
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="stop (exit 0) after the step at this mission time, s (default: the mission's "
        "duration)",
    )
    p.add_argument("--alpha", type=float, default=None, help="override the mission's alpha")
    p.add_argument("--engage", action="store_true", help="switch every vehicle to GUIDED at start")
    p.add_argument(
        "--scan-timeout", type=positive_float, default=0.5, help="wall s to wait for all scans"
    )
    p.add_argument("--progress", action="store_true", help="print 'progress T K' per step")
    p.add_argument(
        "--zenoh-config", default=None, help="publish the status feed with this Zenoh JSON5 config"
    )
    p.add_argument(
        "--zenoh-connect", action="append", default=[], help="Zenoh endpoint to connect (repeat)"
    )
    p.add_argument("--no-feed", action="store_true", help="do not publish the status feed")
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: FILE holds the 32-byte key as 64 hex characters; unsigned and "
        "badly signed frames are then refused and everything sent is signed",
    )
    p.add_argument(
        "--lost-after",
        type=positive_float,
        default=None,
        metavar="S",
        help="a vehicle silent for S wall seconds is lost (default: mission lost_after_s)",
    )
    p.add_argument(
        "--resend", type=positive_float, default=0.3, help="wall s between setpoint resends"
    )
    p.add_argument(
        "--tlog-max-mb",
        type=positive_float,
        default=100.0,
        metavar="MB",
        help="rotate OUT/flight.tlog at this size (flight.1.tlog ... flight.10.tlog kept)",
    )
    p.add_argument(
        "--no-checkpoint",
        action="store_true",
        help="do not write or resume OUT/checkpoint.npz",
    )
    p.add_argument(
        "--cpu",
        type=int,
        default=None,
        metavar="N",
        help="pin the daemon to CPU N (a step that stays on one core keeps its caches warm)",
    )
    p.add_argument(
        "--gc",
        choices=("idle", "auto"),
        default=os.environ.get("STANDOFF_DAEMON_GC", "auto"),
        help="garbage collection: Python's own (auto, the default), or after each step, off the "
        "report-to-setpoint path (idle; gcs.daemon.gc_policy); env STANDOFF_DAEMON_GC",
    )
    p.add_argument(
        "--turn-datagrams",
        type=int,
        default=int(os.environ.get("STANDOFF_DAEMON_TURN", "0")),
        metavar="N",
        help="datagrams read per loop turn (default 0: every one waiting; 1: each its own turn, "
        "a smaller latency but more work per datagram, see README); env STANDOFF_DAEMON_TURN",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=int(os.environ.get("STANDOFF_DAEMON_RT", "0")),
        metavar="P",
        help="run the daemon under the real-time FIFO scheduler at priority P (1..99; default 0: "
        "the ordinary scheduler), so that other processes on its CPU do not delay a step's "
        "setpoints; needs CAP_SYS_NICE (or root); env STANDOFF_DAEMON_RT",
    )
    p.set_defaults(func=run)


def set_realtime(priority: int) -> str | None:
    """Put this process (its main thread, and the threads it starts later) under the real-time
    FIFO scheduler at ``priority`` (1..99); returns None, or why it cannot be done. The daemon
    sleeps in ``select`` between turns, so it takes its CPU only while it works; the kernel
    keeps a share of every CPU for the others even so (``kernel.sched_rt_runtime_us``)."""
    if not hasattr(os, "sched_setscheduler"):
        return "real-time scheduling is not supported on this system"
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= priority <= hi:
        return f"priority {priority} is out of range, expected {lo}..{hi}"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return f"the system refused it ({exc.strerror}; needs CAP_SYS_NICE or root)"
    return None


def pin_to_cpu(cpu: int) -> str | None:
    """Pin this process to CPU ``cpu``; returns None, or why it cannot be done."""
    if not hasattr(os, "sched_setaffinity"):
        return "CPU affinity is not supported on this system"
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        return f"CPU {cpu} is not one this process may use, expected one of {allowed}"
    os.sched_setaffinity(0, {cpu})
    return None


def run(args: argparse.Namespace) -> int:
    from gcs.daemon.runner import Daemon, DaemonConfig, mission_with_alpha
    from gcs.link.signing import KeyFileError, read_signing_key
    from gcs.mission_file import load_mission

    key = None
    if args.signing_key is not None:
        try:
            key = read_signing_key(args.signing_key)
        except KeyFileError as exc:
            log.error("standoff-gcs: %s", exc)
            return 2
    if args.cpu is not None:
        why = pin_to_cpu(args.cpu)
        if why is not None:
            log.error("standoff-gcs: --cpu %s: %s", args.cpu, why)
            return 2
    if args.rt_priority:
        why = set_realtime(args.rt_priority)
        if why is not None:
            log.error("standoff-gcs: --rt-priority %s: %s", args.rt_priority, why)
            return 2
        log.info("standoff-gcs: real-time FIFO scheduler, priority %d", args.rt_priority)

    mission = mission_with_alpha(load_mission(args.mission, include_truth=False), args.alpha)
    duration = mission.params.duration_s if args.duration is None else float(args.duration)
    if args.out is not None:
        keep_mission_copy(args.mission, Path(args.out))
    cfg = DaemonConfig(
        mavlink_url=args.mavlink,
        out_dir=args.out,
        duration_s=duration,
        engage=args.engage,
        scan_timeout_s=args.scan_timeout,
        progress=args.progress,
        signing_key=key,
        lost_after_s=args.lost_after,
        resend_s=args.resend,
        checkpoint=not args.no_checkpoint,
        mission_path=str(Path(args.mission).resolve()),
        tlog_max_bytes=int(args.tlog_max_mb * 1024 * 1024),
        gc_policy=args.gc,
        turn_datagrams=args.turn_datagrams if args.turn_datagrams > 0 else None,
    )
    try:
        daemon = Daemon(mission, cfg)
    except (OSError, ValueError) as exc:
        log.error("standoff-gcs: cannot open %s: %s", args.mavlink, exc)
        return 2

    if not args.no_feed:
        # without a config: a peer listening on tcp/127.0.0.1:7447, multicast scouting off
        from gcs.daemon.feed import attach_feed

        explicit = bool(args.zenoh_config or args.zenoh_connect)
        try:
            attach_feed(daemon, args.zenoh_config, args.zenoh_connect)
        except Exception as exc:
            if explicit:  # the operator asked for this feed: refuse to run without it
                log.error("standoff-gcs: status feed not started: %s", exc)
                daemon.link.close()
                return 2
            daemon.problems.raise_(
                "feed_not_started",
                None,
                f"default status feed not started ({exc}); flying without it (pass "
                "--zenoh-config to choose another endpoint)",
                0.0,
            )

    def handler(signum: int, frame: Any) -> None:
        daemon.stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    rc = daemon.run()
    c = daemon.counters()
    log.info(
        "standoff-gcs: %s after %d steps; setpoints %s, rejected %s",
        "mission flown" if daemon.finished else "stopped",
        c["steps"],
        c["setpoints"],
        daemon.rejections(),
        extra={"t_s": daemon.mission_time_s(), "steps": int(c["steps"])},
    )
    return rc


def keep_mission_copy(mission_path: str, out_dir: Path) -> None:
    """Copy the mission file to ``OUT/mission.yaml`` (``standoff-gcs report`` reads it)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    dst = out_dir / "mission.yaml"
    try:
        if Path(mission_path).resolve() != dst.resolve():
            shutil.copyfile(mission_path, dst)
    except OSError as exc:
        log.warning("mission file not copied to %s: %s", dst, exc)
