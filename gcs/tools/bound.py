"""``standoff-gcs bound``: how well any following law could do on a mission (a true bound).

For each UAV s, with the allocation n(s, k) of a run (its :class:`~gcs.metrics.RunLog`, or a
true-states run flown here) and the targets' true positions T_n(k), a backward dynamic
programme over a horizontal grid (``cell_m``, default 100 m) in the mission's steps (dt) finds
the best path from the UAV's real start, flying at up to its maximum speed, outside every hard
threat grown by the margin at the UAV's own height. Relaxed so that the result is a true bound
of what the closed loop can reach (every real path maps onto an admissible grid path whose score
is at least as good):

* minimum speed, acceleration, turn rate and the autopilot's lags are dropped (any path at up
  to v_max);
* the true position x_k is snapped to its cell c_k (at most h = cell / sqrt 2 away), so a grid
  step may reach every cell whose centre is within v_max dt + 2 h (|c_k+1 - c_k| <= v_max dt +
  2 h), each cell's score takes the best point of the cell (distances relaxed by h), and a cell
  is forbidden only where its centre is inside the hill grown by margin - h;
* UAVs are bounded one by one (no separation, no coupling), except AASD below.

Figures (definitions of :mod:`gcs.metrics`):

* ``pttr``: upper bound of PTTR (mean over UAVs of the best fraction of steps within 1.8 R_sf
  of the allocated target);
* ``standoff_error_m``: lower bound of mean |d - R_sf| (per UAV over its allocated steps, then
  over UAVs, as :func:`gcs.metrics.standoff_error_m`);
* ``asd_floor_m``: least mean of max(d, R_sf) any path reaches: ASD cannot settle at its ideal
  R_sf before the UAV has reached its ring (a follower inside its ring could show a smaller ASD,
  so this is the floor of ASD for one that keeps to the ring or outside it);
* ``aasd_rad``: lower bound of AASD from each follower's forward-reachable set (the union of
  its reachable cells): at each step the azimuths about the target (1-degree bins, each cell
  spanning asin(h / d) either side of its centre's; deviations relaxed by two bins) at which
  each follower can be; for two followers the least spacing deviation over reachable pairs,
  for three or more 0.

The grid is vectorised numpy (scipy.ndimage for the one-step reach); one mission takes seconds.
Frame: local ENU metres, seconds, radians.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from gcs.metrics import PTTR_FACTOR, RunLog, jsonable
from gcs.mission import Mission
from gcs.threats import ThreatMap

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_BINS = 360


@dataclass(frozen=True)
class Bound:
    """The bound of one mission and allocation (see the module docstring)."""

    pttr: float
    standoff_error_m: float
    asd_floor_m: float
    aasd_rad: float
    cell_m: float
    steps: int
    per_uav_pttr: FloatArray  # (S,)

    def as_dict(self) -> dict[str, Any]:
        return dict(
            jsonable(
                {
                    "pttr": self.pttr,
                    "standoff_error_m": self.standoff_error_m,
                    "asd_floor_m": self.asd_floor_m,
                    "aasd_rad": self.aasd_rad,
                    "cell_m": self.cell_m,
                    "steps": self.steps,
                    "per_uav_pttr": self.per_uav_pttr,
                }
            )
        )


def _footprint(radius_cells: float) -> BoolArray:
    r = int(math.floor(radius_cells))
    ax = np.arange(-r, r + 1)
    return np.hypot(ax[:, None], ax[None, :]) <= radius_cells + 1e-9


def compute_bound(mission: Mission, run: RunLog, cell_m: float = 100.0) -> Bound:
    """The bound for ``mission`` with the allocation and true target positions of ``run``."""
    p = mission.params
    dt = p.dt_s
    r_sf = p.standoff_m
    h = cell_m / math.sqrt(2.0)
    tgt = run.target_true_m[..., :2]  # (K, N, 2)
    k_steps = run.n_steps
    starts = np.array([u.position_m for u in mission.uavs], float)
    lo = np.minimum(np.nanmin(tgt.reshape(-1, 2), axis=0), starts[:, :2].min(axis=0)) - 3000.0
    hi = np.maximum(np.nanmax(tgt.reshape(-1, 2), axis=0), starts[:, :2].max(axis=0)) + 3000.0
    nx = int(math.ceil((hi[0] - lo[0]) / cell_m)) + 1
    ny = int(math.ceil((hi[1] - lo[1]) / cell_m)) + 1
    xs = lo[0] + cell_m * np.arange(nx)
    ys = lo[1] + cell_m * np.arange(ny)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")  # (X, Y)
    threats = ThreatMap.from_mission(mission)
    n_uav = mission.n_uavs
    pttr_s = np.zeros(n_uav)
    err_s = np.full(n_uav, np.nan)
    asd_s = np.full(n_uav, np.nan)
    reach_sets: list[list[BoolArray]] = []
    for s, u in enumerate(mission.uavs):
        z = u.position_m[2]
        if threats.n_hard:
            margin = max(p.threat_margin_m - h, 0.0)
            f = threats.grown_f_xy(np.stack([gx, gy], -1), np.asarray(z, float), margin)
            free = ~(f >= 0.0).any(axis=-1)
        else:
            free = np.ones(gx.shape, bool)
        foot = _footprint((u.speed_max_mps * dt + 2.0 * h) / cell_m)
        square = bool(foot.all())  # a full square: the separable (fast) filter is the same

        def grow_max(v: FloatArray, foot: BoolArray = foot, square: bool = square) -> FloatArray:
            if square:
                return ndimage.maximum_filter(v, size=foot.shape[0], mode="nearest")
            return ndimage.maximum_filter(v, footprint=foot, mode="nearest")

        def grow_min(v: FloatArray, foot: BoolArray = foot, square: bool = square) -> FloatArray:
            if square:
                return ndimage.minimum_filter(v, size=foot.shape[0], mode="nearest")
            return ndimage.minimum_filter(v, footprint=foot, mode="nearest")

        a = run.assignment[:, s]
        valid = (a >= 0) & (a < run.n_targets)
        # (K, X, Y) distance of each cell to the allocated target, computed step by step
        v_pttr = np.zeros(gx.shape)
        v_err = np.zeros(gx.shape)
        v_asd = np.zeros(gx.shape)
        neg = np.where(free, 0.0, -1e18)
        pos = np.where(free, 0.0, 1e18)
        for k in range(k_steps - 1, -1, -1):
            if k < k_steps - 1:
                v_pttr = grow_max(v_pttr)
                v_err = grow_min(v_err)
                v_asd = grow_min(v_asd)
            if valid[k]:
                t = tgt[k, a[k]]
                d = np.hypot(gx - t[0], gy - t[1])
                v_pttr = v_pttr + (d <= PTTR_FACTOR * r_sf + h)
                v_err = v_err + np.maximum(np.abs(d - r_sf) - h, 0.0)
                v_asd = v_asd + np.maximum(d - h, r_sf)
            v_pttr = v_pttr + neg
            v_err = v_err + pos
            v_asd = v_asd + pos
        i0 = int(round((starts[s, 0] - lo[0]) / cell_m))
        j0 = int(round((starts[s, 1] - lo[1]) / cell_m))
        cnt = int(valid.sum())
        pttr_s[s] = v_pttr[i0, j0] / k_steps
        if cnt:
            err_s[s] = v_err[i0, j0] / cnt
            asd_s[s] = v_asd[i0, j0] / cnt
        # forward reachable sets (for AASD), kept as azimuth sets per step
        reach = np.zeros(gx.shape, bool)
        reach[i0, j0] = True
        az_sets: list[BoolArray] = []
        saturated = False
        for k in range(k_steps):
            if k > 0 and not saturated:
                grown_reach = ndimage.binary_dilation(reach, structure=foot) & free
                saturated = bool(np.array_equal(grown_reach, reach))
                reach = grown_reach
            if valid[k]:
                t = tgt[k, a[k]]
                if _circle_reached(reach, gx, gy, t, cell_m):
                    az_sets.append(np.ones(_BINS, bool))  # every azimuth (exactly)
                    continue
                az_sets.append(_azimuths(gx[reach] - t[0], gy[reach] - t[1], h))
                continue
            else:
                az_sets.append(np.zeros(_BINS, bool))
        reach_sets.append(az_sets)
    aasd = _aasd_bound(run, reach_sets)
    return Bound(
        pttr=float(np.mean(pttr_s)),
        standoff_error_m=float(np.nanmean(err_s)) if np.isfinite(err_s).any() else math.nan,
        asd_floor_m=float(np.nanmean(asd_s)) if np.isfinite(asd_s).any() else math.nan,
        aasd_rad=aasd,
        cell_m=cell_m,
        steps=k_steps,
        per_uav_pttr=pttr_s,
    )


def _azimuths(dx: FloatArray, dy: FloatArray, h: float) -> BoolArray:
    """The 1-degree azimuth bins (about the target) of every point of the cells whose centres
    are at (dx, dy) from it: a cell at distance d spans at most asin(h / d) either side."""
    w = 2.0 * np.pi / _BINS
    d = np.hypot(dx, dy)
    az = np.arctan2(dy, dx)
    half = np.arcsin(np.minimum(1.0, h / np.maximum(d, 1e-9)))
    lo = np.floor((az - half + np.pi) / w).astype(np.intp)
    hi = np.floor((az + half + np.pi) / w).astype(np.intp)
    if np.any(hi - lo + 1 >= _BINS):
        return np.ones(_BINS, bool)
    start = lo % _BINS
    diff = np.zeros(2 * _BINS + 1, np.int64)
    np.add.at(diff, start, 1)
    np.add.at(diff, start + (hi - lo + 1), -1)
    c = np.cumsum(diff)[: 2 * _BINS]
    present: BoolArray = (c[:_BINS] + c[_BINS:]) > 0
    return present


def _circle_reached(
    reach: BoolArray, gx: FloatArray, gy: FloatArray, t: FloatArray, cell_m: float
) -> bool:
    """Whether the reachable cells hold a whole circle (of cells, radius 1 km) about ``t``: the
    follower can then be at every azimuth about the target (each 1-degree bin is crossed)."""
    i0 = (t[0] - gx[0, 0]) / cell_m
    j0 = (t[1] - gy[0, 0]) / cell_m
    ang = np.linspace(-np.pi, np.pi, 16 * _BINS, endpoint=False)
    rad = 1000.0 / cell_m
    ii = np.rint(i0 + rad * np.cos(ang)).astype(np.intp)
    jj = np.rint(j0 + rad * np.sin(ang)).astype(np.intp)
    inside = (ii >= 0) & (ii < reach.shape[0]) & (jj >= 0) & (jj < reach.shape[1])
    return bool(inside.all() and reach[ii, jj].all())


def _aasd_bound(run: RunLog, az: list[list[BoolArray]]) -> float:
    """Lower bound of AASD from the followers' reachable azimuth sets (1-degree bins)."""
    width = 2.0 * np.pi / _BINS
    gaps = np.arange(_BINS) * width
    dev_of_gap = np.abs(np.minimum(gaps, 2 * np.pi - gaps) - np.pi / 2.0)
    dev_of_gap = np.maximum(dev_of_gap - 2.0 * width, 0.0)  # the binning relaxed
    idx = (np.arange(_BINS)[:, None] + np.arange(_BINS)[None, :]) % _BINS  # a1 + gap
    per_target = []
    for n in range(run.n_targets):
        devs = []
        for k in range(run.n_steps):
            fol = np.flatnonzero(run.assignment[k] == n)
            if fol.size < 2:
                continue
            if fol.size > 2:
                devs.append(0.0)
                continue
            a1, a2 = az[fol[0]][k], az[fol[1]][k]
            if a1.all() and a2.all():
                devs.append(0.0)
                continue
            have = (a1[:, None] & a2[idx]).any(axis=0)  # gap g reachable
            devs.append(float(dev_of_gap[have].min()) if have.any() else 0.0)
        if devs:
            per_target.append(float(np.mean(devs)))
    return float(np.mean(per_target)) if per_target else math.nan


def true_states_run(mission: Mission, seed: int = 1, steps: int | None = None) -> RunLog:
    """A true-states closed-loop run of the mission (its allocation feeds the bound)."""
    from gcs.tools.closed_loop import run_closed_loop

    run, _ = run_closed_loop(
        mission, seed, noise_sigma_rad=0.0, true_trajectories=True, steps=steps
    )
    return run


# ---- CLI --------------------------------------------------------------------------------------


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "bound",
        help="dynamic-programme bound of PTTR, |d - R_sf|, ASD and AASD for a mission",
        description=(
            "Backward dynamic programme over a grid: the best any path at up to the maximum "
            "speed could do from each UAV's real start, hills with the margin, with the "
            "allocation of a run (--run-log) or of a true-states run flown here."
        ),
    )
    p.add_argument("--mission", required=True, help="mission YAML file (with its truth section)")
    p.add_argument("--run-log", default=None, help="RunLog (.npz) whose allocation to use")
    p.add_argument("--alpha", type=float, default=None, help="alpha of the true-states run")
    p.add_argument("--seed", type=int, default=1, help="seed of the true-states run (default 1)")
    p.add_argument("--cell-m", type=float, default=100.0, help="grid cell (default 100 m)")
    p.add_argument("--json", default=None, metavar="OUT", help="write the bound as JSON here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gcs.mission_file import MissionError, load_mission
    from gcs.tools.closed_loop import with_alpha

    if not (math.isfinite(args.cell_m) and args.cell_m > 0):
        print(f"standoff-gcs bound: --cell-m: {args.cell_m:g}, expected > 0", file=sys.stderr)
        return 2
    try:
        mission = load_mission(args.mission, include_truth=True)
    except MissionError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    if args.alpha is not None:
        mission = with_alpha(mission, args.alpha)
    if args.run_log is not None:
        try:
            runlog = RunLog.load(args.run_log)
        except (OSError, KeyError, ValueError) as exc:
            print(f"standoff-gcs bound: --run-log: {args.run_log}: {exc}", file=sys.stderr)
            return 2
        if runlog.n_uavs != mission.n_uavs or runlog.n_targets != mission.n_targets:
            print(
                f"standoff-gcs bound: --run-log: {args.run_log}: not a run of this mission",
                file=sys.stderr,
            )
            return 2
    else:
        runlog = true_states_run(mission, args.seed)
    b = compute_bound(mission, runlog, args.cell_m)
    print(format_bound(mission.name, b))
    if args.json is not None:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(b.as_dict(), fh, indent=2, allow_nan=False)
            fh.write("\n")
    return 0


def format_bound(name: str, b: Bound) -> str:
    return (
        f"{name}: bound over {b.steps} steps, {b.cell_m:g} m grid: PTTR <= {b.pttr:.3f}, "
        f"mean |d - R_sf| >= {b.standoff_error_m:.0f} m, ASD floor {b.asd_floor_m:.0f} m, "
        f"AASD >= {b.aasd_rad:.3f} rad"
    )
