"""Problems said at once (gcs.daemon.problems): each once when it starts and once when it ends,
in the log (warning/error, then info) and in the health payload's ``problems``."""

from __future__ import annotations

import logging
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from gcs.daemon.problems import Problems
from gcs.daemon.runner import Daemon, DaemonConfig
from gcs.mission import Mission
from gcs.mission_file import load_mission
from gcs.tools.replay import RecordingLink
from tests.test_daemon import MISSION, frame_from, heartbeat


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


def records(caplog: pytest.LogCaptureFixture, code: str) -> list[logging.LogRecord]:
    return [r for r in caplog.records if getattr(r, "code", None) == code]


def test_state_machine_says_each_problem_once(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO)
    p = Problems()
    assert p.raise_("not_guided", "uav2", "uav2 left GUIDED", 12.0)
    assert not p.raise_("not_guided", "uav2", "uav2 still out of GUIDED", 15.0)  # no new word
    assert p.raise_("vehicle_lost", "uav3", "uav3 silent", 13.0)
    act = p.active()
    assert [a["code"] for a in act] == ["vehicle_lost", "not_guided"]  # errors first
    assert act[1] == {
        "code": "not_guided",
        "severity": "warning",
        "subject": "uav2",
        "message": "uav2 still out of GUIDED",
        "since_s": 12.0,
    }
    assert p.clear("not_guided", "uav2", 30.0)
    assert not p.clear("not_guided", "uav2", 31.0)
    levels = [(r.levelname, r.code) for r in caplog.records]  # type: ignore[attr-defined]
    assert levels == [
        ("WARNING", "not_guided"),
        ("ERROR", "vehicle_lost"),
        ("INFO", "not_guided"),
    ]
    assert "after 18.0 s" in caplog.records[-1].getMessage()
    with pytest.raises(ValueError):
        p.raise_("x", None, "m", 0.0, severity="fatal")


def test_streak_opens_at_once_and_closes_after_good_steps() -> None:
    p = Problems()
    seq = [True, False, True, False, False, False, False]
    opened = []
    for k, bad in enumerate(seq):
        p.streak("step_incomplete", bad, "incomplete", float(k), clear_after=3)
        opened.append(p.is_open("step_incomplete"))
    assert opened == [True, True, True, True, True, False, False]
    assert p.raised == 1 and p.cleared == 1


def _daemon(mission: Mission) -> Daemon:
    return Daemon(mission, DaemonConfig(mavlink_url="test"), RecordingLink())  # type: ignore[arg-type]


def test_daemon_says_mode_changes_and_unknown_systems_once(
    mission: Mission, caplog: pytest.LogCaptureFixture
) -> None:
    from gcs.daemon.feed import daemon_health
    from gcs.feed.schema import health_payload

    caplog.set_level(logging.INFO)
    d = _daemon(mission)
    for u in mission.uavs:
        d.dispatch(frame_from(heartbeat(15), int(u.sysid), 1), 0.0)
    name2 = mission.uavs[1].name
    for w in (1.0, 2.0, 3.0):  # LOITER heartbeats keep coming: said once
        d.dispatch(frame_from(heartbeat(12), 2, 1), w)
        d.advance(w)
    for w in (1.5, 2.5):
        assert d.dispatch(frame_from(heartbeat(), 77, 1), w) == "unknown_system"
    assert {(p["code"], p["subject"]) for p in d.problems.active()} == {
        ("not_guided", name2),
        ("unknown_system", "system 77"),
    }
    health = daemon_health(d)
    out = SimpleNamespace(
        stage_ms={},
        estimates=SimpleNamespace(position_m=np.full((mission.n_targets, 3), np.nan)),
        dropped={},
        time_s=0.0,
    )
    fleet = SimpleNamespace(active=np.ones(mission.n_uavs, bool))
    payload = health_payload(mission, out, fleet, (), health)  # type: ignore[arg-type]
    assert sorted(p["code"] for p in payload["problems"]) == ["not_guided", "unknown_system"]
    for p in payload["problems"]:
        assert set(p) == {"code", "severity", "subject", "message", "since_s"}
        assert p["severity"] == "warning" and isinstance(p["since_s"], float)
    d.dispatch(frame_from(heartbeat(15), 2, 1), 4.0)  # back in GUIDED
    d.advance(4.0 + 11.0)  # and the unknown system quiet for 11 s (the fleet too: lost)
    assert not d.problems.subjects("not_guided") and not d.problems.subjects("unknown_system")
    ng = records(caplog, "not_guided")
    assert [r.levelname for r in ng] == ["WARNING", "INFO"]
    assert "left GUIDED for LOITER" in ng[0].getMessage()
    assert ng[0].sysid == 2 and ng[0].uav == name2  # type: ignore[attr-defined]
    assert [r.levelname for r in records(caplog, "unknown_system")] == ["WARNING", "INFO"]


def test_lost_vehicles_said_once_but_not_at_the_end_of_the_mission(
    mission: Mission, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    d = _daemon(mission)
    for u in mission.uavs:
        d.dispatch(frame_from(heartbeat(15), int(u.sysid), 1), 0.0)
    d.advance(0.1)
    lost_after = d.registry.lost_after_s
    d.advance(lost_after + 1.0)
    d.advance(lost_after + 2.0)
    assert [r.levelname for r in records(caplog, "vehicle_lost")] == ["ERROR"] * mission.n_uavs
    for u in mission.uavs:  # heard again
        d.dispatch(frame_from(heartbeat(15), int(u.sysid), 1), lost_after + 3.0)
    d.advance(lost_after + 3.0)
    assert not d.problems.subjects("vehicle_lost")
    caplog.clear()
    d.finished = True  # the mission is flown: the fleet going quiet is no loss
    d.advance(3 * lost_after + 10.0)
    assert not records(caplog, "vehicle_lost") and d.events["lost"] == mission.n_uavs


def test_coverage_problems_follow_the_assignment(mission: Mission) -> None:
    d = _daemon(mission)
    k = int(mission.params.coverage_k)
    t1, t2 = (t.name for t in mission.targets[:2])
    s = mission.n_uavs
    out: Any = SimpleNamespace(assignment=np.zeros(s, np.int64))  # all on target 1
    d._step_problems(3.0, True, 0.01, out)
    assert d.problems.is_open("target_uncovered", t2) and not d.problems.is_open(
        "target_uncovered", t1
    )
    one = np.zeros(s, np.int64)
    one[0] = 1  # target 2 followed by one UAV
    d._step_problems(6.0, True, 0.01, SimpleNamespace(assignment=one))
    assert not d.problems.is_open("target_uncovered", t2)
    assert d.problems.is_open("coverage_degraded", t2) == (k > 1)
    d._step_problems(9.0, False, 2.0, SimpleNamespace(assignment=one))
    assert d.problems.is_open("step_incomplete") and d.problems.is_open("step_late")


def test_feed_not_started_is_a_problem(monkeypatch: pytest.MonkeyPatch, tmp_path: Any) -> None:
    """The default feed failing is said as a problem (the daemon flies on)."""
    import gcs.daemon.feed as feedmod
    from gcs.cli import main

    def boom(*a: Any, **k: Any) -> None:
        raise RuntimeError("endpoint in use")

    seen: list[Daemon] = []
    monkeypatch.setattr(feedmod, "attach_feed", boom)
    monkeypatch.setattr(Daemon, "run", lambda self: seen.append(self) or 0)
    rc = main(["run", "--mission", str(MISSION), "--mavlink", "udpin:127.0.0.1:0"])
    assert rc == 0 and seen
    assert [p["code"] for p in seen[0].problems.active()] == ["feed_not_started"]
    assert "endpoint in use" in seen[0].problems.active()[0]["message"]
    seen[0].link.close()


def test_clock_hook_and_handler_errors_said_once(
    mission: Mission, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    caplog.set_level(logging.INFO)
    d = _daemon(mission)
    d.dispatch(frame_from(heartbeat(15), 1, 1), 0.0)
    v = d.registry.by_sysid[1]
    d.clock_sync(v, False, "no TIMESYNC answer")
    d.clock_sync(v, False, "no TIMESYNC answer")
    assert d.problems.subjects("clock_unsynced") == [v.name]
    d.clock_sync(v, True)
    assert [r.levelname for r in records(caplog, "clock_unsynced")] == ["WARNING", "INFO"]

    def broken(msg: Any, now: float) -> None:
        raise KeyError("boom")

    monkeypatch.setattr(d.registry, "handle", broken)
    caplog.clear()
    for w in (1.0, 2.0, 3.0):
        assert d.dispatch(frame_from(heartbeat(15), 1, 1), w) == "handler_error"
    warned = [r for r in caplog.records if "refused" in r.getMessage()]
    assert [r.levelname for r in warned] == ["WARNING"]  # once; the rest at debug
