"""The wind grid: still air and steady winds from four directions, wind-aware guidance on and off.

Flies the offline closed loop (``standoff-gcs evaluate``'s: sigma ``--noise-deg`` estimated runs
plus the true-trajectory reference runs TTLR needs) ``--runs`` times per cell with run r's seed
``seed * 100003 + r``, and prints per cell (wind speed, from, awareness): PTTR (mean and sample sd
over runs), ASD (m), AASD (rad), TTLR, hard-threat incursions (total, and the most in one run),
steps above G_TH (total), and the wind estimate's RMS error (m/s, mean over runs). Still air is
flown once (awareness changes nothing there: the estimate is zero).

``--json OUT`` journals every finished run to ``OUT.runs.jsonl`` (one line per run, keyed by
its cell, seed and settings) and writes the cell table to ``OUT`` at the end; ``--resume`` reads
the journal and flies only the runs not in it, so an interrupted grid goes on where it stopped.
``--report`` flies nothing and prints the table of the journalled runs (a cell still being flown
shows how many runs it has). ``--wind-aware on|off|both`` picks the guidance cells (default both).
Each journal line carries the commit it was flown on (``git describe --always --dirty``), and
``--report`` prints each cell's commits.

``--true-runs K`` flies only the first K runs' true-trajectory reference (default: all): without
gusts a true-trajectory run does not depend on its seed (no bearing noise; the seed draws only
sensor noise, detections and scan order, none of which the truth-fed pipeline sees), so K = 2
shows that (both runs alike) and halves the grid's cost; TTLR then takes the ratio of the mean
estimated total to the mean true total as before.

    nice -n 10 python bench/wind_grid.py --mission missions/paper-4uav.yaml --runs 20 \\
        --workers 1 --speeds 5,10,15 --from 0,90,180,270 --json wind_grid.json --resume
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from gcs.metrics import aggregate, jsonable, run_metrics
from gcs.mission import GustSpec, with_wind
from gcs.mission_file import load_mission
from gcs.tools.closed_loop import run_closed_loop, with_alpha
from gcs.tools.evaluate import run_seed


def _one(
    job: tuple[str, float, float, bool, float, float, int, bool, float, str | None],
) -> dict[str, Any]:
    path, speed, frm, aware, alpha, sigma, seed, true, gust, guidance = job
    m = with_alpha(with_wind(load_mission(path, include_truth=True), speed, frm, aware), alpha)
    if guidance is not None:
        m = replace(m, params=replace(m.params, guidance=guidance))
    if gust > 0.0:
        m = replace(m, wind=replace(m.wind, gusts=GustSpec(gust, 10.0)))
    if true:
        log, _ = run_closed_loop(m, seed, noise_sigma_rad=0.0, true_trajectories=True)
        return run_metrics(log)
    log, _ = run_closed_loop(m, seed, noise_sigma_rad=sigma)
    return run_metrics(log, sigma, sigma)


Job = tuple[str, float, float, bool, float, float, int, bool, float, str | None]


def job_key(job: Job) -> str:
    """The journal key of one run: every setting that changes its result."""
    path, speed, frm, aware, alpha, sigma, seed, true, gust, guidance = job
    still = speed == 0.0
    return json.dumps(
        [
            os.path.basename(path),
            speed,
            0.0 if still else frm,
            True if still else aware,
            alpha,
            round(sigma, 12),
            seed,
            true,
            gust,
            guidance,
        ]
    )


def read_journal(path: str) -> dict[str, dict[str, Any]]:
    """Finished runs of a journal (a torn last line, from an interrupted write, is skipped)."""
    done: dict[str, dict[str, Any]] = {}
    if not os.path.exists(path):
        return done
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            done[rec["key"]] = rec["metrics"]
    return done


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mission", default="missions/paper-4uav.yaml")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise-deg", type=float, default=1.0)
    ap.add_argument("--alpha", type=float, default=1.0)
    ap.add_argument("--speeds", default="5,10,15", help="wind speeds (m/s)")
    ap.add_argument("--from", dest="frm", default="0,90,180,270", help="from directions (deg)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--gust-mps", type=float, default=0.0, help="gust sigma (tau 10 s; 0: none)")
    ap.add_argument("--guidance", default=None, help="paper | ring (default: the mission's)")
    ap.add_argument("--no-still", action="store_true", help="skip the still-air cell")
    ap.add_argument("--wind-aware", choices=("on", "off", "both"), default="both")
    ap.add_argument(
        "--json", default=None, help="cell table OUT, runs journalled to OUT.runs.jsonl"
    )
    ap.add_argument("--resume", action="store_true", help="skip the runs in the journal")
    ap.add_argument(
        "--true-runs",
        type=int,
        default=None,
        help="true-trajectory reference runs per cell (default: --runs; seed-independent "
        "without gusts)",
    )
    ap.add_argument(
        "--report",
        action="store_true",
        help="fly nothing: print the table of the journalled runs (a cell short of --runs "
        "shows the runs it has)",
    )
    a = ap.parse_args()
    if a.report and not a.json:
        ap.error("--report needs --json OUT (its journal OUT.runs.jsonl)")
    sigma = math.radians(a.noise_deg)
    cells: list[tuple[float, float, bool]] = [] if a.no_still else [(0.0, 0.0, True)]
    awareness = {"on": (True,), "off": (False,), "both": (True, False)}[a.wind_aware]
    for aware in awareness:
        for s in (float(x) for x in a.speeds.split(",")):
            for f in (float(x) for x in a.frm.split(",")):
                cells.append((s, f, aware))
    n_true = a.runs if a.true_runs is None else max(1, min(a.true_runs, a.runs))
    jobs: list[Job] = [
        (a.mission, s, f, aw, a.alpha, sigma, run_seed(a.seed, r), true, a.gust_mps, a.guidance)
        for (s, f, aw) in cells
        for true in (False, True)
        for r in range(n_true if true else a.runs)
    ]
    commit = _commit()
    journal = f"{a.json}.runs.jsonl" if a.json else None
    done = read_journal(journal) if (journal and (a.resume or a.report)) else {}
    # the commit of each journalled run (runs flown now: this commit)
    commits = read_commits(journal) if (journal and (a.resume or a.report)) else {}
    if a.report:
        jobs = [j for j in jobs if job_key(j) in done]
    pool = ProcessPoolExecutor(1 if a.report else a.workers)
    # in order: cells finish one by one; journalled runs are not flown again
    futures: list[Future[dict[str, Any]]] = []
    for job in jobs:
        key = job_key(job)
        if key in done:
            fut: Future[dict[str, Any]] = Future()
            fut.set_result(done[key])
        else:
            fut = pool.submit(_one, job)
            if journal is not None:
                fut.add_done_callback(_journal_writer(journal, key, commit))
        futures.append(fut)
    out: list[dict[str, Any]] = []
    hdr = (
        f"{'wind':>5} {'from':>5} {'aware':>5} {'PTTR':>6} {'sd':>6} {'ASD m':>7} {'AASD':>6} "
        f"{'TTLR':>6} {'inc':>4} {'max/run':>7} {'>G_TH':>6} {'wind err':>8} {'clear m':>7}"
        f"{'  runs  commits' if a.report else ''}"
    )
    gusts = f", gusts {a.gust_mps:g} m/s (tau 10 s)" if a.gust_mps > 0 else ""
    print(
        f"{a.mission}: {a.runs} runs per cell, sigma {a.noise_deg:g} deg, alpha {a.alpha:g}{gusts}"
    )
    print(hdr)
    by_job = dict(zip((job_key(j) for j in jobs), futures, strict=True))
    for s, f, aw in cells:
        # the cell's runs with both the estimated and the true-trajectory run (all of them
        # unless --report shows a cell still being flown)
        est, true = [], []
        cell_keys: list[str] = []
        for r in range(a.runs):
            ke, kt = (
                job_key(
                    (
                        a.mission,
                        s,
                        f,
                        aw,
                        a.alpha,
                        sigma,
                        run_seed(a.seed, r),
                        t,
                        a.gust_mps,
                        a.guidance,
                    )
                )
                for t in (False, True)
            )
            if ke in by_job:
                est.append(by_job[ke].result())
                cell_keys.append(ke)
            if kt in by_job:
                true.append(by_job[kt].result())
                cell_keys.append(kt)
        if not est or not true:
            continue
        row = aggregate(est, true, noise_deg=a.noise_deg, alpha=a.alpha)
        cell_commits = ",".join(sorted({commits.get(k, commit) for k in cell_keys}))
        pttrs = np.array([float(r["pttr"]) for r in est])
        inc = [int(r["hard_threat_incursions"]) for r in est + true]
        row.update(
            wind_mps=s,
            wind_from_deg=f,
            wind_aware=aw,
            pttr_sd=float(pttrs.std(ddof=1)) if pttrs.size > 1 else None,
            pttr_runs=pttrs.tolist(),
            incursions_max_per_run=max(inc),
            true_incursions=sum(int(r["hard_threat_incursions"]) for r in true),
            true_runs=len(true),
            true_pttr_runs=[float(r["pttr"]) for r in true],
            commits=cell_commits,
            least_clearance_m=min(_finite(r.get("min_hard_clearance_m")) for r in est + true),
        )
        out.append(dict(jsonable(row)))
        err = row["wind_error_rms_mps"]
        sd = row["pttr_sd"]
        print(
            f"{s:5g} {f:5g} {('on' if aw else 'off'):>5} {row['pttr']:6.3f} "
            f"{(sd if sd is not None else float('nan')):6.3f} {row['asd_m']:7.1f} "
            f"{row['aasd_rad']:6.3f} {row['ttlr']:6.3f} {row['hard_threat_incursions']:4d} "
            f"{max(inc):7d} {row['steps_above_gth']:6d} "
            f"{(err if err is not None else float('nan')):8.3f} {row['least_clearance_m']:7.1f}"
            f"{f'{len(est):6d}  {cell_commits}' if a.report else ''}",
            flush=True,
        )
    pool.shutdown()
    if a.json and not a.report:
        with open(a.json, "w", encoding="utf-8") as fh:
            json.dump({"mission": a.mission, "runs": a.runs, "rows": out}, fh, indent=1)


def _finite(x: Any) -> float:
    return float(x) if x is not None else math.inf


def _plain(x: Any) -> Any:
    """Numpy values made plain, NaN kept (Python's json writes and reads it back as NaN), so a
    journalled run aggregates as the fresh one did."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, np.ndarray | list | tuple):
        return [_plain(v) for v in (x.tolist() if isinstance(x, np.ndarray) else x)]
    if isinstance(x, np.generic):
        return x.item()
    return x


def _commit() -> str:
    """The code's commit (``git describe --always --dirty``; "?" outside a git checkout)."""
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=here,
            capture_output=True,
            text=True,
            check=True,
        )
        return out.stdout.strip() or "?"
    except (OSError, subprocess.CalledProcessError):
        return "?"


def read_commits(path: str) -> dict[str, str]:
    """The commit each journalled run was flown on ("?" for lines from before commits)."""
    out: dict[str, str] = {}
    if not os.path.exists(path):
        return out
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            out[rec["key"]] = str(rec.get("commit", "?"))
    return out


def _journal_writer(path: str, key: str, commit: str) -> Any:
    """A done-callback appending the run's metrics to the journal (one JSON line)."""

    def write(fut: Future[dict[str, Any]]) -> None:
        if fut.cancelled() or fut.exception() is not None:
            return
        rec = {"key": key, "commit": commit, "metrics": _plain(fut.result())}
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(rec) + "\n")

    return write


if __name__ == "__main__":
    main()
