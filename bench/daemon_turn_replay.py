"""Benchmark: the daemon's step turns replayed from a recorded flight, noise filtered.

A recorded ``flight.tlog`` (``standoff-gcs run`` / ``demo``) is cut into the recorded daemon's
loop turns (frames with one stamp, as ``standoff-gcs replay`` does). A fresh
:class:`~gcs.daemon.runner.Daemon` on a real ``udpin`` link (its setpoints go out by ``sendto`` to
a local sink socket, so packing and sending are timed too) is fed each turn's vehicle frames as
raw bytes through :meth:`gcs.link.Link.feed` (decode, routes, tlog off), then dispatched and
advanced on the turn's recorded ground time (:class:`~gcs.link.ground_clock.ReplayClock`). The
flight is replayed ``--repeats`` times (a fresh daemon each: the same inputs give the same
steps); each step turn's time is the **minimum over the repeats** (what the machine's load
added is filtered out), from the turn's first frame to the end of its ``advance`` (the steps'
setpoints sent): the part of report-to-setpoint the daemon's own code decides (no socket wait,
no ``recvmsg``). Printed: p50 / p99 / max of those, and of ``feed``, ``dispatch``, ``advance``,
and of each turn's last step's ``build``, ``pipeline``, ``send`` (:mod:`gcs.daemon.phases`, the
thread's CPU time: the replay's ground clock stands still within a turn), over
the step turns after the first ``--skip`` (start-up: the first steps set up the tracks).
Python's garbage collector falls on the same turns in every replay (the same allocations), so
the minimum does not filter it: ``--no-gc`` times with it off (collected between replays).

Times another tree with ``PYTHONPATH=TREE`` (run from outside both trees); a tree without
deferred dispatch (``Daemon.dispatch(in_turn=...)``) is driven the old way.

    cd /tmp && PYTHONPATH=TREE python REPO/bench/daemon_turn_replay.py RUN/flight.tlog \\
        --mission RUN/mission.yaml [--repeats 7] [--json OUT]
"""

from __future__ import annotations

import argparse
import gc
import inspect
import json
import os
import socket
import sys
import time
from itertools import groupby
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if not os.environ.get("PYTHONPATH"):
    sys.path.insert(0, str(ROOT))

from gcs.daemon.runner import Daemon, DaemonConfig  # noqa: E402
from gcs.link import open_link  # noqa: E402
from gcs.link.ground_clock import ReplayClock  # noqa: E402
from gcs.mission_file import load_mission  # noqa: E402
from gcs.tools.replay import ground_offset, tlog_records  # noqa: E402


def replay_once(mission: Any, turns: list[tuple[int, list[bytes]]], offset: int) -> np.ndarray:
    """One replay; per turn that stepped: (total, feed, dispatch, advance, and of its last
    step: build, pipeline, send) seconds."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    addr = sink.getsockname()
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    clock = ReplayClock(offset)
    cfg = DaemonConfig(mavlink_url="udpin", checkpoint=False)
    d = Daemon(mission, cfg, link=link, clock=clock)
    deferred = "in_turn" in inspect.signature(d.dispatch).parameters
    rows = []
    try:
        for stamp, frames in turns:
            now = clock.set_stamp(stamp)
            n = len(d.log)
            t0 = time.perf_counter()
            msgs = []
            for f in frames:
                msgs.extend(link.feed(f, addr))
            t1 = time.perf_counter()
            if deferred:
                for m in msgs:
                    d.dispatch(m, now, in_turn=True)
            else:
                for m in msgs:
                    d.dispatch(m, now)
            t2 = time.perf_counter()
            d.advance(now)
            t3 = time.perf_counter()
            if deferred:
                d.dispatch_deferred()
            if len(d.log) > n:  # the last step's build / pipeline / send, thread CPU (the
                # replay's ground clock stands still within a turn: its wall phases are 0)
                ph = np.asarray(d.log.rows["phase_cpu_ms"][-1], float) * 1e-3
                rows.append((t3 - t0, t1 - t0, t2 - t1, t3 - t2, ph[4], ph[5], ph[6]))
            try:
                while True:
                    sink.recv(65536)
            except BlockingIOError:
                pass
    finally:
        link.close()
        sink.close()
    return np.asarray(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("tlog")
    ap.add_argument("--mission", required=True)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--skip", type=int, default=5, help="first step turns left out (start-up)")
    ap.add_argument("--no-gc", action="store_true", help="garbage collector off while timing")
    ap.add_argument("--gcs-sysid", type=int, default=255)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    mission = load_mission(args.mission, include_truth=False)
    records = list(tlog_records(args.tlog))
    offset, _exact = ground_offset(records, args.gcs_sysid)
    turns = []
    for stamp, group in groupby(records, key=lambda r: r[0]):
        frames = [bytes(m.get_msgbuf()) for _, m in group if m.get_srcSystem() != args.gcs_sysid]
        turns.append((stamp, frames))
    runs = []
    for _ in range(args.repeats):
        if args.no_gc:  # the collector's passes fall on the same turns each replay: off
            gc.collect()
            gc.disable()
        try:
            runs.append(replay_once(mission, turns, offset))
        finally:
            gc.enable()
    steps = min(len(r) for r in runs)
    best = np.min(np.stack([r[args.skip : steps] for r in runs]), axis=0) * 1e3  # ms a turn
    out: dict[str, Any] = {"steps": len(best), "repeats": args.repeats}
    print(f"{len(best)} step turns (after {args.skip}), min of {args.repeats} replays (ms):")
    names = ("turn", "feed", "dispatch", "advance", "build", "pipeline", "send")
    for i, name in enumerate(names):
        x = best[:, i]
        out[name] = {
            "p50": float(np.percentile(x, 50)),
            "p99": float(np.percentile(x, 99)),
            "max": float(x.max()),
            "mean": float(x.mean()),
        }
        r = out[name]
        print(f"  {name:>8}: p50 {r['p50']:.3f}  p99 {r['p99']:.3f}  max {r['max']:.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
