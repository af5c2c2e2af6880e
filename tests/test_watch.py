"""``standoff-gcs watch``: the ``--once --json`` snapshot against a running feed, the live view
under a pseudo-terminal, and the pure view model.

The feed runs in this process on a free loopback port; ``watch`` runs as a separate process
connected only through Zenoh. Waits are bounded; nothing asserts a duration.
"""

from __future__ import annotations

import fcntl
import json
import os
import pty
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import termios
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from gcs.feed.schema import SCHEMA_VERSION, StepSnapshot, Topics, VehicleInfo, step_payloads
from gcs.feed.watch import FeedView
from gcs.frames import LocalFrame
from gcs.mission import Mission
from gcs.mission_file import load_mission

ROOT = Path(__file__).resolve().parent.parent
MISSION_FILE = ROOT / "missions" / "paper-4uav.yaml"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b\][^\x07]*\x07|\x1b[()][A-Z0-9]|\r")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION_FILE, include_truth=False)


@pytest.fixture(scope="module")
def flown() -> list[Any]:
    from gcs.pipeline.pipeline import Pipeline
    from sim_vehicles.world import World

    m = load_mission(MISSION_FILE, include_truth=True)
    world, pipe = World(m, seed=5), Pipeline(m)
    steps = []
    for _ in range(8):
        inp = world.observe()
        out = pipe.step(inp)
        steps.append((inp.time_s, out, inp.fleet))
        world.advance(out.commands)
    return steps


def vehicles(mission: Mission) -> list[VehicleInfo]:
    return [VehicleInfo(u.sysid, u.name, "ok", "GUIDED", 0.1) for u in mission.uavs]


class Running:
    """A StatusFeed on a free port, publishing the flown steps in a loop from a thread."""

    def __init__(self, mission: Mission, flown: list[Any], period_s: float = 0.05) -> None:
        from gcs.feed.publisher import StatusFeed, feed_config

        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.feed = StatusFeed(mission, feed_config(listen=[self.endpoint]))
        self.mission, self.flown, self.period_s = mission, flown, period_s
        self.k = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def publish_one(self) -> None:
        t, out, fleet = self.flown[self.k % len(self.flown)]
        self.k += 1
        health = {"frames_in": 10 * self.k, "frames_out": 4 * self.k, "rejected": {"unsigned": 2}}
        self.feed.publish_step(3.0 * self.k, out, fleet, vehicles(self.mission), health)

    def _run(self) -> None:
        while not self.stop.is_set():
            self.publish_one()
            self.stop.wait(self.period_s)

    def close(self) -> None:
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join()
        self.feed.close()


@pytest.fixture
def running(mission: Mission, flown: list[Any]) -> Iterator[Running]:
    r = Running(mission, flown)
    try:
        yield r
    finally:
        r.close()


def watch_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "gcs.cli", "watch", *args]


# ---- --once --json -------------------------------------------------------------------------------
def test_once_json_prints_the_current_snapshot(mission: Mission, running: Running) -> None:
    for _ in range(3):
        running.publish_one()
    assert running.feed.wait_idle(10)
    expected_t = running.feed.snapshot()["time_s"]
    res = subprocess.run(
        watch_cmd("--connect", running.endpoint, "--mission", mission.name, "--once", "--json"),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    lines = [x for x in res.stdout.splitlines() if x.strip()]
    assert len(lines) == 1  # one JSON document, nothing else on stdout
    snap = json.loads(lines[0])
    assert snap["schema"] == SCHEMA_VERSION and snap["kind"] == "snapshot"
    assert snap["time_s"] == expected_t == 9.0
    assert snap["mission"]["name"] == mission.name
    assert [u["name"] for u in snap["mission"]["uavs"]] == [u.name for u in mission.uavs]
    assert len(snap["threats"]["soft"]) == len(mission.soft_threats)
    for u in mission.uavs:
        p = snap["uavs"][u.name]
        assert p["sysid"] == u.sysid and p["link"] == "ok" and p["time_s"] == expected_t
    assert set(snap["targets"]) == {t.name for t in mission.targets}
    assert snap["health"]["frames_in"] == 30 and snap["health"]["rejected"]["unsigned"] == 2
    assert set(snap["allocation"]["assignments"]) == {u.name for u in mission.uavs}


def test_once_without_a_gcs_exits_1(mission: Mission) -> None:
    res = subprocess.run(
        watch_cmd(
            "--connect", f"tcp/127.0.0.1:{free_port()}", "--once", "--json", "--timeout", "1"
        ),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1 and res.stdout == ""
    assert "no snapshot" in res.stderr


# ---- the live view under a pseudo-terminal -------------------------------------------------------
def _read_until(fd: int, buf: bytearray, done: Any, deadline: float) -> bool:
    while time.monotonic() < deadline:
        r, _, _ = select.select([fd], [], [], 0.2)
        if fd in r:
            try:
                chunk = os.read(fd, 65536)
            except OSError:  # EIO: the child closed the terminal
                return done(buf)
            if not chunk:
                return done(buf)
            buf.extend(chunk)
        if done(buf):
            return True
    return done(buf)


def screen_text(buf: bytes) -> str:
    return ANSI.sub("", buf.decode("utf-8", "replace"))


def test_live_view_in_a_pty_shows_uavs_and_health_and_exits_cleanly(
    mission: Mission, running: Running
) -> None:
    running.thread.start()
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 140, 0, 0))
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "140", "LINES": "40"}
    env.pop("NO_COLOR", None)
    proc = subprocess.Popen(
        watch_cmd("--connect", running.endpoint, "--mission", mission.name),
        cwd=ROOT,
        stdin=slave,
        stdout=slave,
        stderr=slave,
        env=env,
        close_fds=True,
    )
    os.close(slave)
    buf = bytearray()
    names = [u.name for u in mission.uavs] + [t.name for t in mission.targets]

    def shows_picture(b: bytearray) -> bool:
        text = screen_text(bytes(b))
        return (
            all(n in text for n in names)
            and "health: step" in text
            and "vehicles online 4/4" in text
            and "GCS alive" in text
        )

    try:
        ok = _read_until(master, buf, shows_picture, time.monotonic() + 30)
        text = screen_text(bytes(buf))
        assert ok, f"the live view never showed the picture:\n{text[-3000:]}"
        assert proc.poll() is None  # still live
        assert "rejected unsigned=2" in text
        # it keeps refreshing: a later step's mission time appears
        later = 3.0 * (running.k + 2)

        def shows_later(b: bytearray) -> bool:
            times = [float(x) for x in re.findall(r"t = ([0-9.]+) s", screen_text(bytes(b)))]
            return bool(times) and max(times) >= later

        assert _read_until(master, buf, shows_later, time.monotonic() + 30), "no refresh"
        proc.send_signal(signal.SIGINT)
        _read_until(master, buf, lambda b: proc.poll() is not None, time.monotonic() + 20)
        rc = proc.wait(timeout=20)
        assert rc == 0, screen_text(bytes(buf))[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)


# ---- the view model (no network) -----------------------------------------------------------------
def test_view_model_renders_every_topic(mission: Mission, flown: list[Any]) -> None:
    from rich.console import Console

    frame = LocalFrame(mission.origin)
    t, out, fleet = flown[-1]
    vs = vehicles(mission)
    vs[1] = VehicleInfo(vs[1].sysid, vs[1].name, "lost", "LOITER", 12.0)
    snap = StepSnapshot(t, out, fleet, tuple(vs), {"frames_in": 5, "rejected": {"malformed": 3}})
    view = FeedView()
    ends = [view.apply(p) for _, p in step_payloads(mission, frame, snap, Topics.for_mission("m"))]
    assert ends == [False] * (len(ends) - 1) + [True]  # the health ends a step
    assert view.apply({"schema": 999, "kind": "health"}) is False and view.bad_samples == 1
    console = Console(record=True, width=140, color_system=None)
    console.print(view.render())
    text = console.export_text()
    for u in mission.uavs:
        assert u.name in text
    assert "lost" in text and "LOITER" in text
    assert "rejected malformed=3" in text and "vehicles online 3/4" in text


# ---- 80x24, staleness, problems ------------------------------------------------------------------
def _large_view(now: float) -> tuple[FeedView, Mission]:
    from gcs.pipeline.pipeline import Pipeline
    from sim_vehicles.world import World

    m = load_mission(ROOT / "missions" / "large-12uav.yaml", include_truth=True)
    world, pipe = World(m, seed=1), Pipeline(m)
    for _ in range(3):
        inp = world.observe()
        out = pipe.step(inp)
        world.advance(out.commands)
    vs = [VehicleInfo(u.sysid, u.name, "ok", "GUIDED", 0.2) for u in m.uavs]
    probs = [
        {
            "code": "not_guided",
            "severity": "warning",
            "subject": m.uavs[3].name,
            "message": f"{m.uavs[3].name} left GUIDED for LOITER",
            "since_s": 6.0,
        },
        {
            "code": "vehicle_lost",
            "severity": "error",
            "subject": m.uavs[5].name,
            "message": f"{m.uavs[5].name} silent for 5 s",
            "since_s": 3.0,
        },
    ]
    health = {
        "frames_in": 91234,
        "frames_out": 9876,
        "rejected": {"unknown_system": 1321},
        "problems": probs,
    }
    snap = StepSnapshot(inp.time_s, out, inp.fleet, tuple(vs), health)
    view = FeedView(stale_after_s=5.0)
    for _, p in step_payloads(m, LocalFrame(m.origin), snap, Topics.for_mission(m.name)):
        view.apply(p, now=now)
    view.gcs_alive = True
    return view, m


def _screen(view: FeedView, now: float) -> list[str]:
    from rich.console import Console

    c = Console(width=80, height=24, record=True, color_system=None, file=open(os.devnull, "w"))
    c.print(view.render(now=now, height=24))
    return c.export_text().rstrip("\n").split("\n")


def test_80x24_shows_12_uavs_5_targets_health_and_problems() -> None:
    view, m = _large_view(now=100.0)
    lines = _screen(view, 100.5)
    text = "\n".join(lines)
    assert len(lines) <= 24 and max(len(x) for x in lines) <= 80, text
    for u in m.uavs:
        assert any(x.startswith(u.name + " ") for x in lines), (u.name, text)
    for t in m.targets:
        assert any(x.startswith(t.name + " ") for x in lines), (t.name, text)
    assert "…" not in text, text  # nothing cut
    for unit in ("E km", "N km", "alt m", "hdg°", "m/s", "seen s", "vn m/s", "1σ m"):
        assert unit in text
    assert "vehicles online 12/12" in text and "rejected unknown_system=1321" in text
    # problems, errors first
    err = next(i for i, x in enumerate(lines) if "vehicle_lost" in x)
    warn = next(i for i, x in enumerate(lines) if "not_guided" in x)
    assert err < warn and lines[err].startswith("ERR") and lines[warn].startswith("WARN")


def test_a_silent_feed_is_shown_stale_not_ok() -> None:
    view, m = _large_view(now=100.0)
    live = "\n".join(_screen(view, 101.0))
    assert "FEED STALE" not in live and "stale" not in live
    view.gcs_alive = False
    lines = _screen(view, 123.4)
    text = "\n".join(lines)
    assert "FEED STALE 23 s" in text and "GCS LOST" in text
    assert "vehicles online ?/12" in text
    assert "problems: none" not in text  # the problems are still the last said ones
    rows = [x for x in lines if x.split(" ")[0] in {u.name for u in m.uavs}]
    assert len(rows) == 12 and all(x.split()[1] == "stale" for x in rows), text
    assert all(x.split()[-1] == "23.6" for x in rows)  # 0.2 s said + 23.4 s of silence
    # one UAV two steps behind the others is stale on its own
    view2, m2 = _large_view(now=100.0)
    name = m2.uavs[0].name
    view2.uavs[name]["time_s"] = float(view2.uavs[name]["time_s"]) - 2 * 3.0
    row = next(x for x in _screen(view2, 100.5) if x.startswith(name + " "))
    assert row.split()[1] == "stale"
