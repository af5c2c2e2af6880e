"""Per-run CPU of evaluate's closed-loop runs on a fixed set of grid cells, and their metrics.

    python bench/run_cpu.py [--runs R] [--repeat K] [--json OUT] [--compare REF.json]
                            [--profile N] [--guidance paper|ring]

Flies evaluate's own per-run function (``gcs.tools.evaluate._fly``, what a grid worker runs)
in this process for the README grid's 12 cells of paper-4uav (true trajectories at alpha 1,
0.9, 0.8 and noise 0.5, 1, 2 deg at each alpha), runs 0..R-1 with grid seed 1, ``--repeat``
times over. It prints the process CPU time per run (least and median over the repeats: on a
shared machine the least is the figure least disturbed by other load; CPU time, not wall, so
that waiting for a core does not count) and a breakdown by part (world observe / advance,
pipeline step, metrics, the rest of the loop). ``--json OUT`` keeps every run's metrics;
``--compare REF.json`` prints the largest relative difference of any metric against such a
file (0: bit-identical). ``--profile N`` prints cProfile's top N functions of one pass instead.

Run it in two trees back to back (``PYTHONPATH=TREE python bench/run_cpu.py``) for a
before/after ratio on the same machine.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import pstats
import statistics
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from gcs.metrics import jsonable
from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline
from gcs.tools import evaluate as ev
from sim_vehicles.world import World

ROOT = Path(__file__).resolve().parents[1]
ALPHAS = (1.0, 0.9, 0.8)
NOISES = (0.5, 1.0, 2.0)


def tasks(runs: int) -> list[Any]:
    out = []
    for r in range(runs):
        seed = ev.run_seed(1, r)
        out += [ev._Task("true", 0.0, a, r, seed) for a in ALPHAS]
        out += [ev._Task("est", x, a, r, seed) for x in NOISES for a in ALPHAS]
    return out


def _largest_rel(a: Any, b: Any) -> float:
    if isinstance(a, dict):
        return max((_largest_rel(a[k], b[k]) for k in a), default=0.0)
    if isinstance(a, list):
        if len(a) != len(b):
            return math.inf
        return max((_largest_rel(x, y) for x, y in zip(a, b, strict=True)), default=0.0)
    if isinstance(a, bool) or a is None or isinstance(a, str):
        return 0.0 if a == b else math.inf
    if isinstance(a, (int, float)):
        if b is None:
            return math.inf
        fa, fb = float(a), float(b)
        if fa == fb:
            return 0.0
        return abs(fa - fb) / max(abs(fa), abs(fb), 1e-300)
    return 0.0 if a == b else math.inf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=None)
    ap.add_argument("--compare", default=None)
    ap.add_argument("--profile", type=int, default=0)
    ap.add_argument("--guidance", default="paper", choices=("paper", "ring"))
    args = ap.parse_args()
    m = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    m = replace(m, params=replace(m.params, guidance=args.guidance))
    todo = tasks(args.runs)
    ev._fly(m, todo[3], 20)  # compile / load every kernel before timing

    parts: dict[str, float] = {}

    def timed(obj: Any, name: str, key: str) -> None:
        f = getattr(obj, name)

        def g(*a: Any, **k: Any) -> Any:
            t = time.process_time()
            try:
                return f(*a, **k)
            finally:
                parts[key] = parts.get(key, 0.0) + time.process_time() - t

        setattr(obj, name, g)

    if args.profile:
        pr = cProfile.Profile()
        pr.enable()
        for t in todo:
            ev._fly(m, t, None)
        pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(args.profile)
        return

    per_run: list[float] = []
    results: dict[str, Any] = {}
    for rep in range(args.repeat):
        t0 = time.process_time()
        for t in todo:
            one = ev._fly(m, t, None)
            if rep == 0:
                results[f"{t.kind}/{t.noise_deg:g}/{t.alpha:g}/{t.run}"] = json.loads(
                    json.dumps(jsonable(one["metrics"]))
                )
        per_run.append((time.process_time() - t0) / len(todo))
    # one more pass with the parts timed (the wrappers cost a little; not in the figure above)
    timed(World, "observe", "world observe")
    timed(World, "advance", "world advance")
    timed(Pipeline, "step", "pipeline step")
    timed(ev, "run_metrics", "metrics")
    t0 = time.process_time()
    for t in todo:
        ev._fly(m, t, None)
    total = time.process_time() - t0
    n = len(todo)
    print(
        f"{n} runs ({args.guidance} guidance): CPU per run least {1000 * min(per_run):.1f} ms, "
        f"median {1000 * statistics.median(per_run):.1f} ms over {args.repeat} passes "
        f"({', '.join(f'{1000 * x:.1f}' for x in per_run)})"
    )
    rest = total - sum(parts.values())
    for k, v in [*parts.items(), ("loop and run overhead", rest)]:
        print(f"  {k:24s} {1000 * v / n:7.1f} ms per run ({100 * v / total:4.1f}%)")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1), encoding="utf-8")
    if args.compare:
        ref = json.loads(Path(args.compare).read_text(encoding="utf-8"))
        worst = max(_largest_rel(ref[k], results[k]) for k in ref)
        print(f"largest relative difference of any metric against {args.compare}: {worst:.3g}")


if __name__ == "__main__":
    main()
