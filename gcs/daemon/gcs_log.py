"""The daemon's per-step record: :class:`GcsLog`, written append-only in chunks off the loop.

Files in the daemon's folder:

* ``gcs_log.chunks``: the record while the mission flies. Every ``chunk_rows`` steps the rows
  not yet written are handed to a writer thread, which appends them as one chunk and fsyncs: a
  chunk is ``b"GLC1"``, the byte length (8 bytes, big-endian), the CRC-32 of the body and the
  number of rows (4 bytes each) and the body, an ``np.savez_compressed`` of the rows stacked (no
  pickle). A reader stops at the first torn or corrupt chunk. The loop thread never writes the
  log itself.
* ``gcs_log.npz``: the whole record with ``meta_json`` (the daemon's counters), written once when
  the daemon stops (:meth:`GcsLog.finish`), for the tools. :func:`load_gcs_log` reads it, or the
  chunks file next to it when the daemon was killed before it could write it.

The rows of the steps after the last written chunk travel in every checkpoint (see
:mod:`gcs.daemon.checkpoint`, written and fsynced before the ``progress`` line): after
``kill -9`` the daemon that resumes takes the chunks up to the checkpoint's step plus the
checkpoint's pending rows, so no step that was reported is lost (:meth:`GcsLog.restore`).

Memory: the loop keeps the last ``memory_rows`` rows (for the feed and the tests) and the rows
not yet written; everything older is only on disk.
"""

from __future__ import annotations

import io
import json
import logging
import os
import queue
import struct
import threading
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from gcs.daemon.phases import PHASES
from gcs.mission import Mission

log = logging.getLogger(__name__)

KEYS = (
    "time_s",
    "fleet_position_m",
    "fleet_heading_rad",
    "fleet_speed_mps",
    "active",
    "estimate_m",
    "predicted_m",
    "assignment",
    "case",
    "n_sensors",
    "n_scans",
    "complete",
    "cmd_heading_rad",
    "cmd_speed_mps",
    "cmd_altitude_m",
    "latency_s",
    "pipeline_ms",
    "wait_s",
    "wall_s",
    "fleet_clock_s",  # the step's time on the fleet clock (s)
    "scan_clock_s",  # (S,) each UAV's scan stamp in its own clock (s; NaN: no scan)
    "phase_ms",  # (P,) the latency's phases, wall ms (gcs.daemon.phases.PHASES; NaN: unknown)
    "phase_cpu_ms",  # (P,) the same phases' CPU time of the loop thread, ms
    "turn_msgs",  # messages the step's turn read and dispatched (NaN: not run in a turn)
    "rx_queue_ms",  # the step's turn's tick - its last datagram's kernel receipt, ms (NaN: unknown)
)
# keys a log written before they existed lacks: filled with NaN rows of this width when read
_LATER_KEYS: dict[str, tuple[int, ...]] = {
    "phase_ms": (len(PHASES),),
    "phase_cpu_ms": (len(PHASES),),
    "turn_msgs": (),
    "rx_queue_ms": (),
}
CHUNKS_NAME = "gcs_log.chunks"
NPZ_NAME = "gcs_log.npz"
_MAGIC = b"GLC1"
_HEAD = struct.Struct(">4sQII")  # magic, body bytes, CRC-32 of the body, rows
MAX_CHUNK_BYTES = 256 * 1024 * 1024  # a larger length field is corruption


def empty_arrays(mission: Mission) -> dict[str, np.ndarray]:
    """Zero-row arrays of every key, shaped for ``mission``."""
    s, n = mission.n_uavs, mission.n_targets
    shapes = {
        "time_s": (0,),
        "fleet_position_m": (0, s, 3),
        "estimate_m": (0, n, 3),
        "predicted_m": (0, n, 3),
        "n_sensors": (0, n),
        "n_scans": (0,),
        "complete": (0,),
        "latency_s": (0,),
        "pipeline_ms": (0,),
        "wait_s": (0,),
        "wall_s": (0,),
        "fleet_clock_s": (0,),
        "phase_ms": (0, len(PHASES)),
        "phase_cpu_ms": (0, len(PHASES)),
        "turn_msgs": (0,),
        "rx_queue_ms": (0,),
    }
    return {k: np.zeros(shapes.get(k, (0, s))) for k in KEYS}


def stack_rows(rows: dict[str, list[Any]], mission: Mission) -> dict[str, np.ndarray]:
    """Rows (lists per key) as arrays; zero-row arrays of the right shape when empty."""
    if not rows.get("time_s"):
        return empty_arrays(mission)
    return {k: np.asarray(rows[k]) for k in KEYS}


def _concat(parts: list[dict[str, np.ndarray]], mission: Mission) -> dict[str, np.ndarray]:
    parts = [p for p in parts if len(p["time_s"])]
    if not parts:
        return empty_arrays(mission)
    return {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in KEYS}


def encode_chunk(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    body = buf.getvalue()
    rows = len(np.asarray(arrays["time_s"]))
    return _HEAD.pack(_MAGIC, len(body), zlib.crc32(body), rows) + body


class _Span:
    """One whole chunk of a chunks file: where it starts, its body and its row count."""

    def __init__(self, start: int, body_at: int, n: int, rows: int) -> None:
        self.start, self.body_at, self.n, self.rows = start, body_at, n, rows


def _scan(path: str | os.PathLike[str]) -> tuple[list[_Span], int]:
    """The whole chunks of ``path`` (CRC checked) and the byte offset where they end."""
    spans: list[_Span] = []
    end = 0
    try:
        fh = open(path, "rb")  # noqa: SIM115 - closed below
    except FileNotFoundError:
        return spans, 0
    with fh:
        while True:
            head = fh.read(_HEAD.size)
            if len(head) < _HEAD.size:
                break
            magic, n, crc, rows = _HEAD.unpack(head)
            if magic != _MAGIC or n > MAX_CHUNK_BYTES:
                log.warning("%s: corrupt chunk header at byte %d, the rest is ignored", path, end)
                break
            body = fh.read(n)
            if len(body) < n or zlib.crc32(body) != crc:
                log.warning("%s: torn chunk at byte %d, ignored", path, end)
                break
            spans.append(_Span(end, end + _HEAD.size, n, rows))
            end += _HEAD.size + n
    return spans, end


def with_later_keys(rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``rows`` (a chunk or a checkpoint's rows) with the keys added since it was written
    (:data:`_LATER_KEYS`) as NaN."""
    if "time_s" not in rows:
        return rows
    n = len(np.asarray(rows["time_s"]))
    for k, shape in _LATER_KEYS.items():
        if k not in rows:
            rows[k] = np.full((n, *shape), np.nan)
    return rows


def _decode(fh: Any, span: _Span) -> dict[str, np.ndarray]:
    fh.seek(span.body_at)
    with np.load(io.BytesIO(fh.read(span.n)), allow_pickle=False) as z:
        return with_later_keys({k: z[k] for k in z.files})


def read_chunks(path: str | os.PathLike[str], mission: Mission) -> dict[str, np.ndarray]:
    """Every whole chunk of ``path`` concatenated (zero rows if missing); stops at a torn one."""
    spans, _ = _scan(path)
    parts: list[dict[str, np.ndarray]] = []
    if spans:
        with open(path, "rb") as fh:
            for sp in spans:
                try:
                    parts.append(_decode(fh, sp))
                except Exception as exc:  # a chunk that does not fit: stop there
                    log.warning("%s: unreadable chunk (%r), the rest is ignored", path, exc)
                    break
    return _concat(parts, mission)


class _Writer(threading.Thread):
    """Appends chunks to the chunks file and fsyncs, off the loop thread."""

    def __init__(self, path: Path, durable: int = 0) -> None:
        super().__init__(name="gcs-log-writer", daemon=True)
        self.path = path
        # (rows by key, global end index): stacked and encoded here, off the loop thread
        self.jobs: queue.Queue[tuple[dict[str, list[Any]], int] | None] = queue.Queue()
        self.errors = 0
        self.chunks_written = 0
        self.durable = durable  # rows [0, durable) are on disk (set by this thread only)

    def run(self) -> None:
        while True:
            job = self.jobs.get()
            if job is None:
                return
            rows, end = job
            try:
                chunk = encode_chunk({k: np.asarray(rows[k]) for k in KEYS})
                with open(self.path, "ab") as fh:
                    fh.write(chunk)
                    fh.flush()
                    os.fsync(fh.fileno())
                self.chunks_written += 1
                self.durable = end
            except (OSError, ValueError) as exc:
                self.errors += 1
                log.error("gcs log chunk not written to %s: %r", self.path, exc)


class GcsLog:
    """Per-step record of the daemon (see the module docs); in memory only without ``out_dir``."""

    KEYS = KEYS

    def __init__(
        self,
        mission: Mission,
        out_dir: str | os.PathLike[str] | None = None,
        chunk_rows: int = 10,
        memory_rows: int = 4096,
    ) -> None:
        self.mission = mission
        self.meta: dict[str, Any] = {}
        self.chunk_rows = max(1, int(chunk_rows))
        self.memory_rows = max(1, int(memory_rows))
        self.rows: dict[str, list[Any]] = {k: [] for k in KEYS}  # the newest rows in memory
        self._dropped = 0  # rows older than the memory window (on disk)
        # rows not known to be on disk yet: global indices [_pending_start, len(self))
        self.pending: dict[str, list[Any]] = {k: [] for k in KEYS}
        self._pending_start = 0
        self._handed = 0  # rows [0, _handed) were handed to the writer
        self.out_dir = None if out_dir is None else Path(out_dir)
        self._writer: _Writer | None = None
        if self.out_dir is not None:
            self._writer = _Writer(self.out_dir / CHUNKS_NAME)
            self._writer.start()

    @property
    def chunks_path(self) -> Path | None:
        return None if self.out_dir is None else self.out_dir / CHUNKS_NAME

    # ---- rows ----------------------------------------------------------------------------------
    def append(self, **row: Any) -> None:
        for k, shape in _LATER_KEYS.items():  # (optional: NaN when not given)
            if k not in row:
                row[k] = np.full(shape, np.nan) if shape else np.nan
        for k in KEYS:
            self.rows[k].append(row[k])
            if self._writer is not None:
                self.pending[k].append(row[k])
        over = len(self.rows["time_s"]) - self.memory_rows
        if over > 0:
            for k in KEYS:
                del self.rows[k][:over]
            self._dropped += over

    def __len__(self) -> int:
        return self._dropped + len(self.rows["time_s"])

    def _trim(self) -> None:
        """Forget the pending rows the writer has made durable."""
        if self._writer is None:
            return
        drop = self._writer.durable - self._pending_start
        if drop > 0:
            for k in KEYS:
                del self.pending[k][:drop]
            self._pending_start += drop

    def pending_arrays(self) -> dict[str, np.ndarray]:
        """The rows not yet known to be on disk (they go into every checkpoint)."""
        self._trim()
        return stack_rows(self.pending, self.mission)

    def maybe_flush(self) -> bool:
        """Hand the rows not handed yet to the writer once there are ``chunk_rows`` of them."""
        if len(self) - self._handed < self.chunk_rows:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Hand every row not handed yet to the writer thread (returns at once)."""
        self._trim()
        end = len(self)
        if self._writer is None or end <= self._handed:
            return
        first = self._handed - self._pending_start
        rows = {k: self.pending[k][first:] for k in KEYS}  # copies of the lists, shared arrays
        self._writer.jobs.put((rows, end))
        self._handed = end

    def drain(self) -> None:
        """Flush and wait until the writer has written everything (then stops it)."""
        self.flush()
        if self._writer is not None and self._writer.is_alive():
            self._writer.jobs.put(None)
            self._writer.join()

    # ---- files ---------------------------------------------------------------------------------
    def start_fresh(self) -> None:
        """A new mission in this folder: no chunks, no stale npz (called before any row)."""
        if self.out_dir is None:
            return
        (self.out_dir / CHUNKS_NAME).unlink(missing_ok=True)
        (self.out_dir / NPZ_NAME).unlink(missing_ok=True)

    def restore(self, t_ck_s: float, checkpoint_rows: dict[str, np.ndarray] | None) -> None:
        """Resume: the chunks' rows up to ``t_ck_s`` plus the checkpoint's pending rows (the
        steps after the last chunk written). Only the file's tail is touched: a torn chunk is cut
        off, chunks with rows after the checkpoint are cut back, the checkpoint's rows appended;
        only the last ``memory_rows`` rows are decoded. The npz goes (it is written again when
        this daemon stops)."""
        if self.out_dir is None:
            return
        path = self.out_dir / CHUNKS_NAME
        spans, end = _scan(path)
        tail: list[dict[str, np.ndarray]] = []  # decoded chunks from the end, newest first
        append: list[dict[str, np.ndarray]] = []  # rows to write after the cut
        cut = end
        with open(path, "rb") if spans else open(os.devnull, "rb") as fh:
            i = len(spans)
            while i > 0:  # chunks with rows after the checkpoint (a checkpoint write failed)
                d = _decode(fh, spans[i - 1])
                t = np.asarray(d["time_s"], float)
                if not (t.size and t.max() > t_ck_s + 1e-6):
                    break
                keep = t <= t_ck_s + 1e-6
                i -= 1
                cut = spans[i].start
                if keep.any():
                    append.insert(0, {k: np.asarray(d[k])[keep] for k in KEYS})
            spans = spans[:i]
            have = sum(len(a["time_s"]) for a in append)
            j = len(spans)
            while j > 0 and have < self.memory_rows:
                d = _decode(fh, spans[j - 1])
                tail.insert(0, {k: np.asarray(d[k]) for k in KEYS})
                have += spans[j - 1].rows
                j -= 1
        kept = _concat([*tail, *append], self.mission)
        last = float(kept["time_s"][-1]) if len(kept["time_s"]) else -np.inf
        if checkpoint_rows is not None and len(checkpoint_rows.get("time_s", ())):
            checkpoint_rows = with_later_keys(dict(checkpoint_rows))
            ct = np.asarray(checkpoint_rows["time_s"], float)
            newer = (ct > last + 1e-6) & (ct <= t_ck_s + 1e-6)
            if newer.any():
                append.append({k: np.asarray(checkpoint_rows[k])[newer] for k in KEYS})
        new_rows = _concat(append, self.mission)
        with open(path, "ab") as out:
            out.truncate(cut)
            if len(new_rows["time_s"]):
                out.write(encode_chunk(new_rows))
            out.flush()
            os.fsync(out.fileno())
        (self.out_dir / NPZ_NAME).unlink(missing_ok=True)
        n = sum(sp.rows for sp in spans) + len(new_rows["time_s"])
        window = _concat([*tail, new_rows], self.mission)
        w = len(window["time_s"])
        first = max(0, w - self.memory_rows)
        self.rows = {k: list(np.asarray(window[k])[first:]) for k in KEYS}
        self._dropped = n - (w - first)
        self.pending = {k: [] for k in KEYS}
        self._pending_start = self._handed = n
        if self._writer is not None:
            self._writer.durable = n

    def arrays(self) -> dict[str, Any]:
        """The whole record (from disk and memory) with ``meta_json``."""
        if self.out_dir is not None:
            self.drain()
            out = dict(read_chunks(self.out_dir / CHUNKS_NAME, self.mission))
        else:
            out = dict(stack_rows(self.rows, self.mission))
        out["meta_json"] = np.asarray(json.dumps(self.meta, default=_json_default))
        return out

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the whole record as one npz (atomically)."""
        p = Path(path)
        tmp = p.with_name(p.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **self.arrays())
        os.replace(tmp, p)

    def finish(self) -> None:
        """The daemon stops: everything written, then ``gcs_log.npz`` for the tools."""
        if self.out_dir is not None:
            self.save(self.out_dir / NPZ_NAME)


def load_gcs_log(path: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read ``gcs_log.npz``: (arrays by name, meta dict). If it is missing (the daemon was
    killed) and ``gcs_log.chunks`` is beside it, the chunks are read (meta then says
    ``{"partial": true}``)."""
    p = Path(path)
    if not p.exists() and (p.parent / CHUNKS_NAME).exists():
        return _load_chunks_only(p.parent / CHUNKS_NAME), {"partial": True}
    with np.load(p, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "meta_json"}
        meta = json.loads(str(z["meta_json"])) if "meta_json" in z.files else {}
    return arrays, meta


def _load_chunks_only(path: Path) -> dict[str, Any]:
    """Chunks without the mission (shapes of empty keys are then unknown: (0,))."""
    spans, _ = _scan(path)
    if not spans:
        return {k: np.zeros((0,)) for k in KEYS}
    with open(path, "rb") as fh:
        parts = [_decode(fh, sp) for sp in spans]
    return {k: np.concatenate([p[k] for p in parts]) for k in KEYS}


def _json_default(x: Any) -> Any:
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    return str(x)
