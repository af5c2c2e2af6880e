"""The operator status feed: payload schema, delivery to a separate process over Zenoh on
loopback, the late joiner's snapshot and liveliness, publishing that never waits for a slow
subscriber, and the example ACL (user/password authentication, read-only operators).

Every network test uses free TCP ports on 127.0.0.1 and multicast scouting off. Waits are
bounded (a subprocess is given a deadline and reports what it saw); nothing asserts a duration.
"""

from __future__ import annotations

import json
import math
import os
import queue
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.feed.schema import (
    REJECT_REASONS,
    SCHEMA_VERSION,
    StepSnapshot,
    Topics,
    VehicleInfo,
    allocation_payload,
    health_from_counters,
    health_payload,
    key_chunk,
    snapshot_payload,
    step_payloads,
    target_estimate_payload,
    uav_state_payload,
)
from gcs.frames import LocalFrame, paper_to_compass_deg
from gcs.mission import Mission
from gcs.mission_file import load_mission
from gcs.types import FleetState, GuidanceCommands, StepOutput, TargetEstimates

ROOT = Path(__file__).resolve().parent.parent
MISSION_FILE = ROOT / "missions" / "paper-4uav.yaml"
ACL_CONFIG = ROOT / "config" / "zenoh" / "gcs-acl.json5"
OPERATOR_CONFIG = ROOT / "config" / "zenoh" / "operator.json5"
CREDENTIALS = ROOT / "config" / "zenoh" / "credentials.txt"


# ---- fixtures and helpers ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION_FILE, include_truth=False)


def constructed_step(mission: Mission, t: float = 30.0) -> tuple[StepOutput, FleetState]:
    """A hand-made step of the 4-UAV, 2-target mission with known values."""
    s, n = mission.n_uavs, mission.n_targets
    pos = np.array([[1000.0 * i, 500.0, 400.0 + 10 * i] for i in range(s)])
    pos[3] = np.nan  # UAV 4: no telemetry this step
    fleet = FleetState(
        time_s=t,
        position_m=pos,
        heading_rad=np.array([0.0, math.pi / 2, math.pi, -math.pi / 2]),
        speed_mps=np.array([30.0, 31.0, 32.0, np.nan]),
        active=np.array([True, True, True, False]),
    )
    est = TargetEstimates(
        position_m=np.array([[2000.0, 3000.0, 0.0], [np.nan, np.nan, np.nan]]),
        n_sensors=np.array([3, 0]),
        uncertainty_m=np.array([25.5, np.nan]),
        predicted_position_m=np.array([[2030.0, 3040.0, 0.0], [5000.0, 6000.0, 0.0]]),
        predicted_velocity_mps=np.array([[10.0, 20.0, 0.0], [-5.0, 0.0, 0.0]]),
        heading_rad=np.array([0.0, math.pi]),
    )
    out = StepOutput(
        time_s=t,
        estimates=est,
        assignment=np.array([0, 0, 1, -1]),
        dummy_position_m=np.array([[100.0, 200.0], [300.0, 400.0], [500.0, 600.0], [np.nan] * 2]),
        commands=GuidanceCommands(
            heading_rad=np.array([math.pi / 4, 0.0, 0.0, np.nan]),
            speed_mps=np.array([35.0, 36.0, 37.0, np.nan]),
            altitude_m=np.array([500.0, 500.0, 500.0, np.nan]),
            case=np.array([1, 2, 4, 0]),
        ),
        stage_ms={"fusion": 1.5, "guidance": 0.5},
        dropped={"stale_scan": 2},
    )
    assert n == 2 and s == 4
    return out, fleet


def feed_endpoint() -> str:
    """A Zenoh endpoint of its own for one test: a Unix socket in a fresh directory, so no TCP
    port is probed, raced for or shared with the operator's 7447."""
    return f"unixsock-stream/{tempfile.mkdtemp(prefix='standoff-feed-')}/zenoh.sock"


class Child:
    """A Python subprocess running ``script`` with one JSON argument; lines read by a thread."""

    def __init__(self, script: str, args: dict[str, Any], stdin: bool = False) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", script, json.dumps(args)],
            cwd=ROOT,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.all: list[str] = []
        self.err: list[str] = []
        self._readers = [
            threading.Thread(target=self._read, args=(self.proc.stdout, True), daemon=True),
            threading.Thread(target=self._read, args=(self.proc.stderr, False), daemon=True),
        ]
        for r in self._readers:
            r.start()

    def _read(self, stream: Any, out: bool) -> None:
        for line in stream:
            line = line.rstrip("\n")
            if out:
                self.all.append(line)
                self.lines.put(line)
            else:
                self.err.append(line)

    def wait_line(self, prefix: str, timeout_s: float = 20.0) -> str:
        """The next line starting with ``prefix`` (bounded wait; fails the test otherwise)."""
        while True:
            try:
                line = self.lines.get(timeout=timeout_s)
            except queue.Empty:
                pytest.fail(f"no {prefix!r} line within {timeout_s} s; got {self.all}")
            if line.startswith(prefix):
                return line

    def result(self, timeout_s: float = 30.0) -> dict[str, Any]:
        """The JSON of the child's last ``RESULT`` line, once it exited."""
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f"child did not finish within {timeout_s} s: {self.all} {self.err[-20:]}")
        for r in self._readers:
            r.join(5.0)
        results = [x for x in self.all if x.startswith("RESULT ")]
        assert results, f"child rc={self.proc.returncode}, no RESULT: {self.all} {self.err[-20:]}"
        return dict(json.loads(results[-1][len("RESULT ") :]))

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


# Shared by the child scripts: a Zenoh config from a file and/or JSON overrides.
_OPEN = """
import json, sys, time
import zenoh
a = json.loads(sys.argv[1])
cfg = zenoh.Config.from_file(a["config_file"]) if a.get("config_file") else zenoh.Config()
for k, v in a.get("overrides", {}).items():
    cfg.insert_json5(k, json.dumps(v))
"""

# Subscribes to the mission's feed and stops once every expected key was received for one step
# (and, with "until_time", once the health of that step time arrived; with "after_time", for a
# step at or after that time), or at its deadline.
COLLECT = (
    _OPEN
    + """
session = zenoh.open(cfg)
sub = session.declare_subscriber(a["key"], zenoh.handlers.FifoChannel(10000))
print("READY", flush=True)
by_time, latest, n, first = {}, {}, 0, True
deadline = time.monotonic() + a["max_wait_s"]
done = False
while not done and time.monotonic() < deadline:
    s = sub.try_recv()
    if s is None:
        time.sleep(0.005)
        continue
    n += 1
    if first:
        print("FIRST", flush=True)
        first = False
    key, p = str(s.key_expr), json.loads(s.payload.to_bytes())
    latest[key] = p
    by_time.setdefault(p.get("time_s"), set()).add(key)
    until, after = a.get("until_time"), a.get("after_time")
    done = any(set(a["expect"]) <= keys and (until is None or t == until)
               and (after is None or (t is not None and t >= after))
               for t, keys in by_time.items())
peers = [str(z) for z in session.info.peers_zid()]
session.close()
print("RESULT " + json.dumps({"done": done, "n": n, "latest": latest, "peers": peers}), flush=True)
"""
)

# A late joiner: the snapshot by query and the GCS's liveliness token, retried until its deadline.
LATE = (
    _OPEN
    + """
with zenoh.open(cfg) as session:
    snap, alive = None, []
    deadline = time.monotonic() + a["max_wait_s"]
    while (snap is None or not alive) and time.monotonic() < deadline:
        if snap is None:
            for r in session.get(a["snapshot"], timeout=1.0):
                if r.ok is not None:
                    snap = json.loads(r.ok.payload.to_bytes())
        if not alive:
            alive = [str(r.ok.key_expr) for r in session.liveliness().get(a["alive"], timeout=1.0)
                     if r.ok is not None]
        time.sleep(0.05)
print("RESULT " + json.dumps({"snapshot": snap, "alive": alive}), flush=True)
"""
)

# A deliberately slow subscriber: its callback blocks (on stdin) from the first sample on, which
# stalls its whole session, the Zenoh pitfall.
SLOW = (
    _OPEN
    + """
processed = 0
def callback(sample):
    global processed
    if processed == 0:
        print("STALLED", flush=True)
    sys.stdin.readline()  # blocks until the test closes our stdin
    processed += 1
session = zenoh.open(cfg)
sub = session.declare_subscriber(a["key"], callback)
print("READY", flush=True)
while sys.stdin.readline():
    pass
time.sleep(0.2)
session.close()  # a session left open with a callback subscriber would keep us alive
print("RESULT " + json.dumps({"processed": processed}), flush=True)
"""
)

# An operator: reads the feed for a while, tries to forge samples, then queries the snapshot
# (a round trip on the same link, so the GCS has handled the forged puts once it answered).
OPERATOR = (
    _OPEN
    + """
try:
    session = zenoh.open(cfg)
except zenoh.ZError as exc:
    print("RESULT " + json.dumps({"open_error": str(exc), "n": 0, "snapshot": None}), flush=True)
    sys.exit(0)
sub = session.declare_subscriber(a["key"], zenoh.handlers.FifoChannel(10000))
print("READY", flush=True)
n = 0
deadline = time.monotonic() + a["listen_s"]
while time.monotonic() < deadline and n < a.get("enough", 10**9):
    s = sub.try_recv()
    if s is None:
        time.sleep(0.01)
        continue
    if json.loads(s.payload.to_bytes()).get("kind") != "forged":
        n += 1
for key in a.get("forge", []):
    session.put(key, json.dumps({"kind": "forged", "by": a.get("who")}))
snap = None
deadline = time.monotonic() + a.get("snapshot_wait_s", 0.0)
while snap is None and time.monotonic() < deadline:
    for r in session.get(a["snapshot"], timeout=1.0):
        if r.ok is not None:
            snap = json.loads(r.ok.payload.to_bytes())
peers = [str(z) for z in session.info.peers_zid()]
session.close()
print("RESULT " + json.dumps({"n": n, "snapshot": snap, "peers": peers}), flush=True)
"""
)


def client_overrides(endpoint: str) -> dict[str, Any]:
    return {
        "mode": "client",
        "connect/endpoints": [endpoint],
        "scouting/multicast/enabled": False,
    }


@pytest.fixture(scope="module")
def flown() -> list[tuple[StepOutput, FleetState]]:
    """A few real steps of the paper mission: the emulator's world and the pipeline."""
    from gcs.pipeline.pipeline import Pipeline
    from sim_vehicles.world import World

    m = load_mission(MISSION_FILE, include_truth=True)
    world, pipe = World(m, seed=3), Pipeline(m)
    steps = []
    for _ in range(12):
        inp = world.observe()
        out = pipe.step(inp)
        steps.append((out, inp.fleet))
        world.advance(out.commands)
    return steps


def vehicles_of(mission: Mission) -> list[VehicleInfo]:
    return [
        VehicleInfo(u.sysid, u.name, "ok" if i < 3 else "lost", "GUIDED", 0.2 * i)
        for i, u in enumerate(mission.uavs)
    ]


class Stepper:
    """Publishes the flown steps over and over with increasing mission times (a thread)."""

    def __init__(self, feed: Any, mission: Mission, steps: list[Any], period_s: float = 0.02):
        self.feed, self.mission, self.steps, self.period_s = feed, mission, steps, period_s
        self.k = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def publish_one(self, t: float | None = None) -> tuple[float, bool]:
        out, fleet = self.steps[self.k % len(self.steps)]
        t = 3.0 * self.k if t is None else t
        self.k += 1
        health = {"frames_in": 100 + self.k, "frames_out": 50 + self.k, "rejected": {"x": 1}}
        return t, self.feed.publish_step(t, out, fleet, vehicles_of(self.mission), health)

    def _run(self) -> None:
        while not self.stop.is_set():
            self.publish_one()
            self.stop.wait(self.period_s)

    def __enter__(self) -> Stepper:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()


def expected_keys(mission: Mission) -> list[str]:
    tp = Topics.for_mission(mission.name)
    return (
        [tp.uav_state(u.name) for u in mission.uavs]
        + [tp.target_estimate(t.name) for t in mission.targets]
        + [tp.allocation, tp.health]
    )


@pytest.fixture
def feed(mission: Mission) -> Iterator[tuple[Any, int]]:
    from gcs.feed.publisher import StatusFeed, feed_config

    endpoint = feed_endpoint()
    f = StatusFeed(mission, feed_config(listen=[endpoint]))
    try:
        yield f, endpoint
    finally:
        f.close()


# ---- schema --------------------------------------------------------------------------------------
def test_payload_schema_keys_units_and_version(mission: Mission) -> None:
    out, fleet = constructed_step(mission)
    frame = LocalFrame(mission.origin)
    tp = Topics.for_mission(mission.name)
    vehicles = vehicles_of(mission)
    snap = StepSnapshot(out.time_s, out, fleet, tuple(vehicles), {"frames_in": 7})
    payloads = step_payloads(mission, frame, snap, tp, {"published": 3, "dropped": 1})
    assert [k for k, _ in payloads] == expected_keys(mission)
    for _, p in payloads:
        assert p["schema"] == SCHEMA_VERSION == 1
        assert p["mission"] == "paper-4uav" and p["time_s"] == 30.0
        json.dumps(p, allow_nan=False)  # strict JSON: no NaN anywhere

    u0 = uav_state_payload(mission, frame, out, fleet, 0, vehicles[0])
    assert set(u0) >= {
        "lat", "lon", "alt_m", "heading_deg", "speed_mps", "target", "case", "link",
        "cmd_heading_deg", "cmd_speed_mps", "cmd_alt_m", "mode", "last_seen_s", "sysid",
    }  # fmt: skip
    lat, lon, alt = frame.to_geodetic(0.0, 500.0, 400.0)
    assert u0["lat"] == pytest.approx(lat, abs=1e-7) and u0["lon"] == pytest.approx(lon, abs=1e-7)
    assert u0["alt_m"] == pytest.approx(alt, abs=0.01)
    assert u0["heading_deg"] == pytest.approx(90.0)  # paper psi 0 (east) = compass 90
    assert u0["cmd_heading_deg"] == pytest.approx(paper_to_compass_deg(math.pi / 4))  # 45
    assert u0["cmd_alt_m"] == pytest.approx(mission.origin.alt_m + 500.0)
    assert (u0["target"], u0["case"], u0["link"], u0["speed_mps"]) == ("target1", 1, "ok", 30.0)
    u1 = uav_state_payload(mission, frame, out, fleet, 1)
    assert u1["heading_deg"] == pytest.approx(0.0)  # north
    u3 = uav_state_payload(mission, frame, out, fleet, 3, vehicles[3])
    assert u3["lat"] is None and u3["target"] is None and u3["case"] == 0
    assert u3["link"] == "lost" and u3["cmd_speed_mps"] is None

    t0 = target_estimate_payload(mission, frame, out, 0)
    assert (t0["ve_mps"], t0["vn_mps"], t0["n_sensors"], t0["uncertainty_m"]) == (10, 20, 3, 25.5)
    assert t0["lat"] == pytest.approx(frame.to_geodetic(2000.0, 3000.0, 0.0)[0], abs=1e-7)
    assert t0["ground_speed_mps"] == pytest.approx(math.hypot(10, 20), abs=1e-3)
    assert t0["predicted"]["time_s"] == 30.0 + mission.params.dt_s
    t1 = target_estimate_payload(mission, frame, out, 1)
    assert t1["lat"] is None and t1["uncertainty_m"] is None and t1["n_sensors"] == 0
    assert t1["predicted"]["x_m"] == 5000.0 and t1["heading_deg"] == pytest.approx(270.0)

    al = allocation_payload(mission, frame, out)
    assert al["assignments"] == {
        "uav1": "target1",
        "uav2": "target1",
        "uav3": "target2",
        "uav4": None,
    }
    assert al["coverage"] == {"target1": ["uav1", "uav2"], "target2": ["uav3"]}
    assert al["dummy_points"]["uav2"]["x_m"] == 300.0 and al["dummy_points"]["uav4"]["lat"] is None

    h = health_payload(mission, out, fleet, vehicles, {"frames_in": 7, "rejected": {"odd": 2}})
    assert h["step_ms"] == pytest.approx(2.0)  # the stages' sum when the daemon gives none
    assert list(h["rejected"])[: len(REJECT_REASONS)] == list(REJECT_REASONS)
    assert h["rejected"]["odd"] == 2 and h["rejected"]["bad_signature"] == 0
    assert (h["vehicles_online"], h["vehicles_expected"], h["vehicles_lost"]) == (3, 4, ["uav4"])
    assert (h["frames_in"], h["frames_out"], h["targets_estimated"]) == (7, 0, 1)
    assert h["dropped"] == {"stale_scan": 2}

    latest = dict(payloads)
    snap_p = snapshot_payload(mission, frame, latest)
    assert snap_p["kind"] == "snapshot" and snap_p["time_s"] == 30.0
    assert snap_p["mission"]["uavs"][0] == {"name": "uav1", "sysid": 1}
    assert len(snap_p["threats"]["hard"]) == len(mission.hard_threats) > 0
    assert len(snap_p["threats"]["soft"]) == len(mission.soft_threats) > 0
    assert snap_p["uavs"]["uav3"]["case"] == 4 and snap_p["health"]["feed"]["dropped"] == 1


def test_health_from_daemon_counters() -> None:
    counters = {
        "link": {
            "rx_frames": 900,
            "tx_frames": 80,
            "malformed": 2,
            "bad_signature": 1,
            "io_error": 0,
        },
        "rejected": {"unknown_system": 4, "malformed": 1},
        "scans": {"scan_without_position": 3},
        "steps": 12,
        "wall_s": 36.5,
    }
    h = health_from_counters(counters)
    assert (h["frames_in"], h["frames_out"], h["steps"], h["uptime_s"]) == (900, 80, 12, 36.5)
    assert h["rejected"] == {"malformed": 3, "bad_signature": 1, "unknown_system": 4}
    assert h["scans"] == {"scan_without_position": 3}


def test_health_carries_each_vehicles_clock() -> None:
    """Offsets, drift and sync quality of every UAV's clock reach the health payload."""
    clk = {"offset_s": -3600.0, "drift_ppm": 20.0, "sync": "good", "source": "timesync"}
    h = health_from_counters({"link": {}, "clocks": {"uav3": clk}})
    assert h["clocks"] == {"uav3": clk}


def test_key_chunks_are_single_safe_chunks() -> None:
    assert key_chunk("uav-1.a_b") == "uav-1.a_b"
    assert key_chunk("a/b*c$d?e#f g") == "a_b_c_d_e_f_g"
    assert key_chunk("") == "_"
    assert Topics.for_mission("my mission").uav_state("x/y") == "standoff/my_mission/uav/x_y/state"


# ---- over Zenoh ----------------------------------------------------------------------------------
def test_separate_process_receives_every_topic_and_a_late_joiner_the_snapshot(
    mission: Mission, flown: list[Any], feed: tuple[Any, int]
) -> None:
    f, endpoint = feed
    tp = Topics.for_mission(mission.name)
    keys = expected_keys(mission)
    sub = Child(
        COLLECT,
        {"overrides": client_overrides(endpoint), "key": tp.all, "expect": keys, "max_wait_s": 20},
    )
    try:
        sub.wait_line("READY")
        with Stepper(f, mission, flown):
            res = sub.result()
    finally:
        sub.kill()
    assert res["done"], f"missing: {set(keys) - set(res['latest'])}"
    latest = res["latest"]
    for u in mission.uavs:
        p = latest[tp.uav_state(u.name)]
        assert p["uav"] == u.name and p["sysid"] == u.sysid and p["schema"] == SCHEMA_VERSION
        assert -90 <= p["lat"] <= 90 and p["case"] in (1, 2, 3, 4) and p["mode"] == "GUIDED"
    assert latest[tp.uav_state("uav4")]["link"] == "lost"
    for t in mission.targets:
        assert latest[tp.target_estimate(t.name)]["target"] == t.name
    assert set(latest[tp.allocation]["assignments"]) == {u.name for u in mission.uavs}
    h = latest[tp.health]
    assert h["vehicles_online"] == 3 and h["frames_in"] > 100 and "rejected" in h

    assert f.wait_idle(10.0)
    last_t = f.snapshot()["time_s"]
    late = Child(
        LATE,
        {
            "overrides": client_overrides(endpoint),
            "snapshot": tp.snapshot,
            "alive": f"{tp.root}/alive/**",
            "max_wait_s": 15,
        },
    )
    res = late.result()
    snap = res["snapshot"]
    assert snap is not None and snap["kind"] == "snapshot" and snap["schema"] == SCHEMA_VERSION
    assert snap["time_s"] == last_t
    assert snap["mission"]["name"] == mission.name
    assert len(snap["threats"]["hard"]) == len(mission.hard_threats)
    assert all(snap["uavs"][u.name]["time_s"] == last_t for u in mission.uavs)
    assert all(snap["targets"][t.name] is not None for t in mission.targets)
    assert snap["allocation"] is not None and snap["health"] is not None
    assert res["alive"] == [tp.alive]


def test_publish_never_waits_for_a_stalled_subscriber(
    mission: Mission, flown: list[Any], feed: tuple[Any, int]
) -> None:
    """A subscriber whose callback blocks does not block publish(), the worker, or others."""
    f, endpoint = feed
    tp = Topics.for_mission(mission.name)
    final_t = 1.0e6
    slow = Child(SLOW, {"overrides": client_overrides(endpoint), "key": tp.all}, stdin=True)
    fast = Child(
        COLLECT,
        {
            "overrides": client_overrides(endpoint),
            "key": tp.all,
            "expect": [tp.health],
            "until_time": final_t,
            "max_wait_s": 30,
        },
    )
    try:
        slow.wait_line("READY")
        fast.wait_line("READY")
        with Stepper(f, mission, flown):
            slow.wait_line("STALLED")  # its session is now stuck in a callback
            fast.wait_line("FIRST")
        before = f.stats()
        returned = []
        stepper = Stepper(f, mission, flown)
        stepper.k = 10_000
        for i in range(50):
            t, _ = stepper.publish_one(final_t if i == 49 else 3.0 * stepper.k)
            returned.append(t)
        # every publish() returned while the slow subscriber is still inside its first callback
        assert len(returned) == 50 and slow.proc.poll() is None
        assert slow.all == ["READY", "STALLED"]
        assert f.wait_idle(10.0), "the worker is stuck behind the stalled subscriber"
        after = f.stats()
        assert after["queued"] - before["queued"] == 50
        assert after["published"] + after["dropped"] == after["queued"]
        res = fast.result()  # another subscriber still got the newest step
        assert res["done"] and res["latest"][tp.health]["time_s"] == final_t
        assert slow.proc.stdin is not None
        slow.proc.stdin.close()  # let the slow one go: it then exits on its own
        assert slow.result()["processed"] >= 1
    finally:
        slow.kill()
        fast.kill()


def test_queue_drops_the_oldest_step_when_the_worker_is_stalled(
    mission: Mission, flown: list[Any], feed: tuple[Any, int]
) -> None:
    """Deterministic: the worker is held inside a send; publish() keeps returning, the queue
    keeps the newest ``queue_steps`` and counts what it dropped."""
    f, _ = feed
    entered, release = threading.Event(), threading.Event()
    sent: list[float] = []
    real_send = f._send

    def held_send(snap: StepSnapshot, counters: Any) -> None:
        entered.set()
        release.wait(30)
        sent.append(snap.time_s)
        real_send(snap, counters)

    f._send = held_send
    out, fleet = flown[0]
    assert f.publish_step(0.0, out, fleet) is True
    assert entered.wait(10)  # the worker holds step 0 and is stuck
    cap = f._queue.maxlen
    results = [f.publish_step(float(k), out, fleet) for k in range(1, cap + 6)]
    assert results[:cap] == [True] * cap and results[cap:] == [False] * 5
    st = f.stats()
    assert st["dropped"] == 5 and st["pending"] == cap and st["published"] == 0
    release.set()
    assert f.wait_idle(10)
    assert sent == [0.0] + [float(k) for k in range(6, cap + 6)]  # the oldest 5 were dropped
    st = f.stats()
    assert st["published"] == cap + 1 and st["published"] + st["dropped"] == st["queued"]
    assert f.snapshot()["time_s"] == float(cap + 5)


def test_feed_refuses_to_publish_from_a_forked_child(mission: Mission, flown: list[Any]) -> None:
    from gcs.feed.publisher import StatusFeed, feed_config

    with StatusFeed(mission, feed_config(listen=[feed_endpoint()])) as f:
        f._pid = -1  # as seen from a child forked after the session was opened
        out, fleet = flown[0]
        with pytest.raises(RuntimeError, match="fork"):
            f.publish_step(0.0, out, fleet)
        f._pid = __import__("os").getpid()
    assert f.closed
    f.close()  # idempotent


# ---- access control ------------------------------------------------------------------------------
def acl_feed(mission: Mission, endpoint: str) -> Any:
    import zenoh

    from gcs.feed.publisher import StatusFeed

    cfg = zenoh.Config.from_file(str(ACL_CONFIG))
    cfg.insert_json5("listen/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(CREDENTIALS)))
    return StatusFeed(mission, cfg)


def operator_args(
    endpoint: str, tp: Topics, password: str | None = None, **kw: Any
) -> dict[str, Any]:
    ov: dict[str, Any] = {"connect/endpoints": [endpoint]}
    if password is not None:
        ov["transport/auth/usrpwd/password"] = password
    ov.update(kw.pop("overrides", {}))
    return {
        "config_file": str(OPERATOR_CONFIG),
        "overrides": ov,
        "key": tp.all,
        "snapshot": tp.snapshot,
        **kw,
    }


def test_acl_operators_read_but_cannot_put_and_wrong_credentials_get_nothing(
    mission: Mission, flown: list[Any]
) -> None:
    import zenoh

    tp = Topics.for_mission(mission.name)
    endpoint = feed_endpoint()
    forged = [tp.uav_state("uav1"), tp.health, f"{tp.root}/command"]
    with acl_feed(mission, endpoint) as f:
        gcs_side = f.session.declare_subscriber(tp.all, zenoh.handlers.FifoChannel(100000))
        with Stepper(f, mission, flown, period_s=0.05):
            operator = Child(
                OPERATOR,
                operator_args(
                    endpoint,
                    tp,
                    who="operator",
                    listen_s=15,
                    enough=20,
                    forge=forged,
                    snapshot_wait_s=10,
                ),
            )
            wrong_peer = Child(
                OPERATOR,
                operator_args(
                    endpoint,
                    tp,
                    password="not-the-password",
                    overrides={"mode": "peer", "listen/endpoints": []},
                    who="intruder",
                    listen_s=3,  # bounded wait while the GCS publishes
                    forge=forged,
                    snapshot_wait_s=1,
                ),
            )
            wrong_client = Child(
                OPERATOR, operator_args(endpoint, tp, password="not-the-password", listen_s=1)
            )
            op, wp, wc = operator.result(), wrong_peer.result(), wrong_client.result()
            # positive control: the GCS user may put, and the GCS-side subscriber sees it
            relay = Child(
                OPERATOR,
                operator_args(
                    endpoint,
                    tp,
                    overrides={"transport/auth/usrpwd/user": "gcs"},
                    password="change-me-gcs",
                    who="gcs",
                    listen_s=0,
                    forge=[tp.uav_state("uav1")],
                    snapshot_wait_s=10,
                ),
            )
            rl = relay.result()
        seen: list[Any] = []
        while (s := gcs_side.try_recv()) is not None:
            p = json.loads(s.payload.to_bytes())
            if p.get("kind") == "forged":
                seen.append(p.get("by"))
        gcs_side.undeclare()

    # the operator reads: samples and the snapshot
    assert op["n"] >= 20 and op["snapshot"] is not None and op["snapshot"]["kind"] == "snapshot"
    # ... but its puts were not accepted (it got its snapshot reply after them, on the same link)
    assert "operator" not in seen
    # the GCS user's put was accepted (the check above can fail)
    assert rl["snapshot"] is not None and seen.count("gcs") == 1
    # wrong credentials: a peer is never connected and receives nothing ...
    assert wp["n"] == 0 and wp["snapshot"] is None and wp["peers"] == [] and "intruder" not in seen
    # ... and a client is refused at open
    assert "open_error" in wc and wc["n"] == 0


def test_feed_config_errors_and_cli_options(mission: Mission) -> None:
    import argparse

    from gcs.feed.publisher import FeedError, StatusFeed, add_feed_arguments, open_feed

    with pytest.raises(FeedError, match="bad Zenoh config"):
        from gcs.feed.publisher import feed_config

        feed_config(ROOT / "no-such-config.json5")
    p = argparse.ArgumentParser()
    add_feed_arguments(p)
    assert open_feed(mission, p.parse_args(["--no-feed"])) is None
    endpoint = feed_endpoint()
    cfg_file = ROOT / "config" / "zenoh" / "gcs-peer.json5"
    args = p.parse_args(["--zenoh-config", str(cfg_file)])
    assert args.zenoh_config == str(cfg_file) and args.zenoh_connect is None
    with StatusFeed(mission, feed_config(listen=[endpoint])):
        # the endpoint is taken: a clear error, not a hang
        with pytest.raises(FeedError, match="cannot open"):
            StatusFeed(mission, feed_config(listen=[endpoint]))


def test_vehicle_infos_from_a_registry(mission: Mission) -> None:
    from types import SimpleNamespace

    from gcs.feed.schema import vehicle_infos

    reg = SimpleNamespace(
        lost_after_s=5.0,
        by_sysid={
            1: SimpleNamespace(last_heard_wall=99.0, custom_mode=15),
            2: SimpleNamespace(last_heard_wall=90.0, custom_mode=11),
        },
    )
    names = {15: "GUIDED", 11: "RTL"}
    vi = vehicle_infos(mission, reg, 100.0, lambda m: names.get(m, "unknown"))
    assert [(v.name, v.link, v.mode) for v in vi] == [
        ("uav1", "ok", "GUIDED"),
        ("uav2", "lost", "RTL"),
        ("uav3", "unseen", "unknown"),
        ("uav4", "unseen", "unknown"),
    ]
    assert vi[0].last_seen_s == pytest.approx(1.0) and vi[2].last_seen_s is None
    out, fleet = constructed_step(mission)
    h = health_payload(mission, out, fleet, vi)
    assert (h["vehicles_online"], h["vehicles_lost"], h["vehicles_unseen"]) == (
        1,
        ["uav2"],
        ["uav3", "uav4"],
    )


def test_default_listen_endpoint_follows_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without a config file the feed listens on 7447, unless $STANDOFF_FEED_LISTEN says
    otherwise (the suite's conftest sets an OS-chosen port, so no test touches 7447)."""
    from gcs.feed.publisher import DEFAULT_LISTEN, LISTEN_ENV, feed_config

    assert DEFAULT_LISTEN == "tcp/127.0.0.1:7447"
    assert os.environ[LISTEN_ENV] == "tcp/127.0.0.1:0"  # set by conftest for every child too
    assert json.loads(feed_config().get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    monkeypatch.delenv(LISTEN_ENV)
    assert json.loads(feed_config().get_json("listen/endpoints")) == [DEFAULT_LISTEN]
    monkeypatch.setenv(LISTEN_ENV, "tcp/127.0.0.1:17447")
    assert json.loads(feed_config().get_json("listen/endpoints")) == ["tcp/127.0.0.1:17447"]
    # connecting to a router: no listener at all, whatever the environment says
    assert json.loads(feed_config(connect=["tcp/127.0.0.1:1"]).get_json("listen/endpoints")) == []
