"""Restart: ``kill -9`` the daemon mid-mission, start it again with the same arguments, and it
picks the mission up from its checkpoint: the fleet is commanded again within 3 steps and the
UAVs stay with their targets."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.daemon.checkpoint import load_checkpoint, mission_fingerprint, save_checkpoint
from gcs.daemon.runner import Daemon, DaemonConfig, load_gcs_log
from gcs.daemon.stdout_lines import Listening, parse_line
from gcs.link import open_link
from gcs.mission import Mission
from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline
from gcs.tools.scoring import align_by_clock
from sim_vehicles.fleet import load_truth

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"
OTHER = ROOT / "missions" / "paper-5uav.yaml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


def _asd(
    truth: dict[str, Any],
    t_gcs: np.ndarray,
    assign: np.ndarray,
    t0: float,
    t1: float,
    scan_clock: np.ndarray | None = None,
) -> float:
    """Mean distance of each UAV to the true position of its allocated target, steps in [t0, t1]."""
    t_true = np.asarray(truth["time_s"])
    d: list[float] = []
    if scan_clock is not None:  # the daemon's mission clock is mapped: align by scan stamps
        t_gcs = align_by_clock(truth, {"scan_clock_s": scan_clock}, t_true)
    for k, t in enumerate(t_gcs):
        if not t0 <= t <= t1:
            continue
        j = int(np.argmin(np.abs(t_true - t)))
        if abs(t_true[j] - t) > 1e-3:
            continue
        for s, n in enumerate(assign[k]):
            if n >= 0:
                p = truth["uav_position_m"][j, s, :2]
                q = truth["target_position_m"][j, n, :2]
                d.append(float(np.linalg.norm(p - q)))
    return float(np.mean(d))


def test_checkpoint_round_trip_and_refusals(tmp_path: Path, mission: Mission) -> None:
    pipe = Pipeline(mission)
    pipe.state.formation_offset_rad[:] = [0.25, -0.5]
    pipe.state.last_time_s = 42.0
    path = tmp_path / "checkpoint.npz"
    pred = np.arange(6.0).reshape(2, 3)
    save_checkpoint(path, mission, 14, 42_000_000, {1: 15, 2: None}, pred, pipe.state)
    ck = load_checkpoint(path, mission, Pipeline(mission).state)
    assert ck is not None and ck.steps == 14 and ck.last_step_usec == 42_000_000
    assert ck.vehicles == {1: 15, 2: None}
    np.testing.assert_array_equal(ck.prev_pred, pred)
    np.testing.assert_array_equal(ck.state.formation_offset_rad, [0.25, -0.5])
    assert ck.state.last_time_s == 42.0
    # another mission, a truncated file, garbage: not used
    other = load_mission(OTHER, include_truth=False)
    assert mission_fingerprint(other) != mission_fingerprint(mission)
    assert load_checkpoint(path, other, Pipeline(other).state) is None
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    assert load_checkpoint(path, mission, Pipeline(mission).state) is None
    path.write_bytes(b"garbage")
    assert load_checkpoint(path, mission, Pipeline(mission).state) is None


def test_checkpoint_older_than_the_fleet_clock_is_dropped(tmp_path: Path, mission: Mission) -> None:
    """The fleet restarted (its clock is back at 0): the daemon rebuilds from fresh reports."""
    from test_hostile_link import Bench

    pipe = Pipeline(mission)
    save_checkpoint(
        tmp_path / "checkpoint.npz",
        mission,
        100,
        300_000_000,
        {1: 15},
        np.zeros((2, 3)),
        pipe.state,
    )
    b = Bench(mission)
    b.daemon.link.close()
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    b.daemon = Daemon(mission, DaemonConfig(mavlink_url="udpin", out_dir=str(tmp_path)), link)
    assert b.daemon.restart is not None and b.daemon.gatherer.last_step_s == 300.0
    for _ in range(3):
        b.fly_step(strict=False)
    assert b.daemon.events["checkpoint_dropped"] == 1
    assert len(b.daemon.log) >= 2 and b.daemon.log.rows["time_s"][0] <= 3.0
    b.daemon.link.close()


def _feed_step(b: Any) -> None:
    """One step's heartbeats, telemetry and scans of every UAV at ``b.t`` into the bench's
    daemon, with no loop turn after them (a backlog: the next ``advance`` finds them all)."""
    from support import gpi, heartbeat

    from gcs.dialect import mavlink as mav
    from gcs.link import encode_bearing_scan

    for i, u in enumerate(b.mission.uavs):
        p = np.asarray(u.position_m, float) + [30.0 * b.t, 0.0, 0.0]
        assert b.feed(heartbeat(), u.sysid) is None
        assert b.feed(gpi(b.frame, b.t, p), u.sysid) is None
        for m in encode_bearing_scan(
            mav, int(round(b.t * 1e6)), b.seq, [0.3 + i], [-0.05], [0.02], [0.02]
        ):
            assert b.feed(m, u.sysid, 191) is None
    b.seq += 1
    b.t += b.mission.params.dt_s


def _bench(mission: Mission, out_dir: Path | None = None, **cfg: Any) -> Any:
    from test_hostile_link import Bench

    b = Bench(mission)
    b.daemon.link.close()
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    conf = DaemonConfig(
        mavlink_url="udpin",
        scan_timeout_s=0.05,
        future_s=60.0,
        out_dir=None if out_dir is None else str(out_dir),
        **cfg,
    )
    b.daemon = Daemon(mission, conf, link)
    return b


@pytest.mark.parametrize("backlog_steps", [2, None], ids=["skipped", "stepped_through"])
def test_a_backlog_read_in_one_turn_steps_only_its_newest_steps(
    mission: Mission, backlog_steps: int | None, caplog: pytest.LogCaptureFixture
) -> None:
    """Six steps' reports read in one turn: the three newest are stepped (backlog_steps 2: the
    newest and the two before it), the three older are skipped, counted and said at WARNING;
    two in one turn (a late bucket and the next) are both stepped. ``None``: every one stepped
    (the daemon before this: 6 steps in one turn, each replaced by the next at once)."""
    b = _bench(mission, backlog_steps=backlog_steps)
    try:
        dt = mission.params.dt_s
        for _ in range(3):
            assert b.fly_step() == 1
        for _ in range(2):  # two steps in one turn: nothing skipped
            _feed_step(b)
        n = len(b.daemon.log)
        b.daemon.advance(b.wall)
        assert len(b.daemon.log) == n + 2
        assert b.daemon.events["stale_steps_skipped"] == 0
        t_first = b.t
        for _ in range(6):
            _feed_step(b)
        n = len(b.daemon.log)
        with caplog.at_level(logging.WARNING, logger="gcs.daemon.runner"):
            b.daemon.advance(b.wall)
        t = np.asarray(b.daemon.log.rows["time_s"])
        if backlog_steps is None:
            assert len(b.daemon.log) == n + 6
            assert b.daemon.events["stale_steps_skipped"] == 0
            return
        assert len(b.daemon.log) == n + 3
        assert b.daemon.events["stale_steps_skipped"] == 3
        # mission times map the vehicles' clocks through the daemon's receive clock (the bench
        # answers no TIMESYNC), so they carry the load's few ms of jitter: 50 ms still tells
        # steps 3 s apart
        np.testing.assert_allclose(t[-3:], t_first + dt * np.arange(3, 6), atol=0.05)
        said = [r for r in caplog.records if "stale steps" in r.getMessage()]
        assert len(said) == 1 and said[0].levelno == logging.WARNING
        assert said[0].getMessage().startswith("skipped 3 stale steps"), said[0].getMessage()
        # the fleet is commanded from the newest step on, as ever
        assert b.fly_step() == 1
    finally:
        b.daemon.link.close()


def test_restart_hears_the_fleet_at_its_first_report_and_skips_the_backlog(
    tmp_path: Path, mission: Mission
) -> None:
    """A restarted daemon that finds seven steps' reports waiting (the fleet flew on while it
    started): ``first_heard_s`` is the mission time of the first of them (not the newest
    report's, which made the restart look commanded within a step of hearing), the four older
    are skipped (``skipped_steps``), the first step is the third newest."""
    dt = mission.params.dt_s
    b = _bench(mission, tmp_path)
    for _ in range(4):
        assert b.fly_step() == 1
    t_ck = float(b.daemon.log.rows["time_s"][-1])
    b.daemon.close()  # the checkpoint of the last step stays (the mission is not flown)
    b2 = _bench(mission, tmp_path)
    b2.t, b2.seq = b.t + 5 * dt, b.seq + 5  # flown unheard while the daemon was down
    b2.daemon, b = b2.daemon, b2
    try:
        assert b.daemon.restart is not None
        assert b.daemon.restart["checkpoint_s"] == pytest.approx(t_ck, abs=1e-5)
        t_first = b.t
        for _ in range(7):
            _feed_step(b)
        b.daemon.advance(b.wall)
        r = b.daemon.restart
        assert r is not None
        # mapped through the receive clock (no TIMESYNC here): a few ms of load jitter
        assert r["first_heard_s"] == pytest.approx(t_first, abs=0.05), r
        assert r["skipped_steps"] == 4, r
        assert r["first_step_s"] == pytest.approx(t_first + 4 * dt, abs=0.05), r
        assert len(b.daemon.log) == 4 + 3
        # commanded within 3 steps of hearing, the skipped backlog apart
        assert r["first_step_s"] - r["first_heard_s"] - r["skipped_steps"] * dt <= 3 * dt, r
    finally:
        b.daemon.close()


def test_kill_9_and_restart_resumes_within_3_steps(tmp_path: Path) -> None:
    """kill -9 at mission time 60 s, the same command again: it resumes from the checkpoint and
    commands within 3 steps of hearing the fleet again. The emulator runs in lockstep (as SITL
    does): while the killed daemon's contact lasts it holds each step for its setpoints (up to
    1 s of wall time), so the restarted daemon's Python start-up costs seconds of wall time, not
    tens of seconds of mission flown blind at 20x (the old one-in-five failure: a wall-time race
    between that start-up and the emulator)."""
    out = tmp_path / "gcs"
    dur = 180.0

    def gcs_argv(port: int) -> list[str]:
        return [
            sys.executable, "-m", "gcs.cli", "run", "--mission", str(MISSION),
            "--mavlink", f"udpin:127.0.0.1:{port}", "--out", str(out), "--duration", f"{dur}",
            "--progress",
        ]  # fmt: skip

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    log1 = open(tmp_path / "daemon1.log", "w")  # noqa: SIM115
    d1 = subprocess.Popen(gcs_argv(0), stdout=subprocess.PIPE, stderr=log1, text=True, env=env)
    procs: list[subprocess.Popen[Any]] = [d1]
    try:
        assert d1.stdout is not None
        said = parse_line(d1.stdout.readline().strip())
        assert isinstance(said, Listening), said
        port = said.port  # from the OS; the restarted daemon takes the same one
        sim_argv = [
            sys.executable, "-m", "sim_vehicles.cli", "--mission", str(MISSION),
            "--gcs", f"udpout:127.0.0.1:{port}", "--speedup", "20", "--duration", f"{dur}",
            "--truth-log", str(tmp_path / "truth.npz"), "--quiet", "--seed", "2", "--lockstep",
            # contact (and so the lockstep hold) lasts 20 s of wall time without a GCS, not 5:
            # on a loaded machine the restarted daemon's start-up took over 5 s, the emulator
            # then flew 69 s of mission at 20x before it was heard, the tracks had aged out
            # and 12 steps had no command (three runs side by side failed so, all three)
            "--gcs-timeout", "20",
        ]  # fmt: skip
        sim = subprocess.Popen(sim_argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        procs.append(sim)
        t_kill = 0.0
        for line in d1.stdout:
            if line.startswith("progress "):
                t_kill = float(line.split()[1])
                if t_kill >= 60.0:
                    break
        d1.send_signal(signal.SIGKILL)
        d1.wait(5)
        assert (out / "checkpoint.npz").exists()
        time.sleep(0.5)
        log2 = open(tmp_path / "daemon2.log", "w")  # noqa: SIM115
        d2 = subprocess.Popen(gcs_argv(port), stdout=subprocess.DEVNULL, stderr=log2, env=env)
        procs.append(d2)
        assert sim.wait(60) == 0
        assert d2.wait(20) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    err2 = (tmp_path / "daemon2.log").read_text()
    assert "resuming from checkpoint" in err2, err2
    arrays, meta = load_gcs_log(out / "gcs_log.npz")
    restarts = meta["counters"]["restarts"]
    assert len(restarts) == 1
    r = restarts[0]
    assert abs(r["checkpoint_s"] - t_kill) <= 3.0
    # commanded again within 3 steps of the vehicles' clock when the daemon first heard them
    # again (their first report: a backlog the restart found in the socket is older than its
    # newest report), the stale backlog it skipped apart (Daemon._ready_buckets)
    assert r["first_heard_s"] <= r["first_step_s"], r
    assert r["first_step_s"] - r["first_heard_s"] - 3.0 * r["skipped_steps"] <= 3 * 3.0 + 1e-6, r
    t = np.asarray(arrays["time_s"])
    assert np.all(np.diff(t) > 0)  # one log, in time order, across the restart
    assert t[-1] == pytest.approx(dur, abs=0.05)  # mission clock: the mapped fleet clock
    after = t >= r["first_step_s"]
    assert np.isfinite(np.asarray(arrays["cmd_heading_rad"])[after]).all()
    assert (np.asarray(arrays["assignment"])[after] >= 0).all()
    # the resumed allocation still follows: ASD after the restart like ASD before it
    truth = load_truth(tmp_path / "truth.npz")
    assign = np.asarray(arrays["assignment"])
    clk = np.asarray(arrays["scan_clock_s"])
    before_asd = _asd(truth, t, assign, 30.0, r["checkpoint_s"], clk)
    after_asd = _asd(truth, t, assign, r["first_step_s"] + 9.0, dur, clk)
    print(f"restart {r}, ASD before {before_asd:.0f} m, after {after_asd:.0f} m")
    assert after_asd < 1.5 * before_asd + 300.0, (before_asd, after_asd)
    assert int(truth["hard_incursion"].sum()) == 0
