"""The run log's rows: what one step saw, estimated, predicted and commanded, and how long it took.

:class:`StepRecorder` turns one step (its :class:`~gcs.daemon.scans.Bucket`, the
:class:`~gcs.daemon.inputs.StepPlan`, the pipeline's :class:`~gcs.types.StepOutput` and a
:class:`StepTiming`) into a row of the daemon log (:class:`~gcs.daemon.gcs_log.GcsLog`). It keeps
the one-step predictions of the previous step, logged beside this step's estimates (``predicted_m``)
and carried by the checkpoint (:mod:`gcs.daemon.resume`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.daemon.gcs_log import GcsLog
from gcs.daemon.inputs import StepPlan
from gcs.daemon.phases import PHASES
from gcs.daemon.scans import Bucket
from gcs.mission import Mission
from gcs.types import StepOutput


@dataclass(frozen=True)
class StepTiming:
    """Ground times (s) of one step: pipeline start and end, setpoints sent, and the loop's
    start (for ``wall_s``); the latency's phases, wall and CPU ms (:mod:`gcs.daemon.phases`;
    None: not measured, logged as NaN)."""

    pipeline_start: float
    pipeline_end: float
    sent: float
    loop_start: float
    phase_ms: np.ndarray | None = None
    phase_cpu_ms: np.ndarray | None = None
    turn_msgs: float = float("nan")  # messages the step's turn read
    rx_queue_ms: float = float("nan")  # its turn's tick - kernel receipt (gcs.daemon.phases)


class StepRecorder:
    """Appends one row per step to a :class:`GcsLog` (see module docs)."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.prev_pred = np.full((mission.n_targets, 3), np.nan)

    def reset(self) -> None:
        """Forget the previous step's predictions (the mission is rebuilt)."""
        self.prev_pred = np.full((self.mission.n_targets, 3), np.nan)

    def record(
        self, log: GcsLog, bucket: Bucket, plan: StepPlan, out: StepOutput, timing: StepTiming
    ) -> float:
        """Append the step's row; returns its latency (s, last report to setpoints sent)."""
        inp, cmd = plan.input, out.commands
        latency = timing.sent - bucket.last_rx
        log.append(
            time_s=inp.time_s,
            fleet_position_m=inp.fleet.position_m,
            fleet_heading_rad=inp.fleet.heading_rad,
            fleet_speed_mps=inp.fleet.speed_mps,
            active=inp.fleet.active,
            estimate_m=out.estimates.position_m,
            predicted_m=self.prev_pred,
            assignment=out.assignment,
            case=cmd.case,
            n_sensors=out.estimates.n_sensors,
            n_scans=len(inp.scans),
            complete=bucket.complete,
            cmd_heading_rad=cmd.heading_rad,
            cmd_speed_mps=cmd.speed_mps,
            cmd_altitude_m=cmd.altitude_m,
            latency_s=latency,
            pipeline_ms=(timing.pipeline_end - timing.pipeline_start) * 1e3,
            wait_s=bucket.last_rx - bucket.first_rx,
            wall_s=timing.sent - timing.loop_start,
            fleet_clock_s=bucket.time_s,
            phase_ms=_phase_row(timing.phase_ms),
            phase_cpu_ms=_phase_row(timing.phase_cpu_ms),
            turn_msgs=float(timing.turn_msgs),
            rx_queue_ms=float(timing.rx_queue_ms),
            scan_clock_s=np.array(
                [
                    bucket.scans[i].time_usec * 1e-6 if i in bucket.scans else np.nan
                    for i in range(self.mission.n_uavs)
                ]
            ),
        )
        self.prev_pred = np.asarray(out.estimates.predicted_position_m, float).copy()
        return latency


def _phase_row(row: np.ndarray | None) -> np.ndarray:
    return np.full(len(PHASES), np.nan) if row is None else np.asarray(row, float)


__all__ = ["StepRecorder", "StepTiming"]
