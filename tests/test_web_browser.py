"""The live map in a real headless Chromium during a real demo (emulator and daemon over
loopback MAVLink, the feed on Zenoh, ``standoff-gcs web`` as its own process).

The page must show the 4 UAVs and 2 targets within :data:`FLEET_DEADLINE_S` of being opened on
a running demo (issue 15), move them as the feed moves, and reconnect its WebSocket when the
map server restarts. The feed uses a Unix socket of its own, the page an OS-given port. The
page's own clock (``data-fleet-ms``: ``performance.now()`` when the whole fleet was first drawn,
from navigation start) is printed;
``STANDOFF_WEB_SCREENSHOT=PATH`` also saves the screenshot there (docs/live-map.png is made so).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest
from chromium_cdp import Chromium, chromium_executable
from test_feed import MISSION_FILE, ROOT, feed_endpoint

from gcs.mission_file import load_mission

FLEET_DEADLINE_S = 2.0  # issue 15: 4 UAVs and 2 targets within 2 s of opening the page
LOST_UAV, LOST_FROM_S = 3, 300.0  # uav3 goes silent at t = 300 s: drawn lost, where last seen

READ = (
    "!document.body ? '{}' : JSON.stringify({uavs: +document.body.dataset.uavsDrawn, targets: "
    "+document.body.dataset.targetsDrawn, time: document.body.dataset.time, ws: "
    "document.body.dataset.ws, fleetMs: document.body.dataset.fleetMs, pos: "
    "Array.from(document.querySelectorAll('g.uav')).map(g => [g.dataset.name, "
    "+g.dataset.x, +g.dataset.y, g.dataset.link, g.dataset.lastKnown])})"
)


class Proc:
    """A subprocess whose stdout lines are collected by a thread."""

    def __init__(self, argv: list[str]) -> None:
        # a session of its own, so that a last-resort SIGKILL reaches its group
        self.proc = subprocess.Popen(
            argv,
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.all: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.all.append(line.rstrip("\n"))
            self.lines.put(line.rstrip("\n"))

    def wait_line(self, prefix: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            if line.startswith(prefix):
                return line
        pytest.fail(f"no {prefix!r} line within {timeout_s} s: {self.all[-30:]}")

    def stop(self) -> None:
        """SIGINT (``demo`` then stops its daemon and emulator, which run in sessions of their
        own; ``web`` exits 0), then SIGKILL to the process group after 30 s."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


def _web(endpoint: str, listen: str) -> tuple[Proc, str]:
    web = Proc(
        [sys.executable, "-m", "gcs.cli", "web", "--connect", endpoint] + ["--listen", listen]
    )
    line = web.wait_line("standoff-gcs web: serving ", 60)
    return web, line.split("serving ", 1)[1].strip()


def _until(what: str, cond: Any, timeout_s: float, poll_s: float = 0.02) -> Any:
    """Poll ``cond()`` until it returns something truthy (returned) or fail at the deadline."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = cond()
        if last:
            return last
        time.sleep(poll_s)
    pytest.fail(f"{what}: not within {timeout_s} s (last: {last!r})")


def _steps(url: str) -> int:
    try:
        with urllib.request.urlopen(url + "api/picture", timeout=5) as r:
            return int(json.loads(r.read())["state"].get("steps") or 0)
    except OSError:
        return 0


def test_live_map_in_headless_chromium(tmp_path: Path) -> None:
    if chromium_executable() is None:
        pytest.fail("chromium is not installed (Debian: apt-get install chromium; .ci/run does)")
    mission = load_mission(MISSION_FILE)
    endpoint = feed_endpoint()
    cfg = tmp_path / "gcs.json5"
    cfg.write_text(
        f'{{ mode: "peer", listen: {{ endpoints: ["{endpoint}"] }},'
        " scouting: { multicast: { enabled: false } } }"
    )
    demo = Proc(
        [sys.executable, "-m", "gcs.cli", "demo", "--mission", str(MISSION_FILE)]
        + ["--duration", "600", "--speedup", "10", "--seed", "1", "--no-progress"]
        + ["--fail", f"{LOST_UAV}@{LOST_FROM_S:g}-600"]  # its link lost for the rest of the run
        + ["--zenoh-config", str(cfg), "--out", str(tmp_path / "demo")]
    )
    web: Proc | None = None
    try:
        web, url = _web(endpoint, "127.0.0.1:0")
        with Chromium(tmp_path / "chromium") as browser:
            # the demo is running and its feed reaches the map server
            _until("feed through the map server", lambda: _steps(url) >= 3, 120, 0.2)

            t0 = time.monotonic()
            browser.navigate(url)
            first = _until(
                "4 UAVs and 2 targets drawn",
                lambda: (
                    r
                    if (r := json.loads(browser.evaluate(READ) or "{}")).get("uavs")
                    == mission.n_uavs
                    and r.get("targets") == mission.n_targets
                    else None
                ),
                FLEET_DEADLINE_S,
            )
            seen_s = time.monotonic() - t0
            names = sorted(p[0] for p in first["pos"])
            assert names == sorted(u.name for u in mission.uavs)
            assert first["fleetMs"] is not None
            print(
                f"\nlive map: fleet drawn {float(first['fleetMs']):.1f} ms after navigation "
                f"start (page clock); {seen_s * 1000:.0f} ms seen by the test"
            )

            # they move as the feed moves: a later read in which every linked UAV has left the
            # position of the first (under load one step's pose may lag a step behind the
            # clock, so the wait is on the condition, not on the next step alone)
            t1 = float(first["time"])
            a = {n: (x, y) for n, x, y, link, _ in first["pos"] if link == "ok"}

            def moved() -> dict[str, Any] | None:
                r = json.loads(browser.evaluate(READ))
                if float(r.get("time") or 0.0) <= t1:
                    return None
                b = {n: (x, y) for n, x, y, link, _ in r["pos"] if link == "ok"}
                both = set(a) & set(b)
                ok = len(both) >= mission.n_uavs - 1 and all(a[n] != b[n] for n in both)
                return r if ok else None  # all but uav3, maybe

            second = _until(f"every linked UAV moved after t={t1}", moved, 30)
            assert float(second["time"]) > t1

            # a picture with trails, uav3 lost for a while (or at the mission time
            # STANDOFF_WEB_SCREENSHOT_T, for the docs)
            t_shot = float(
                os.environ.get("STANDOFF_WEB_SCREENSHOT_T") or max(t1 + 90, LOST_FROM_S + 60)
            )
            _until(
                f"mission time {t_shot:g} s",
                lambda: float(json.loads(browser.evaluate(READ))["time"] or 0) >= t_shot,
                120,
                0.2,
            )
            shot = tmp_path / "live-map.png"
            browser.screenshot(shot)
            if os.environ.get("STANDOFF_WEB_SCREENSHOT"):
                shutil.copyfile(shot, os.environ["STANDOFF_WEB_SCREENSHOT"])
            assert shot.stat().st_size > 20_000  # a drawn map, not a blank page
            now = json.loads(browser.evaluate(READ))
            lost = {n: (link, last) for n, _, _, link, last in now["pos"]}  # last: no fix now
            if float(now["time"]) >= LOST_FROM_S + 20:  # the daemon calls it lost after 5 s
                assert lost[f"uav{LOST_UAV}"][0] == "lost", now
                assert now["uavs"] == mission.n_uavs  # still on the map, where last seen

            # the map server restarts: the page says so, reconnects and goes on
            port = url.rstrip("/").rsplit(":", 1)[1]
            web.stop()
            _until(
                "page notices the server is gone",
                lambda: json.loads(browser.evaluate(READ))["ws"] == "closed",
                10,
            )
            t_before = float(json.loads(browser.evaluate(READ))["time"] or 0)
            web, _ = _web(endpoint, f"127.0.0.1:{port}")
            _until(
                "page reconnected and live again",
                lambda: (
                    (r := json.loads(browser.evaluate(READ)))["ws"] == "open"
                    and float(r["time"] or 0) > t_before
                ),
                30,
                0.1,
            )
    finally:
        if web is not None:
            web.stop()
        demo.stop()


def test_page_lists_the_health_problems(tmp_path: Path) -> None:
    """ops' problems contract on the page: every problem of the health payload is listed (errors
    first), the daemon's absence is said, and a feed without problems says none."""
    import asyncio

    import uvicorn
    from test_web import _snapshot, _step

    from gcs.frames import LocalFrame
    from gcs.web.cli import bind_socket
    from gcs.web.server import Hub, create_app

    if chromium_executable() is None:
        pytest.fail("chromium is not installed (Debian: apt-get install chromium; .ci/run does)")
    mission = load_mission(MISSION_FILE)
    frame = LocalFrame(mission.origin)
    hub = Hub()
    hub.picture.apply_snapshot(_snapshot(mission, frame))
    steps = _step(mission, frame, 30.0)
    for p in steps[:-1]:
        hub.picture.apply(p)
    problems = [
        {"code": "uav_not_guided", "severity": "warning", "subject": "uav2",
         "message": "uav2 left GUIDED (LOITER)", "since_s": 12.0},
        {"code": "target_uncovered", "severity": "error", "subject": "target2",
         "message": "no UAV follows target2", "since_s": 27.0},
    ]  # fmt: skip
    hub.picture.apply({**steps[-1], "problems": problems})
    sock = bind_socket("127.0.0.1", 0)
    server = uvicorn.Server(uvicorn.Config(create_app(hub), log_level="warning", lifespan="on"))
    loop = asyncio.new_event_loop()
    thread = threading.Thread(
        target=loop.run_until_complete, args=(server.serve(sockets=[sock]),), daemon=True
    )
    thread.start()
    items = (
        "!document.body ? null : Array.from(document.querySelectorAll('#problems li'))"
        ".map(li => [li.className, li.textContent])"
        ".filter(([, t]) => !t.startsWith('feed_silent'))"  # a slow machine: the page's own
    )
    try:
        _until("server up", lambda: server.started, 20)
        with Chromium(tmp_path / "chromium") as browser:
            browser.navigate(f"http://127.0.0.1:{sock.getsockname()[1]}/")
            got = _until(
                "problems listed", lambda: (r := browser.evaluate(items)) and len(r) == 2 and r, 10
            )
            assert [c for c, _ in got] == ["error", "warning"]
            assert "target_uncovered" in got[0][1] and "no UAV follows target2" in got[0][1]
            assert "uav2" in got[1][1] and "since t = 12 s" in got[1][1]
            # the daemon goes away: said first, as an error
            hub.picture.set_alive(False)
            asyncio.run_coroutine_threadsafe(hub.publish(), loop).result(10)
            got = _until(
                "gcs_lost listed", lambda: len(r := browser.evaluate(items)) == 3 and r, 10
            )
            assert got[0][0] == "error" and "gcs_lost" in got[0][1]
            # back, and a health without problems (today's feed): none reported
            hub.picture.set_alive(True)
            hub.picture.apply(steps[-1])
            asyncio.run_coroutine_threadsafe(hub.publish(), loop).result(10)
            got = _until(
                "no problems",
                lambda: (r := browser.evaluate(items)) and r[0][0] == "none" and r,
                10,
            )
            assert len(got) == 1
    finally:
        server.should_exit = True
        thread.join(10)
        sock.close()
