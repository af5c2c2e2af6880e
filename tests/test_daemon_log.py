"""The daemon's log and checkpoint on disk (issue 14.7): the log is appended in chunks by a
writer thread (never rewritten while flying), the checkpoint is fsynced and carries the rows not
yet written, so a daemon killed at any point and started again has every step it reported."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from gcs.daemon.checkpoint import save_checkpoint
from gcs.daemon.runner import Daemon, DaemonConfig, load_gcs_log
from gcs.link import open_link
from gcs.mission import Mission
from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


def _bench(mission: Mission, out: Path) -> object:
    from test_hostile_link import Bench

    b = Bench(mission)
    b.daemon.link.close()
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    b.daemon = Daemon(
        mission, DaemonConfig(mavlink_url="udpin", out_dir=str(out), scan_timeout_s=0.05), link
    )
    return b


def _kill(d: Daemon) -> None:
    """What kill -9 leaves: no close(), no final save; the socket goes with the process."""
    d.link.close()


def test_log_is_appended_in_chunks_not_rewritten(tmp_path: Path, mission: Mission) -> None:
    import io
    import struct

    b = _bench(mission, tmp_path)
    d = b.daemon  # type: ignore[attr-defined]
    for _ in range(22):
        b.fly_step()  # type: ignore[attr-defined]
    assert len(d.log) >= 21
    assert not (tmp_path / "gcs_log.npz").exists()  # nothing rewritten while flying
    d.log.drain()  # wait for the writer thread (the loop never waits for it)
    raw = (tmp_path / "gcs_log.chunks").read_bytes()
    rows: list[int] = []
    at = 0
    while at < len(raw):
        magic, n, _crc, k = struct.unpack(">4sQII", raw[at : at + 20])
        assert magic == b"GLC1"
        with np.load(io.BytesIO(raw[at + 20 : at + 20 + n])) as z:
            assert len(z["time_s"]) == k
            rows.append(k)
        at += 20 + n
    assert rows[:2] == [10, 10]  # one chunk per 10 steps, appended: the first left as it was
    d.link.close()


def test_kill_9_at_any_step_loses_no_reported_step(
    tmp_path: Path, mission: Mission, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The writer may not have written anything yet when the daemon dies: the checkpoint, written
    before the step is reported, has the rows."""
    from gcs.daemon import gcs_log

    monkeypatch.setattr(gcs_log._Writer, "run", lambda self: None)  # a writer that never writes
    b = _bench(mission, tmp_path)
    d = b.daemon  # type: ignore[attr-defined]
    for _ in range(13):
        b.fly_step()  # type: ignore[attr-defined]
    reported = list(np.asarray(d.log.rows["time_s"]))
    assert len(reported) >= 12
    _kill(d)
    monkeypatch.undo()
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    d2 = Daemon(mission, DaemonConfig(mavlink_url="udpin", out_dir=str(tmp_path)), link)
    try:
        assert d2.restart is not None
        assert len(d2.log) == len(reported)
        np.testing.assert_allclose(np.asarray(d2.log.rows["time_s"]), reported)
    finally:
        d2.close()
    arrays, _ = load_gcs_log(tmp_path / "gcs_log.npz")
    np.testing.assert_allclose(arrays["time_s"], reported)


def test_kill_9_after_chunks_were_written_keeps_each_step_once(
    tmp_path: Path, mission: Mission
) -> None:
    b = _bench(mission, tmp_path)
    d = b.daemon  # type: ignore[attr-defined]
    for _ in range(23):
        b.fly_step()  # type: ignore[attr-defined]
    reported = list(np.asarray(d.log.rows["time_s"]))
    d.log.drain()
    d.write_checkpoint()  # the writer may have caught up after the last checkpoint, or not
    _kill(d)
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    d2 = Daemon(mission, DaemonConfig(mavlink_url="udpin", out_dir=str(tmp_path)), link)
    try:
        np.testing.assert_allclose(np.asarray(d2.log.rows["time_s"]), reported)
    finally:
        d2.close()
    arrays, meta = load_gcs_log(tmp_path / "gcs_log.npz")
    np.testing.assert_allclose(arrays["time_s"], reported)
    assert meta["mission"] == mission.name


def test_checkpoint_is_fsynced(
    tmp_path: Path, mission: Mission, monkeypatch: pytest.MonkeyPatch
) -> None:
    synced: list[int] = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real(fd))[1])
    pipe = Pipeline(mission)
    save_checkpoint(tmp_path / "checkpoint.npz", mission, 1, 3_000_000, {1: 15}, np.zeros((2, 3)),
                    pipe.state)  # fmt: skip
    assert len(synced) >= 1


def test_memory_keeps_a_window_of_rows(tmp_path: Path, mission: Mission) -> None:
    from gcs.daemon.gcs_log import GcsLog

    log = GcsLog(mission, tmp_path, chunk_rows=5, memory_rows=8)
    s, n = mission.n_uavs, mission.n_targets
    for k in range(40):
        log.append(
            time_s=3.0 * k, fleet_position_m=np.zeros((s, 3)), fleet_heading_rad=np.zeros(s),
            fleet_speed_mps=np.zeros(s), active=np.ones(s, bool), estimate_m=np.zeros((n, 3)),
            predicted_m=np.zeros((n, 3)), assignment=np.zeros(s, int), case=np.ones(s, int),
            n_sensors=np.zeros(n, int), n_scans=s, complete=True, cmd_heading_rad=np.zeros(s),
            cmd_speed_mps=np.zeros(s), cmd_altitude_m=np.zeros(s), latency_s=0.0,
            pipeline_ms=1.0, wait_s=0.0, wall_s=float(k), fleet_clock_s=3.0 * k,
            scan_clock_s=np.zeros(s),
        )  # fmt: skip
        log.maybe_flush()
    assert len(log) == 40 and len(log.rows["time_s"]) == 8
    log.drain()
    assert len(log.pending_arrays()["time_s"]) == 0
    np.testing.assert_allclose(log.arrays()["time_s"], 3.0 * np.arange(40))


def test_restore_cuts_a_torn_tail_and_rows_after_the_checkpoint(
    tmp_path: Path, mission: Mission
) -> None:
    from gcs.daemon.gcs_log import CHUNKS_NAME, GcsLog

    def fill(log: GcsLog, ks: range) -> None:
        s, n = mission.n_uavs, mission.n_targets
        for k in ks:
            log.append(
                time_s=3.0 * k, fleet_position_m=np.zeros((s, 3)), fleet_heading_rad=np.zeros(s),
                fleet_speed_mps=np.zeros(s), active=np.ones(s, bool), estimate_m=np.zeros((n, 3)),
                predicted_m=np.zeros((n, 3)), assignment=np.zeros(s, int), case=np.ones(s, int),
                n_sensors=np.zeros(n, int), n_scans=s, complete=True,
                cmd_heading_rad=np.zeros(s), cmd_speed_mps=np.zeros(s),
                cmd_altitude_m=np.zeros(s), latency_s=0.0, pipeline_ms=1.0, wait_s=0.0,
                wall_s=float(k), fleet_clock_s=3.0 * k, scan_clock_s=np.zeros(s),
            )  # fmt: skip
            log.maybe_flush()

    log = GcsLog(mission, tmp_path, chunk_rows=5, memory_rows=7)
    fill(log, range(30))
    log.drain()
    path = tmp_path / CHUNKS_NAME
    with open(path, "ab") as fh:
        fh.write(b"GLC1\x00\x00\x00\x00\x00\x01\x00\x00garbage")  # a chunk torn by a power cut
    # the checkpoint is at step 22 (t = 66 s): rows 23.. were written but never checkpointed
    pending = {k: np.asarray(v) for k, v in log.rows.items()}
    log2 = GcsLog(mission, tmp_path, chunk_rows=5, memory_rows=7)
    log2.restore(66.0, pending)
    assert len(log2) == 23
    np.testing.assert_allclose(log2.rows["time_s"], 3.0 * np.arange(16, 23))
    fill(log2, range(23, 26))
    log2.drain()
    np.testing.assert_allclose(log2.arrays()["time_s"], 3.0 * np.arange(26))
