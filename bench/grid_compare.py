"""Compare two `standoff-gcs evaluate --json` grids cell by cell (bench/grid_timing.sh).

    python bench/grid_compare.py BEFORE.json AFTER.json

For every cell (noise, alpha) and every numeric table entry (per-target lists entry by entry)
prints the largest difference, absolute and in units of the Monte Carlo standard error of the
mean (std of the per-run values / sqrt(runs), from BEFORE.runs.jsonl, the grid's journal),
and the wall times. Entries whose runs do not vary (a true-trajectory cell: every run the same,
SE at rounding level) are reported apart, as a relative difference. "identical" when every
entry is equal. Exit 0 always (a report).
"""

from __future__ import annotations

import json
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

# table entry -> per-run metric it is the mean of (run_metrics keys), for the standard error
PER_RUN = {
    "armse_m": "armse_m",
    "armse_median_m": "error_median_m",
    "armse_p95_m": "error_p95_m",
    "asd_m": "asd_m",
    "aasd_rad": "aasd_rad",
    "aasd_on_station_rad": "aasd_on_station_rad",
    "standoff_error_m": "standoff_error_m",
    "pttr": "pttr",
    "availability": "availability",
}


def _flat(x: Any) -> list[Any]:
    if isinstance(x, list):
        return [y for e in x for y in _flat(e)]
    return [x]


def _runs(path: Path) -> dict[tuple[str, float, float], list[dict[str, Any]]]:
    """Per-run metrics of a grid's journal, by (kind, noise, alpha)."""
    out: dict[tuple[str, float, float], list[dict[str, Any]]] = defaultdict(list)
    journal = path.with_suffix(".runs.jsonl")  # evaluate's journal beside OUT.json
    if not journal.is_file():
        journal = Path(str(path) + ".runs.jsonl")
    if not journal.is_file():
        return out
    for line in journal.read_text().splitlines():
        rec = json.loads(line)
        task = json.loads(rec["task"])
        key = (task["kind"], float(task["noise_deg"]), float(task["alpha"]))
        out[key].append(rec["result"]["metrics"])
    return out


def _se(values: list[Any]) -> list[float]:
    """Standard error of the mean per entry of a list of (possibly list-valued) values."""
    cols = [_flat(v) for v in values if v is not None]
    if len(cols) < 2:
        return []
    out = []
    for i in range(len(cols[0])):
        xs = [float(c[i]) for c in cols if c[i] is not None and math.isfinite(float(c[i]))]
        if len(xs) < 2:
            out.append(float("nan"))
            continue
        m = sum(xs) / len(xs)
        sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))
        out.append(sd / math.sqrt(len(xs)))
    return out


def main(before: str, after: str) -> None:
    a, b = json.loads(Path(before).read_text()), json.loads(Path(after).read_text())
    runs = _runs(Path(before))
    print(f"wall: {before} {a['wall_s']:.1f} s, {after} {b['wall_s']:.1f} s")
    worst_se = (0.0, "")
    worst_det = (0.0, "")  # cells whose runs do not vary (true trajectories): relative difference
    worst_abs: dict[str, tuple[float, str]] = {}
    worst_se_of: dict[str, tuple[float, str]] = {}  # per entry, in standard errors
    n_diff = 0
    for ra, rb in zip(a["rows"], b["rows"], strict=True):
        cell = f"noise {ra['noise_deg']} alpha {ra['alpha']}"
        kind = "true" if float(ra["noise_deg"]) == 0.0 else "est"
        per_run = runs.get((kind, float(ra["noise_deg"]), float(ra["alpha"])), [])
        for key, va in ra.items():
            vb = rb.get(key)
            if va == vb or key.startswith("step_ms"):
                continue
            fa, fb = _flat(va), _flat(vb)
            se = _se([r.get(PER_RUN[key]) for r in per_run]) if key in PER_RUN else []
            for i, (x, y) in enumerate(zip(fa, fb, strict=False)):
                if x == y or not isinstance(x, (int, float)) or not isinstance(y, (int, float)):
                    continue
                n_diff += 1
                d = abs(float(x) - float(y))
                if d > worst_abs.get(key, (0.0, ""))[0]:
                    worst_abs[key] = (d, cell)
                if i >= len(se) or not se[i] > 0:
                    continue
                if se[i] <= 1e-9 * max(1.0, abs(float(x))):  # runs identical: no Monte Carlo noise
                    rel = d / max(abs(float(x)), 1e-300)
                    if rel > worst_det[0]:
                        worst_det = (rel, f"{key}[{i}] at {cell}: {x} -> {y}")
                else:
                    if d / se[i] > worst_se_of.get(key, (0.0, ""))[0]:
                        worst_se_of[key] = (d / se[i], cell)
                    if d / se[i] > worst_se[0]:
                        worst_se = (d / se[i], f"{key}[{i}] at {cell}: {x} -> {y} (SE {se[i]:.3g})")
    if n_diff == 0:
        print("identical: every cell's every entry is equal")
        return
    print(f"{n_diff} entries differ; largest absolute difference per entry:")
    for key, (d, cell) in sorted(worst_abs.items()):
        print(f"  {key:28s} {d:.3g} ({cell})")
    print("largest difference in Monte Carlo standard errors per entry:")
    for key, (z, cell) in sorted(worst_se_of.items()):
        print(f"  {key:28s} {z:.3g} SE ({cell})")
    print(f"largest difference in Monte Carlo standard errors: {worst_se[0]:.3g} SE, {worst_se[1]}")
    if worst_det[1]:
        print(
            "largest relative difference where the runs do not vary (SE ~ 0): "
            f"{worst_det[0]:.3g}, {worst_det[1]}"
        )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
