"""``standoff-gcs bench``: pipeline speed at fleet scale, beside Stone Soup and the paper.

Sections of the report (and of the JSON written with ``--json OUT``):

- ``cases``: generated missions (:mod:`gcs.tools.scenarios`) of 4x2, 16x4, 64x16 and 256x64
  UAVs x targets flown in closed loop with the emulator's world; each pipeline step is timed per
  stage (``StepOutput.stage_ms``; the world's own time is not counted) after one warm-up step:
  step p50/p99, mean ms per stage, and the peak Python/numpy heap of a step (tracemalloc, on
  extra steps run after the timed ones so that tracing does not slow the timed steps). The cases
  run with ANLSE ``max_pairs`` = ``--max-pairs`` (default 10, the bound on C(J, 2)).
- ``max_pairs``: what that bound costs: the scans of one 16x4 closed-loop run are replayed
  through pipelines with max_pairs None (all pairs), 10 and 3; ARMSE and ANLSE time of each on
  the identical measurements.
- ``peers`` / ``ours``: ``missions/paper-4uav.yaml`` (alpha 0.8, 1 deg noise, seed 1) in closed
  loop; its recorded scans are then fed to the Stone Soup tracker of
  :mod:`gcs.tools.peer_stonesoup`, started from our first ANLSE estimates. ARMSE (mean over
  targets of the per-target 3-D RMSE, over the steps each method has an estimate) and ms per
  step of fusion, for both; plus our whole-step p50 against the paper's MATLAB figures
  (0.197 s per step for 4 UAVs, 0.283 s for 5).
- ``loop`` / ``sim``: the daemon's report-to-setpoint latency and the emulator's capacity, when
  their instrumentation exists (``bench/daemon_latency.py``); otherwise a "not measured" reason.

No figure here is asserted by the test suite; timings depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.mission import Mission
from gcs.pipeline.pipeline import STAGES, Pipeline
from gcs.tools.scenarios import generated_mission
from gcs.types import StepInput, StepOutput

CASES = ((4, 2), (16, 4), (64, 16), (256, 64))
FULL_STEPS = {4: 200, 16: 80, 64: 30, 256: 10}  # timed steps per case (by UAV count)
QUICK_STEPS = {4: 4, 16: 3, 64: 2, 256: 1}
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
    p.add_argument("--max-pairs", type=int, default=10, help="ANLSE pair bound of the cases")
    p.add_argument("--no-peers", action="store_true", help="skip the Stone Soup comparison")
    p.set_defaults(func=run)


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


def _pct(x: list[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(x, float), q)) if len(x) else float("nan")


# ---- pipeline cases ---------------------------------------------------------------------------
def bench_case(n_uavs: int, n_targets: int, steps: int, max_pairs: int | None) -> dict[str, Any]:
    """Time ``steps`` closed-loop pipeline steps (after one warm-up) of a generated mission."""
    from sim_vehicles.world import World

    m = generated_mission(n_uavs, n_targets, seed=0)
    m = replace(m, params=replace(m.params, max_pairs=max_pairs))
    world = World(m, seed=1, noise_sigma_rad=np.deg2rad(1.0))
    pipe = Pipeline(m)
    step_ms: list[float] = []
    stages: dict[str, list[float]] = {s: [] for s in STAGES}
    n_sensors: list[float] = []
    mem_steps = 1
    peak = 0
    for k in range(steps + 1 + mem_steps):
        inp = world.observe()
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
    return {
        "uavs": n_uavs,
        "targets": n_targets,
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
            "ours_fusion_ms_p50": ours["fusion_ms_p50"],
            "ours_armse_m": ours["armse_m"],
        }
    return ours, peers


def bench_loop() -> tuple[dict[str, Any], dict[str, Any]]:
    """Loop and emulator figures: not measured by this command yet (see the reasons)."""
    script = _ROOT / "bench" / "daemon_latency.py"
    if script.exists():
        loop = (
            "not measured here: bench/daemon_latency.py (daemon + emulator over loopback UDP, "
            "from a mission file) exists but is not wired into this command, and there is no "
            "64x16 mission file for it; run it directly for the 4x2 latency"
        )
    else:
        loop = "not measured: no daemon latency instrumentation (bench/daemon_latency.py) yet"
    sim = "not measured: no emulator capacity (vehicles in real time on one core) probe yet"
    return {"not_measured": loop}, {"not_measured": sim}


# ---- report -------------------------------------------------------------------------------------
def _print_report(result: dict[str, Any]) -> None:
    head = f"{'case':>8} {'J':>5} {'p50 ms':>8} {'p99 ms':>8} " + " ".join(
        f"{s[:8]:>8}" for s in STAGES
    )
    print("pipeline step (stage columns: mean ms)")
    print(head + f" {'peak MiB':>8}")
    for c in result["cases"]:
        print(
            f"{c['uavs']:>4}x{c['targets']:<3} {c['mean_sensors_per_target']:5.1f} "
            f"{c['step_ms_p50']:8.2f} {c['step_ms_p99']:8.2f} "
            + " ".join(f"{c['stages'][s]:8.2f}" for s in STAGES)
            + f" {c['peak_mib']:8.2f}"
        )
    mp = result.get("max_pairs")
    if mp:
        print(f"\nANLSE pair bound on {mp['mission']} ({mp['steps']} steps, same scans)")
        for r in mp["rows"]:
            print(
                f"  max_pairs {r['max_pairs']!s:>5}: ARMSE {r['armse_m']:7.1f} m, "
                f"ANLSE {r['anlse_ms']:6.2f} ms"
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
                f"ARMSE {p['armse_m']:7.1f} m, median {p['median_error_m']:6.1f} m"
            )
    print(
        f"  whole step p50 {o['step_ms_p50']:.2f} ms (4 UAVs), {o['step_ms_p50_5uav']:.2f} ms "
        f"(5 UAVs); paper (MATLAB) 197 / 283 ms: x{o['paper_over_ours_4uav']:.0f} / "
        f"x{o['paper_over_ours_5uav']:.0f}"
    )
    for key in ("loop", "sim"):
        v = result[key]
        print(f"{key}: {v.get('not_measured', json.dumps(v))}")


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    steps = QUICK_STEPS if args.quick else FULL_STEPS
    cases = [bench_case(s, n, steps[s], args.max_pairs) for s, n in CASES]
    max_pairs = bench_max_pairs(6 if args.quick else 120)
    ours, peers = bench_peers(12 if args.quick else None, not args.no_peers)
    loop, sim = bench_loop()
    result = {
        "cases": cases,
        "max_pairs": max_pairs,
        "peers": peers,
        "ours": ours,
        "loop": loop,
        "sim": sim,
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "cpus": os.cpu_count(),
            "load_avg_1m": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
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
    return 0


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x)}")
