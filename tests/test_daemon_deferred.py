"""A loop turn's messages that no step reads (a TIMESYNC reply, status-only telemetry, the
sensor's HEARTBEAT) are dispatched after the turn's steps (issue 16: the reply's clock fit is
off the report-to-setpoint path), at the turn's ground time, each counted once; the
vehicle's own TIMESYNC request, its autopilot HEARTBEAT and its telemetry are not deferred."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import frame_from, gpi, heartbeat

from gcs.daemon.dispatch import after_step
from gcs.daemon.runner import Daemon, DaemonConfig
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame
from gcs.link import encode_bearing_scan, open_link
from gcs.mission import Mission
from gcs.mission_file import load_mission

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


def test_which_messages_wait_for_the_steps() -> None:
    def m(msg: Any, compid: int = 1) -> Any:
        return frame_from(msg, 3, compid)

    assert after_step(m(mav.MAVLink_timesync_message(123, 456)))  # a reply to our request
    assert not after_step(m(mav.MAVLink_timesync_message(0, 456)))  # the vehicle asking
    assert after_step(m(mav.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0)))
    assert after_step(m(heartbeat(), 191))  # the bearing sensor's
    assert not after_step(m(heartbeat()))  # the autopilot's: its mode decides the commands
    assert not after_step(m(mav.MAVLink_system_time_message(0, 1000)))
    assert not after_step(m(mav.MAVLink_command_ack_message(1, 0)))


@pytest.mark.parametrize("defer", [True, False], ids=["deferred", "before_the_step"])
def test_a_timesync_reply_in_the_steps_turn_is_taken_after_the_step(
    mission: Mission, defer: bool
) -> None:
    """The step's turn holds a TIMESYNC reply and an ATTITUDE of UAV 1 before its scans: the
    step runs on the clock map it had (the reply not yet taken), and after the turn the reply
    is taken, at the turn's time, and both are counted once. ``defer=False``: the reply is
    taken before the step (the daemon before this)."""
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    cfg = DaemonConfig(
        mavlink_url="udpin", scan_timeout_s=0.05, future_s=60.0, defer_bookkeeping=defer
    )
    d = Daemon(mission, cfg, link)
    fr = LocalFrame(mission.origin)
    sys1 = int(mission.uavs[0].sysid)
    seen: list[tuple[int, int]] = []
    clock = d.registry.clock
    d.step_listeners.append(
        lambda inp, out: seen.append((len(clock.clock(sys1).ts), d.received["TIMESYNC"]))
    )

    def turn(t: float, seq: int, extra: list[Any]) -> float:
        now = d.clock.tick()
        msgs = []
        for i, u in enumerate(mission.uavs):
            p = np.asarray(u.position_m, float) + [30.0 * t, 0.0, 0.0]
            msgs += [frame_from(heartbeat(), u.sysid, 1), frame_from(gpi(fr, t, p), u.sysid, 1)]
            if i == 0:
                msgs += extra
            for m in encode_bearing_scan(
                mav, int(round(t * 1e6)), seq, [0.3], [-0.05], [0.02], [0.02]
            ):
                msgs.append(frame_from(m, u.sysid, 191))
        for m in msgs:
            assert d.dispatch(m, now, in_turn=True) is None
        d.advance(now)
        d.dispatch_deferred()
        return now

    try:
        dt = mission.params.dt_s
        for k in range(3):
            turn(k * dt, k, [])
        assert len(d.log) == 3
        ts1 = clock._round_order[-1]  # the daemon's newest TIMESYNC request
        t = 3 * dt
        reply = frame_from(mav.MAVLink_timesync_message(int(round(t * 1e9)), ts1), sys1, 1)
        att = frame_from(mav.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0), sys1, 1)
        n_ts, n_att = d.received["TIMESYNC"], d.received["ATTITUDE"]
        now = turn(t, 3, [reply, att])
        assert len(d.log) == 4
        # after the turn: taken once each, the reply at the turn's ground time
        assert d.received["TIMESYNC"] == n_ts + 1 and d.received["ATTITUDE"] == n_att + 1
        assert clock.clock(sys1).ts[-1][0] == now
        assert d._deferred == []
        if defer:  # the step saw the clock as it was before the reply
            assert seen[-1] == (len(clock.clock(sys1).ts) - 1, n_ts)
        else:
            assert seen[-1] == (len(clock.clock(sys1).ts), n_ts + 1)
    finally:
        link.close()


def test_system_time_waits_only_when_timesync_maps_the_clock(mission: Mission) -> None:
    """A SYSTEM_TIME in a turn waits for the turn's steps only when its vehicle's clock is
    mapped by TIMESYNC (its stamp then moves no delta a step uses); mapped by arrival times,
    it is taken at once (it moves the map). Deferred, its sender counts as heard at once and
    the message is counted once, after the steps."""
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    d = Daemon(mission, DaemonConfig(mavlink_url="udpin", future_s=60.0), link)
    fr = LocalFrame(mission.origin)
    sys1 = int(mission.uavs[0].sysid)
    try:
        now = d.clock.tick()
        for u in mission.uavs:
            p = np.asarray(u.position_m, float)
            for m in (frame_from(heartbeat(), u.sysid, 1), frame_from(gpi(fr, 1.0, p), u.sysid, 1)):
                d.dispatch(m, now, in_turn=True)
        d.dispatch_deferred()
        c = d.registry.clock.clock(sys1)
        assert c.delta is not None and c.source == "arrival"
        n_arr = len(c.arrivals)
        st = frame_from(mav.MAVLink_system_time_message(0, 1100), sys1, 1)
        now = d.clock.tick()
        assert d.dispatch(st, now, in_turn=True) is None
        assert d._deferred == [] and d.received["SYSTEM_TIME"] == 1  # taken before the step
        assert len(c.arrivals) == n_arr + 1
        c.source = "timesync"  # as the TIMESYNC rounds map it
        now = d.clock.tick()
        st2 = frame_from(mav.MAVLink_system_time_message(0, 1200), sys1, 1)
        assert d.dispatch(st2, now, in_turn=True) is None
        assert len(d._deferred) == 1 and d.received["SYSTEM_TIME"] == 1
        assert len(c.arrivals) == n_arr + 1  # not taken yet
        assert d.registry.by_sysid[sys1].last_heard_wall == now  # heard at once
        assert d.dispatch_deferred() == 1
        assert d.received["SYSTEM_TIME"] == 2 and len(c.arrivals) == n_arr + 2
        assert c.arrivals[-1] == (now, 1.2)
        d.cfg.defer_bookkeeping = False  # off: taken at once
        now = d.clock.tick()
        st3 = frame_from(mav.MAVLink_system_time_message(0, 1300), sys1, 1)
        d.dispatch(st3, now, in_turn=True)
        assert d._deferred == [] and d.received["SYSTEM_TIME"] == 3
    finally:
        link.close()
