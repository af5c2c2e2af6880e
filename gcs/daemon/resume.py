"""Resume: the daemon's checkpoint after every step, and picking a mission up from it.

:meth:`Resume.load` reads ``DIR/checkpoint.npz`` (:mod:`gcs.daemon.checkpoint`) when it belongs
to the mission and returns a :class:`Resumed` for the daemon to apply (the pipeline's state, the
last step's mission and fleet time, the clock map, the one-step predictions, the vehicles'
modes); it keeps what resuming did (:attr:`Resume.restart`: the checkpoint's time and steps, the
first step after it, when the vehicles were first heard again) and the earlier restarts.
:meth:`Resume.check` says when the vehicles' clock, as mapped, is older than the checkpoint (the
fleet restarted meanwhile): the daemon then drops the checkpoint and rebuilds the mission from
fresh reports. :meth:`Resume.save` writes the checkpoint (fsynced; a failure is counted and
logged, never raised).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcs.daemon.checkpoint import FILE_NAME, load_checkpoint, save_checkpoint
from gcs.mission import Mission
from gcs.pipeline.pipeline import PipelineState

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Resumed:
    """What a checkpoint gives back (times: ``t_s`` mission time, ``epoch_f`` fleet time)."""

    state: PipelineState
    t_s: float  # mission time of the checkpoint's last step
    steps: int
    epoch_f: float  # fleet-clock time of mission time 0
    deltas: dict[int, float]  # vehicle clock offsets tau - F
    prev_pred: np.ndarray
    modes: dict[int, int | None]  # sysid -> custom mode
    log_rows: dict[str, np.ndarray] | None

    @property
    def last_step_f(self) -> float:
        return self.epoch_f + self.t_s


@dataclass(frozen=True)
class CheckpointData:
    """One step's checkpoint (see :func:`gcs.daemon.checkpoint.save_checkpoint`)."""

    steps: int
    last_step_s: float  # mission time
    epoch_f: float
    deltas: dict[int, float | None]
    modes: dict[int, int | None]
    prev_pred: np.ndarray
    state: PipelineState
    log_rows: dict[str, np.ndarray]


class Resume:
    """Checkpoints of one mission in ``out_dir`` (see module docs)."""

    def __init__(self, mission: Mission, out_dir: Path) -> None:
        self.mission = mission
        self.path = out_dir / FILE_NAME
        self.restart: dict[str, Any] | None = None  # what resuming from a checkpoint did
        self.restarts: list[dict[str, Any]] = []  # the earlier ones
        self.pending = False  # resumed, first step not run yet

    def all_restarts(self) -> list[dict[str, Any]]:
        return list(self.restarts) + ([self.restart] if self.restart else [])

    def load(self, template: PipelineState) -> Resumed | None:
        """The checkpoint if it fits this mission (None: start from fresh reports)."""
        ck = load_checkpoint(self.path, self.mission, template)
        if ck is None:
            if self.path.exists():
                log.info("checkpoint does not fit this mission: starting from fresh reports")
            return None
        t_ck = ck.last_step_usec * 1e-6
        ckc = ck.clock or {}
        deltas = ckc.get("deltas")
        if deltas is None:  # a checkpoint without a clock map: its times were the vehicles'
            deltas = {str(int(u.sysid)): 0.0 for u in self.mission.uavs}
        self.restarts = [r for r in ck.extra.get("restarts", []) if isinstance(r, dict)]
        self.restart = {
            "checkpoint_s": t_ck,
            "steps": ck.steps,
            "first_step_s": None,
            "skipped_steps": 0,  # stale backlog skipped before the first step (Daemon.advance)
        }
        self.pending = True
        log.info("resuming from checkpoint: step %d, t=%.1f s", ck.steps, t_ck)
        return Resumed(
            state=ck.state,
            t_s=t_ck,
            steps=ck.steps,
            epoch_f=float(ckc.get("epoch_f", 0.0)),
            deltas={int(k): float(d) for k, d in dict(deltas).items() if d is not None},
            prev_pred=ck.prev_pred,
            modes=dict(ck.vehicles),
            log_rows=ck.log_rows,
        )

    def check(self, mission_now_s: float, heard_s: float | None = None) -> bool:
        """True when the vehicles' clock (mission time ``mission_now_s`` as mapped) is older
        than the checkpoint: the fleet restarted, the checkpoint is to be dropped.
        ``heard_s``: the mission time of the first report heard since the restart (default
        ``mission_now_s``), kept as ``first_heard_s`` the first time."""
        if self.restart is None:
            return False
        if self.restart.get("first_heard_s") is None:
            # the vehicles' clock when heard again: the first report's, not the newest one's
            # (a backlog read in one turn is older than the consensus after it)
            heard = mission_now_s if heard_s is None else min(heard_s, mission_now_s)
            self.restart["first_heard_s"] = heard
        t_ck = float(self.restart["checkpoint_s"])
        if mission_now_s >= t_ck - self.mission.params.dt_s:
            return False
        log.warning(
            "vehicles' clock t=%.1f s is older than the checkpoint (t=%.1f s): "
            "rebuilding from fresh reports",
            mission_now_s,
            t_ck,
        )
        self.restart = None
        self.pending = False
        return True

    def skipped(self, n: int) -> None:
        """``n`` stale buckets were skipped before the first step after resuming."""
        if self.restart is not None and self.pending:
            self.restart["skipped_steps"] = int(self.restart.get("skipped_steps", 0)) + int(n)

    def first_step(self, t_s: float) -> None:
        """The first step after resuming ran at mission time ``t_s``."""
        self.pending = False
        if self.restart is not None:
            self.restart["first_step_s"] = t_s
            log.info(
                "resumed: first step at t=%.1f s (checkpoint t=%.1f s)",
                t_s,
                self.restart["checkpoint_s"],
            )

    def save(self, data: CheckpointData) -> bool:
        """Write the checkpoint; False (logged) when it could not be written."""
        clock = {"epoch_f": data.epoch_f, "deltas": {str(k): d for k, d in data.deltas.items()}}
        try:
            save_checkpoint(
                self.path,
                self.mission,
                data.steps,
                int(round(data.last_step_s * 1e6)),
                data.modes,
                data.prev_pred,
                data.state,
                clock=clock,
                log_rows=data.log_rows,
                extra={"restarts": self.all_restarts()},
            )
        except OSError as exc:
            log.warning("checkpoint not written: %r", exc)
            return False
        return True

    def finished(self) -> None:
        """The mission is flown: nothing to resume."""
        self.path.unlink(missing_ok=True)


__all__ = ["CheckpointData", "Resume", "Resumed"]
