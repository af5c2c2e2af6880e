"""What the operator status feed costs the pipeline: step time with and without it, side by side.

    .venv/bin/python bench/feed_overhead.py [--mission missions/paper-4uav.yaml] [--steps 200]

Three runs of the same closed loop (``sim_vehicles.world.World`` + ``gcs.pipeline.Pipeline``, the
same seed, so the same computations), one after the other in one process:

* ``no feed``: the pipeline alone;
* ``feed, no subscriber``: a :class:`~gcs.feed.publisher.StatusFeed` on a loopback port, every
  step handed to :meth:`~gcs.feed.publisher.StatusFeed.publish_step`, nobody listening;
* ``feed, slow subscriber``: the same with a separate process subscribed to
  ``standoff/<mission>/**`` through a callback that sleeps ``--slow-ms`` per sample (a
  deliberately slow callback, which stalls that subscriber's whole Zenoh session).

The step time measured is what the daemon's step pays: ``pipeline.step`` plus ``publish_step``
(the emulator's observe/advance are outside). The loop runs flat out (``--pace-ms 0``), the
worst case for the feed's worker thread, which then competes with the next step for the GIL;
the real daemon steps every ``dt_s`` (3 s) and leaves it idle time.
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs.feed.publisher import StatusFeed, feed_config  # noqa: E402
from gcs.feed.schema import VehicleInfo  # noqa: E402
from gcs.mission import Mission  # noqa: E402
from gcs.mission_file import load_mission  # noqa: E402
from gcs.pipeline.pipeline import Pipeline  # noqa: E402
from sim_vehicles.world import World  # noqa: E402

SLOW_SUBSCRIBER = """
import json, sys, time
import zenoh
a = json.loads(sys.argv[1])
cfg = zenoh.Config()
cfg.insert_json5("mode", '"client"')
cfg.insert_json5("connect/endpoints", json.dumps([a["endpoint"]]))
cfg.insert_json5("scouting/multicast/enabled", "false")
n = 0
stopping = False
def callback(sample):
    global n
    if stopping:
        return  # drain the backlog at once so that close() returns
    n += 1
    if n == 1:
        print("FIRST", flush=True)
    time.sleep(a["slow_s"])
session = zenoh.open(cfg)
sub = session.declare_subscriber(a["key"], callback)
print("READY", flush=True)
sys.stdin.readline()  # until the bench closes our stdin
stopping = True
print("PROCESSED", n, flush=True)
session.close()
"""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_loop(
    mission: Mission, steps: int, seed: int, feed: StatusFeed | None, pace_s: float
) -> dict[str, list[float]]:
    world, pipe = World(mission, seed=seed), Pipeline(mission)
    vehicles = [VehicleInfo(u.sysid, u.name, "ok", "GUIDED", 0.1) for u in mission.uavs]
    step_ms: list[float] = []
    publish_us: list[float] = []
    for k in range(steps):
        inp = world.observe()
        t0 = time.perf_counter()
        out = pipe.step(inp)
        t1 = time.perf_counter()
        if feed is not None:
            health = {"frames_in": 40 * k, "frames_out": 8 * k, "rejected": {}}
            feed.publish_step(inp.time_s, out, inp.fleet, vehicles, health)
        t2 = time.perf_counter()
        step_ms.append((t2 - t0) * 1e3)
        publish_us.append((t2 - t1) * 1e6)
        world.advance(out.commands)
        if pace_s > 0:
            time.sleep(pace_s)
    return {"step_ms": step_ms, "publish_us": publish_us}


def summary(xs: list[float]) -> dict[str, float]:
    s = sorted(xs)
    return {
        "median": statistics.median(s),
        "mean": statistics.fmean(s),
        "p95": s[min(len(s) - 1, int(round(0.95 * (len(s) - 1))))],
        "max": s[-1],
    }


def attach_slow_subscriber(
    mission: Mission, feed: StatusFeed, endpoint: str, slow_s: float, seed: int
) -> subprocess.Popen[str]:
    """Start the slow subscriber and publish until it received a first sample."""
    sub = subprocess.Popen(
        [
            sys.executable,
            "-c",
            SLOW_SUBSCRIBER,
            json.dumps({"endpoint": endpoint, "key": feed.topics.all, "slow_s": slow_s}),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert sub.stdout is not None
    if sub.stdout.readline().strip() != "READY":
        raise RuntimeError("the slow subscriber did not start")
    world, pipe = World(mission, seed=seed), Pipeline(mission)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        inp = world.observe()
        out = pipe.step(inp)
        feed.publish_step(inp.time_s, out, inp.fleet)
        world.advance(out.commands)
        r, _, _ = select.select([sub.stdout], [], [], 0.05)
        if r and sub.stdout.readline().strip() == "FIRST":
            return sub
    sub.kill()
    raise RuntimeError("the slow subscriber never attached")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "missions" / "paper-4uav.yaml"))
    ap.add_argument("--steps", type=int, default=200, help="steps per mode (all rounds)")
    ap.add_argument("--rounds", type=int, default=5, help="the modes alternate this many times")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--slow-ms", type=float, default=200.0, help="subscriber sleep per sample")
    ap.add_argument("--pace-ms", type=float, default=0.0, help="sleep between steps")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = ap.parse_args(argv)
    mission = load_mission(args.mission, include_truth=True)
    pace = args.pace_ms / 1e3
    per_round = max(1, args.steps // args.rounds)
    modes = ("no feed", "feed, no subscriber", "feed, slow subscriber")
    results: dict[str, dict[str, Any]] = {m: {"step_ms": [], "publish_us": []} for m in modes}

    run_loop(mission, 10, args.seed, None, 0.0)  # warm-up (imports, caches)
    ep_quiet = f"tcp/127.0.0.1:{free_port()}"
    ep_slow = f"tcp/127.0.0.1:{free_port()}"
    with (
        StatusFeed(mission, feed_config(listen=[ep_quiet])) as quiet,
        StatusFeed(mission, feed_config(listen=[ep_slow])) as slow,
    ):
        sub = attach_slow_subscriber(mission, slow, ep_slow, args.slow_ms / 1e3, args.seed + 1)
        slow.wait_idle(30)
        base = {"feed, no subscriber": quiet.stats(), "feed, slow subscriber": slow.stats()}
        feeds: dict[str, StatusFeed | None] = dict(zip(modes, (None, quiet, slow), strict=True))
        # the modes alternate (same seed, same computations), so load drift hits them alike
        for _ in range(args.rounds):
            for mode in modes:
                loop = run_loop(mission, per_round, args.seed, feeds[mode], pace)
                results[mode]["step_ms"] += loop["step_ms"]
                results[mode]["publish_us"] += loop["publish_us"]
                f = feeds[mode]
                if f is not None:
                    f.wait_idle(30)  # its backlog is not the next mode's cost
        for mode, f0 in base.items():
            f = feeds[mode]
            assert f is not None
            now = f.stats()
            results[mode]["stats"] = {
                k: now[k] - f0[k] for k in ("queued", "published", "dropped", "puts")
            }
        assert sub.stdin is not None and sub.stdout is not None
        sub.stdin.close()
        line = sub.stdout.readline().split()
        sub.wait(30)
        results["feed, slow subscriber"]["subscriber_processed"] = (
            int(line[1]) if len(line) == 2 else -1
        )

    n_puts = mission.n_uavs + mission.n_targets + 2
    print(
        f"feed overhead: {mission.name} ({mission.n_uavs} UAVs, {mission.n_targets} targets, "
        f"{n_puts} puts a step), {per_round * args.rounds} steps a mode in {args.rounds} "
        f"alternating rounds, pace {args.pace_ms:g} ms, slow subscriber "
        f"{args.slow_ms:g} ms/sample"
    )
    print(
        f"{'mode':24s} {'step median':>11s} {'mean':>7s} {'p95':>7s} {'max':>7s}   "
        f"{'publish() median':>16s} {'max':>8s}   feed"
    )
    figures: dict[str, Any] = {}
    for mode, r in results.items():
        st, pu = summary(r["step_ms"]), summary(r["publish_us"])
        figures[mode] = {
            "step_ms": st,
            "publish_us": pu,
            **{k: v for k, v in r.items() if k not in ("step_ms", "publish_us")},
        }
        feed_txt = ""
        if "stats" in r:
            fs: dict[str, int] = r["stats"]
            feed_txt = f"published {fs['published']}, dropped {fs['dropped']}"
            if "subscriber_processed" in r:
                feed_txt += f"; the slow subscriber processed {r['subscriber_processed']} samples"
        if mode == "no feed":
            pub_txt = f"{'-':>16s} {'-':>8s}"
        else:
            pub_txt = f"{pu['median']:13.1f} us {pu['max']:6.0f} us"
        step_txt = f"{st['median']:8.2f} ms {st['mean']:7.2f} {st['p95']:7.2f} {st['max']:7.2f}"
        print(f"{mode:24s} {step_txt}   {pub_txt}   {feed_txt}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
