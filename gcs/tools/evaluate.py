"""``standoff-gcs evaluate``: the Monte Carlo grid of the paper's Sec. IV-C (Tables 3-4).

For each cell (noise level sigma in degrees, trade-off alpha) the offline closed loop
(:func:`gcs.tools.closed_loop.run_closed_loop`) is flown ``runs`` times and the per-run metrics
(:func:`gcs.metrics.run_metrics`) are pooled into one table row (:func:`gcs.metrics.aggregate`).

Conventions:

* Run r of every cell uses the seed ``seed * 100003 + r``. The world draws sensor noise,
  detections and report shuffling from separate streams and the targets' motion is
  deterministic, so run r of every cell sees the same target motion; in particular the
  estimated-trajectory run r and the true-trajectory run r of the same alpha pair up.
* Noise level 0 is the paper's "true trajectories": the pipeline is fed the true target states
  (sensor noise set to 0). ARMSE and the CRB are meaningless there and written as null.
* TTLR of a cell (noise > 0, alpha) = mean path length of its runs / mean path length of the
  true-trajectory runs at the same alpha and seeds (:func:`gcs.metrics.ttlr`, default
  convention). Those reference runs are flown whenever some row needs them, even when noise 0
  is not in the grid, and each (alpha, seed) only once. The noise-0 row's TTLR is computed
  against itself (1 by definition).
* The CRB column is the per-scan Cramer-Rao bound (:func:`gcs.crb.crb_for_log`) with
  sigma_az = sigma_el = the cell's noise level, averaged over runs like ARMSE.
* ``--r0-km`` and ``--false-alarms`` override every UAV's sensor (detection range of eq. 12,
  Poisson mean of false detections per scan) before the grid is flown (:func:`with_sensor`).
* Runs are spread over worker processes or a Dask cluster (:mod:`gcs.tools.grid_runner`); each
  task is one run and returns only its metrics dict and a small timing summary. Results are
  sorted by run index before pooling, so the numbers do not depend on the backend or the number
  of workers (step timings, being wall-clock measurements, do). With ``--json OUT`` every
  finished run is also kept in ``OUT.runs.jsonl``; ``--resume`` flies only the missing runs.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.metrics import aggregate, jsonable, run_metrics
from gcs.mission import Mission, with_wind
from gcs.mission_file import MissionError, load_mission
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.response import ResponseLearner
from gcs.tools.closed_loop import run_closed_loop, with_alpha
from gcs.tools.grid_runner import (
    RunJournal,
    grid_fingerprint,
    journal_path,
    run_tasks,
    task_key,
)

SEED_STRIDE = 100003  # run r of the grid with seed S uses S * SEED_STRIDE + r

ProgressFn = Callable[[int, int], None]  # (runs done, runs in total)

log = logging.getLogger(__name__)


def with_sensor(
    mission: Mission, r0_km: float | None = None, false_alarms: float | None = None
) -> Mission:
    """The mission with every UAV's r0 (km) and/or false alarms per scan replaced (None: kept)."""
    kw: dict[str, Any] = {}
    if r0_km is not None:
        if not (math.isfinite(r0_km) and r0_km > 0):
            raise ValueError(f"--r0-km: {r0_km:g} is not allowed, expected a number > 0")
        kw["r0_m"] = float(r0_km) * 1000.0
    if false_alarms is not None:
        if not (math.isfinite(false_alarms) and false_alarms >= 0):
            raise ValueError(f"--false-alarms: {false_alarms:g} is not allowed, expected >= 0")
        kw["false_alarms_per_scan"] = float(false_alarms)
    if not kw:
        return mission
    return replace(mission, uavs=tuple(replace(u, **kw) for u in mission.uavs))


def run_seed(seed: int, run: int) -> int:
    """The world seed of Monte Carlo run ``run`` of a grid with seed ``seed``."""
    return int(seed) * SEED_STRIDE + int(run)


# ---- one run (in a worker process) ----------------------------------------------------------


@dataclass(frozen=True)
class _Task:
    kind: str  # "est" (estimated trajectories) or "true" (true trajectories)
    noise_deg: float  # 0 for "true"
    alpha: float
    run: int
    seed: int
    airframe: str = "kinematic"  # the world's airframe (sim_vehicles.airframe.AIRFRAMES)
    learn_response: bool = True  # the pipeline learns each UAV's response


def _step_totals_ms(timings: dict[str, list[float]]) -> list[float]:
    """Per-step pipeline time (ms): the sum over the stages of each step."""
    if not timings:
        return []
    arr = np.asarray([v for v in timings.values()], float)
    return [float(x) for x in arr.sum(axis=0)]


def _fly(mission: Mission, task: _Task, steps: int | None) -> dict[str, Any]:
    """One closed-loop run; returns its metrics and per-step times, never the RunLog."""
    m = with_alpha(mission, task.alpha)
    kw: dict[str, Any] = {
        "steps": steps,
        "airframe": task.airframe,
        "pipeline": Pipeline(m, response=ResponseLearner.from_mission(m, task.learn_response)),
    }
    if task.kind == "true":
        log, timings = run_closed_loop(
            m, task.seed, noise_sigma_rad=0.0, true_trajectories=True, **kw
        )
        metrics = run_metrics(log)
    else:
        sigma = math.radians(task.noise_deg)
        log, timings = run_closed_loop(m, task.seed, noise_sigma_rad=sigma, **kw)
        metrics = run_metrics(log, sigma, sigma)
    return {"metrics": metrics, "step_ms": _step_totals_ms(timings)}


# ---- the grid ---------------------------------------------------------------------------------


def _check_grid(
    noises_deg: Sequence[float], alphas: Sequence[float], runs: int, workers: int | None
) -> tuple[list[float], list[float]]:
    noises = [float(x) for x in noises_deg]
    als = [float(a) for a in alphas]
    if not noises:
        raise ValueError("--noise-deg: no noise level given, expected e.g. 0,0.5,1,2")
    if not als:
        raise ValueError("--alpha: no alpha given, expected e.g. 1,0.9,0.8")
    for x in noises:
        if not math.isfinite(x) or x < 0:
            raise ValueError(f"--noise-deg: {x:g} is not allowed, expected finite values >= 0")
    for a in als:
        if not (math.isfinite(a) and 0.0 < a <= 1.0):
            raise ValueError(f"--alpha: {a:g} is outside (0, 1]")
    if int(runs) < 1:
        raise ValueError(f"--runs: {runs} is not allowed, expected an integer >= 1")
    if workers is not None and int(workers) < 1:
        raise ValueError(f"--workers: {workers} is not allowed, expected an integer >= 1")
    # dedupe, keep the order given (rows are grouped by noise, then alpha, in that order)
    return list(dict.fromkeys(noises)), list(dict.fromkeys(als))


def _percentiles(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    p50, p99 = np.percentile(np.asarray(values, float), [50.0, 99.0])
    return float(p50), float(p99)


def evaluate_grid(
    mission_path_or_mission: str | os.PathLike[str] | Mission,
    noises_deg: Sequence[float],
    alphas: Sequence[float],
    runs: int,
    seed: int,
    workers: int | None = None,
    steps: int | None = None,
    progress: ProgressFn | None = None,
    airframe: str = "kinematic",
    learn_response: bool = True,
    *,
    scheduler: str | None = None,
    journal: str | os.PathLike[str] | None = None,
    resume: bool = False,
    guidance: str | None = None,
    bound_cell_m: float | None = None,
) -> dict[str, Any]:
    """Fly the Monte Carlo grid and pool it into table rows (strict-JSON friendly dict).

    Args:
        mission_path_or_mission: a mission YAML path (loaded with its truth section) or a
            :class:`Mission` that has ``truth``.
        noises_deg: noise levels sigma (deg) applied to every sensor's azimuth and elevation;
            0 means true trajectories.
        alphas: trade-off values, each in (0, 1].
        runs: Monte Carlo runs per cell (>= 1).
        seed: grid seed; run r uses :func:`run_seed` (seed, r).
        workers: worker processes (default ``os.cpu_count()``); 1 runs in this process.
        steps: fly only this many steps per run (quick runs; None: the whole mission).
        progress: called as ``progress(done, total)`` at start and after each finished run.
        airframe: the offline world's airframe, ``kinematic`` or ``arduplane``
            (:mod:`sim_vehicles.airframe`).
        learn_response: the pipeline learns each UAV's heading and speed response
            (:mod:`gcs.pipeline.response`); False plans with the mission's constants.
        scheduler: fly the runs on a Dask cluster: ``"local"`` starts a LocalCluster of
            ``workers`` processes, anything else is a scheduler address (``tcp://HOST:PORT``).
            The numbers are the same as with ``workers`` (see :mod:`gcs.tools.grid_runner`).
        journal: keep each finished run in this JSON-lines file (:class:`RunJournal`).
        resume: take the runs already in ``journal`` and fly only the missing ones.
        guidance: ``paper`` or ``ring`` in place of the mission's ``algorithm.guidance``.
        bound_cell_m: also compute the dynamic-programme bound (:mod:`gcs.tools.bound`) on a
            grid of this cell, per alpha, with the allocation of the true-states run 0; each
            row then carries ``bound`` and ``bound_gap`` (how far each metric is from it).

    Returns:
        ``{"mission", "seed", "runs", "steps", "workers", "wall_s", "step_ms_p50",
        "step_ms_p99", "rows": [...]}``; each row is :func:`gcs.metrics.aggregate`'s dict plus
        ``step_ms_p50`` / ``step_ms_p99`` (pipeline time per step over the cell's runs, ms),
        ordered by noise then alpha as given. NaN is written as None.

    Raises:
        ValueError: a bad grid argument (negative noise, alpha outside (0, 1], runs < 1, ...).
        MissionError: the mission file is bad or lacks the truth section.
    """
    noises, als = _check_grid(noises_deg, alphas, runs, workers)
    runs = int(runs)
    if steps is not None and int(steps) < 1:
        raise ValueError(f"--steps: {steps} is not allowed, expected an integer >= 1")
    if isinstance(mission_path_or_mission, Mission):
        mission = mission_path_or_mission
    else:
        mission = load_mission(Path(os.fspath(mission_path_or_mission)), include_truth=True)
    if mission.truth is None:
        raise MissionError(
            mission.name, "truth", "missing, the evaluator needs the targets' motion"
        )
    if guidance is not None:
        if guidance not in ("paper", "ring"):
            raise ValueError(f"--guidance: {guidance!r}, expected paper or ring")
        mission = replace(mission, params=replace(mission.params, guidance=guidance))
    n_workers = int(workers) if workers is not None else (os.cpu_count() or 1)

    # Tasks: every estimated cell, plus the true-trajectory reference of each alpha, once.
    tasks: list[_Task] = []
    for a in als:
        for r in range(runs):
            tasks.append(_Task("true", 0.0, a, r, run_seed(seed, r), airframe, learn_response))
    for x in noises:
        if x == 0.0:
            continue
        for a in als:
            for r in range(runs):
                tasks.append(_Task("est", x, a, r, run_seed(seed, r), airframe, learn_response))

    results: dict[_Task, dict[str, Any]] = {}
    total = len(tasks)
    book = None
    if journal is not None:
        book = RunJournal(journal, grid_fingerprint(mission, steps), resume)
        results = {t: book.done[task_key(t)] for t in tasks if task_key(t) in book.done}
    # the longest runs first (estimated trajectories fly the whole pipeline, the true-trajectory
    # runs skip fusion), so that the workers finish together; results are keyed by task, so
    # the order changes no number
    todo = [t for t in tasks if t not in results and t.kind == "est"]
    todo += [t for t in tasks if t not in results and t.kind != "est"]
    t0 = time.perf_counter()
    if progress is not None:
        progress(len(results), total)
    try:
        for task, one in run_tasks(
            _fly, mission, todo, steps, workers=n_workers, scheduler=scheduler
        ):
            one = json.loads(json.dumps(jsonable(one)))  # as a resumed run reads it back
            results[task] = one
            if book is not None:
                book.record(task, one)
            if progress is not None:
                progress(len(results), total)
    finally:
        if book is not None:
            book.close()
    wall_s = time.perf_counter() - t0

    def cell(kind: str, x: float, a: float) -> list[dict[str, Any]]:
        sel = [t for t in results if t.kind == kind and t.noise_deg == x and t.alpha == a]
        return [results[t] for t in sorted(sel, key=lambda t: t.run)]

    bounds: dict[float, dict[str, Any]] = {}
    if bound_cell_m is not None:
        from gcs.tools.bound import compute_bound, true_states_run

        for a in als:
            m_a = with_alpha(mission, a)
            bounds[a] = compute_bound(
                m_a, true_states_run(m_a, run_seed(seed, 0), steps), bound_cell_m
            ).as_dict()

    rows: list[dict[str, Any]] = []
    for x in noises:
        for a in als:
            true_res = cell("true", 0.0, a)
            true_rows = [res_["metrics"] for res_ in true_res]
            if x == 0.0:
                res = true_res
                row = aggregate(true_rows, true_rows, noise_deg=x, alpha=a)
                for key in (
                    "armse_m",
                    "armse_median_m",
                    "armse_p95_m",
                    "crb_m",
                    "crb_median_m",
                    "pcrb_m",
                    "pcrb_median_m",
                ):
                    row[key] = [None] * mission.n_targets
            else:
                res = cell("est", x, a)
                est_rows = [res_["metrics"] for res_ in res]
                row = aggregate(est_rows, true_rows, noise_deg=x, alpha=a)
            row["step_ms_p50"], row["step_ms_p99"] = _percentiles(
                [v for res_ in res for v in res_["step_ms"]]
            )
            if a in bounds:
                row["bound"] = bounds[a]
                row["bound_gap"] = bound_gap(row, bounds[a])
            rows.append(row)
    # overall timing: every run flown once (the reference runs included)
    all_ms = [v for t in tasks for v in results[t]["step_ms"]]
    p50, p99 = _percentiles(all_ms)
    out = {
        "mission": mission.name,
        "seed": int(seed),
        "runs": runs,
        "steps": None if steps is None else int(steps),
        "workers": n_workers,
        "airframe": airframe,
        "learn_response": bool(learn_response),
        "wind_mps": mission.wind.speed_mps,
        "wind_from_deg": mission.wind.from_deg,
        "wind_aware": bool(mission.params.wind_aware),
        "scheduler": scheduler,
        "runs_flown": len(todo),
        "runs_resumed": total - len(todo),
        "noise_deg": noises,
        "alpha": als,
        "guidance": mission.params.guidance,
        "wall_s": wall_s,
        "step_ms_p50": p50,
        "step_ms_p99": p99,
        "rows": rows,
    }
    return dict(jsonable(out))


def bound_gap(row: dict[str, Any], bound: dict[str, Any]) -> dict[str, Any]:
    """How far a row's metrics are from the bound (>= 0 up to the bound's relaxation): PTTR
    bound - PTTR; |d - R_sf| - its floor; ASD - its floor; AASD - its floor."""

    def gap(value: Any, ref: Any, sign: float) -> float | None:
        if value is None or ref is None:
            return None
        return float(sign * (float(value) - float(ref)))

    return {
        "pttr": gap(row.get("pttr"), bound.get("pttr"), -1.0),
        "standoff_error_m": gap(row.get("standoff_error_m"), bound.get("standoff_error_m"), 1.0),
        "asd_m": gap(row.get("asd_m"), bound.get("asd_floor_m"), 1.0),
        "aasd_rad": gap(row.get("aasd_rad"), bound.get("aasd_rad"), 1.0),
    }


# ---- the table --------------------------------------------------------------------------------


def _f(x: Any, fmt: str) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "-"
    return format(x, fmt)


def table_columns(n_targets: int) -> list[str]:
    """Headers of the Table-3-shaped table (distances in metres)."""
    return (
        ["Noise (deg)", "alpha"]
        + [f"ARMSE {i + 1} (m)" for i in range(n_targets)]
        + [f"med/p95 {i + 1} (m)" for i in range(n_targets)]
        + [f"CRB {i + 1} (m)" for i in range(n_targets)]
        + [f"PCRB {i + 1} (m)" for i in range(n_targets)]
        + [f"lost s {i + 1}" for i in range(n_targets)]
        + ["avail", "perm lost", "swaps"]
        + [
            "TTLR",
            "ASD (m)",
            "|d-R| (m)",
            "AASD (rad)",
            "AASD stn",
            "PTTR",
            "incursions",
            "steps>G_TH",
            "min sep (m)",
            "min hsep (m)",
            "min clear (m)",
            "step ms p50/p99",
        ]
    )


def table_rows(result: dict[str, Any]) -> list[list[str]]:
    """The rows of the table as strings; the noise label only on the first row of its group."""
    out: list[list[str]] = []
    prev_noise: Any = object()
    for row in result["rows"]:
        n_t = len(row["armse_m"] or [])
        armse = row["armse_m"] or [None] * n_t
        crb = row["crb_m"] or [None] * n_t
        pcrb = row.get("pcrb_m") or [None] * n_t
        med = row.get("armse_median_m") or [None] * n_t
        p95 = row.get("armse_p95_m") or [None] * n_t
        lost = row.get("track_lost_s") or [None] * n_t
        avail = row.get("availability") or []
        av = [a for a in avail if a is not None]
        noise = row["noise_deg"]
        label = _f(noise, "g") if noise != prev_noise else ""
        prev_noise = noise
        out.append(
            [label, _f(row["alpha"], "g")]
            + [_f(v, ".1f") for v in armse]
            + [f"{_f(a, '.1f')}/{_f(b, '.0f')}" for a, b in zip(med, p95, strict=True)]
            + [_f(v, ".1f") for v in crb]
            + [_f(v, ".1f") for v in pcrb]
            + [_f(v, ".0f") for v in lost]
            + [
                _f(min(av), ".3f") if av else "-",
                f"{row.get('permanent_losses', '-')} ({row.get('lost_runs', '-')} runs)",
                str(row.get("identity_swaps", "-")),
            ]
            + [
                _f(row["ttlr"], ".3f"),
                _f(row["asd_m"], ".0f"),
                _f(row.get("standoff_error_m"), ".0f"),
                _f(row["aasd_rad"], ".3f"),
                _f(row.get("aasd_on_station_rad"), ".3f"),
                _f(row["pttr"], ".3f"),
                str(row["hard_threat_incursions"]),
                str(row["steps_above_gth"]),
                _f(row["min_separation_m"], ".0f"),
                _f(row.get("min_horizontal_separation_m"), ".0f"),
                _f(row.get("min_hard_clearance_m"), ".0f"),
                f"{_f(row['step_ms_p50'], '.2f')}/{_f(row['step_ms_p99'], '.2f')}",
            ]
        )
    return out


def format_plain_table(result: dict[str, Any]) -> str:
    """The table as plain, right-aligned text (for pipes and logs)."""
    n_t = len(result["rows"][0]["armse_m"] or []) if result["rows"] else 0
    head = table_columns(n_t)
    body = table_rows(result)
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    prev = None
    for r in body:
        if r[0] and prev is not None:
            lines.append("")  # blank line between noise groups
        prev = r[0] or prev
        lines.append("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))
    return "\n".join(lines)


def _title(result: dict[str, Any]) -> str:
    steps = "" if result.get("steps") is None else f", {result['steps']} steps"
    af = result.get("airframe", "kinematic")
    learn = "" if result.get("learn_response", True) else ", response learning off"
    wind = ""
    if result.get("wind_mps"):
        aware = "" if result.get("wind_aware", True) else ", wind-awareness off"
        wind = f", wind {result['wind_mps']:g} m/s from {result['wind_from_deg']:g} deg{aware}"
    return (
        f"{result['mission']}: {result['runs']} runs per cell, seed {result['seed']}{steps}, "
        f"airframe {af}{learn}{wind} "
        "(ARMSE, CRB, ASD, min sep in metres; paper Table 3 prints km)"
    )


def bound_lines(result: dict[str, Any]) -> list[str]:
    """One line per row that has a bound: the bound and each metric's distance to it."""
    out = []
    for row in result["rows"]:
        b, g = row.get("bound"), row.get("bound_gap")
        if not b or not g:
            continue
        out.append(
            f"noise {_f(row['noise_deg'], 'g')} alpha {_f(row['alpha'], 'g')}: "
            f"PTTR {_f(row['pttr'], '.3f')} <= bound {_f(b['pttr'], '.3f')} "
            f"(gap {_f(g['pttr'], '.3f')}); |d-R| {_f(row.get('standoff_error_m'), '.0f')} m >= "
            f"{_f(b['standoff_error_m'], '.0f')} (gap {_f(g['standoff_error_m'], '.0f')}); "
            f"ASD {_f(row['asd_m'], '.0f')} m, floor {_f(b['asd_floor_m'], '.0f')} "
            f"(gap {_f(g['asd_m'], '.0f')}); AASD {_f(row['aasd_rad'], '.3f')} >= "
            f"{_f(b['aasd_rad'], '.3f')} (gap {_f(g['aasd_rad'], '.3f')})"
        )
    return out


def _summary(result: dict[str, Any]) -> str:
    return (
        f"wall time {result['wall_s']:.1f} s for {result['runs_flown']} runs on "
        f"{result['workers']} worker(s); pipeline step time p50 "
        f"{_f(result['step_ms_p50'], '.2f')} ms, p99 {_f(result['step_ms_p99'], '.2f')} ms"
    )


def print_result(result: dict[str, Any], tty: bool) -> None:
    if tty:
        from rich.console import Console
        from rich.table import Table

        n_t = len(result["rows"][0]["armse_m"] or []) if result["rows"] else 0
        table = Table(title=_title(result))
        for i, h in enumerate(table_columns(n_t)):
            table.add_column(h, justify="right", style="bold" if i < 2 else None)
        prev = None
        for r in table_rows(result):
            if r[0] and prev is not None:
                table.add_section()
            prev = r[0] or prev
            table.add_row(*r)
        console = Console()
        console.print(table)
        for line in bound_lines(result):
            console.print(line, highlight=False)
        console.print(_summary(result), highlight=False)
    else:
        print(_title(result))
        print(format_plain_table(result))
        for line in bound_lines(result):
            print(line)
        print(_summary(result))


# ---- CLI --------------------------------------------------------------------------------------


def parse_float_list(text: str, option: str) -> list[float]:
    """``"0,0.5,1"`` -> [0.0, 0.5, 1.0]; ValueError with a one-line message otherwise."""
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(p == "" for p in parts):
        raise ValueError(f"{option}: {text!r} is not a comma-separated list of numbers")
    out = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise ValueError(
                f"{option}: {p!r} in {text!r} is not a number, expected e.g. 0,0.5,1"
            ) from None
        if not math.isfinite(v):
            raise ValueError(f"{option}: {p!r} is not a finite number")
        out.append(v)
    return out


def _parse_int(text: str, option: str) -> int:
    try:
        return int(str(text).strip())
    except ValueError:
        raise ValueError(f"{option}: {text!r} is not an integer") from None


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="Monte Carlo grid over noise levels and alpha (paper Tables 3-4)",
        description=(
            "Fly the offline closed loop N times per (noise, alpha) cell and print a table "
            "shaped like the paper's Table 3 (distances in metres). Noise 0 = true "
            "trajectories; TTLR uses the true-trajectory runs with the same alpha and seeds."
        ),
    )
    p.add_argument("--mission", required=True, help="mission YAML file (with its truth section)")
    p.add_argument("--runs", default="50", help="Monte Carlo runs per cell (default 50)")
    p.add_argument(
        "--noise-deg", default="0,0.5,1,2", help="noise levels in deg (default 0,0.5,1,2)"
    )
    p.add_argument("--alpha", default="1,0.9,0.8", help="alpha values in (0,1] (default 1,0.9,0.8)")
    p.add_argument("--seed", default="1", help="grid seed (default 1)")
    p.add_argument("--workers", default=None, help="worker processes (default: all CPUs)")
    p.add_argument("--steps", default=None, help="fly only this many steps per run (quick runs)")
    p.add_argument("--r0-km", default=None, help="override every sensor's r0 (km, eq. 12)")
    p.add_argument(
        "--false-alarms", default=None, help="override every sensor's false alarms per scan"
    )
    p.add_argument(
        "--airframe",
        choices=("kinematic", "arduplane", "jsbsim"),
        default="kinematic",
        help="the offline world's UAV response (default kinematic; see sim_vehicles.airframe)",
    )
    p.add_argument(
        "--response-learning",
        choices=("on", "off"),
        default="on",
        help="learn each UAV's heading/speed response in flight (off: trust the mission's "
        "constants; default on)",
    )
    p.add_argument(
        "--wind-mps", type=float, default=None, help="steady wind speed (m/s; default: mission's)"
    )
    p.add_argument(
        "--wind-from-deg",
        type=float,
        default=None,
        help="compass direction the wind blows FROM (deg; default: the mission's)",
    )
    p.add_argument(
        "--wind-aware",
        choices=("on", "off"),
        default=None,
        help="estimate the wind and fly the guidance through it (default: the mission's "
        "algorithm.wind_aware, true); off plans in still air",
    )
    p.add_argument("--json", default=None, metavar="OUT", help="write the result as JSON here")
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="fly the runs on a Dask cluster: 'local' starts one with --workers processes, "
        "else a scheduler address such as tcp://scheduler:8786",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="with --json OUT: keep the runs already in OUT.runs.jsonl, fly only the rest",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--guidance", choices=("paper", "ring"), default=None, help="override algorithm.guidance"
    )
    p.add_argument(
        "--bound",
        action="store_true",
        help="also compute the DP bound (standoff-gcs bound) and print each metric's distance",
    )
    p.add_argument("--bound-cell-m", type=float, default=100.0, help="bound grid (default 100)")
    p.set_defaults(func=run)


def _err(msg: str) -> int:
    log.error("standoff-gcs evaluate: %s", msg)
    return 2


def run(args: argparse.Namespace) -> int:
    try:
        noises = parse_float_list(args.noise_deg, "--noise-deg")
        alphas = parse_float_list(args.alpha, "--alpha")
        runs = _parse_int(args.runs, "--runs")
        seed = _parse_int(args.seed, "--seed")
        workers = None if args.workers is None else _parse_int(args.workers, "--workers")
        steps = None if args.steps is None else _parse_int(args.steps, "--steps")
        _check_grid(noises, alphas, runs, workers)
        if steps is not None and steps < 1:
            raise ValueError(f"--steps: {steps} is not allowed, expected an integer >= 1")
        if seed < 0:
            raise ValueError(f"--seed: {seed} is not allowed, expected an integer >= 0")
    except ValueError as exc:
        return _err(str(exc))
    mission = load_mission(args.mission, include_truth=True)
    try:
        r0 = None if args.r0_km is None else parse_float_list(args.r0_km, "--r0-km")[0]
        fa = (
            None
            if args.false_alarms is None
            else parse_float_list(args.false_alarms, "--false-alarms")[0]
        )
        mission = with_sensor(mission, r0, fa)
        aware = None if args.wind_aware is None else args.wind_aware == "on"
        mission = with_wind(mission, args.wind_mps, args.wind_from_deg, aware)
    except ValueError as exc:
        return _err(str(exc))
    if args.json is not None:
        out_dir = Path(args.json).parent
        if not out_dir.is_dir():
            return _err(f"--json: directory {str(out_dir)!r} does not exist")
    elif args.resume:
        return _err("--resume needs --json OUT (the finished runs are kept in OUT.runs.jsonl)")
    grid_opts: dict[str, Any] = {
        "scheduler": args.scheduler,
        "journal": None if args.json is None else journal_path(args.json),
        "resume": bool(args.resume),
    }

    cell = args.bound_cell_m if args.bound else None
    if cell is not None and not (math.isfinite(cell) and cell > 0):
        return _err(f"--bound-cell-m: {cell:g} is not allowed, expected > 0")
    grid_opts["guidance"] = args.guidance
    grid_opts["bound_cell_m"] = cell
    world_kw: dict[str, Any] = {
        "airframe": args.airframe,
        "learn_response": args.response_learning == "on",
    }
    show_bar = not args.quiet and sys.stderr.isatty()
    try:
        if show_bar:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            with Progress(
                TextColumn("evaluate"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
                transient=True,
            ) as bar:
                job = bar.add_task("runs", total=None)

                def tick(done: int, total: int) -> None:
                    bar.update(job, completed=done, total=total)

                result = evaluate_grid(
                    mission,
                    noises,
                    alphas,
                    runs,
                    seed,
                    workers,
                    steps,
                    tick,
                    **grid_opts,
                    **world_kw,
                )
        else:
            result = evaluate_grid(
                mission, noises, alphas, runs, seed, workers, steps, **grid_opts, **world_kw
            )
    except ValueError as exc:
        return _err(str(exc))
    except (OSError, TimeoutError) as exc:  # e.g. no Dask scheduler at --scheduler ADDRESS
        if args.scheduler is None:
            raise
        return _err(f"--scheduler {args.scheduler}: cannot run the grid there: {exc}")
    except KeyboardInterrupt:
        log.warning("standoff-gcs evaluate: interrupted")
        return 130

    print_result(result, tty=sys.stdout.isatty())
    if args.json is not None:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2, allow_nan=False)
            fh.write("\n")
    return 0
