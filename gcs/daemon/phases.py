"""Where one step's report-to-setpoint latency goes: wall and CPU time per phase.

**Report-to-setpoint** (the daemon log's ``latency_s``) is the ground time from the loop turn
that received the step's last report (the turn's tick, read right after ``select`` said the
socket was readable, :mod:`gcs.link.ground_clock`; the bucket's ``last_rx``) to the moment the
step's last setpoint left the socket (``sendto`` returned). It does not count the time the
datagram waited in the kernel before the daemon read it: that is logged beside it
(``rx_queue_ms``, :meth:`PhaseClock.queue_ms`, from the kernel's receive stamp of the turn's
last datagram) and :func:`phase_summary` gives both and their sum (``from_arrival``: from the
kernel's receipt of that datagram to the setpoints leaving).

With one datagram a loop turn (:class:`~gcs.daemon.runner.DaemonConfig` ``turn_datagrams``
1, not the default) a step's turn holds only its last report's datagram: the latency then no
longer counts the burst's earlier datagrams, and ``rx_queue_ms`` is exactly how long the last
report waited behind them (on a loaded machine longer than the one turn for all takes: the
per-turn work costs more than it saves, measured by ``bench/daemon_latency.py``).

It is cut into :data:`PHASES`, consecutive, so that they add up to the latency:

* ``wait``: from the turn that brought the last report to the turn that ran the step (0 when
  the step starts in the same turn, as it does when the bucket is complete; a bucket let out
  by its timeout, or a step run by a later turn, waits here);
* ``read``: reading the turn's datagrams and parsing them (:meth:`gcs.link.Link.recv`);
* ``dispatch``: the turn's messages through :meth:`gcs.daemon.runner.Daemon.dispatch`;
* ``ready``: the turn's link checks, assembler poll and the gatherer's ``ready`` up to the step;
* ``build``: the pipeline input and the setpoint plan (:mod:`gcs.daemon.inputs`);
* ``pipeline``: :meth:`gcs.pipeline.pipeline.Pipeline.step`;
* ``send``: encoding and sending every setpoint (:mod:`gcs.daemon.setpoints`).

The CPU time of the loop thread (``time.thread_time``) is taken at the same marks: it is the
part of each phase the daemon itself spent computing, robust to a loaded machine (the wall time
adds what the scheduler took away). A step run outside :meth:`~gcs.daemon.runner.Daemon.poll_once`
(a test calling ``step`` directly) has NaN for the turn's phases.

:class:`PhaseClock` holds the marks of the current turn; :meth:`PhaseClock.row` turns them into
one step's ``phase_ms`` and ``phase_cpu_ms`` rows of the daemon log.
"""

from __future__ import annotations

import math
import time

import numpy as np

PHASES = ("wait", "read", "dispatch", "ready", "build", "pipeline", "send")
_NAN = math.nan


class PhaseClock:
    """The marks of one loop turn and one step (ground times ``g`` s, thread CPU ``c`` s)."""

    def __init__(self) -> None:
        self.reset_turn()
        self.step_marks: list[tuple[float, float]] = []

    def reset_turn(self) -> None:
        """Forget the turn's marks (a step run outside a turn has NaN for them)."""
        self.turn_g = _NAN  # the turn's tick (the ground time of every message it read)
        self.turn_c = _NAN  # CPU before the turn's recv (select's wait costs no CPU)
        self.read_g = self.read_c = _NAN
        self.dispatch_g = self.dispatch_c = _NAN
        self.turn_msgs = _NAN  # messages the turn read
        self.rx_kernel_g = _NAN  # the kernel's receive time of the turn's last datagram

    def turn_start(self) -> None:
        self.turn_c = time.thread_time()

    def read_done(
        self, tick_g: float, g: float, n_msgs: int = 0, rx_kernel_g: float = _NAN
    ) -> None:
        self.turn_g = tick_g
        self.turn_msgs = float(n_msgs)
        self.rx_kernel_g = rx_kernel_g
        self.read_g, self.read_c = g, time.thread_time()

    def queue_ms(self, last_rx: float) -> float:
        """The turn's tick minus the kernel's receive time of the last datagram it read (ms;
        :meth:`gcs.link.Link.enable_rx_stamps`), for a step whose last report this turn read
        (``last_rx``); NaN otherwise or without stamps. With one datagram a turn it is how long
        the step's last report waited in the socket; a turn that read several (the emulator's
        burst ends with its scans) can be negative: that datagram came while the turn read.
        Latency plus this is arrival-to-setpoint. Not part of the latency (module docs)."""
        if not (math.isfinite(self.rx_kernel_g) and self.turn_g == last_rx):
            return _NAN
        return (self.turn_g - self.rx_kernel_g) * 1e3

    def dispatch_done(self, g: float) -> None:
        self.dispatch_g, self.dispatch_c = g, time.thread_time()

    def step_begin(self, g: float) -> None:
        """The step starts (the end of ``ready``); marks of a step that failed are dropped."""
        self.step_marks = [(g, time.thread_time())]

    def step_mark(self, g: float) -> None:
        """Mark the end of the next phase from ``ready`` on (in :data:`PHASES` order)."""
        self.step_marks.append((g, time.thread_time()))

    def row(self, last_rx: float) -> tuple[np.ndarray, np.ndarray]:
        """The step's (``phase_ms``, ``phase_cpu_ms``), each in :data:`PHASES` order; clears
        the step's marks. ``last_rx``: the ground time of the turn that brought its last
        report. ``step_marks`` must hold the ends of ``ready``, ``build``, ``pipeline``,
        ``send``."""
        marks, self.step_marks = self.step_marks, []
        wall = np.full(len(PHASES), np.nan)
        cpu = np.full(len(PHASES), np.nan)
        if len(marks) != len(PHASES) - 3:
            return wall, cpu
        same_turn = self.turn_g == last_rx
        if math.isfinite(self.turn_g):
            wall[0] = max(0.0, self.turn_g - last_rx)
            cpu[0] = 0.0 if same_turn else _NAN
            wall[1], cpu[1] = self.read_g - self.turn_g, self.read_c - self.turn_c
            wall[2], cpu[2] = self.dispatch_g - self.read_g, self.dispatch_c - self.read_c
            g, c = self.dispatch_g, self.dispatch_c
        else:
            g, c = marks[0]
        for i, (gi, ci) in enumerate(marks):
            if i or math.isfinite(self.turn_g):
                wall[3 + i], cpu[3 + i] = gi - g, ci - c
            g, c = gi, ci
        return wall * 1e3, cpu * 1e3


def phase_summary(gcs_log: dict[str, np.ndarray], first: int = 0) -> dict[str, dict[str, float]]:
    """Per phase of :data:`PHASES` (and ``total``): p50/p99/mean of the wall ms and the CPU ms
    over the steps ``first:`` of a daemon log's arrays (steps with the phase unknown left out;
    an older log without phases gives ``{}``)."""
    if "phase_ms" not in gcs_log:
        return {}
    wall = np.asarray(gcs_log["phase_ms"], float)[first:]
    cpu = np.asarray(gcs_log["phase_cpu_ms"], float)[first:]
    if wall.ndim != 2 or wall.shape[0] == 0:
        return {}
    out: dict[str, dict[str, float]] = {}
    cols = [*((name, wall[:, i], cpu[:, i]) for i, name in enumerate(PHASES))]
    cols.append(("total", wall.sum(axis=1), cpu[:, 1:].sum(axis=1)))
    msgs = np.asarray(gcs_log.get("turn_msgs", np.full(len(wall), np.nan)), float)[first:]
    for name, w, c in cols:
        w, c = w[np.isfinite(w)], c[np.isfinite(c)]
        row: dict[str, float] = {"steps": float(w.size)}
        for tag, x in (("wall", w), ("cpu", c)):
            if x.size:
                row[f"{tag}_p50"] = float(np.percentile(x, 50))
                row[f"{tag}_p99"] = float(np.percentile(x, 99))
                row[f"{tag}_mean"] = float(x.mean())
        out[name] = row
    if "rx_queue_ms" in gcs_log:  # the socket wait before the turn, and arrival to setpoint
        q = np.asarray(gcs_log["rx_queue_ms"], float)[first:]
        for name, x in (("rx_queue", q), ("from_arrival", q + wall.sum(axis=1))):
            x = x[np.isfinite(x)]
            if x.size:
                out[name] = {
                    "steps": float(x.size),
                    "wall_p50": float(np.percentile(x, 50)),
                    "wall_p99": float(np.percentile(x, 99)),
                    "wall_mean": float(x.mean()),
                }
    ok = np.isfinite(msgs) & (msgs > 0)
    if ok.any():  # the turn's message count, and read and dispatch per message (us CPU)
        i_r, i_d = PHASES.index("read"), PHASES.index("dispatch")
        out["per_msg"] = {
            "steps": float(ok.sum()),
            "msgs_p50": float(np.percentile(msgs[ok], 50)),
            "read_us_cpu_p50": float(np.nanpercentile(cpu[ok, i_r] / msgs[ok], 50) * 1e3),
            "dispatch_us_cpu_p50": float(np.nanpercentile(cpu[ok, i_d] / msgs[ok], 50) * 1e3),
        }
    return out


def format_phases(summary: dict[str, dict[str, float]]) -> str:
    """:func:`phase_summary` as a text table (ms)."""
    head = f"{'phase':>9} | {'wall p50':>8} | {'wall p99':>8} | {'cpu p50':>8} | {'cpu p99':>8}"
    lines = [head]
    for name, r in summary.items():
        if name == "per_msg":
            continue
        cells = [r.get(k, math.nan) for k in ("wall_p50", "wall_p99", "cpu_p50", "cpu_p99")]
        lines.append(f"{name:>9} | " + " | ".join(f"{v:8.3f}" for v in cells))
    pm = summary.get("per_msg")
    if pm:
        lines.append(
            f"step's turn: {pm['msgs_p50']:.0f} messages p50; CPU per message p50: read "
            f"{pm['read_us_cpu_p50']:.1f} us, dispatch {pm['dispatch_us_cpu_p50']:.1f} us"
        )
    return "\n".join(lines)


__all__ = ["PHASES", "PhaseClock", "format_phases", "phase_summary"]
