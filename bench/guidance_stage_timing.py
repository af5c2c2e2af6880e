"""The guidance stage alone, ring against paper, at 4x2 (missions/paper-4uav.yaml, 1 deg, seed 1).

    python bench/guidance_stage_timing.py [--guidance paper,ring] [--replays 15] [--dispatches]
        [--slow]

Flies one closed-loop run per guidance, records every step's ``GuidanceInput`` and replays each
one ``--replays`` times through the same stage (a pure function of its input); each step's
least time is the noise-filtered figure. Prints p50 / p99 / mean over the steps (ms).
``--dispatches`` also replays the steps once counting the calls from Python into compiled
(numba) kernels of the ``gcs`` modules, per step, by kernel (a kernel called from another is
not counted: it is not a dispatch). ``--slow``: over the slowest tenth of the steps, the mean
least time in each kernel and in the Python around them (the p99 tail, by where it goes);
``--split``: with ``--slow``, the paper's one-call stage (guidance_kernels._learned_guidance)
run as Python calling the kernels it chains, so that its time splits by them too (its
results the same; the dispatches it adds, ~1 us each, counted in the Python).
Run with ``PYTHONPATH`` set to another tree to time it.
"""

from __future__ import annotations

import argparse
import collections
import copy
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.mission_file import load_mission
from gcs.pipeline import guidance_stage, ring_guidance
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.response import ResponseLearner
from gcs.tools.closed_loop import run_closed_loop

ROOT = Path(__file__).resolve().parents[1]


def recorded_stage(guidance: str) -> list[tuple[Any, Any]]:
    """(stage, input) of every call of the named guidance stage over one closed-loop run of
    paper-4uav (1 deg, learned response), the inputs deep-copied for replay."""
    cls: Any = ring_guidance.RingGuidance if guidance == "ring" else guidance_stage.PaperGuidance
    recorded: list[tuple[Any, Any]] = []
    original = cls.__call__

    def record(self: Any, inp: Any) -> Any:
        recorded.append((self, copy.deepcopy(inp)))
        return original(self, inp)

    m = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)
    m = replace(m, params=replace(m.params, guidance=guidance))
    cls.__call__ = record
    try:
        pipe = Pipeline(m, response=ResponseLearner.from_mission(m, True))
        run_closed_loop(m, 1, noise_sigma_rad=math.radians(1.0), pipeline=pipe)
    finally:
        cls.__call__ = original
    return recorded


def stage_times(guidance: str, replays: int) -> tuple[int, np.ndarray]:
    """(steps, least time of each step after the first, ms) of the named guidance stage."""
    recorded = recorded_stage(guidance)
    best = np.full(len(recorded), np.inf)
    for _ in range(replays):
        for k, (stage, inp) in enumerate(recorded):
            t0 = time.perf_counter()
            stage(inp)
            best[k] = min(best[k], time.perf_counter() - t0)
    return len(recorded), best[1:] * 1e3


def dispatches(guidance: str) -> tuple[float, dict[str, float]]:
    """(Python-to-kernel calls per step, the same by kernel) of the named guidance stage over
    one recorded run: every numba dispatcher in a loaded ``gcs`` module is wrapped by a counter
    for one replay (module attributes only: the stage calls its kernels through them)."""
    from numba.core.registry import CPUDispatcher

    recorded = recorded_stage(guidance)
    counts: collections.Counter[str] = collections.Counter()
    wrapped: list[tuple[Any, str, Any]] = []

    def counter(f: Any, key: str) -> Any:
        def call(*a: Any, **k: Any) -> Any:
            counts[key] += 1
            return f(*a, **k)

        return call

    for name, mod in list(sys.modules.items()):
        if name.startswith("gcs") and mod is not None:
            for attr, obj in list(vars(mod).items()):
                if isinstance(obj, CPUDispatcher):
                    wrapped.append((mod, attr, obj))
                    setattr(mod, attr, counter(obj, f"{name}.{attr}"))
    try:
        for stage, inp in recorded:
            stage(inp)
    finally:
        for mod, attr, obj in wrapped:
            setattr(mod, attr, obj)
    n = len(recorded)
    return sum(counts.values()) / n, {k: v / n for k, v in counts.most_common()}


def _split_learned_guidance(*a: Any) -> tuple[Any, ...]:
    """guidance_kernels._learned_guidance as Python calling the kernels it chains (the same
    calls in the same order, so the same results), each then timed by :func:`slow_steps`."""
    from gcs.pipeline import guidance_kernels as gk
    from gcs.pipeline import kernels

    v, model, v_min, v_max, frac, frac_inv, p, psi, wind, windy, hills, soft = a[:12]
    dummy, dummy_vel, act, prm = a[12:]
    dt, cap, margin, g_th, alpha, r_th, k_v, k_r = (float(x) for x in prm[:8])
    horizon_s, max_horizon_s, sample_s = float(prm[8]), float(prm[9]), float(prm[10])
    tau_h, a_lat, tau_v, a_up, a_dn, brake_a = model
    cy, sy, centre, axes, section, reach = hills
    brake = prm[12] * brake_a
    delta, lo, hi, spacing, _, _, v_lo, cand, case, desired, admissible, speed = (
        gk._learned_front(
            v, tau_h, a_lat, tau_v, a_up, a_dn, brake, v_min, v_max, dt, cap, frac, p, psi,
            wind, windy, cy, sy, centre, axes, section, margin, *soft, g_th, dummy, dummy_vel,
            alpha, r_th, k_v, k_r,
        )
    )  # fmt: skip
    n, n_c = delta.shape
    unsafe = np.zeros(n, bool)
    if prm[11] > 0.0 and centre.shape[0]:
        near, horizon = gk._near_hills(p, v, tau_h, a_lat, True, wind, windy, centre, reach,
                                       margin, horizon_s, max_horizon_s)  # fmt: skip
        rr = np.flatnonzero(near.any(axis=1))
        if rr.size:
            e_h, d_v = gk._commands(v[rr], speed[rr], delta[rr], tau_h[rr], a_lat[rr],
                                    tau_v[rr], a_up[rr], a_dn[rr], v_min[rr], v_max[rr], dt,
                                    cap, frac_inv)  # fmt: skip
            err_x, err_v = np.zeros((n, n_c + 1)), np.zeros(n)
            err_x[rr, :n_c], err_v[rr] = e_h, (v[rr] + d_v) - v[rr]
            t_pen = kernels._arange(sample_s, max(horizon, horizon_s) + 1e-9, sample_s)
            pen = kernels._hard_pen(p, psi, v, err_x, err_v, tau_h, a_lat, tau_v, a_up, a_dn,
                                    wind if windy else np.zeros((0, 2)), near, t_pen, cy, sy,
                                    centre, axes, margin)  # fmt: skip
            admissible, unsafe = gk._keep_safe(admissible, pen)
            case[unsafe], speed[unsafe] = 1, v_lo[unsafe]
    heading, cmd_v = gk._learned_back(psi, cand, delta, admissible, desired, lo, hi, spacing,
                                      v, speed, tau_h, a_lat, tau_v, a_up, a_dn, v_min, v_max,
                                      dt, cap, frac_inv)  # fmt: skip
    heading[~act], cmd_v[~act], case[~act], unsafe[~act] = np.nan, np.nan, 0, False
    return heading, cmd_v, case, unsafe


def slow_steps(
    guidance: str, replays: int, share: float = 0.1, split: bool = False
) -> tuple[int, dict[str, float]]:
    """Where the slowest steps' time goes: every numba dispatcher of the ``gcs`` modules
    timed (as :func:`dispatches` counts them), each step replayed ``replays`` times, each
    step's least total and least time in each kernel; over the slowest ``share`` of the steps
    (by that least total), the mean ms in each kernel and in the Python around them (the
    total less the kernels; the timers' own cost, ~0.2 us a call, included there).
    ``split``: the paper's one-call stage as :func:`_split_learned_guidance`."""
    from numba.core.registry import CPUDispatcher

    from gcs.pipeline import guidance_kernels as gk

    recorded = recorded_stage(guidance)
    fused = gk._learned_guidance
    if split:  # compile what the split calls from Python now, before the timers wrap them
        gk._learned_guidance = _split_learned_guidance
        try:
            for stage, inp in recorded:
                stage(inp)
        finally:
            gk._learned_guidance = fused
    spent: collections.Counter[str] = collections.Counter()
    wrapped: list[tuple[Any, str, Any]] = []

    def timer(f: Any, key: str) -> Any:
        def call(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                spent[key] += time.perf_counter() - t0

        return call

    for name, mod in list(sys.modules.items()):
        if name.startswith("gcs") and mod is not None:
            for attr, obj in list(vars(mod).items()):
                if isinstance(obj, CPUDispatcher):
                    wrapped.append((mod, attr, obj))
                    setattr(mod, attr, timer(obj, attr))
    if split:  # (the kernels it calls are looked up in their modules: timed as wrapped above)
        wrapped.append((gk, "_learned_guidance", fused))
        gk._learned_guidance = _split_learned_guidance
    n = len(recorded)
    total = np.full(n, np.inf)
    parts: dict[str, np.ndarray] = collections.defaultdict(lambda: np.full(n, np.inf))
    try:
        for _ in range(replays):
            for k, (stage, inp) in enumerate(recorded):
                spent.clear()
                t0 = time.perf_counter()
                stage(inp)
                total[k] = min(total[k], time.perf_counter() - t0)
                for key in set(spent) | set(parts):
                    parts[key][k] = min(parts[key][k], spent.get(key, 0.0))
    finally:
        for mod, attr, obj in wrapped:
            setattr(mod, attr, obj)
    order = np.argsort(total[1:])[::-1] + 1
    slow = order[: max(1, int(round(share * (n - 1))))]
    out = {k: float(v[slow].mean() * 1e3) for k, v in parts.items() if v[slow].mean() > 0}
    out = dict(sorted(out.items(), key=lambda kv: -kv[1]))
    out["python (the rest)"] = float(total[slow].mean() * 1e3) - sum(out.values())
    return slow.size, {"total": float(total[slow].mean() * 1e3), **out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--guidance", default="paper,ring")
    ap.add_argument("--replays", type=int, default=15)
    ap.add_argument("--dispatches", action="store_true", help="count kernel calls per step")
    ap.add_argument(
        "--slow", action="store_true", help="the slowest tenth of the steps: ms by kernel"
    )
    ap.add_argument(
        "--split", action="store_true", help="--slow: the paper's one-call stage by kernel"
    )
    args = ap.parse_args()
    for g in args.guidance.split(","):
        if args.slow:
            n_slow, by = slow_steps(g, args.replays, split=args.split)
            parts = ", ".join(f"{k} {v:.3f}" for k, v in by.items())
            print(f"{g} stage, slowest {n_slow} steps (least of {args.replays}), mean ms: {parts}")
        if args.dispatches:
            per_step, by_kernel = dispatches(g)
            parts = ", ".join(f"{k.rsplit('.', 1)[-1]} {v:.2f}" for k, v in by_kernel.items())
            print(f"{g} stage: {per_step:.2f} kernel dispatches per step ({parts})")
        n, ms = stage_times(g, args.replays)
        print(
            f"{g} stage, {n} steps, least of {args.replays}: p50 {np.percentile(ms, 50):.3f} ms, "
            f"p99 {np.percentile(ms, 99):.3f} ms, mean {ms.mean():.3f} ms"
        )


if __name__ == "__main__":
    main()
