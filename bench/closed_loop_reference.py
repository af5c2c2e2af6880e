"""Record closed-loop references and check a tree against them (the kernels' acceptance test).

    STANDOFF_KERNELS=numpy python bench/closed_loop_reference.py record REF.npz [--guidance G]
    python bench/closed_loop_reference.py check REF.npz [--guidance G]

Flies paper-4uav seeds 0-2 (sigma 1 deg), paper-4uav seed 0 with the true trajectories and
large-12uav seed 0 (sigma 1 deg) in closed loop, whole missions. ``record`` keeps every RunLog
array (REF.npz) and the runs' metrics (REF.npz.json); ``check`` flies them again and prints,
per run, how many arrays differ and the largest relative difference of any metric (0:
bit-identical). Recorded with the numpy reference (``STANDOFF_KERNELS=numpy``) it is what the
compiled kernels are checked against. ``--guidance paper|ring`` flies every mission with that
guidance law (default: each mission's own ``algorithm.guidance``).
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.metrics import jsonable, run_metrics
from gcs.mission_file import load_mission
from gcs.tools.closed_loop import run_closed_loop

ROOT = Path(__file__).resolve().parents[1]
CASES = [("paper-4uav", s, 1.0, False) for s in (0, 1, 2)] + [
    ("paper-4uav", 0, 0.0, True),
    ("large-12uav", 0, 1.0, False),
]


def fly(guidance: str | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    arrays: dict[str, np.ndarray] = {}
    metrics: dict[str, Any] = {}
    for name, seed, deg, truth in CASES:
        m = load_mission(ROOT / "missions" / f"{name}.yaml", include_truth=True)
        if guidance is not None:
            m = replace(m, params=replace(m.params, guidance=guidance))
        sigma = math.radians(deg)
        t0 = time.perf_counter()
        log, timings = run_closed_loop(m, seed, noise_sigma_rad=sigma, true_trajectories=truth)
        wall = time.perf_counter() - t0
        pipe = sum(sum(v) for v in timings.values()) / 1e3
        key = f"{name}_s{seed}_{'truth' if truth else deg}"
        print(f"{key}: wall {wall:.2f} s, pipeline {pipe:.2f} s", flush=True)
        metrics[key] = json.loads(
            json.dumps(jsonable(run_metrics(log) if truth else run_metrics(log, sigma, sigma)))
        )
        for f in fields(log):
            v = getattr(log, f.name)
            if isinstance(v, np.ndarray):
                arrays[f"{key}/{f.name}"] = v
    return arrays, metrics


def _flat(x: Any) -> list[Any]:
    return [y for e in x for y in _flat(e)] if isinstance(x, list) else [x]


def check(path: str, arrays: dict[str, np.ndarray], metrics: dict[str, Any]) -> None:
    ref = np.load(path)
    ref_metrics = json.loads(Path(path + ".json").read_text())
    for key in ref_metrics:
        names = [k for k in ref.files if k.startswith(key + "/")]
        differ = [
            k
            for k in names
            if not np.array_equal(ref[k], arrays[k], equal_nan=ref[k].dtype.kind == "f")
        ]
        worst, where, other = 0.0, "", set()
        for k2, a in ref_metrics[key].items():
            b = metrics[key][k2]
            for u, v in zip(_flat(a), _flat(b), strict=False):
                if u == v:
                    continue
                if isinstance(u, (int, float)) and isinstance(v, (int, float)):
                    rel = abs(u - v) / max(abs(u), 1e-9)
                    if rel > worst:
                        worst, where = rel, k2
                else:
                    other.add(k2)
        print(
            f"{key}: {len(differ)} of {len(names)} arrays differ; metrics: "
            + ("identical" if worst == 0.0 and not other else f"max rel diff {worst:.2e} ({where})")
            + (f"; other differences {sorted(other)}" if other else "")
        )


def main(mode: str, path: str, guidance: str | None = None) -> None:
    arrays, metrics = fly(guidance)
    if mode == "record":
        np.savez_compressed(path, **arrays)
        Path(path + ".json").write_text(json.dumps(metrics, indent=1))
    else:
        check(path, arrays, metrics)


if __name__ == "__main__":
    g = sys.argv[sys.argv.index("--guidance") + 1] if "--guidance" in sys.argv else None
    main(sys.argv[1], sys.argv[2], g)
