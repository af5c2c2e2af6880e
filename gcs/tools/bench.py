"""``standoff-gcs bench``: pipeline speed at fleet scale, beside Stone Soup and the paper.

Sections of the report (and of the JSON written with ``--json OUT``):

- ``cases``: generated missions (:mod:`gcs.tools.scenarios`) of 4x2, 16x4, 64x16 and 256x64
  UAVs x targets flown in closed loop with the emulator's world; each pipeline step is timed per
  stage (``StepOutput.stage_ms``; the world's own time is not counted) after one warm-up step:
  step p50/p99, mean ms per stage, and the peak Python/numpy heap of a step (tracemalloc, on
  extra steps run after the timed ones so that tracing does not slow the timed steps); 4x2 times
  the whole 1300 s mission, the larger cases its first 200, 30 and 10 steps. The cases
  run with ANLSE ``max_pairs`` = ``--max-pairs`` (default 10, the bound on C(J, 2)). The
  pipeline sections (``cases``, ``max_pairs``, ``peers``) run pinned to one CPU
  (:func:`pinned_cpu`; ``--no-pin`` leaves them free), recorded as
  ``machine.pipeline_pinned_cpu``. At 4x2 the recorded inputs are also replayed 5 times
  through fresh pipelines, and each step's least time gives ``step_ms_p50_replay_min`` /
  ``step_ms_p99_replay_min``: the pipeline's own cost, the machine's noise filtered out. Each
  replay is also flown with the numpy reference code in place of the compiled kernels
  (:mod:`gcs.pipeline.kernels`), alternating with the kernels' replays so both see the same
  load: ``step_ms_p50_replay_min_numpy`` / ``step_ms_p99_replay_min_numpy``.
- ``max_pairs``: what that bound costs: the scans of one 16x4 closed-loop run are replayed
  through pipelines with max_pairs None (all pairs), 10 and 3; ARMSE and ANLSE time of each on
  the identical measurements.
- ``throughput``: evaluate's closed-loop runs per second on one core, and the pipeline's share
  of a run (:func:`bench_throughput`).
- ``peers`` / ``ours``: ``missions/paper-4uav.yaml`` (alpha 0.8, 1 deg noise, seed 1) in closed
  loop; its recorded scans are then fed to the Stone Soup tracker of
  :mod:`gcs.tools.peer_stonesoup`, started from our first ANLSE estimates. ARMSE (mean over
  targets of the per-target 3-D RMSE, over the steps each method has an estimate) and ms per
  step of fusion, for both; plus our whole-step p50 against the paper's MATLAB figures
  (0.197 s per step for 4 UAVs, 0.283 s for 5).
- ``loop``: the daemon's report-to-setpoint latency (p50, p99) and frames per second over
  loopback MAVLink, daemon and emulator as two processes (``standoff-gcs demo``, lockstep) on
  generated 4x2 and 64x16 missions written as mission files (:func:`bench_loop`).
- ``sim``: the emulator's capacity, the largest generated fleet that ``standoff-sim`` simulates
  in real time at full telemetry rate on one core, against a passive sink (:func:`bench_sim`).
  ``loop`` and ``sim`` are skipped by ``--quick`` (with the reason in their place).

No figure here is asserted by the test suite; timings depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import tracemalloc
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.mission import Mission
from gcs.pipeline import kernels
from gcs.pipeline.pipeline import STAGES, Pipeline
from gcs.tools.scenarios import generated_mission
from gcs.types import StepInput, StepOutput

CASES = ((4, 2), (16, 4), (64, 16), (256, 64))
# timed steps per case (by UAV count); at most the whole generated mission (1300 s: 433 steps)
FULL_STEPS = {4: 433, 16: 200, 64: 30, 256: 10}
QUICK_STEPS = {4: 4, 16: 3, 64: 2, 256: 1}
REPLAYS = {4: 5}  # noise-filtered replays of the recorded inputs (by UAV count)
P99_TARGET_MS = {4: 2.0, 64: 50.0, 256: 250.0}  # the step p99 targets (issue 5), by UAV count
PAPER_STEP_MS = {"4": 197.0, "5": 283.0}  # Jiang & Liang 2018, MATLAB, per 3 s step
_ROOT = Path(__file__).resolve().parents[2]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "bench",
        help="time the pipeline at fleet scale, beside Stone Soup",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--quick", action="store_true", help="a few steps per case (smoke test)")
    p.add_argument("--json", metavar="OUT", help="write the results as JSON to OUT")
    p.add_argument(
        "--plot", metavar="PNG", help="draw the pipeline cases (stage shares, growth) to PNG"
    )
    p.add_argument("--max-pairs", type=int, default=10, help="ANLSE pair bound of the cases")
    p.add_argument("--no-peers", action="store_true", help="skip the Stone Soup comparison")
    p.add_argument(
        "--guidance",
        choices=("paper", "ring"),
        default=None,
        help="guidance of the pipeline cases (default: the missions' algorithm.guidance)",
    )
    p.add_argument(
        "--no-pin",
        action="store_true",
        help="leave the pipeline timings free to migrate between CPUs (default: pinned to one)",
    )
    p.set_defaults(func=run)


@contextmanager
def pinned_cpu(enabled: bool = True) -> Iterator[int | None]:
    """Run the block on one CPU (the last one this process may use); yields it, or None.

    A step of a few milliseconds that the scheduler moves to another core starts with cold
    caches there; on a shared machine that, not the pipeline, sets the tail of the timings.
    Pinning is what a real-time ground station would do with its loop too. The previous CPU
    set is restored afterwards; where affinity is not supported, nothing is pinned.
    """
    if not enabled or not hasattr(os, "sched_setaffinity"):
        yield None
        return
    before = os.sched_getaffinity(0)
    cpu = max(before)
    os.sched_setaffinity(0, {cpu})
    try:
        yield cpu
    finally:
        os.sched_setaffinity(0, before)


# ---- closed loop with recording ---------------------------------------------------------------
def _fly(
    mission: Mission, seed: int, steps: int, noise_sigma_rad: float | None = None
) -> tuple[list[StepInput], list[StepOutput], np.ndarray]:
    """Closed loop of ``steps`` steps; returns the inputs, outputs and true target positions."""
    from sim_vehicles.world import World

    world = World(mission, seed=seed, noise_sigma_rad=noise_sigma_rad)
    pipe = Pipeline(mission)
    inputs: list[StepInput] = []
    outputs: list[StepOutput] = []
    truth = np.zeros((steps, mission.n_targets, 3))
    for k in range(steps):
        inp = world.observe()
        out = pipe.step(inp)
        truth[k] = world.target_position_m
        inputs.append(inp)
        outputs.append(out)
        world.advance(out.commands)
    return inputs, outputs, truth


def _armse(est: np.ndarray, truth: np.ndarray) -> float:
    """Mean over targets of sqrt(mean over steps with an estimate of ||e||^2), metres."""
    e = np.linalg.norm(est - truth, axis=-1)  # (K, N)
    have = np.isfinite(e)
    cnt = have.sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rmse = np.sqrt(np.where(have, e, 0.0).__pow__(2).sum(0) / cnt)
    rmse = rmse[cnt > 0]
    return float(np.mean(rmse)) if rmse.size else float("nan")


def _median_error(est: np.ndarray, truth: np.ndarray) -> float:
    e = np.linalg.norm(est - truth, axis=-1)
    return float(np.median(e[np.isfinite(e)])) if np.isfinite(e).any() else float("nan")


def _lost_targets(est: np.ndarray, truth: np.ndarray) -> int:
    """Targets with no estimate within 1 km of the truth in the last 25% of the steps (as
    :func:`gcs.metrics.permanent_losses`): a comparison of errors is fair only without them."""
    e = np.linalg.norm(est - truth, axis=-1)
    held = np.isfinite(e) & (np.nan_to_num(e, nan=np.inf) <= 1000.0)
    return int((~held[int(0.75 * e.shape[0]) :].any(axis=0)).sum())


def _pct(x: list[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(x, float), q)) if len(x) else float("nan")


# ---- pipeline cases ---------------------------------------------------------------------------
def bench_case(
    n_uavs: int,
    n_targets: int,
    steps: int,
    max_pairs: int | None,
    replays: int = 0,
    guidance: str | None = None,
) -> dict[str, Any]:
    """Time ``steps`` closed-loop pipeline steps (after one warm-up) of a generated mission;
    no more than the mission has (its duration over dt, the warm-up included).

    With ``replays`` > 0 the recorded step inputs are also fed, that many times, to fresh
    pipelines: the pipeline is deterministic, so every replay does exactly the work of the
    closed loop, and the minimum over them of each step's time is that step's cost with the
    machine's noise (other processes, interrupts) filtered out (``step_ms_*_replay_min``)."""
    from sim_vehicles.world import World

    m = generated_mission(n_uavs, n_targets, seed=0)
    m = replace(m, params=replace(m.params, max_pairs=max_pairs))
    if guidance is not None:  # ``paper`` or ``ring`` in place of the mission's
        m = replace(m, params=replace(m.params, guidance=guidance))
    steps = min(steps, int(m.params.duration_s / m.params.dt_s) - 1)
    world = World(m, seed=1, noise_sigma_rad=np.deg2rad(1.0))
    pipe = Pipeline(m)
    step_ms: list[float] = []
    stages: dict[str, list[float]] = {s: [] for s in STAGES}
    n_sensors: list[float] = []
    inputs = []
    mem_steps = 1
    peak = 0
    for k in range(steps + 1 + mem_steps):
        inp = world.observe()
        if replays and k <= steps:
            inputs.append(inp)
        tracing = k > steps
        if tracing:
            tracemalloc.start()
        out = pipe.step(inp)
        if tracing:
            peak = max(peak, tracemalloc.get_traced_memory()[1])
            tracemalloc.stop()
        elif k > 0:  # step 0 is the warm-up
            step_ms.append(sum(out.stage_ms.values()))
            for s in STAGES:
                stages[s].append(out.stage_ms.get(s, 0.0))
            n_sensors.append(float(np.mean(out.estimates.n_sensors)))
        world.advance(out.commands)
    best = np.full(len(inputs), np.inf)
    best_ref = np.full(len(inputs), np.inf)
    with_ref = replays and kernels.enabled()
    for _ in range(replays):
        # each replay is flown twice, with the compiled kernels and with the numpy reference
        # code they replace (gcs.pipeline.kernels), alternately: both see the same load
        for on, into in ((True, best), (False, best_ref)) if with_ref else ((True, best),):
            before = kernels.use_kernels(on)
            try:
                again = Pipeline(m)
                for k, inp in enumerate(inputs):
                    into[k] = min(into[k], sum(again.step(inp).stage_ms.values()))
            finally:
                kernels.use_kernels(before)
    replay = {
        "replays": replays,
        "step_ms_p50_replay_min": _pct(best[1:], 50) if replays else None,
        "step_ms_p99_replay_min": _pct(best[1:], 99) if replays else None,
        "step_ms_p50_replay_min_numpy": _pct(best_ref[1:], 50) if with_ref else None,
        "step_ms_p99_replay_min_numpy": _pct(best_ref[1:], 99) if with_ref else None,
    }
    return {
        "uavs": n_uavs,
        "targets": n_targets,
        "guidance": m.params.guidance,
        "hard_threats": len(m.hard_threats),
        "soft_threats": len(m.soft_threats),
        "steps": len(step_ms),
        "max_pairs": max_pairs,
        "mean_sensors_per_target": float(np.mean(n_sensors)) if n_sensors else float("nan"),
        "step_ms_p50": _pct(step_ms, 50),
        "step_ms_p99": _pct(step_ms, 99),
        "stages": {s: float(np.mean(v)) if v else float("nan") for s, v in stages.items()},
        "stages_p99": {s: _pct(v, 99) for s, v in stages.items()},
        "peak_mib": peak / 2**20,
        **replay,
    }


# ---- the pair bound ---------------------------------------------------------------------------
def bench_max_pairs(steps: int, bounds: tuple[int | None, ...] = (None, 10, 3)) -> dict[str, Any]:
    """ARMSE and ANLSE ms of several ``max_pairs`` on one 16x4 run's recorded scans (replay)."""
    m = generated_mission(16, 4, seed=0)
    inputs, _, truth = _fly(m, seed=2, steps=steps, noise_sigma_rad=np.deg2rad(1.0))
    rows = []
    for bound in bounds:
        pipe = Pipeline(replace(m, params=replace(m.params, max_pairs=bound)))
        est = np.full(truth.shape, np.nan)
        anlse_ms = []
        for k, inp in enumerate(inputs):
            out = pipe.step(inp)
            est[k] = out.estimates.position_m
            anlse_ms.append(out.stage_ms["anlse"])
        rows.append(
            {
                "max_pairs": bound,
                "armse_m": _armse(est, truth),
                "anlse_ms": float(np.mean(anlse_ms)),
            }
        )
    return {"mission": m.name, "steps": steps, "rows": rows}


# ---- association with clutter -----------------------------------------------------------------
def bench_clutter(
    steps: int, false_alarms: tuple[float, ...] = (0.0, 2.0, 5.0), replays: int = 3
) -> dict[str, Any]:
    """Association and fusion cost per step on paper-4uav (r0 35 km, 1 deg) with false alarms:
    each level's recorded inputs replayed ``replays`` times, each step's least time kept."""
    from gcs.mission_file import load_mission

    base = load_mission(_ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    rows = []
    for fa in false_alarms:
        m = replace(
            base,
            uavs=tuple(replace(u, r0_m=35e3, false_alarms_per_scan=fa) for u in base.uavs),
        )
        inputs, _, truth = _fly(m, seed=1, steps=steps, noise_sigma_rad=np.deg2rad(1.0))
        assoc = np.full(len(inputs), np.inf)
        fusion = np.full(len(inputs), np.inf)
        step = np.full(len(inputs), np.inf)
        est = np.full(truth.shape, np.nan)
        for _ in range(replays):
            pipe = Pipeline(m)
            for k, inp in enumerate(inputs):
                out = pipe.step(inp)
                ms = out.stage_ms
                assoc[k] = min(assoc[k], ms["association"])
                fusion[k] = min(fusion[k], ms["association"] + ms["anlse"] + ms["prediction"])
                step[k] = min(step[k], sum(ms.values()))
                est[k] = out.estimates.position_m
        n_det = [sum(int(np.size(sc.azimuth_rad)) for sc in inp.scans) for inp in inputs]
        rows.append(
            {
                "false_alarms_per_scan": fa,
                "detections_per_step": float(np.mean(n_det)),
                "association_ms_p50": _pct(assoc[1:], 50),
                "association_ms_p99": _pct(assoc[1:], 99),
                "fusion_ms_p50": _pct(fusion[1:], 50),
                "step_ms_p50": _pct(step[1:], 50),
                "step_ms_p99": _pct(step[1:], 99),
                "median_error_m": _median_error(est, truth),
            }
        )
    return {"mission": "paper-4uav, r0 35 km", "steps": steps, "replays": replays, "rows": rows}


# ---- peers --------------------------------------------------------------------------------------
def bench_peers(steps: int | None, with_peers: bool) -> tuple[dict[str, Any], dict[str, Any]]:
    """Ours and Stone Soup on the same recorded scans of paper-4uav (alpha 0.8, 1 deg, seed 1)."""
    from gcs.mission_file import load_mission
    from gcs.tools import peer_stonesoup
    from gcs.tools.closed_loop import with_alpha

    path = _ROOT / "missions" / "paper-4uav.yaml"
    m = with_alpha(load_mission(path, include_truth=True), 0.8)
    k_all = int(round(m.params.duration_s / m.params.dt_s)) + 1
    k = k_all if steps is None else min(steps, k_all)
    inputs, outputs, truth = _fly(m, seed=1, steps=k, noise_sigma_rad=np.deg2rad(1.0))
    est = np.stack([o.estimates.position_m for o in outputs])
    fusion_ms = [sum(o.stage_ms[s] for s in STAGES[:3]) for o in outputs[1:]]
    step_ms = [sum(o.stage_ms.values()) for o in outputs[1:]]
    p50 = _pct(step_ms, 50)
    ours = {
        "mission": m.name,
        "steps": k,
        "armse_m": _armse(est, truth),
        "median_error_m": _median_error(est, truth),
        "fusion_ms_p50": _pct(fusion_ms, 50),
        "step_ms_p50": p50,
        "step_ms_p99": _pct(step_ms, 99),
        "paper_step_ms": PAPER_STEP_MS,
        "paper_over_ours_4uav": PAPER_STEP_MS["4"] / p50 if p50 > 0 else None,
    }
    # paper-5uav: the step time only, for the paper's second figure
    m5 = with_alpha(load_mission(_ROOT / "missions" / "paper-5uav.yaml", include_truth=True), 0.8)
    _, out5, _ = _fly(m5, seed=1, steps=min(k, 100), noise_sigma_rad=np.deg2rad(1.0))
    p50_5 = _pct([sum(o.stage_ms.values()) for o in out5[1:]], 50)
    ours["step_ms_p50_5uav"] = p50_5
    ours["paper_over_ours_5uav"] = PAPER_STEP_MS["5"] / p50_5 if p50_5 > 0 else None

    peers: dict[str, Any] = {}
    if not with_peers:
        peers["stonesoup"] = {"not_measured": "skipped (--no-peers)"}
    elif not peer_stonesoup.available():
        peers["stonesoup"] = {"not_measured": "stonesoup not installed (pip install '.[peers]')"}
    else:
        have = np.all(np.isfinite(est), axis=-1)  # (K, N)
        first = np.where(have.any(0), np.argmax(have, axis=0), -1).astype(np.int64)
        first_est = np.stack(
            [est[f, n] if f >= 0 else np.full(3, np.nan) for n, f in enumerate(first)]
        )
        res = peer_stonesoup.run_stonesoup(inputs, first_est, first)
        peers["stonesoup"] = {
            "tracker": "EKF + GNNWith2DAssignment, CartesianToElevationBearing, constant velocity",
            "steps": k,
            "step_ms_p50": _pct(res.step_ms[1:], 50),
            "step_ms_p99": _pct(res.step_ms[1:], 99),
            "armse_m": _armse(res.estimate_m, truth),
            "median_error_m": _median_error(res.estimate_m, truth),
            "reinitiation": peer_stonesoup.REINITIATION,
            "lost_targets": _lost_targets(res.estimate_m, truth),
            "ours_lost_targets": _lost_targets(est, truth),
            "ours_fusion_ms_p50": ours["fusion_ms_p50"],
            "ours_armse_m": ours["armse_m"],
        }
    return ours, peers


LOOP_PIN_EMULATOR = True  # bench_loop: the emulator on the CPUs the daemon does not use
LOOP_CASES = ((4, 2, 20.0, 240.0), (64, 16, 5.0, 90.0))  # UAVs, targets, speedup, mission s
SIM_FLEETS = (64, 128, 240)  # UAVs (targets: a quarter); MAVLink system ids stop at 255
SIM_WINDOW_S = 6.0  # wall seconds counted per fleet, after SIM_WARMUP_S
SIM_WARMUP_S = 1.5
_TELEMETRY_HZ = 4.0  # the emulator's telemetry rate (one slice of 0.25 s)


def bench_throughput(runs: int, steps: int | None, guidance: str | None = None) -> dict[str, Any]:
    """evaluate's throughput on one core: ``runs`` closed-loop runs of paper-4uav (sigma 1 deg)
    flown one after another in this process, as one evaluate worker flies them; how much of a
    run is the pipeline and how much the emulated world (sensors, targets, kinematics).
    ``guidance`` (``paper`` / ``ring``) in place of the mission's own."""
    import math

    from gcs.mission_file import load_mission
    from gcs.tools.closed_loop import run_closed_loop

    mission = load_mission(_ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    if guidance is not None:
        mission = replace(mission, params=replace(mission.params, guidance=guidance))
    walls: list[float] = []
    pipeline_s = 0.0
    n_steps = 0
    for r in range(runs):
        t0 = time.perf_counter()
        _, timings = run_closed_loop(
            mission, seed=r, noise_sigma_rad=math.radians(1.0), steps=steps
        )
        walls.append(time.perf_counter() - t0)
        pipeline_s += sum(sum(v) for v in timings.values()) / 1e3
        n_steps += len(next(iter(timings.values()), []))
    total = float(sum(walls))
    return {
        "mission": mission.name,
        "runs": runs,
        "steps_per_run": n_steps // max(runs, 1),
        "s_per_run": total / runs,
        "runs_per_s_per_core": runs / total,
        "pipeline_share": pipeline_s / total,
        "world_and_loop_share": 1.0 - pipeline_s / total,
    }


def bench_loop(
    max_pairs: int | None = 10, pin: bool = True, guidance: str | None = None
) -> dict[str, Any]:
    """Report-to-setpoint latency of the daemon over loopback MAVLink (``standoff-gcs demo``).

    For each of :data:`LOOP_CASES` a generated mission is written as a mission file
    (:func:`~gcs.tools.scenarios.write_mission_yaml`) and flown by the daemon and the emulator
    as two processes over loopback UDP, in lockstep, at the given speedup, for the given mission
    seconds, with the ANLSE pair bound ``max_pairs`` of the pipeline cases (written into the
    file's ``algorithm.max_pairs``). From the daemon's own log (``gcs_log.npz``): latency from
    the arrival of a step's last BEARING_REPORT to the moment its last setpoint left the socket,
    p50/p99 over the steps (the pipeline's share apart), and frames per second (received + sent
    by the daemon over the flight's wall time, as ``bench/daemon_latency.py`` counts them). The
    start-up steps, before the first complete one (the daemon waits for the whole fleet to be
    heard), are left out and counted; a step that went out incomplete (a scan's frames lost on
    the loopback socket, so the gatherer waited for its timeout) is kept in p50/p99 and also
    counted, with the p50/p99 of the complete steps alone beside it. With ``pin`` and two or
    more CPUs the daemon runs on the last one (``standoff-gcs run --cpu``; ``daemon_cpu``).
    ``guidance`` (``paper`` / ``ring``) is written into the file's ``algorithm.guidance`` in
    place of the default.
    """
    import io
    import tempfile

    from gcs.daemon.phases import phase_summary
    from gcs.daemon.runner import load_gcs_log
    from gcs.tools.demo import run_demo
    from gcs.tools.scenarios import write_mission_yaml

    # the daemon on one CPU (the emulator is left to the others), like its pipeline cases
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    daemon_cpu = cpus[-1] if pin and len(cpus) >= 2 else None
    loop: dict[str, Any] = {}
    for n_uavs, n_targets, speedup, duration in LOOP_CASES:
        key = f"{n_uavs}x{n_targets}"
        with tempfile.TemporaryDirectory(prefix="standoff-bench-loop-") as tmp:
            m = generated_mission(n_uavs, n_targets, seed=0)
            m = replace(m, params=replace(m.params, max_pairs=max_pairs))
            if guidance is not None:
                m = replace(m, params=replace(m.params, guidance=guidance))
            path = write_mission_yaml(m, Path(tmp) / f"{key}.yaml")
            try:
                run_demo(
                    str(path),
                    Path(tmp) / "run",
                    speedup=speedup,
                    duration_s=duration,
                    seed=1,
                    noise_deg=1.0,
                    lockstep=True,
                    show_progress=False,
                    out=io.StringIO(),
                    gcs_args=("--cpu", str(daemon_cpu)) if daemon_cpu is not None else (),
                    # the vehicles are other machines: the emulator keeps off the daemon's CPU
                    sim_args=(
                        ("--cpus", ",".join(str(c) for c in cpus if c != daemon_cpu))
                        if daemon_cpu is not None and LOOP_PIN_EMULATOR
                        else ()
                    ),
                )
                gcs, meta = load_gcs_log(Path(tmp) / "run" / "gcs_log.npz")
            except Exception as exc:  # a failed child is reported, the bench goes on
                loop[key] = {"not_measured": f"demo failed: {str(exc).splitlines()[0]}"}
                continue
        link = meta["counters"]["link"]
        complete = np.asarray(gcs["complete"], bool)
        # start-up: the steps before the first complete one waited for the fleet to be heard
        # (the gatherer's discovery timeout); they are left out of the latency figures
        start = int(np.argmax(complete)) if complete.any() else 0
        lat_all = np.asarray(gcs["latency_s"], float) * 1e3
        lat_ms = lat_all[start:]
        pipe_ms = np.asarray(gcs["pipeline_ms"], float)[start:]
        w = np.asarray(gcs["wall_s"], float)
        wall = float(w[-1] - w[0]) * len(w) / max(len(w) - 1, 1)
        loop[key] = {
            "latency_ms_p50": _pct(lat_ms, 50),
            "latency_ms_p99": _pct(lat_ms, 99),
            "frames_per_s": (link["rx_frames"] + link["tx_frames"]) / wall if wall > 0 else None,
            "pipeline_ms_p50": _pct(pipe_ms, 50),
            "pipeline_ms_p99": _pct(pipe_ms, 99),
            "latency_ms_p50_complete_steps": _pct(lat_all[start:][complete[start:]], 50),
            "latency_ms_p99_complete_steps": _pct(lat_all[start:][complete[start:]], 99),
            "steps": int(lat_ms.size),
            "startup_steps_excluded": start,
            "startup_latency_ms_max": float(lat_all[:start].max()) if start else None,
            "incomplete_steps": int(np.count_nonzero(~complete[start:])),
            "partial_scans": int(meta["counters"].get("scans", {}).get("partial_scan", 0)),
            "speedup": speedup,
            "mission_s": duration,
            "max_pairs": max_pairs,
            "daemon_cpu": daemon_cpu,
            "guidance": m.params.guidance,
            # wall and CPU ms per phase of the latency (gcs.daemon.phases)
            "phases": phase_summary(gcs, start),
        }
    return loop


def _cpu_s(pid: int) -> float:
    """utime + stime of a process, seconds (/proc/PID/stat fields 14 and 15)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields_ = fh.read().rsplit(")", 1)[1].split()
    return (int(fields_[11]) + int(fields_[12])) / os.sysconf("SC_CLK_TCK")


def _count_frames(data: bytes, counts: dict[int, int]) -> int:
    """Count the MAVLink (v1 or v2) frames of a datagram by message id; returns the frames."""
    i, n = 0, 0
    while i < len(data):
        magic = data[i]
        if magic == 0xFD and i + 10 <= len(data):
            ln, incompat = data[i + 1], data[i + 2]
            msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            i += 12 + ln + (13 if incompat & 1 else 0)
        elif magic == 0xFE and i + 6 <= len(data):
            ln, msg_id = data[i + 1], data[i + 5]
            i += 8 + ln
        else:
            break
        counts[msg_id] = counts.get(msg_id, 0) + 1
        n += 1
    return n


def sim_capacity_probe(n_uavs: int, window_s: float = SIM_WINDOW_S) -> dict[str, Any]:
    """Run ``standoff-sim`` at speedup 1 for a generated fleet against a passive UDP sink.

    The sink (this process) only counts frames; nothing answers the vehicles, so they fly their
    mission plan at full telemetry rate (HEARTBEAT 1 Hz, GLOBAL_POSITION_INT, ATTITUDE,
    SYS_STATUS and SYSTEM_TIME at 4 Hz, a BEARING_REPORT scan each dt). Over ``window_s`` wall
    seconds after a warm-up: the emulator's CPU time (/proc utime + stime) per wall second, and
    the GLOBAL_POSITION_INT rate achieved per vehicle. It keeps up when it needs less than one
    core and every vehicle's telemetry arrives at >= 97.5% of 4 Hz on average (the window's edges
    cost up to one slice).
    """
    import select
    import socket
    import subprocess
    import sys
    import tempfile

    from gcs.tools.scenarios import write_mission_yaml

    mavlink_gpi = 33  # GLOBAL_POSITION_INT
    with tempfile.TemporaryDirectory(prefix="standoff-bench-sim-") as tmp:
        m = generated_mission(n_uavs, max(1, n_uavs // 4), seed=0)
        path = write_mission_yaml(m, Path(tmp) / "fleet.yaml")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        argv = [
            sys.executable,
            "-m",
            "sim_vehicles.cli",
            "--mission",
            str(path),
            "--gcs",
            f"udpout:127.0.0.1:{port}",
            "--speedup",
            "1",
            "--quiet",
            "--seed",
            "1",
            "--duration",
            f"{window_s + SIM_WARMUP_S + 60.0:.0f}",
        ]
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        counts: dict[int, int] = {}
        frames = 0
        try:
            t_first = None
            t_end = time.monotonic() + 60.0  # start-up limit
            cpu0 = t0 = None
            while time.monotonic() < t_end:
                ready, _, _ = select.select([sock], [], [], 0.1)
                now = time.monotonic()
                if ready:
                    data = sock.recv(65536)
                    if t_first is None:
                        t_first, t_end = now, now + SIM_WARMUP_S + window_s
                    if t0 is not None:
                        frames += _count_frames(data, counts)
                if t_first is not None and t0 is None and now >= t_first + SIM_WARMUP_S:
                    t0, cpu0 = now, _cpu_s(proc.pid)
                if proc.poll() is not None:
                    break
            if t0 is None or proc.poll() is not None:
                err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
                return {"uavs": n_uavs, "not_measured": f"emulator did not run: {err[-200:]}"}
            wall = time.monotonic() - t0
            cpu = _cpu_s(proc.pid) - float(cpu0 or 0.0)
        finally:
            proc.terminate()
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
            sock.close()
    rate = counts.get(mavlink_gpi, 0) / wall / n_uavs
    cpu_frac = cpu / wall
    return {
        "uavs": n_uavs,
        "targets": max(1, n_uavs // 4),
        "wall_s": wall,
        "cpu_frac": cpu_frac,
        "frames_per_s": frames / wall,
        "telemetry_hz_per_uav": rate,
        "keeps_up": bool(cpu_frac < 1.0 and rate >= 0.975 * _TELEMETRY_HZ),
    }


def bench_sim(fleets: tuple[int, ...] = SIM_FLEETS) -> dict[str, Any]:
    """The emulator's capacity: the largest fleet of ``fleets`` simulated in real time.

    Fleets are probed in increasing size (:func:`sim_capacity_probe`) until one does not keep
    up; the machine's other load counts against the emulator, so quote it with the figure.
    """
    rows = []
    for n in fleets:
        row = sim_capacity_probe(n)
        rows.append(row)
        if not row.get("keeps_up", False):
            break
    ok = [r["uavs"] for r in rows if r.get("keeps_up")]
    last = rows[-1]
    # one mission's fleet is capped by the MAVLink system ids (1..255); past the largest fleet,
    # the CPU per vehicle gives the capacity one core would have (an extrapolation, so labelled)
    per_uav = last.get("cpu_frac", 0.0) / last["uavs"] if last.get("keeps_up") else 0.0
    return {
        "extrapolated_uavs_per_core": int(1.0 / per_uav) if per_uav > 0 else None,
        "max_realtime_uavs": max(ok) if ok else 0,
        "limit": "largest fleet probed"
        if len(rows) == len(fleets) and rows[-1].get("keeps_up")
        else "next fleet fell behind",
        "telemetry": "HEARTBEAT 1 Hz, 4 telemetry messages at 4 Hz, a scan per dt, per vehicle",
        "rows": rows,
    }


# ---- report -------------------------------------------------------------------------------------
def _print_report(result: dict[str, Any]) -> None:
    head = f"{'case':>8} {'J':>5} {'p50 ms':>8} {'p99 ms':>8} " + " ".join(
        f"{s[:8]:>8}" for s in STAGES
    )
    cpu = result["machine"].get("pipeline_pinned_cpu")
    where = f"pinned to CPU {cpu}" if cpu is not None else "not pinned"
    print(f"pipeline step (stage columns: mean ms; {where})")
    print(head + f" {'peak MiB':>8}")
    for c in result["cases"]:
        print(
            f"{c['uavs']:>4}x{c['targets']:<3} {c['mean_sensors_per_target']:5.1f} "
            f"{c['step_ms_p50']:8.2f} {c['step_ms_p99']:8.2f} "
            + " ".join(f"{c['stages'][s]:8.2f}" for s in STAGES)
            + f" {c['peak_mib']:8.2f}"
        )
    for c in result["cases"]:
        if c.get("replays"):
            print(
                f"  {c['uavs']}x{c['targets']}, each step's least time over {c['replays']} "
                "replays of its inputs (machine noise filtered): "
                f"p50 {c['step_ms_p50_replay_min']:.2f} ms, "
                f"p99 {c['step_ms_p99_replay_min']:.2f} ms"
            )
            if c.get("step_ms_p50_replay_min_numpy") is not None:
                print(
                    "    the same replays with the numpy reference in place of the compiled "
                    f"kernels: p50 {c['step_ms_p50_replay_min_numpy']:.2f} ms, "
                    f"p99 {c['step_ms_p99_replay_min_numpy']:.2f} ms"
                )
    mp = result.get("max_pairs")
    if mp:
        print(f"\nANLSE pair bound on {mp['mission']} ({mp['steps']} steps, same scans)")
        for r in mp["rows"]:
            print(
                f"  max_pairs {r['max_pairs']!s:>5}: ARMSE {r['armse_m']:7.1f} m, "
                f"ANLSE {r['anlse_ms']:6.2f} ms"
            )
    cl = result.get("clutter")
    if cl:
        print(
            f"\nassociation with false detections, {cl['mission']} ({cl['steps']} steps, least "
            f"of {cl['replays']} replays)"
        )
        for r in cl["rows"]:
            print(
                f"  {r['false_alarms_per_scan']:g} false/scan ({r['detections_per_step']:.1f} "
                f"detections/step): association p50 {r['association_ms_p50']:.2f} ms, p99 "
                f"{r['association_ms_p99']:.2f} ms; fusion p50 {r['fusion_ms_p50']:.2f} ms; step "
                f"p50 {r['step_ms_p50']:.2f} / p99 {r['step_ms_p99']:.2f} ms; median error "
                f"{r['median_error_m']:.1f} m"
            )
    o = result["ours"]
    print(f"\nsame scans, {o['mission']} ({o['steps']} steps):")
    print(
        f"  ours      : fusion {o['fusion_ms_p50']:7.2f} ms/step p50, ARMSE {o['armse_m']:7.1f} m"
    )
    for name, p in result["peers"].items():
        if "not_measured" in p:
            print(f"  {name:<10}: {p['not_measured']}")
        else:
            print(
                f"  {name:<10}: fusion {p['step_ms_p50']:7.2f} ms/step p50, "
                f"ARMSE {p['armse_m']:7.1f} m, median {p['median_error_m']:6.1f} m, "
                f"lost targets {p['lost_targets']} (ours {p['ours_lost_targets']}); "
                f"re-initiation: {p['reinitiation']}"
            )
    print(
        f"  whole step p50 {o['step_ms_p50']:.2f} ms (4 UAVs), {o['step_ms_p50_5uav']:.2f} ms "
        f"(5 UAVs); paper (MATLAB) 197 / 283 ms: x{o['paper_over_ours_4uav']:.0f} / "
        f"x{o['paper_over_ours_5uav']:.0f}"
    )
    tp = result["throughput"]
    print(
        f"\nevaluate throughput, one core: {tp['runs_per_s_per_core']:.3f} runs/s "
        f"({tp['s_per_run']:.2f} s per {tp['steps_per_run']}-step run of {tp['mission']}; "
        f"pipeline {100 * tp['pipeline_share']:.0f}%, world and loop "
        f"{100 * tp['world_and_loop_share']:.0f}%)"
    )
    loop = result["loop"]
    print("\nloop (daemon over loopback MAVLink, lockstep): report-to-setpoint latency")
    if "not_measured" in loop:
        print(f"  {loop['not_measured']}")
    for key, v in loop.items():
        if key == "not_measured":
            continue
        if "not_measured" in v:
            print(f"  {key:>6}: {v['not_measured']}")
            continue
        print(
            f"  {key:>6}: p50 {v['latency_ms_p50']:7.2f} ms, p99 {v['latency_ms_p99']:7.2f} ms "
            f"(pipeline p50 {v['pipeline_ms_p50']:.2f} ms), {v['frames_per_s']:8.0f} frames/s, "
            f"{v['steps']} steps at {v['speedup']:g}x; {v['incomplete_steps']} incomplete "
            f"(complete steps: p99 {v['latency_ms_p99_complete_steps']:.2f} ms), "
            f"{v['startup_steps_excluded']} start-up steps left out"
        )
    sim = result["sim"]
    print("\nsim (standoff-sim at speedup 1, full telemetry rate, passive sink)")
    if "not_measured" in sim:
        print(f"  {sim['not_measured']}")
    else:
        for r in sim["rows"]:
            if "not_measured" in r:
                print(f"  {r['uavs']:>4} UAVs: {r['not_measured']}")
                continue
            print(
                f"  {r['uavs']:>4} UAVs: CPU {100 * r['cpu_frac']:5.1f}% of a core, telemetry "
                f"{r['telemetry_hz_per_uav']:4.2f} Hz/UAV, {r['frames_per_s']:7.0f} frames/s: "
                f"{'keeps up' if r['keeps_up'] else 'falls behind'}"
            )
        print(f"  real-time capacity: {sim['max_realtime_uavs']} UAVs ({sim['limit']})")
        if sim.get("extrapolated_uavs_per_core"):
            print(
                f"  (CPU per vehicle extrapolated to one core: ~{sim['extrapolated_uavs_per_core']}"
                " UAVs; one MAVLink network holds 255 systems at most)"
            )


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    steps = QUICK_STEPS if args.quick else FULL_STEPS
    with pinned_cpu(not args.no_pin) as cpu:
        cases = [
            bench_case(s, n, steps[s], args.max_pairs, REPLAYS.get(s, 0), args.guidance)
            for s, n in CASES
        ]
        max_pairs = bench_max_pairs(6 if args.quick else 120)
        clutter = bench_clutter(6 if args.quick else 200)
        ours, peers = bench_peers(12 if args.quick else None, not args.no_peers)
        throughput = bench_throughput(1, 40) if args.quick else bench_throughput(3, None)
    if args.quick:
        why = "skipped in --quick (daemon and emulator runs take tens of seconds); run `bench`"
        loop: dict[str, Any] = {"not_measured": why}
        sim: dict[str, Any] = {"not_measured": why}
    else:
        loop, sim = bench_loop(args.max_pairs, pin=not args.no_pin), bench_sim()
    result: dict[str, Any] = {
        "cases": cases,
        "max_pairs": max_pairs,
        "clutter": clutter,
        "peers": peers,
        "ours": ours,
        "throughput": throughput,
        "loop": loop,
        "sim": sim,
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "cpus": os.cpu_count(),
            "load_avg_1m": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "pipeline_pinned_cpu": cpu,
        },
        "quick": bool(args.quick),
    }
    result["wall_s"] = time.perf_counter() - t0
    _print_report(result)
    print(
        f"\nbench wall time {result['wall_s']:.1f} s (load avg {result['machine']['load_avg_1m']})"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2, default=_json_default) + "\n")
    if args.plot:
        from gcs.plot import plot_bench

        plot_bench(cases, args.plot, P99_TARGET_MS, title="standoff-gcs bench: pipeline step")
        print(f"plot: {args.plot}")
    return 0


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x)}")
