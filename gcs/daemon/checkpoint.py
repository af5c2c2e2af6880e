"""The daemon's checkpoint: what it needs to pick a mission up after ``kill -9``.

Written after every step to ``DIR/checkpoint.npz`` (numpy ``savez`` of plain arrays, no pickle,
to a temporary file that is fsynced and then replaces the old one with ``os.replace``, the folder
fsynced after it, so a crash or a power cut leaves either the previous or the new checkpoint,
never half of one). It is written before the daemon reports the step (``progress``). It holds

* ``meta_json``: format version, the mission's fingerprint (:func:`mission_fingerprint`), the
  number of steps run, the last step's scan time (``last_step_usec``), the vehicle map (system id
  -> mission index, last custom mode) and the previous one-step prediction;
* ``ps.*``: every field of the pipeline's :class:`~gcs.pipeline.pipeline.PipelineState`, the
  :class:`~gcs.pipeline.tracker.TrackState` flattened as ``ps.track.<field>``;
* ``log.*``: the daemon log's rows not yet in ``gcs_log.chunks`` (see :mod:`gcs.daemon.gcs_log`),
  so that the log and the checkpoint agree after ``kill -9``;
* ``meta_json.extra``: what the daemon carries across restarts (the list of restarts).

:func:`load_checkpoint` returns None for a missing, unreadable or foreign checkpoint (another
mission, another format, fields the running pipeline does not have): the daemon then starts from
fresh reports.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcs.mission import Mission
from gcs.pipeline.pipeline import PipelineState

VERSION = 2
FILE_NAME = "checkpoint.npz"


def mission_fingerprint(mission: Mission) -> str:
    """A hash of what makes two missions the same one for the daemon."""
    p = mission.params
    desc = {
        "name": mission.name,
        "origin": [mission.origin.lat_deg, mission.origin.lon_deg, mission.origin.alt_m],
        "uavs": [[u.name, int(u.sysid), list(u.position_m)] for u in mission.uavs],
        "targets": [[t.name, list(t.initial_position_m)] for t in mission.targets],
        "dt_s": p.dt_s,
        "window": p.window,
        "coverage_k": p.coverage_k,
    }
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class Checkpoint:
    """A loaded checkpoint."""

    steps: int
    last_step_usec: int
    vehicles: dict[int, int | None]  # sysid -> last custom mode
    prev_pred: np.ndarray
    state: PipelineState
    clock: dict[str, Any] | None = None  # the fleet clock's epoch and offsets (runner's)
    log_rows: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)


def _flatten(state: PipelineState) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(state):
        v = getattr(state, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            for g in dataclasses.fields(v):
                out[f"ps.{f.name}.{g.name}"] = np.asarray(getattr(v, g.name))
        elif v is None:
            out[f"ps.{f.name}.none"] = np.asarray(0)
        else:
            out[f"ps.{f.name}"] = np.asarray(v)
    return out


def _unflatten(template: PipelineState, arrays: dict[str, np.ndarray]) -> PipelineState:
    """A PipelineState shaped like ``template`` from ``arrays``; KeyError/ValueError if they do
    not fit."""
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(template):
        v = getattr(template, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            sub = {}
            for g in dataclasses.fields(v):
                a = arrays[f"ps.{f.name}.{g.name}"]
                ref = np.asarray(getattr(v, g.name))
                if a.shape != ref.shape:
                    raise ValueError(f"checkpoint field {f.name}.{g.name}: shape {a.shape}")
                sub[g.name] = a.astype(ref.dtype).copy()
            kw[f.name] = type(v)(**sub)
        elif f"ps.{f.name}.none" in arrays:
            kw[f.name] = None
        else:
            a = arrays[f"ps.{f.name}"]
            if isinstance(v, np.ndarray):
                if a.shape != v.shape:
                    raise ValueError(f"checkpoint field {f.name}: shape {a.shape}")
                kw[f.name] = a.astype(v.dtype).copy()
            elif a.ndim == 0:
                kw[f.name] = a.item()
            else:
                kw[f.name] = a.copy()
    return type(template)(**kw)


def save_checkpoint(
    path: str | os.PathLike[str],
    mission: Mission,
    steps: int,
    last_step_usec: int,
    vehicles: dict[int, int | None],
    prev_pred: np.ndarray,
    state: PipelineState,
    clock: dict[str, Any] | None = None,
    log_rows: dict[str, np.ndarray] | None = None,
    extra: dict[str, Any] | None = None,
    fsync: bool = True,
) -> None:
    meta = {
        "version": VERSION,
        "mission": mission_fingerprint(mission),
        "steps": int(steps),
        "last_step_usec": int(last_step_usec),
        "vehicles": {str(k): v for k, v in vehicles.items()},
        "clock": clock,
        "extra": dict(extra or {}),
    }
    arrays = _flatten(state)
    arrays["prev_pred"] = np.asarray(prev_pred, float)
    for k, v in (log_rows or {}).items():
        arrays[f"log.{k}"] = np.asarray(v)
    arrays["meta_json"] = np.asarray(json.dumps(meta, default=str))
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]
        if fsync:
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, p)
    if fsync:
        _fsync_dir(p.parent)


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (where the OS allows opening a folder)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def load_checkpoint(
    path: str | os.PathLike[str], mission: Mission, template: PipelineState
) -> Checkpoint | None:
    """The checkpoint at ``path`` if it exists and belongs to ``mission`` (else None)."""
    p = Path(path)
    if not p.is_file():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("meta_json")))
        if meta.get("version") != VERSION or meta.get("mission") != mission_fingerprint(mission):
            return None
        prev = np.asarray(arrays.pop("prev_pred"), float)
        if prev.shape != (mission.n_targets, 3):
            return None
        log_rows = {k[4:]: arrays.pop(k) for k in list(arrays) if k.startswith("log.")}
        state = _unflatten(template, arrays)
        vehicles = {
            int(k): (None if v is None else int(v)) for k, v in dict(meta["vehicles"]).items()
        }
        clock = meta.get("clock")
        return Checkpoint(
            int(meta["steps"]),
            int(meta["last_step_usec"]),
            vehicles,
            prev.copy(),
            state,
            dict(clock) if isinstance(clock, dict) else None,
            log_rows,
            dict(meta.get("extra") or {}),
        )
    except Exception:  # unreadable, truncated or foreign: rebuild from fresh reports
        return None
