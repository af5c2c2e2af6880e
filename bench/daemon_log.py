"""What writing the daemon's log costs the loop thread, one day of steps at real time.

    .venv/bin/python bench/daemon_log.py --rows 28800

Prints JSON: the time of one whole-log rewrite at ``--rows`` rows (what the daemon did every 10
steps before issue 14: ``np.savez_compressed`` of every row, on the loop thread) against the
loop thread's share now, per step: ``GcsLog.append`` + ``maybe_flush`` (hands 10 rows to the
writer thread) + ``pending_arrays`` and the fsynced checkpoint that carries them; plus the writer
thread's time per chunk, the bytes on disk and the rows kept in memory. Timings on a shared
machine are contended: compare the two in the same run.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs.daemon.checkpoint import save_checkpoint  # noqa: E402
from gcs.daemon.gcs_log import CHUNKS_NAME, GcsLog  # noqa: E402
from gcs.mission_file import load_mission  # noqa: E402
from gcs.pipeline.pipeline import Pipeline  # noqa: E402


def _row(k: int, s: int, n: int, rng: np.random.Generator) -> dict[str, object]:
    return {
        "time_s": 3.0 * k,
        "fleet_position_m": rng.normal(size=(s, 3)),
        "fleet_heading_rad": rng.normal(size=s),
        "fleet_speed_mps": rng.normal(size=s),
        "active": np.ones(s, bool),
        "estimate_m": rng.normal(size=(n, 3)),
        "predicted_m": rng.normal(size=(n, 3)),
        "assignment": np.arange(s) % n,
        "case": np.ones(s, int),
        "n_sensors": np.full(n, s),
        "n_scans": s,
        "complete": True,
        "cmd_heading_rad": rng.normal(size=s),
        "cmd_speed_mps": rng.normal(size=s),
        "cmd_altitude_m": rng.normal(size=s),
        "latency_s": 0.01,
        "pipeline_ms": 5.0,
        "wait_s": 0.0,
        "wall_s": float(k),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rows", type=int, default=28_800)
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=20,
        help="time the checkpoint on every Nth step only (each costs ms; the log is per step)",
    )
    p.add_argument("--mission", default=str(ROOT / "missions" / "paper-4uav.yaml"))
    args = p.parse_args(argv)
    mission = load_mission(args.mission)
    s, n = mission.n_uavs, mission.n_targets
    rng = np.random.default_rng(0)
    pipe = Pipeline(mission)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        log = GcsLog(mission, out, chunk_rows=10)
        per_step: list[float] = []
        ck_ms: list[float] = []
        ck_nosync_ms: list[float] = []
        everything: dict[str, list[object]] = {}  # what the old GcsLog kept in memory
        for k in range(args.rows):
            row = _row(k, s, n, rng)
            for key, v in row.items():
                everything.setdefault(key, []).append(v)
            t0 = time.perf_counter()
            log.append(**row)
            pending = log.pending_arrays()
            t1 = time.perf_counter()
            if k % args.checkpoint_every == 0:
                save_checkpoint(out / "checkpoint.npz", mission, k + 1, int(3e6 * k), {1: 15},
                                np.zeros((n, 3)), pipe.state, log_rows=pending)  # fmt: skip
                ck_ms.append((time.perf_counter() - t1) * 1e3)
            t2 = time.perf_counter()
            log.maybe_flush()
            t3 = time.perf_counter()
            per_step.append((t1 - t0 + t3 - t2) * 1e3)
            if (
                k % args.checkpoint_every == 0
            ):  # the same checkpoint without fsync (as before issue 14), sampled
                t4 = time.perf_counter()
                save_checkpoint(
                    out / "checkpoint2.npz",
                    mission,
                    k + 1,
                    int(3e6 * k),
                    {1: 15},
                    np.zeros((n, 3)),
                    pipe.state,
                    log_rows=pending,
                    fsync=False,
                )
                ck_nosync_ms.append((time.perf_counter() - t4) * 1e3)
        t0 = time.perf_counter()
        log.drain()
        drain_s = time.perf_counter() - t0
        writer = log._writer  # noqa: SLF001
        chunks_bytes = (out / CHUNKS_NAME).stat().st_size
        t0 = time.perf_counter()
        with open(out / "rewrite.npz", "wb") as fh:  # the old every-10-steps rewrite
            np.savez_compressed(fh, **{k: np.asarray(v) for k, v in everything.items()})
        rewrite_ms = (time.perf_counter() - t0) * 1e3
        npz_bytes = (out / "rewrite.npz").stat().st_size
        report = {
            "rows": args.rows,
            "old_rewrite_every_10_steps_ms": round(rewrite_ms, 1),
            "old_rewrite_bytes": npz_bytes,
            "loop_log_ms_per_step": {
                "median": round(float(np.median(per_step)), 3),
                "p99": round(float(np.percentile(per_step, 99)), 3),
                "max": round(float(np.max(per_step)), 3),
            },
            "checkpoint_fsynced_ms_per_step": {
                "median": round(float(np.median(ck_ms)), 3),
                "p99": round(float(np.percentile(ck_ms, 99)), 3),
                "max": round(float(np.max(ck_ms)), 3),
            },
            "checkpoint_not_fsynced_ms_per_step_median": round(float(np.median(ck_nosync_ms)), 3),
            "writer_chunks": writer.chunks_written if writer is not None else 0,
            "writer_drain_at_end_s": round(drain_s, 3),
            "chunks_file_bytes": chunks_bytes,
            "rows_in_memory": len(log.rows["time_s"]),
        }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
