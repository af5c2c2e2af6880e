"""A turn- and speed-feasible witness: a real flyable path under the bound (the other side of
the interval [witness, bound] for the airframe's own limits).

:func:`gcs.tools.bound.witness` finds the best path of a strict programme with no turn or speed
limit after the start (it can reverse at once, hover). Here each UAV *flies*, with the kinematic
model of the mission's limits integrated every ``sub_s`` (airspeed in [v_min, v_max] changed at
no more than the acceleration limits, heading changed at no more than the turn-rate limits,
ground velocity v e(psi) + the steady wind), one of a set of motion primitives per step (a
constant turn rate among ``n_turn`` across the limits and an acceleration among {a_min, 0,
a_max}, held for dt). The primitive is chosen by the witness programme's score-to-go (cell
centres, no start reach) at the end of a ``depth``-step look-ahead, ties to the nearer of the
target's standoff ring;
one whose sub-steps come within ``buffer_m`` of a hill grown by the bound's margin is not
flown (the flown path's clearance is measured on every sub-step: :attr:`FlyableWitness.clear`),
nor, with ``soft``, one that ends a step where the air defences' G is at or above the run's
G_TH (the steps are where that rule is judged: :func:`gcs.metrics.steps_above_gth`).
So the path is flyable by construction and scored exactly at the steps: a lower estimate of the
flyable optimum, which lies in [this, the heading bound (g)]. Frame: ENU metres, seconds,
radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.metrics import PTTR_FACTOR, RunLog
from gcs.mission import Mission
from gcs.threats import ThreatMap

FloatArray = NDArray[np.float64]


def fly_primitives(
    x: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    w: FloatArray,
    acc: FloatArray,
    v_lo: FloatArray | float,
    v_hi: FloatArray | float,
    wind: tuple[FloatArray | float, FloatArray | float] | None,
    per: int,
    h: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Fly states (x (..., 2) m, heading psi rad, airspeed v m/s) at turn rate w (rad/s) and
    acceleration acc (m/s^2) held for ``per`` sub-steps of ``h`` s, the speed clipped to
    [v_lo, v_hi] each sub-step, the ground velocity v e(psi) + ``wind`` ((east, north)
    components broadcastable to psi; None: still air). Returns the end position, heading and
    speed and the sub-step points (..., per, 2): the flyable witness's flight."""
    pts = np.empty(psi.shape + (per, 2))
    x = np.broadcast_to(x, psi.shape + (2,)).copy()
    for i in range(per):
        v = np.clip(v + acc * h, v_lo, v_hi)
        psi = psi + w * h
        gx = v * np.cos(psi)
        gy = v * np.sin(psi)
        if wind is not None:
            gx = gx + wind[0]
            gy = gy + wind[1]
        x[..., 0] += h * gx
        x[..., 1] += h * gy
        pts[..., i, :] = x
    return x, psi, v, pts


@dataclass(frozen=True)
class FlyableWitness:
    """Flown paths (see the module docstring)."""

    pttr: float  # mean over UAVs of the flown paths' PTTR
    per_uav_pttr: FloatArray  # (S,)
    paths_m: FloatArray  # (K, S, 2) positions at the steps
    clearance_f: float  # the most of the grown hills' F over every sub-step (< 0: clear)
    speeds_mps: FloatArray  # (K, S) airspeed at the steps
    headings_rad: FloatArray  # (K, S) heading at the steps (unwrapped)
    sub_s: float  # the integration step
    soft_steps: int = 0  # (step, UAV) samples k >= 1 at G >= G_TH (0 where the rule was kept)

    @property
    def clear(self) -> bool:
        return self.clearance_f < 0.0


def flown_pttr(mission: Mission, run: RunLog, paths_m: FloatArray) -> FloatArray:
    """Per-UAV PTTR (S,) of paths at the steps (K, S, 2) against the run's allocation."""
    r = PTTR_FACTOR * mission.params.standoff_m
    k = run.n_steps
    a = run.assignment
    valid = (a >= 0) & (a < run.n_targets)
    tg = run.target_true_m[np.arange(k)[:, None], np.clip(a, 0, run.n_targets - 1), :2]
    d = np.hypot(*(paths_m - tg).transpose(2, 0, 1))
    out: FloatArray = ((d <= r) & valid).sum(axis=0) / k
    return out


def fly_witness(
    mission: Mission,
    run: RunLog,
    wit: Any,
    margin_m: float,
    depth: int = 2,
    n_turn: int = 9,
    buffer_m: float = 5.0,
    sub_s: float = 0.1,
    soft: bool = True,
) -> FlyableWitness:
    """The flown paths of the module docstring for every UAV of ``mission`` with the allocation
    of ``run``, guided by ``wit`` (a :class:`gcs.tools.bound.Witness` traced on cells of
    ``wit.cell_m``, with its values); ``margin_m`` the hills' growth. Called by
    :func:`gcs.tools.bound.flyable_witness`, which makes the witness."""
    p = mission.params
    dt = p.dt_s
    margin = float(margin_m)
    cell_m = float(wit.cell_m)
    assert wit.paths_m is not None and wit.values is not None and wit.boxes is not None
    assert wit.origin_m is not None
    org = wit.origin_m
    threats = ThreatMap.from_mission(mission)
    wind = np.asarray(mission.wind.velocity_mps, float)[:2]
    wxy = (float(wind[0]), float(wind[1]))  # the steady wind's components (fly_primitives)
    per = max(int(round(dt / sub_s)), 1)
    h = dt / per
    k_steps = run.n_steps
    r_in = PTTR_FACTOR * p.standoff_m
    a = run.assignment
    valid = (a >= 0) & (a < run.n_targets)
    tg = run.target_true_m[np.arange(k_steps)[:, None], np.clip(a, 0, run.n_targets - 1), :2]
    paths = np.zeros((k_steps, mission.n_uavs, 2))
    speeds = np.zeros((k_steps, mission.n_uavs))
    heads = np.zeros((k_steps, mission.n_uavs))
    worst = -math.inf
    g_th = float(run.g_th)
    has_soft = threats.soft_intensity.size > 0
    for s, u in enumerate(mission.uavs):
        x_start = np.asarray(u.position_m[:2], float)
        keep_soft = soft and has_soft and float(threats.soft_g(x_start)) < g_th
        w_p = np.repeat(np.linspace(u.turn_rate_min_radps, u.turn_rate_max_radps, n_turn), 3)
        a_p = np.tile([u.accel_min_mps2, 0.0, u.accel_max_mps2], n_turn)
        lim = (u.speed_min_mps, u.speed_max_mps)
        z = np.asarray(u.position_m[2], float)
        vals, boxes = wit.values[s], wit.boxes[s]

        def value(k: int, e: FloatArray, vals: list[FloatArray] = vals, boxes: list = boxes) -> Any:
            """The witness's score-to-go at step k of the cells holding points e (..., 2)."""
            i0, i1, j0, j1 = boxes[k]
            ij = np.rint((e - org) / cell_m).astype(np.intp)
            ii, jj = ij[..., 0] - i0, ij[..., 1] - j0
            inb = (ii >= 0) & (ii < i1 - i0) & (jj >= 0) & (jj < j1 - j0)
            out = np.full(e.shape[:-1], -1e9)
            out[inb] = vals[k][ii[inb], jj[inb]]
            return np.where(np.isfinite(out), out, -1e9)

        x = np.asarray(u.position_m[:2], float)
        psi, v = np.asarray(u.heading_rad, float), np.asarray(np.clip(u.speed_mps, *lim), float)
        paths[0, s], speeds[0, s], heads[0, s] = x, v, psi
        for k in range(k_steps - 1):
            e1, p1, v1, pts = fly_primitives(
                x, np.full(w_p.size, psi), np.full(w_p.size, v), w_p, a_p, *lim, wxy, per, h
            )
            # ties (the score-to-go counts steps) to the nearer of the target's ring
            tie = 1e-6 * np.maximum(np.hypot(*(e1 - tg[k + 1, s]).T) - p.standoff_m, 0.0)
            safe = np.ones(w_p.size, bool)
            clear = np.full(w_p.size, -math.inf)
            if threats.n_hard:
                clear = threats.grown_f_xy(pts, z, margin + buffer_m).max(axis=(1, 2))
                safe = clear < 0.0
            if keep_soft:
                safe &= threats.soft_g(e1) < g_th
            score = value(k + 1, e1) - tie
            if k + 2 < k_steps:
                # the next step's primitives from each end: a safe way on (a look-ahead, its
                # hills checked every 0.5 s), and with depth 2 the best score-to-go after it
                e2, _, _, pts2 = fly_primitives(
                    e1[:, None],
                    p1[:, None] + 0.0 * w_p,
                    v1[:, None] + 0.0 * w_p,
                    w_p[None],
                    a_p[None],
                    *lim,
                    wxy,
                    per,
                    h,
                )
                safe2 = np.ones((w_p.size, w_p.size), bool)
                if threats.n_hard:
                    every = max(per // 5, 1)
                    f2 = threats.grown_f_xy(pts2[:, :, every - 1 :: every], z, margin + buffer_m)
                    safe2 = f2.max(axis=(2, 3)) < 0.0
                if keep_soft:
                    safe2 &= threats.soft_g(e2) < g_th
                if depth >= 2:
                    inside = valid[k + 1, s] & (np.hypot(*(e1 - tg[k + 1, s]).T) <= r_in)
                    v2 = np.where(safe2, value(k + 2, e2), -1e9).max(axis=1)
                    score = inside + v2 - tie
                if (safe & safe2.any(axis=1)).any():
                    safe = safe & safe2.any(axis=1)
            pick = (
                int(np.argmax(np.where(safe, score, -np.inf)))
                if safe.any()
                else int(np.argmin(clear))
            )
            if threats.n_hard:
                g = threats.grown_f_xy(pts[pick], z, margin)
                worst = max(worst, float(g.max()))
            x, psi, v = e1[pick], p1[pick], v1[pick]
            paths[k + 1, s], speeds[k + 1, s], heads[k + 1, s] = x, v, psi
    per_uav = flown_pttr(mission, run, paths)
    soft_steps = int(np.count_nonzero(threats.soft_g(paths[1:]) >= g_th)) if has_soft else 0
    return FlyableWitness(
        float(per_uav.mean()), per_uav, paths, worst, speeds, heads, h, soft_steps
    )
