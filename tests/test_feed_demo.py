"""The status feed end to end: during a real demo (emulator and daemon as two processes over
loopback MAVLink), a separate process connected only through Zenoh receives every topic, and a
process that joins late gets the snapshot and sees the daemon's liveliness token."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from test_feed import COLLECT, LATE, MISSION_FILE, ROOT, Child, expected_keys, feed_endpoint

from gcs.feed.schema import Topics
from gcs.mission_file import load_mission


def _peer_joining(endpoint: str) -> dict[str, object]:
    # a peer (not a client) so it can start before the daemon listens and connect when it does
    return {
        "mode": "peer",
        "connect/endpoints": [endpoint],
        "listen/endpoints": [],
        "scouting/multicast/enabled": False,
    }


def test_demo_feed_reaches_a_separate_process_and_a_late_joiner(tmp_path: Path) -> None:
    """Every topic of a step reaches a separate process, and a late joiner gets the snapshot
    and the liveliness token. The step judged is one at t >= 15 s, not the first: the start-up
    step may run before every vehicle's clock is mapped or its scan arrived (the scan timeout),
    leaving a UAV inactive (case 0) there; judging it was the likely cause of the old
    one-in-five failure."""
    mission = load_mission(MISSION_FILE)
    tp = Topics.for_mission(mission.name)
    endpoint = feed_endpoint()
    cfg = tmp_path / "gcs.json5"
    cfg.write_text(
        f'{{ mode: "peer", listen: {{ endpoints: ["{endpoint}"] }},'
        " scouting: { multicast: { enabled: false } } }"
    )
    sub = Child(
        COLLECT,
        {
            "key": f"{tp.root}/**",
            "expect": expected_keys(mission),
            "after_time": 15.0,  # past the start-up step (see the docstring)
            "max_wait_s": 90,
            "overrides": _peer_joining(endpoint),
        },
    )
    demo = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "demo", "--mission", str(MISSION_FILE)]
        + ["--duration", "150", "--speedup", "10", "--seed", "2", "--no-progress"]
        + ["--zenoh-config", str(cfg), "--out", str(tmp_path / "demo")],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    late = None
    try:
        sub.wait_line("READY")
        sub.wait_line("FIRST", timeout_s=60)  # the feed is flowing: whoever joins now is late
        late = Child(
            LATE,
            {
                "snapshot": tp.snapshot,
                "alive": tp.alive,
                "max_wait_s": 30,
                "overrides": _peer_joining(endpoint),
            },
        )
        got = sub.result(timeout_s=120)
        snap = late.result(timeout_s=60)
        out, _ = demo.communicate(timeout=120)
    finally:
        for c in (sub, late):
            if c is not None:
                c.kill()
        if demo.poll() is None:
            demo.kill()
    assert demo.returncode == 0, out[-3000:]
    assert got["done"], f"topics missing: {set(expected_keys(mission)) - set(got['latest'])}"
    for u in mission.uavs:
        state = got["latest"][tp.uav_state(u.name)]
        assert state["time_s"] >= 15.0, state
        assert state["schema"] == 1 and state["link"] == "ok" and state["case"] in (1, 2, 3, 4), (
            state
        )
    health = got["latest"][tp.health]
    assert health["vehicles_online"] == mission.n_uavs, health
    assert snap["snapshot"] is not None and snap["snapshot"]["mission"]["name"] == mission.name
    assert snap["alive"] == [tp.alive]
