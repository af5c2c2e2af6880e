"""Benchmark: how long the live map takes to show the fleet, and what a step costs its server.

1. During a real ``demo`` (feed on a Unix socket of its own), ``standoff-gcs web`` on an
   OS-given port and a headless Chromium (tests/chromium_cdp.py) that opens the page ``--loads``
   times. Per load: ``data-fleet-ms``, the page's ``performance.now()`` when every UAV was
   first drawn (from navigation start: load, script, WebSocket, first map and state), and the
   same as seen by this script (navigate to the DOM saying so, polled every 5 ms).
2. The server's work per step, in process: a :class:`~gcs.web.picture.LivePicture` of
   large-12uav's UAVs with full trails, one step applied, ``state_message()`` serialised; and the
   once-per-mission ``map_message()``.

    .venv/bin/python bench/web_first_view.py [--loads 10]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from chromium_cdp import Chromium  # noqa: E402

from gcs.feed.schema import StepSnapshot, Topics, snapshot_payload, step_payloads  # noqa: E402
from gcs.frames import LocalFrame  # noqa: E402
from gcs.mission_file import load_mission  # noqa: E402
from gcs.types import FleetState, GuidanceCommands, StepOutput, TargetEstimates  # noqa: E402
from gcs.web.picture import TRAIL_POINTS, LivePicture  # noqa: E402

MISSION = ROOT / "missions" / "paper-4uav.yaml"
COUNTS = "!document.body ? -1 : +document.body.dataset.uavsDrawn"
FLEET_MS = "!document.body ? null : document.body.dataset.fleetMs || null"


def _line(proc: subprocess.Popen[str], prefix: str, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith(prefix):
            return line
        if not line and proc.poll() is not None:
            break
    raise SystemExit(f"no {prefix!r} line within {timeout_s} s")


def page_loads(n_loads: int) -> list[tuple[float, float]]:
    mission = load_mission(MISSION)
    tmp = Path(tempfile.mkdtemp(prefix="standoff-web-bench-"))
    endpoint = f"unixsock-stream/{tmp}/zenoh.sock"
    cfg = tmp / "gcs.json5"
    cfg.write_text(
        f'{{ mode: "peer", listen: {{ endpoints: ["{endpoint}"] }},'
        " scouting: { multicast: { enabled: false } } }"
    )
    demo = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "demo", "--mission", str(MISSION)]
        + ["--duration", "1300", "--speedup", "10", "--seed", "1", "--no-progress"]
        + ["--zenoh-config", str(cfg), "--out", str(tmp / "demo")],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    web = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "web", "--connect", endpoint, "--listen", "127.0.0.1:0"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    out = []
    try:
        url = _line(web, "standoff-gcs web: serving ", 60).split("serving ", 1)[1].strip()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # the feed flows through the server
            try:
                with urllib.request.urlopen(url + "api/picture", timeout=5) as r:
                    if (json.loads(r.read())["state"].get("steps") or 0) >= 3:
                        break
            except OSError:
                pass
            time.sleep(0.2)
        with Chromium(tmp / "chromium") as b:
            for _ in range(n_loads):
                b.navigate("about:blank")
                t0 = time.monotonic()
                b.navigate(url)
                while b.evaluate(COUNTS) != mission.n_uavs:
                    if time.monotonic() - t0 > 30:
                        raise SystemExit("fleet not drawn within 30 s")
                    time.sleep(0.005)
                seen_ms = (time.monotonic() - t0) * 1000.0
                out.append((float(b.evaluate(FLEET_MS)), seen_ms))
    finally:
        for p in (web, demo):  # SIGINT: the demo stops its daemon and emulator
            p.send_signal(signal.SIGINT)
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
    return out


def server_costs(reps: int = 50) -> tuple[float, float, int, float]:
    """(state ms median, map ms, state bytes, apply ms median) with full trails."""
    mission = load_mission(ROOT / "missions" / "large-12uav.yaml")
    frame = LocalFrame(mission.origin)
    topics = Topics.for_mission(mission.name)
    s, n = mission.n_uavs, mission.n_targets
    rng = np.random.default_rng(0)
    pic = LivePicture()
    pic.apply_snapshot(snapshot_payload(mission, frame))

    def step(t: float) -> list[dict[str, object]]:
        pos = np.column_stack([rng.uniform(0, 20000, (s, 2)), np.full(s, 800.0)])
        fleet = FleetState(t, pos, rng.uniform(-3, 3, s), np.full(s, 30.0), np.ones(s, bool))
        est = TargetEstimates(
            position_m=np.column_stack([rng.uniform(0, 20000, (n, 2)), np.zeros(n)]),
            n_sensors=np.full(n, 3),
            uncertainty_m=np.full(n, 20.0),
            predicted_position_m=np.column_stack([rng.uniform(0, 20000, (n, 2)), np.zeros(n)]),
            predicted_velocity_mps=np.tile([5.0, 5.0, 0.0], (n, 1)),
            heading_rad=np.zeros(n),
        )
        cmd = GuidanceCommands(np.zeros(s), np.full(s, 30.0), np.full(s, 800.0), np.ones(s, int))
        out = StepOutput(t, est, np.arange(s) % n, rng.uniform(0, 20000, (s, 2)), cmd, {}, {})
        return [p for _, p in step_payloads(mission, frame, StepSnapshot(t, out, fleet), topics)]

    for k in range(TRAIL_POINTS):
        for p in step(3.0 * k):
            pic.apply(p)
    t0 = time.perf_counter()
    pic._map = None
    pic.map_message()
    map_ms = (time.perf_counter() - t0) * 1000.0
    states, applies = [], []
    size = 0
    for k in range(reps):
        payloads = step(3.0 * (TRAIL_POINTS + k))
        t0 = time.perf_counter()
        for p in payloads:
            pic.apply(p)
        applies.append((time.perf_counter() - t0) * 1000.0)
        t0 = time.perf_counter()
        blob = pic.state_json()  # what the server sends each step
        states.append((time.perf_counter() - t0) * 1000.0)
        size = len(blob)
    return float(np.median(states)), map_ms, size, float(np.median(applies))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loads", type=int, default=10)
    args = ap.parse_args()
    loads = page_loads(args.loads)
    page = np.array([a for a, _ in loads])
    seen = np.array([b for _, b in loads])
    print(f"fleet drawn after navigation start, {len(loads)} loads of paper-4uav during a demo:")
    print("  page clock ms: " + " ".join(f"{x:.0f}" for x in page))
    print(
        f"  page clock  min {page.min():.0f}  median {np.median(page):.0f}  max {page.max():.0f} ms"
    )
    print(
        f"  script seen min {seen.min():.0f}  median {np.median(seen):.0f}  max {seen.max():.0f} ms"
    )
    st, mp, size, ap_ms = server_costs()
    print(
        f"server per step, large-12uav with {TRAIL_POINTS}-point trails: apply {ap_ms:.2f} ms, "
        f"state message {st:.2f} ms ({size / 1024:.0f} KiB); map once {mp:.0f} ms"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
