"""``standoff-gcs demo``: the emulated fleet and the daemon as two processes over loopback UDP.

    standoff-gcs demo --mission missions/paper-4uav.yaml --out demo-run

starts ``standoff-gcs run`` on a free loopback port (the daemon reports the port it bound) and
``standoff-sim`` pointed at it, shows the mission time as a progress bar, and when the mission
is flown writes to ``--out``:

* ``metrics.json``: one evaluate row (:func:`gcs.metrics.aggregate` of the run's
  :func:`gcs.metrics.run_metrics`), computed from the emulator's truth log and the daemon's log
  aligned by step time (:func:`assemble_runlog`), with the target names, per-target values by
  name and a glossary (:func:`gcs.tools.report.metrics_document`);
* ``trajectories.png``: the map (:func:`gcs.plot.plot_trajectories`); ``errors.png``: each
  target's estimation error against time (:func:`gcs.plot.plot_errors`);
* ``flight.tlog``: every frame the daemon received and sent (written by the daemon);
* ``runlog.npz`` (the assembled :class:`~gcs.metrics.RunLog`), ``truth.npz``, ``gcs_log.npz``,
  ``daemon.log`` and ``sim.log`` (the children's output).

The emulator runs in lockstep by default (its clock holds at each step until the setpoints of
that step arrived, as SITL lockstep does), so the run matches the offline evaluation with the
same seed; ``--free-run`` lets the clock run on at ``--speedup`` whatever the daemon does.
Ctrl-C (exit 130) or SIGTERM (exit 143) stops both children.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import IO, Any

import numpy as np

from gcs.cli_types import output_dir
from gcs.daemon.stdout_lines import Listening, Progress, parse_line
from gcs.mission import Mission
from gcs.tools.scoring import assemble_runlog, demo_metrics

log = logging.getLogger(__name__)

DEFAULT_SPEEDUP = 50.0
DEFAULT_SEED = 1  # the seed of the README's picture


PORT_WAIT_S = 120.0
"""How long the demo waits for the daemon's ``listening`` line (s). The daemon loads the
pipeline's compiled kernels before it listens: 1-3 s from numba's disk cache, which
:func:`warm_kernels` has filled before the daemon starts (on a 2-core machine under load the
load alone has taken over 10 s)."""


def warm_kernels(mission: Mission, out: IO[str]) -> float:
    """Compile (the first run after an install or a code change: about 75 s of one core) or
    load (about 2 s) the numba kernels of ``mission``'s pipeline in this process, by building
    the same :class:`~gcs.pipeline.pipeline.Pipeline` the daemon builds, so that they are in
    numba's disk cache before the daemon starts and its start stays well inside
    :data:`PORT_WAIT_S`. Says what it does on ``out`` (before and after: a cold start is long);
    returns the seconds it took."""
    from gcs.pipeline.pipeline import Pipeline

    print(
        "loading the pipeline's compiled kernels (the first run after an install compiles "
        "them: a minute or two)",
        file=out,
        flush=True,
    )
    t0 = time.monotonic()
    Pipeline(mission)
    dt = time.monotonic() - t0
    print(f"kernels ready in {dt:.1f} s", file=out, flush=True)
    return dt


class DemoError(RuntimeError):
    """A child failed or timed out (the message says which and shows its log's tail)."""


# ---- children ------------------------------------------------------------------------------------
class DemoTerminated(Exception):
    """The demo was sent SIGTERM: its children are stopped on the way out (exit 143)."""


class _TermGate:
    """SIGTERM raises :class:`DemoTerminated`, but never between a child's start and its entry
    in the list of children to stop (it is then raised once the child is listed)."""

    def __init__(self) -> None:
        self.holding = False
        self.pending = False

    def handler(self, signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: the children are being stopped
        if self.holding:
            self.pending = True
            return
        raise DemoTerminated("SIGTERM")

    def start(self, children: list[Child], *args: Any, **kwargs: Any) -> Child:
        """A new :class:`Child`, listed in ``children`` before SIGTERM can interrupt."""
        self.holding = True
        try:
            child = Child(*args, **kwargs)
            children.append(child)
        finally:
            self.holding = False
        if self.pending:
            self.pending = False
            raise DemoTerminated("SIGTERM")
        return child


_TERM = _TermGate()


class Child:
    """A child process with its output in a log file (and, optionally, stdout in a thread)."""

    def __init__(self, name: str, argv: list[str], log_path: Path, read_stdout: bool) -> None:
        self.name = name
        self.log_path = log_path
        self._log = open(log_path, "w")  # noqa: SIM115 - closed in close()
        self.lines: deque[str] = deque(maxlen=200)
        self.listening: str | None = None
        self.progress_t = 0.0
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE if read_stdout else self._log,
            stderr=self._log,
            stdin=subprocess.DEVNULL,
            text=True,
            env=env,
            start_new_session=True,  # Ctrl-C in the terminal reaches only the demo
        )
        self._reader: threading.Thread | None = None
        if read_stdout:
            self._reader = threading.Thread(target=self._read, daemon=True)
            self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            said = parse_line(line)
            if isinstance(said, Progress):
                self.progress_t = said.time_s
                continue
            if isinstance(said, Listening):
                self.listening = f"{said.host}:{said.port}"
            self.lines.append(line)
            self._log.write(line + "\n")
            self._log.flush()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self, n: int = 15) -> str:
        self._log.flush()
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            text = list(self.lines)
        return "\n".join(text[-n:])

    def stop(self, grace_s: float = 3.0) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGTERM)
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
            except ProcessLookupError:
                pass

    def close(self) -> None:
        self.stop()
        if self._reader is not None:
            self._reader.join(timeout=2.0)
        self._log.close()


def _fail(child: Child, what: str) -> DemoError:
    return DemoError(
        f"{child.name} {what} (exit code {child.proc.poll()}); last lines of "
        f"{child.log_path}:\n{child.tail()}"
    )


def _noise_label(mission: Any, noise_deg: float | None) -> str:
    """The azimuth noise the run used, in degrees (the mission's own unless overridden)."""
    if noise_deg is not None:
        return f"{noise_deg:g} deg"
    sig = sorted({round(math.degrees(u.sigma_az_rad), 3) for u in mission.uavs})
    return "/".join(f"{x:g}" for x in sig) + " deg"


def run_demo(
    mission_path: str,
    out_dir: str | Path,
    *,
    speedup: float = DEFAULT_SPEEDUP,
    duration_s: float | None = None,
    seed: int = DEFAULT_SEED,
    noise_deg: float | None = None,
    alpha: float | None = None,
    lockstep: bool = True,
    timeout_s: float | None = None,
    show_progress: bool = True,
    out: IO[str] | None = None,
    signing_key: str | None = None,
    loss: float = 0.0,
    fail: tuple[str, ...] | list[str] = (),
    lost_after_s: float | None = None,
    gcs_args: tuple[str, ...] | list[str] = (),
    sim_args: tuple[str, ...] | list[str] = (),
    boot_offsets_s: str | None = None,
    clock_drift_ppm: str | None = None,
    latency_ms: str | None = None,
) -> dict[str, Any]:
    """Fly the demo; returns a summary dict (metrics row, run metrics, counters, paths).

    ``signing_key`` (a key file) goes to both children; ``loss`` and ``fail`` to the emulator
    (``--loss``, ``--fail``), ``lost_after_s`` to the daemon (``--lost-after``); ``gcs_args`` and
    ``sim_args`` are appended to the children's command lines as they are.
    """
    from gcs.daemon.runner import load_gcs_log, mission_with_alpha
    from gcs.mission_file import load_mission
    from gcs.plot import plot_errors, plot_trajectories
    from gcs.threats import ThreatMap
    from gcs.tools.report import metrics_document
    from sim_vehicles.fleet import load_truth

    out = out if out is not None else sys.stdout
    mission = mission_with_alpha(load_mission(mission_path, include_truth=True), alpha)
    if mission.truth is None:
        raise DemoError(f"{mission_path}: the demo needs the mission's truth section")
    dur = mission.params.duration_s if duration_s is None else float(duration_s)
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    for name in (
        "flight.tlog",
        "gcs_log.npz",
        "checkpoint.npz",
        "truth.npz",
        "metrics.json",
        "trajectories.png",
        "errors.png",
    ):
        (d / name).unlink(missing_ok=True)
    py = sys.executable
    gcs_argv = [
        py,
        "-m",
        "gcs.cli",
        "run",
        "--mission",
        mission_path,
        "--mavlink",
        "udpin:127.0.0.1:0",
        "--out",
        str(d),
        "--duration",
        f"{dur}",
        "--progress",
    ]
    if alpha is not None:
        gcs_argv += ["--alpha", f"{alpha}"]
    if signing_key is not None:
        gcs_argv += ["--signing-key", str(signing_key)]
    if lost_after_s is not None:
        gcs_argv += ["--lost-after", f"{lost_after_s}"]
    gcs_argv += list(gcs_args)
    wall_budget = (
        timeout_s
        if timeout_s is not None
        else 60.0 + 3.0 * dur / (speedup if speedup > 0 else 200.0)
    )
    warm_kernels(mission, out)
    children: list[Child] = []
    t_start = time.monotonic()
    try:
        daemon = _TERM.start(
            children, "daemon (standoff-gcs run)", gcs_argv, d / "daemon.log", read_stdout=True
        )
        while daemon.listening is None:
            if not daemon.alive():
                raise _fail(daemon, "exited before listening")
            if time.monotonic() - t_start > PORT_WAIT_S:
                raise _fail(daemon, f"did not report its port within {PORT_WAIT_S:.0f} s")
            time.sleep(0.02)
        port = daemon.listening.rsplit(":", 1)[1]
        sim_argv = [
            py,
            "-m",
            "sim_vehicles.cli",
            "--mission",
            mission_path,
            "--gcs",
            f"udpout:127.0.0.1:{port}",
            "--speedup",
            f"{speedup}",
            "--seed",
            str(seed),
            "--truth-log",
            str(d / "truth.npz"),
            "--duration",
            f"{dur}",
        ]
        if noise_deg is not None:
            sim_argv += ["--noise-deg", f"{noise_deg}"]
        if lockstep:
            sim_argv += ["--lockstep"]
        if signing_key is not None:
            sim_argv += ["--signing-key", str(signing_key)]
        if loss:
            sim_argv += ["--loss", f"{loss}"]
        for f in fail:
            sim_argv += ["--fail", str(f)]
        for opt, val in (
            ("--boot-offsets-s", boot_offsets_s),
            ("--clock-drift-ppm", clock_drift_ppm),
            ("--latency-ms", latency_ms),
        ):
            if val is not None:
                sim_argv += [opt, str(val)]
        sim_argv += list(sim_args)
        sim = _TERM.start(
            children, "emulator (standoff-sim)", sim_argv, d / "sim.log", read_stdout=False
        )
        _wait(daemon, sim, dur, t_start, wall_budget, show_progress, out)
        # the daemon stops by itself after the last step; give it a moment to write its log
        try:
            daemon.proc.wait(10.0)
        except subprocess.TimeoutExpired:
            daemon.stop()
        if daemon.proc.returncode not in (0, None):
            raise _fail(daemon, "failed")
    finally:
        for c in children:
            c.close()
    truth = load_truth(d / "truth.npz")
    gcs, meta = load_gcs_log(d / "gcs_log.npz")
    log = assemble_runlog(truth, gcs, mission)
    log.save(d / "runlog.npz")
    row, per_run = demo_metrics(log, mission, noise_deg, mission.params.alpha)
    doc = metrics_document(row, mission, "emulator truth (standoff-sim) + daemon log")
    (d / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n")
    title = (
        f"{mission.name} over MAVLink: seed {seed}, alpha {mission.params.alpha:g}, "
        f"sensor noise {_noise_label(mission, noise_deg)}"
    )
    plot_trajectories(log, ThreatMap.from_mission(mission), d / "trajectories.png", title)
    plot_errors(log, d / "errors.png", f"{mission.name}: estimation error, seed {seed}")
    lat = np.asarray(gcs["latency_s"], float)
    comp = np.asarray(gcs["complete"], bool)
    summary = {
        "complete_share": float(comp.mean()) if comp.size else 0.0,
        "metrics": row,
        "run": per_run,
        "steps_truth": int(log.n_steps),
        "steps_daemon": int(np.asarray(gcs["time_s"]).size),
        "latency_ms_p50": float(np.percentile(lat, 50) * 1e3) if lat.size else None,
        "latency_ms_p99": float(np.percentile(lat, 99) * 1e3) if lat.size else None,
        "wall_s": time.monotonic() - t_start,
        "daemon": meta.get("counters", {}),
        "out_dir": str(d),
    }
    (d / "demo_summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return summary


def _wait(
    daemon: Child,
    sim: Child,
    dur: float,
    t_start: float,
    budget_s: float,
    show_progress: bool,
    out: IO[str],
) -> None:
    """Until the emulator is done; raise DemoError if a child dies or the budget runs out."""

    def check() -> bool:
        rc = sim.proc.poll()
        if rc is not None:
            if rc != 0:
                raise _fail(sim, "failed")
            return True
        if not daemon.alive() and daemon.proc.returncode != 0:
            raise _fail(daemon, "died")
        if time.monotonic() - t_start > budget_s:
            raise DemoError(
                f"the demo did not finish within {budget_s:.0f} s (mission time "
                f"{daemon.progress_t:.0f} of {dur:.0f} s); see {daemon.log_path} and {sim.log_path}"
            )
        return False

    if show_progress:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(
            TextColumn("[bold]mission time"),
            BarColumn(),
            TextColumn("{task.completed:.0f} / {task.total:.0f} s"),
            TimeElapsedColumn(),
            transient=False,
        ) as bar:
            task = bar.add_task("mission", total=dur)
            while not check():
                bar.update(task, completed=min(daemon.progress_t, dur))
                time.sleep(0.1)
            bar.update(task, completed=dur)
    else:
        while not check():
            time.sleep(0.05)


# ---- command line --------------------------------------------------------------------------------
def print_summary(summary: dict[str, Any], out: IO[str]) -> None:
    from rich.console import Console
    from rich.table import Table

    row = summary["metrics"]
    table = Table(title="demo metrics (truth log + daemon log)")
    table.add_column("metric")
    table.add_column("value", justify="right")

    def fmt(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, list):
            return ", ".join(fmt(x) for x in v)
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    for key, v in row.items():
        table.add_row(key, fmt(v))
    table.add_row("steps (truth / daemon)", f"{summary['steps_truth']} / {summary['steps_daemon']}")
    table.add_row(
        "latency p50 / p99 (ms)",
        f"{fmt(summary['latency_ms_p50'])} / {fmt(summary['latency_ms_p99'])}",
    )
    table.add_row("wall time (s)", f"{summary['wall_s']:.1f}")
    Console(file=out).print(table)
    print(
        f"wrote {summary['out_dir']}/metrics.json, trajectories.png, errors.png, flight.tlog "
        f"(standoff-gcs report {summary['out_dir']} redraws them)",
        file=out,
    )


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo",
        help="fly the emulated fleet with the daemon over loopback UDP",
        description="Start the emulator and the daemon as two processes, fly the mission, then "
        "write metrics.json, trajectories.png and flight.tlog to --out.",
    )
    p.add_argument("--mission", required=True, help="mission YAML (with its truth section)")
    p.add_argument("--out", required=True, type=output_dir, help="output folder")
    p.add_argument("--speedup", type=float, default=DEFAULT_SPEEDUP, help="simulated/wall time")
    p.add_argument("--duration", type=float, default=None, help="mission seconds (default: all)")
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_SEED,
        help=f"emulator seed (default {DEFAULT_SEED}, the README's picture)",
    )
    p.add_argument("--noise-deg", type=float, default=None, help="sensor sigma override (deg)")
    p.add_argument("--alpha", type=float, default=None, help="override the mission's alpha")
    p.add_argument(
        "--airframe",
        choices=("kinematic", "arduplane", "jsbsim"),
        default="kinematic",
        help="the emulated UAVs' response, passed to standoff-sim (default kinematic)",
    )
    p.add_argument(
        "--free-run",
        action="store_true",
        help="no lockstep: the emulator's clock runs on whatever the daemon's latency",
    )
    p.add_argument("--timeout", type=float, default=None, help="wall-clock limit (s)")
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing on both sides (FILE: the 32-byte key as 64 hex characters)",
    )
    p.add_argument("--loss", type=float, default=0.0, help="emulator drops this fraction each way")
    p.add_argument(
        "--fail",
        action="append",
        default=[],
        metavar="ID@T0[-T1]",
        help="emulated vehicle ID silent from T0 to T1 (repeatable)",
    )
    p.add_argument(
        "--lost-after", type=float, default=None, help="daemon: lost after S wall seconds"
    )
    p.add_argument(
        "--boot-offsets-s", default=None, metavar="LIST", help="emulator: vehicles' boot clocks"
    )
    p.add_argument(
        "--clock-drift-ppm", default=None, metavar="LIST", help="emulator: vehicles' clock drift"
    )
    p.add_argument(
        "--latency-ms", default=None, metavar="MIN-MAX", help="emulator: link latency each way"
    )
    p.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default=None,
        help="emulator: mimic this autopilot on every UAV (default: the mission's)",
    )
    p.add_argument("--wind-mps", type=float, default=None, help="emulator: steady wind speed (m/s)")
    p.add_argument(
        "--wind-from-deg",
        type=float,
        default=None,
        help="emulator: compass direction the wind blows FROM (deg)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--zenoh-config", default=None, help="daemon: publish the status feed with this config"
    )
    p.add_argument("--no-feed", action="store_true", help="daemon: no Zenoh status feed")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gcs.link.signing import KeyFileError, read_signing_key
    from gcs.logs import logging_argv

    if args.signing_key is not None:
        try:
            read_signing_key(args.signing_key)
        except KeyFileError as exc:
            log.error("standoff-gcs demo: %s", exc)
            return 2
    if not 0.0 <= args.loss < 1.0:
        log.error("standoff-gcs demo: --loss must be in [0, 1)")
        return 2
    # SIGTERM (a service manager, `kill`, a test harness) stops the children as Ctrl-C does;
    # the default action would end the demo at once and leave both children running
    prev = signal.signal(signal.SIGTERM, _TERM.handler)
    try:
        summary = run_demo(
            args.mission,
            args.out,
            speedup=args.speedup,
            duration_s=args.duration,
            seed=args.seed,
            noise_deg=args.noise_deg,
            alpha=args.alpha,
            lockstep=not args.free_run,
            timeout_s=args.timeout,
            show_progress=not args.no_progress and sys.stdout.isatty(),
            signing_key=args.signing_key,
            loss=args.loss,
            fail=args.fail,
            lost_after_s=args.lost_after,
            boot_offsets_s=args.boot_offsets_s,
            clock_drift_ppm=args.clock_drift_ppm,
            latency_ms=args.latency_ms,
            gcs_args=(
                (["--zenoh-config", args.zenoh_config] if args.zenoh_config else [])
                + (["--no-feed"] if args.no_feed else [])
                + logging_argv(args)
            ),
            sim_args=["--airframe", args.airframe]
            + (["--autopilot", args.autopilot] if args.autopilot else [])
            + (["--wind-mps", str(args.wind_mps)] if args.wind_mps is not None else [])
            + (
                ["--wind-from-deg", str(args.wind_from_deg)]
                if args.wind_from_deg is not None
                else []
            )
            + logging_argv(args),
        )
    except DemoError as exc:
        log.error("standoff-gcs demo: %s", exc)
        return 1
    except KeyboardInterrupt:
        log.warning("standoff-gcs demo: interrupted; children stopped")
        return 130
    except DemoTerminated:
        log.warning("standoff-gcs demo: terminated (SIGTERM); children stopped")
        return 143
    finally:
        signal.signal(signal.SIGTERM, prev)
    print_summary(summary, sys.stdout)
    return 0
