"""The live map's server side without a browser: the static layer (hard-threat polylines,
soft-threat contours), payload shaping (positions, trails, predicted paths, allocation,
problems), the ASGI app (page, JSON, WebSocket push) and the feed bridge across a daemon
restart over real Zenoh (a Unix socket of its own)."""

from __future__ import annotations

import asyncio
import json
import re
import time
from typing import Any

import numpy as np
import pytest
from starlette.testclient import TestClient
from test_feed import MISSION_FILE, constructed_step, feed_endpoint

from gcs.cli import build_parser
from gcs.feed.publisher import StatusFeed, feed_config
from gcs.feed.schema import (
    StepSnapshot,
    Topics,
    key_chunk,
    snapshot_payload,
    step_payloads,
    threats_payload,
)
from gcs.frames import LocalFrame
from gcs.mission import Mission
from gcs.mission_file import load_mission
from gcs.threats import ThreatMap
from gcs.web.cli import parse_listen
from gcs.web.map_layer import (
    MapError,
    hard_polylines,
    map_layer,
    soft_contours,
    threat_map_from_payload,
)
from gcs.web.picture import LivePicture, normalise_problems
from gcs.web.server import Hub, ZenohFeed, create_app


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION_FILE, include_truth=False)


@pytest.fixture(scope="module")
def frame(mission: Mission) -> LocalFrame:
    return LocalFrame(mission.origin)


def _snapshot(mission: Mission, frame: LocalFrame, t: float | None = None) -> dict[str, Any]:
    latest: dict[str, Any] = {}
    if t is not None:
        out, fleet = constructed_step(mission, t)
        for k, p in step_payloads(
            mission, frame, StepSnapshot(t, out, fleet), Topics.for_mission(mission.name)
        ):
            latest[k] = p
    return snapshot_payload(mission, frame, latest)


def _step(
    mission: Mission, frame: LocalFrame, t: float, shift_m: float = 0.0
) -> list[dict[str, Any]]:
    out, fleet = constructed_step(mission, t)
    fleet.position_m[:, 0] += shift_m
    snap = StepSnapshot(t, out, fleet)
    return [p for _, p in step_payloads(mission, frame, snap, Topics.for_mission(mission.name))]


# ---- the static layer ---------------------------------------------------------------------------
def test_threat_map_from_the_payload_is_the_missions(mission: Mission, frame: LocalFrame) -> None:
    tm = threat_map_from_payload(threats_payload(mission, frame))
    ref = ThreatMap.from_mission(mission)
    rng = np.random.default_rng(3)
    p = rng.uniform([-2000, -2000, 0], [32000, 28000, 1500], size=(500, 3))
    # the yaw went through compass degrees and back: same ellipsoids
    np.testing.assert_allclose(tm.hard_f(p), ref.hard_f(p), atol=1e-6)
    np.testing.assert_allclose(tm.soft_g(p[:, :2]), ref.soft_g(p[:, :2]), rtol=1e-9)


def test_hard_polylines_lie_on_the_cross_sections(mission: Mission, frame: LocalFrame) -> None:
    tm = ThreatMap.from_mission(mission)
    for z in (0.0, 400.0):
        lines = hard_polylines(tm, z)
        assert len(lines) == tm.n_hard
        for m, line in enumerate(lines):
            if line is None:
                assert tm.hard_semi_axes_m[m, 2] <= z  # above its top
                continue
            pts = np.asarray(line) * 1000.0
            p3 = np.column_stack([pts, np.full(len(pts), z)])
            f = tm.hard_f(p3)[:, m]
            np.testing.assert_allclose(f, 0.0, atol=2e-3)  # on the boundary (metre rounding)
    # above every hill: no section at all
    assert hard_polylines(tm, 1e6) == [None] * tm.n_hard


def test_soft_contours_follow_g_and_mark_g_th(mission: Mission) -> None:
    tm = ThreatMap.from_mission(mission)
    g_th = mission.params.g_th
    cs = soft_contours(tm, g_th)
    th = [c for c in cs if c["g_th"]]
    assert len(th) == 1 and th[0]["level"] == pytest.approx(g_th) and th[0]["lines"]
    levels = [c["level"] for c in cs if not c["g_th"]]
    assert levels == sorted(levels) and len(levels) == 5
    for c in cs:
        for line in c["lines"]:
            g = tm.soft_g(np.asarray(line) * 1000.0)
            np.testing.assert_allclose(g, c["level"], rtol=0.03)
    # a G_TH the field never reaches draws no G_TH line
    assert not [c for c in soft_contours(tm, 1e9) if c["g_th"]]


def test_map_layer_message(mission: Mission, frame: LocalFrame) -> None:
    snap = _snapshot(mission, frame)
    m = map_layer(snap["mission"], snap["threats"], 500.0)
    assert m["type"] == "map" and m["mission"]["uavs"] == [u.name for u in mission.uavs]
    assert m["mission"]["g_th"] == pytest.approx(mission.params.g_th)
    assert m["mission"]["standoff_km"] == pytest.approx(mission.params.standoff_m / 1000.0)
    assert len(m["hard"]) == len(mission.hard_threats) and len(m["soft"]) == len(
        mission.soft_threats
    )
    e = m["extent_km"]
    for s in mission.soft_threats:  # every threat centre is on the map
        assert (
            e["x0"] < s.center_m[0] / 1000.0 < e["x1"]
            and e["y0"] < s.center_m[1] / 1000.0 < e["y1"]
        )
    json.dumps(m, allow_nan=False)  # strict JSON
    with pytest.raises(MapError, match=r"hard\[0\]: semi_axes_m"):
        map_layer(snap["mission"], {"hard": [{"x_m": 0, "y_m": 0, "semi_axes_m": [1, 2]}]})


# ---- payload shaping ----------------------------------------------------------------------------
def test_picture_positions_trails_predictions(mission: Mission, frame: LocalFrame) -> None:
    pic = LivePicture()
    assert pic.apply_snapshot(_snapshot(mission, frame))
    ends = [pic.apply(p) for p in _step(mission, frame, 30.0)]
    assert ends == [False] * (len(ends) - 1) + [True]  # the health ends the step
    ends = [pic.apply(p) for p in _step(mission, frame, 33.0, shift_m=100.0)]
    st = pic.state_message()
    assert st["time_s"] == 33.0 and st["steps"] == 2
    u = {x["name"]: x for x in st["uavs"]}
    # constructed_step: UAV i at (1000 i, 500) m, shifted 100 m east in the second step
    assert (u["uav2"]["x"], u["uav2"]["y"]) == (pytest.approx(1.1), pytest.approx(0.5))
    assert st["trails"]["uav2"] == [[1.0, 0.5], [1.1, 0.5]]
    assert u["uav4"]["x"] is None and st["trails"]["uav4"] == []  # no telemetry, never seen
    assert not u["uav2"]["last_known"]
    # uav2 loses its link: drawn where it was last seen, and said so
    p = _step(mission, frame, 36.0)[1]
    pic.apply({**p, "x_m": None, "y_m": None, "lat": None, "lon": None, "link": "lost"})
    u2 = pic.state_message()["uavs"][1]
    assert (u2["x"], u2["y"], u2["last_known"], u2["link"]) == (1.1, 0.5, True, "lost")
    assert st["target_trails"]["target1"] == [[2.0, 3.0]]  # the same estimate twice: once
    assert u["uav1"]["case"] == 1 and u["uav1"]["z_m"] == pytest.approx(400.0)
    t = {x["name"]: x for x in st["targets"]}
    t1 = t["target1"]
    assert (t1["x"], t1["y"]) == (pytest.approx(2.0), pytest.approx(3.0))
    assert t1["uncertainty_km"] == pytest.approx(0.0255)
    # estimate -> p(k+1|k) -> straight on at v for the horizon (60 s at (10, 20) m/s)
    assert t1["path"][:2] == [[2.0, 3.0], [2.03, 3.04]]
    assert t1["path"][2] == [pytest.approx(2.03 + 0.6), pytest.approx(3.04 + 1.2)]
    t2 = t["target2"]  # no estimate this step: only the prediction
    assert t2["x"] is None and (t2["pred_x"], t2["pred_y"]) == (5.0, 6.0)
    assert {(a["uav"], a["target"]) for a in st["allocation"]} == {
        ("uav1", "target1"),
        ("uav2", "target1"),
        ("uav3", "target2"),
    }
    a1 = next(a for a in st["allocation"] if a["uav"] == "uav1")
    assert (a1["dummy_x"], a1["dummy_y"]) == (pytest.approx(0.1), pytest.approx(0.2))
    assert t1["covered_by"] == ["uav1", "uav2"]
    json.dumps(st, allow_nan=False)


def test_picture_position_from_lat_lon_and_clock_going_back(
    mission: Mission, frame: LocalFrame
) -> None:
    pic = LivePicture()
    pic.apply_snapshot(_snapshot(mission, frame))
    lat, lon, _ = frame.to_geodetic(1234.0, -567.0, 0.0)
    p = _step(mission, frame, 30.0)[0]
    p.update({"x_m": None, "y_m": None, "lat": lat, "lon": lon})  # a lost vehicle's last fix
    pic.apply(p)
    u = pic.state_message()["uavs"][0]
    assert (u["x"], u["y"]) == (pytest.approx(1.234, abs=1e-4), pytest.approx(-0.567, abs=1e-4))
    # the daemon restarted its clock: the trail is broken, not joined across the restart
    for x in _step(mission, frame, 3.0, shift_m=500.0):
        pic.apply(x)
    tr = pic.state_message()["trails"]["uav1"]
    assert tr[0] == [pytest.approx(1.234, abs=1e-4), pytest.approx(-0.567, abs=1e-4)]
    assert tr[1] is None and tr[2] == [0.5, 0.5]


def test_picture_other_missions_and_schemas(mission: Mission, frame: LocalFrame) -> None:
    pic = LivePicture()
    pic.apply_snapshot(_snapshot(mission, frame))
    p = _step(mission, frame, 30.0)[0]
    assert not pic.apply({**p, "mission": "someone-else"}) and pic.uavs == {}
    assert not pic.apply({**p, "schema": 99}) and pic.ignored == 2
    pic.apply(p)
    assert pic.uavs
    # a snapshot of another mission replaces the picture
    other = _snapshot(mission, frame)
    other["mission"] = {**other["mission"], "name": "other", "uavs": [], "targets": []}
    assert pic.apply_snapshot(other) and pic.uavs == {} and pic.mission_name == "other"
    assert not pic.apply_snapshot({"kind": "snapshot", "schema": 1})  # no mission


def test_map_rebuilt_when_the_fleet_height_is_known(mission: Mission, frame: LocalFrame) -> None:
    pic = LivePicture()
    pic.apply_snapshot(_snapshot(mission, frame))
    m0 = pic.map_message()
    assert m0 is not None and m0["flight_z_km"] is None and pic.map_version == 1
    assert all(h["section"] is None for h in m0["hard"])
    for p in _step(mission, frame, 30.0):
        pic.apply(p)
    m1 = pic.map_message()  # heights 400, 410, 420 m above the origin: median 410
    assert m1 is not None and pic.map_version == 2 and m1["flight_z_km"] == pytest.approx(0.41)
    assert any(h["section"] for h in m1["hard"])
    pic.map_message()
    assert pic.map_version == 2  # unchanged height: not rebuilt


def test_problems_shown_when_present_tolerated_when_absent(
    mission: Mission, frame: LocalFrame
) -> None:
    assert normalise_problems(None) == [] and normalise_problems({"problems": "x"}) == []
    got = normalise_problems(
        {
            "problems": [
                {
                    "code": "uav_not_guided",
                    "severity": "warning",
                    "subject": "uav2",
                    "message": "uav2 left GUIDED (LOITER)",
                    "since_s": 12.0,
                },
                "not an object",
                {
                    "code": "target_uncovered",
                    "severity": "error",
                    "subject": "target2",
                    "message": "no UAV follows target2",
                    "since_s": 40.0,
                },
                {"code": "odd", "severity": "fatal", "since_s": "soon"},
            ]
        }
    )
    assert [p["code"] for p in got] == ["target_uncovered", "uav_not_guided", "odd"]
    assert got[2] == {
        "code": "odd",
        "severity": "warning",
        "subject": None,
        "message": "odd",
        "since_s": None,
    }
    pic = LivePicture()
    pic.apply_snapshot(_snapshot(mission, frame))
    steps = _step(mission, frame, 30.0)
    health = steps[-1]
    assert health["problems"] == []  # the feed's health always carries the list (ops)
    # a feed without the key (an older daemon) is tolerated
    old = {k: v for k, v in health.items() if k != "problems"}
    pic.apply(old)
    assert pic.state_message()["problems"] == []
    for p in steps:
        pic.apply(p)
    assert pic.state_message()["problems"] == []
    pic.apply(
        {
            **health,
            "problems": [
                {
                    "code": "clock_unsynced",
                    "severity": "error",
                    "subject": "uav1",
                    "message": "m",
                    "since_s": 3,
                }
            ],
        }
    )
    pic.set_alive(False)
    assert [p["code"] for p in pic.state_message()["problems"]] == ["gcs_lost", "clock_unsynced"]


# ---- the app ------------------------------------------------------------------------------------
def test_app_serves_one_offline_page_and_pushes(mission: Mission, frame: LocalFrame) -> None:
    hub = Hub()
    with TestClient(create_app(hub)) as client:
        r = client.get("/")
        assert r.status_code == 200 and "<svg" in r.text
        # nothing fetched from elsewhere: no http(s) src/href, no external script or font
        assert not re.findall(r"(?:src|href)\s*=\s*[\"']?(?:https?:)?//", r.text)
        assert "@import" not in r.text and "url(http" not in r.text
        assert client.get("/api/picture").json()["map"] is None
        hub.picture.apply_snapshot(_snapshot(mission, frame, 30.0))
        # the page carries the current picture, drawn before the WebSocket opens; a name
        # cannot close its <script> early
        hub.picture.uavs["</script><b>x"] = {}
        html = client.get("/").text
        m = re.search(r'<script id="initial" type="application/json">(.*?)</script>', html, re.S)
        assert m is not None and "</script><b>" not in html
        initial = json.loads(m.group(1))
        assert initial["map"]["mission"]["name"] == mission.name
        assert initial["state"]["time_s"] == 30.0 and len(initial["state"]["uavs"]) == 5
        del hub.picture.uavs["</script><b>x"]
        client.portal.call(hub.publish)
        with client.websocket_connect("/ws") as ws:
            first = ws.receive_json()
            assert first["type"] == "map" and first["mission"]["name"] == mission.name
            st = ws.receive_json()
            assert st["type"] == "state" and len(st["uavs"]) == mission.n_uavs
            assert st["time_s"] == 30.0
            # the next step is pushed without asking (the map is not sent again)
            for p in _step(mission, frame, 33.0):
                hub.picture.apply(p)
            client.portal.call(hub.publish)
            st2 = ws.receive_json()
            assert st2["type"] == "state" and st2["time_s"] == 33.0
        pic = client.get("/api/picture").json()
        assert pic["map"]["type"] == "map" and pic["state"]["time_s"] == 33.0


def test_cli_registered_and_listen_parsed() -> None:
    args = build_parser().parse_args(
        ["web", "--connect", "tcp/127.0.0.1:1", "--listen", "0.0.0.0:0"]
    )
    assert args.command == "web" and args.listen == "0.0.0.0:0"
    assert parse_listen("127.0.0.1:8080") == ("127.0.0.1", 8080)
    assert parse_listen("[::1]:0") == ("::1", 0)
    for bad, msg in (("8080", "HOST:PORT"), ("h:x", "integer"), ("h:70000", "0..65535")):
        with pytest.raises(ValueError, match=msg):
            parse_listen(bad)
        with pytest.raises(SystemExit) as e:  # refused by the parser: usage and exit 2
            build_parser().parse_args(["web", "--listen", bad])
        assert e.value.code == 2
    with pytest.raises(SystemExit):
        build_parser().parse_args(["web", "--trail", "1"])


# ---- the bridge over Zenoh, across a daemon restart ---------------------------------------------
def _peer(endpoint: str, listen: bool) -> Any:
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("peer"))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    ep = json.dumps([endpoint])
    cfg.insert_json5("listen/endpoints" if listen else "connect/endpoints", ep)
    if not listen:
        cfg.insert_json5("listen/endpoints", "[]")
    return cfg


def test_bridge_follows_the_feed_across_a_daemon_restart(mission: Mission) -> None:
    import zenoh

    endpoint = feed_endpoint()

    async def until(what: str, cond: Any, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > deadline:
                pytest.fail(f"{what}: not within {timeout_s} s")
            await asyncio.sleep(0.02)

    async def main() -> None:
        hub = Hub()
        pic = hub.picture
        session = zenoh.open(_peer(endpoint, listen=False))
        bridge = ZenohFeed(session, key_chunk(mission.name), hub)
        task = asyncio.get_running_loop().create_task(bridge.run())
        feed = StatusFeed(mission, feed_config(listen=[endpoint]))
        try:
            await until(
                "first contact: token and snapshot", lambda: pic.gcs_alive and bridge.snapshots >= 1
            )
            seen = hub.version
            out, fleet = constructed_step(mission, 30.0)
            feed.publish_step(30.0, out, fleet)
            await until("step 30 s", lambda: pic.time_s == 30.0 and hub.version > seen)
            assert json.loads(hub.state_json)["time_s"] == 30.0
            feed.close()  # the daemon stops
            await until("daemon gone", lambda: json.loads(hub.state_json)["gcs_alive"] is False)
            assert json.loads(hub.state_json)["problems"][0]["code"] == "gcs_lost"
            # the daemon comes back (same endpoint), its clock restarted
            feed = StatusFeed(mission, feed_config(listen=[endpoint]))
            await until(
                "daemon back, snapshot asked again", lambda: pic.gcs_alive and bridge.snapshots >= 2
            )
            out, fleet = constructed_step(mission, 3.0)
            fleet.position_m[:, 0] += 250.0
            feed.publish_step(3.0, out, fleet)
            await until("step 3 s of the new run", lambda: pic.time_s == 3.0)
            tr = pic.state_message()["trails"]["uav1"]
            assert tr == [[0.0, 0.5], None, [0.25, 0.5]]
            assert not json.loads(hub.state_json)["problems"]
        finally:
            feed.close()
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
            session.close()

    asyncio.run(main())
