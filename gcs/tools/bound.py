"""``standoff-gcs bound``: how well any following law could do on a mission (a true bound).

For each UAV s, with the allocation n(s, k) of a run (its :class:`~gcs.metrics.RunLog`, or a
true-states run flown here) and the targets' true positions T_n(k), a backward dynamic
programme over square cells bounds the best score of any *real path*, i.e. any sequence x_k
with x_0 the UAV's start, |x_k+1 - x_k| <= v dt (v = v_max + the steady wind's speed: a ground
speed) and every x_k outside every hill grown by ``margin_m`` at the UAV's own (held) height.
``margin_m`` defaults to 0.9 of the mission's threat margin: the closed loop's hill filter holds
the margin only to within its step (least clearance, true states: ring 96 m and paper 123 m of
100 on paper-4uav; tests/test_bound.py checks the premise on every run it compares). Minimum
speed, acceleration, turn rate and the autopilot's lags are dropped, and UAVs are bounded one
by one (no separation), except AASD below.

Let U_k(x) be the best score-to-go of a real path at x at step k. W_k (per cell c) is a *bound*
when W_k(c) >= U_k(x) for every x a real path can be at at step k and every cell whose closed
square holds x; then W_0 at the start's cell bounds the whole score. Each relaxation below keeps
that property (by induction from W_K = 0), and the least of two bounds is a bound:

(a) one-step reach: |x - y| <= v dt with x, y in the squares of c, c' means the squares are
    within v dt: g sqrt(max(|i| - 1, 0)^2 + max(|j| - 1, 0)^2) <= v dt for the offset (i, j)
    (g the cell side), i.e. the disc of offsets grown by the 3 x 3 block (:func:`_reach_rects`,
    a union of rectangles: separable running maxima). W_k(c) = s_k(c) + max over reach W_k+1.
(b) scores: s_k(c) is the best over c's square: within 1.8 R_sf iff its nearest point is;
    |d - R_sf| no less than its least over the square (0 where the square spans the ring);
    max(d, R_sf) no less than max(d_min, R_sf).
(c) reach from the start (does not accumulate): |x_k - x_0| <= k v dt, and x_k is outside the
    hills (a square wholly inside one grown hill -- its 4 corners inside; a hill's section at one
    height is an ellipse, convex -- holds no real point) and one step from x_k-1. So x_k's cells
    are in R_k = free & {squares within k v dt of x_0} & reach(R_k-1), and W_k = -inf outside
    R_k is still a bound. Without (c) the grid's slack of about one cell per step accumulated
    from the start: a 100 m grid flew the approach at up to 97 m/s instead of 50.
(d) two grids: a fine grid (``fine_m``, default a quarter of ``cell_m``) over a window
    (+-``window_m``, default 2 km) about the allocated target at each step, the coarse grid
    elsewhere. The fine W_k follows (a)-(c) with W_k+1 taken from the fine window of step k+1
    where it has one and from the coarse cell holding the fine one elsewhere (a coarse cell's
    bound holds for every point of it); a coarse cell inside the window takes the least of its
    own W_k and the most of its fine cells' (their squares cover it). The slack per step is
    then one fine cell where the score is decided (approach, detours and catching up).
(e) the grid: the box of the targets and starts + 3 km, grown to hold every hill with its
    margin and a cell beyond. A real path clamped onto the box is again a real path (projection
    onto a box is 1-Lipschitz and the box's rim is outside the hills) that scores no worse
    (outside, every target is over 3 km away and the clamped point is nearer but still over
    3 km), so nothing is lost by leaving paths that leave the grid out (-inf outside).

Figures (definitions of :mod:`gcs.metrics`):

* ``pttr``: upper bound of PTTR (mean over UAVs of the best fraction of steps within 1.8 R_sf
  of the allocated target);
* ``standoff_error_m``: lower bound of mean |d - R_sf| (per UAV over its allocated steps, then
  over UAVs, as :func:`gcs.metrics.standoff_error_m`);
* ``asd_floor_m``: least mean of max(d, R_sf) any path reaches: ASD cannot settle at its ideal
  R_sf before the UAV has reached its ring (a follower inside its ring could show a smaller ASD,
  so this is the floor of ASD for one that keeps to the ring or outside it);
* ``aasd_rad``: lower bound of AASD from each follower's reach sets R_k of (c): at each step the
  azimuths about the target (1-degree bins, each cell spanning asin(h / d) either side of its
  centre's, h = g / sqrt 2; deviations relaxed by two bins) at which each follower can be; for
  two followers the least spacing deviation over reachable pairs, for three or more 0.

:func:`witness` flies the other side: the best real path of a strict programme (centre to
centre at most v dt apart, hills grown further by half a step and a cell), a lower estimate
of the relaxed optimum; the bound must not be below it (tests) and their distance is the
bound's remaining slack. Vectorised numpy/scipy; paper-4uav takes under a minute on one core.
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
DEFAULT_FINE = 4  # fine cells per coarse cell (side) in the window about the target
DEFAULT_WINDOW_M = 2000.0  # the fine window's half-width
MARGIN_SHARE = 0.9  # the hills grown by this share of the mission's margin (module docstring)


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
    fine_m: float = math.nan  # the fine cell (= cell_m: none)
    margin_m: float = math.nan  # the hills' growth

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
                    "fine_m": self.fine_m,
                    "margin_m": self.margin_m,
                }
            )
        )


def _reach_rects(rho: float, max_rects: int = 10) -> list[tuple[int, int]]:
    """Half-widths (a, b), in cells, of rectangles [-a, a] x [-b, b] whose union holds every cell
    offset (i, j) a square cell can reach within ``rho`` cell widths of its own square:
    g sqrt(max(|i| - 1, 0)^2 + max(|j| - 1, 0)^2) <= rho g, i.e. the disc D_rho = {a^2 + b^2 <=
    rho^2} of offsets grown by the 3 x 3 block. The staircase of D_rho is cut at its corners
    (exact union); beyond ``max_rects`` corners some are merged (a superset: still valid)."""
    rho = max(rho, 0.0) + 1e-9
    r = int(math.floor(rho))
    b = [int(math.floor(math.sqrt(max(rho * rho - a * a, 0.0)))) for a in range(r + 1)]
    corners = [a for a in range(r + 1) if a == r or b[a] > b[a + 1]]
    if len(corners) > max_rects:
        keep = np.unique(np.round(np.linspace(0, len(corners) - 1, max_rects)).astype(int))
        corners = [corners[i] for i in keep]
    out, prev = [], -1
    for a in corners:
        out.append((a + 1, b[prev + 1] + 1))  # |x| in (prev, a]: |y| <= b(prev + 1)
        prev = a
    return out


def _grow_max(v: Any, rects: list[tuple[int, int]], cval: float) -> Any:
    """Max of ``v`` over the union of ``rects`` about each cell (the last two axes), outside
    the grid ``cval``: separable 1-D running maxima (cost independent of the widths)."""
    best = None
    ax0, ax1 = v.ndim - 2, v.ndim - 1
    for a, b in rects:
        t = ndimage.maximum_filter1d(v, 2 * a + 1, axis=ax0, mode="constant", cval=cval)
        t = ndimage.maximum_filter1d(t, 2 * b + 1, axis=ax1, mode="constant", cval=cval)
        best = t if best is None else np.maximum(best, t, out=best)
    assert best is not None
    return best


@dataclass(frozen=True)
class _Grid:
    """Square cells of side g (m); centre (xs[i], ys[j])."""

    xs: FloatArray
    ys: FloatArray
    g: float

    @property
    def shape(self) -> tuple[int, int]:
        return (self.xs.size, self.ys.size)

    def square_dist(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Least and greatest distance (m) from point p (2,) to each cell's closed square."""
        dx = np.abs(self.xs - p[0])[:, None]
        dy = np.abs(self.ys - p[1])[None, :]
        half = 0.5 * self.g
        dmin = np.hypot(np.maximum(dx - half, 0.0), np.maximum(dy - half, 0.0))
        dmax = np.hypot(dx + half, dy + half)
        return dmin, dmax


def _grid(mission: Mission, run: RunLog, cell_m: float, margin_m: float) -> _Grid:
    """The targets' and starts' box + 3 km, grown to hold every hill (with its margin) and a
    cell beyond, so that clamping a real path onto the box keeps it outside the hills."""
    tgt = run.target_true_m[..., :2].reshape(-1, 2)
    starts = np.array([u.position_m for u in mission.uavs], float)[:, :2]
    lo = np.minimum(np.nanmin(tgt, axis=0), starts.min(axis=0)) - 3000.0
    hi = np.maximum(np.nanmax(tgt, axis=0), starts.max(axis=0)) + 3000.0
    for h in mission.hard_threats:
        r = max(h.semi_axes_m[0], h.semi_axes_m[1]) + margin_m + cell_m
        c = np.asarray(h.center_m[:2], float)
        lo, hi = np.minimum(lo, c - r), np.maximum(hi, c + r)
    nx = int(math.ceil((hi[0] - lo[0]) / cell_m)) + 1
    ny = int(math.ceil((hi[1] - lo[1]) / cell_m)) + 1
    return _Grid(lo[0] + cell_m * np.arange(nx), lo[1] + cell_m * np.arange(ny), cell_m)


def _free_cells(threats: ThreatMap, grid: _Grid, z: float, margin_m: float) -> BoolArray:
    """Cells not wholly inside one hill grown by ``margin_m`` at height z: a hill's section at
    one height is an ellipse (convex), so a square lies inside it iff its 4 corners do."""
    free = np.ones(grid.shape, bool)
    half = 0.5 * grid.g
    cx = np.concatenate([grid.xs - half, grid.xs[-1:] + half])  # corner lines
    cy = np.concatenate([grid.ys - half, grid.ys[-1:] + half])
    for m in range(threats.n_hard):  # each hill over its own box of corners only
        c = threats.hard_center_m[m, :2]
        r = float(np.max(threats.hard_semi_axes_m[m, :2])) + margin_m
        i0, i1 = np.searchsorted(cx, [c[0] - r, c[0] + r])
        j0, j1 = np.searchsorted(cy, [c[1] - r, c[1] + r])
        if i1 - i0 < 2 or j1 - j0 < 2:
            continue
        cxy = np.stack(np.meshgrid(cx[i0:i1], cy[j0:j1], indexing="ij"), -1)
        which = np.array([m], np.intp)
        inside = threats.grown_f_xy(cxy, np.asarray(z, float), margin_m, which)[..., 0] > 0.0
        whole = inside[:-1, :-1] & inside[1:, :-1] & inside[:-1, 1:] & inside[1:, 1:]
        free[i0 : i1 - 1, j0 : j1 - 1] &= ~whole
    return free


def _forward_reach(
    grid: _Grid, free: BoolArray, x0: FloatArray, step_m: float, k_steps: int, use_start: bool
) -> list[BoolArray]:
    """Cells a real path from x0 can be in at each step k (a superset; module docstring, (c)):
    free, within k step_m of x0 (``use_start``) and within one step of the set before. The list
    ends (its last set holds for every later step) once the sets stop changing."""
    dmin0, _ = grid.square_dist(x0)
    reach = [dmin0 <= 0.0]
    far = float(np.hypot(np.ptp(grid.xs) + grid.g, np.ptp(grid.ys) + grid.g))
    rects = _reach_rects(step_m / grid.g)
    for k in range(1, k_steps):
        cur = free & _grow_max(reach[-1].view(np.uint8), rects, 0.0).astype(bool)
        if use_start:
            cur &= dmin0 <= k * step_m + 1e-6
        if np.array_equal(cur, reach[-1]) and (not use_start or k * step_m >= far):
            break
        reach.append(cur)
    return reach


def _scores(sub: _Grid, t: FloatArray, r_sf: float) -> FloatArray:
    """(3, X, Y) best score of each cell's square at one step, as maximised: [within 1.8 R_sf,
    -|d - R_sf|, -max(d, R_sf)] (module docstring, (b))."""
    dmin, dmax = sub.square_dist(t)
    c_err = np.maximum(np.maximum(dmin - r_sf, r_sf - dmax), 0.0)
    return np.stack([(dmin <= PTTR_FACTOR * r_sf).astype(float), -c_err, -np.maximum(dmin, r_sf)])


def compute_bound(
    mission: Mission,
    run: RunLog,
    cell_m: float = 100.0,
    fine_m: float | None = None,
    window_m: float = DEFAULT_WINDOW_M,
    use_start: bool = True,
    margin_m: float | None = None,
) -> Bound:
    """The bound for ``mission`` with the allocation and true target positions of ``run``.

    ``cell_m``: the coarse grid; ``fine_m``: the fine grid about the allocated target (default
    ``cell_m`` / 4; ``cell_m`` or more: none), ``window_m`` its half-width; ``use_start``: keep
    each step's cells within a straight-line reach of the start; ``margin_m``: the hills'
    growth (default half the mission's threat margin). ``fine_m=cell_m, use_start=False`` is
    the plain one-step programme of the coarse grid."""
    p = mission.params
    dt = p.dt_s
    r_sf = p.standoff_m
    margin = MARGIN_SHARE * p.threat_margin_m if margin_m is None else float(margin_m)
    grid = _grid(mission, run, cell_m, margin)
    g = grid.g
    f = int(round(cell_m / (cell_m / DEFAULT_FINE if fine_m is None else fine_m)))
    fine = f >= 2
    if fine:
        gf = cell_m / f
        lo = grid.xs[0] - 0.5 * g + 0.5 * gf, grid.ys[0] - 0.5 * g + 0.5 * gf
        fgrid = _Grid(
            lo[0] + gf * np.arange(f * grid.xs.size), lo[1] + gf * np.arange(f * grid.ys.size), gf
        )
        half_c = int(math.ceil(window_m / g))  # window half-width, coarse cells
    tgt = run.target_true_m[..., :2]  # (K, N, 2)
    k_steps = run.n_steps
    threats = ThreatMap.from_mission(mission)
    wind = mission.wind
    v_extra = wind.speed_mps
    if wind.gusts is not None:
        v_extra += 3.0 * math.sqrt(2.0) * wind.gusts.intensity_mps
        log.warning("bound: gusts are unbounded; ground speed taken as v_max + wind + 3 sigma")
    n_uav = mission.n_uavs
    nx, ny = grid.shape
    pttr_s = np.zeros(n_uav)
    err_s = np.full(n_uav, np.nan)
    asd_s = np.full(n_uav, np.nan)
    reach_sets: list[list[BoolArray]] = []
    for s, u in enumerate(mission.uavs):
        step_m = (u.speed_max_mps + v_extra) * dt
        x0 = np.asarray(u.position_m[:2], float)
        z = float(u.position_m[2])
        free = _free_cells(threats, grid, z, margin)
        reach = _forward_reach(grid, free, x0, step_m, k_steps, use_start)
        rects = _reach_rects(step_m / g)
        a = run.assignment[:, s]
        valid = (a >= 0) & (a < run.n_targets)
        if fine:
            free_f = _free_cells(threats, fgrid, z, margin)
            rects_f = _reach_rects(step_m / gf)
            pad = max(max(ra, rb) for ra, rb in rects_f)
        w_c = np.zeros((3, nx, ny))  # W_{k+1} on the coarse grid
        w_f: FloatArray | None = None  # W_{k+1} on the fine window box_f
        box_f = (0, 0, 0, 0)
        start_f = np.zeros(0, bool)
        for k in range(k_steps - 1, -1, -1):
            fwd = reach[min(k, len(reach) - 1)]
            last = k == k_steps - 1
            own = _scores(grid, tgt[k, a[k]], r_sf) if valid[k] else np.zeros((3, nx, ny))
            nxt_c = w_c
            w_c = own if last else own + _grow_max(w_c, rects, -np.inf)
            new_f: FloatArray | None = None
            if fine and valid[k]:
                # the fine window: coarse cells within half_c of the target, f x f fine each
                ci = np.clip(np.floor((tgt[k, a[k]] - (grid.xs[0], grid.ys[0])) / g + 0.5), 0, None)
                c0 = np.maximum(ci.astype(int) - half_c, 0)
                c1 = np.minimum(ci.astype(int) + half_c + 1, (nx, ny))
                i0, j0, i1, j1 = f * c0[0], f * c0[1], f * c1[0], f * c1[1]
                sub = _Grid(fgrid.xs[i0:i1], fgrid.ys[j0:j1], gf)
                own_f = _scores(sub, tgt[k, a[k]], r_sf)
                if not last:
                    # W_{k+1} on the box grown by the reach: fine where known, else coarse
                    p0, q0 = max(i0 - pad, 0), max(j0 - pad, 0)
                    p1, q1 = min(i1 + pad, f * nx), min(j1 + pad, f * ny)
                    ii, jj = np.arange(p0, p1) // f, np.arange(q0, q1) // f
                    nxt = nxt_c[:, ii][:, :, jj]
                    if w_f is not None:
                        b0, b1, d0, d1 = box_f
                        u0, u1 = max(b0, p0), min(b1, p1)
                        v0, v1 = max(d0, q0), min(d1, q1)
                        if u0 < u1 and v0 < v1:
                            nxt[:, u0 - p0 : u1 - p0, v0 - q0 : v1 - q0] = w_f[
                                :, u0 - b0 : u1 - b0, v0 - d0 : v1 - d0
                            ]
                    grown = _grow_max(nxt, rects_f, -np.inf)
                    own_f = own_f + grown[:, i0 - p0 : i1 - p0, j0 - q0 : j1 - q0]
                ok = free_f[i0:i1, j0:j1] & fwd[np.arange(i0, i1) // f][:, np.arange(j0, j1) // f]
                if use_start:
                    ok &= sub.square_dist(x0)[0] <= k * step_m + 1e-6
                own_f[:, ~ok] = -np.inf
                new_f = own_f
                # the coarse cells of the box: the most of their fine cells' bounds
                blk = own_f.reshape(3, c1[0] - c0[0], f, c1[1] - c0[1], f).max(axis=(2, 4))
                view = w_c[:, c0[0] : c1[0], c0[1] : c1[1]]
                np.minimum(view, blk, out=view)
                box_f = (i0, i1, j0, j1)
                if k == 0:
                    start_f = sub.square_dist(x0)[0] <= 0.0
            w_f = new_f
            w_c[:, ~fwd] = -np.inf
        start = reach[0]
        w0 = w_c[:, start].min(axis=1)
        if w_f is not None and start_f.any():
            w0 = np.minimum(w0, w_f[:, start_f].min(axis=1))
        cnt = int(valid.sum())
        pttr_s[s] = float(w0[0]) / k_steps
        if cnt:
            err_s[s] = -float(w0[1]) / cnt
            asd_s[s] = -float(w0[2]) / cnt
        # forward reachable sets (for AASD), kept as azimuth sets per step
        az_sets: list[BoolArray] = []
        xs_g, ys_g = np.meshgrid(grid.xs, grid.ys, indexing="ij")
        h = g / math.sqrt(2.0)
        for k in range(k_steps):
            fwd = reach[min(k, len(reach) - 1)]
            if valid[k]:
                t = tgt[k, a[k]]
                if _circle_reached(fwd, xs_g, ys_g, t, g):
                    az_sets.append(np.ones(_BINS, bool))  # every azimuth (exactly)
                    continue
                az_sets.append(_azimuths(xs_g[fwd] - t[0], ys_g[fwd] - t[1], h))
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
        fine_m=cell_m / f if fine else cell_m,
        margin_m=margin,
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
    p.add_argument(
        "--guidance",
        choices=("paper", "ring"),
        default=None,
        help="guidance of the true-states run (default: the mission's)",
    )
    p.add_argument("--cell-m", type=float, default=100.0, help="grid cell (default 100 m)")
    p.add_argument(
        "--fine-m",
        type=float,
        default=None,
        help="fine cell in the window about each target (default a quarter of --cell-m; "
        "--cell-m or more: none)",
    )
    p.add_argument(
        "--window-m",
        type=float,
        default=DEFAULT_WINDOW_M,
        help="fine window half-width (default 2000 m)",
    )
    p.add_argument(
        "--margin-m",
        type=float,
        default=None,
        help="hills grown by this (default 0.9 of the mission's threat margin)",
    )
    p.add_argument("--json", default=None, metavar="OUT", help="write the bound as JSON here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gcs.mission_file import MissionError, load_mission
    from gcs.tools.closed_loop import with_alpha

    for key, val, least in (
        ("--cell-m", args.cell_m, 0.0),
        ("--fine-m", args.fine_m, 0.0),
        ("--window-m", args.window_m, 0.0),
        ("--margin-m", args.margin_m, -1.0),
    ):
        if val is not None and not (math.isfinite(val) and val > least):
            want = ">= 0" if least < 0 else "> 0"
            print(f"standoff-gcs bound: {key}: {val:g}, expected {want}", file=sys.stderr)
            return 2
    try:
        mission = load_mission(args.mission, include_truth=True)
    except MissionError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    if args.alpha is not None:
        mission = with_alpha(mission, args.alpha)
    if args.guidance is not None:
        from dataclasses import replace

        mission = replace(mission, params=replace(mission.params, guidance=args.guidance))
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
    b = compute_bound(
        mission,
        runlog,
        args.cell_m,
        fine_m=args.fine_m,
        window_m=args.window_m,
        margin_m=args.margin_m,
    )
    print(format_bound(mission.name, b))
    if args.json is not None:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(b.as_dict(), fh, indent=2, allow_nan=False)
            fh.write("\n")
    return 0


def format_bound(name: str, b: Bound) -> str:
    return (
        f"{name}: bound over {b.steps} steps, {b.cell_m:g} m grid ({b.fine_m:g} m about the "
        f"targets), hills + {b.margin_m:g} m: PTTR <= {b.pttr:.3f}, "
        f"mean |d - R_sf| >= {b.standoff_error_m:.0f} m, ASD floor {b.asd_floor_m:.0f} m, "
        f"AASD >= {b.aasd_rad:.3f} rad"
    )


# ---- a real path (a lower estimate of the relaxed optimum) -------------------------------------


@dataclass(frozen=True)
class Witness:
    """Best real paths found by a strict programme on cell centres (see :func:`witness`)."""

    pttr: float  # mean over UAVs of the paths' PTTR
    per_uav_pttr: FloatArray  # (S,)
    paths_m: FloatArray | None  # (K, S, 2) the paths (with ``trace``), else None
    cell_m: float


def witness(
    mission: Mission,
    run: RunLog,
    cell_m: float = 50.0,
    margin_m: float | None = None,
    trace: bool = False,
) -> Witness:
    """The best PTTR of real paths of a strict programme: from each UAV's start, then from cell
    centre to cell centre at most v_max dt apart (a straight segment flown at up to v_max), on
    centres outside every hill grown by the bound's margin + v_max dt / 2 + a cell (so the
    segments keep the margin; :func:`path_clearance_m` checks it), scored exactly at the
    centres. Minimum speed and turn limits are dropped as in the bound, so this is no bound of
    a following law; it is a real path the bound must not beat (the relaxed optimum lies
    between the two)."""
    p = mission.params
    dt = p.dt_s
    r_pttr = PTTR_FACTOR * p.standoff_m
    margin = MARGIN_SHARE * p.threat_margin_m if margin_m is None else float(margin_m)
    grid = _grid(mission, run, cell_m, margin)
    threats = ThreatMap.from_mission(mission)
    tgt = run.target_true_m[..., :2]
    k_steps = run.n_steps
    gx, gy = np.meshgrid(grid.xs, grid.ys, indexing="ij")
    per = np.zeros(mission.n_uavs)
    paths = np.zeros((k_steps, mission.n_uavs, 2)) if trace else None
    for s, u in enumerate(mission.uavs):
        step_m = u.speed_max_mps * dt
        if cell_m > step_m:
            raise ValueError(f"witness: cell_m {cell_m:g} m, expected at most v_max dt {step_m:g}")
        x0 = np.asarray(u.position_m[:2], float)
        z = np.asarray(u.position_m[2], float)
        if threats.n_hard:
            buf = margin + 0.5 * step_m + cell_m
            f = threats.grown_f_xy(np.stack([gx, gy], -1), z, buf)
            ok = ~(f >= 0.0).any(axis=-1)
        else:
            ok = np.ones(grid.shape, bool)
        rects = [(a - 1, b - 1) for a, b in _reach_rects(step_m / cell_m)]  # centre distance
        a = run.assignment[:, s]
        valid = (a >= 0) & (a < run.n_targets)
        v = np.zeros(grid.shape)
        hist: list[FloatArray] = []
        for k in range(k_steps - 1, 0, -1):
            if k < k_steps - 1:
                v = _grow_max(v, rects, -np.inf)
            if valid[k]:
                t = tgt[k, a[k]]
                v = v + (np.hypot(gx - t[0], gy - t[1]) <= r_pttr)
            v = np.where(ok, v, -np.inf)
            if trace:
                hist.insert(0, v.astype(np.float32))
        first = (np.hypot(gx - x0[0], gy - x0[1]) <= step_m) & ok
        s0 = float(valid[0] and np.hypot(*(x0 - tgt[0, a[0]])) <= r_pttr)
        per[s] = (s0 + float(v[first].max())) / k_steps
        if paths is not None:
            paths[0, s] = x0
            cur = np.flatnonzero(np.where(first, v, -np.inf) == v[first].max())[0]
            i, j = np.unravel_index(cur, grid.shape)
            for k in range(1, k_steps):
                paths[k, s] = (grid.xs[i], grid.ys[j])
                if k == k_steps - 1:
                    break
                nxt = hist[k]  # W_{k+1}
                di = np.arange(-rects[-1][0] - 1, rects[-1][0] + 2)
                best, bij = -np.inf, (i, j)
                for ddi in di:
                    for ddj in range(-rects[0][1] - 1, rects[0][1] + 2):
                        ii, jj = i + ddi, j + ddj
                        if not (0 <= ii < grid.shape[0] and 0 <= jj < grid.shape[1]):
                            continue
                        if math.hypot(ddi, ddj) * cell_m > step_m + 1e-9:
                            continue
                        if nxt[ii, jj] > best:
                            best, bij = float(nxt[ii, jj]), (ii, jj)
                i, j = bij
    return Witness(float(np.mean(per)), per, paths, cell_m)


def path_clearance_m(mission: Mission, paths_m: FloatArray, margin_m: float) -> float:
    """Least value, over the segments of ``paths_m`` (K, S, 2; at each UAV's start height)
    sampled every 2 m, of the hills' grown F at ``margin_m`` (negative: outside them all)."""
    threats = ThreatMap.from_mission(mission)
    if not threats.n_hard:
        return -math.inf
    worst = -math.inf
    for s, u in enumerate(mission.uavs):
        a, b = paths_m[:-1, s], paths_m[1:, s]
        n = int(np.ceil(np.max(np.hypot(*(b - a).T)) / 2.0)) + 1
        tt = np.linspace(0.0, 1.0, n)[:, None, None]
        pts = a[None] + tt * (b - a)[None]
        f = threats.grown_f_xy(pts, np.asarray(u.position_m[2], float), margin_m)
        worst = max(worst, float(f.max()))
    return worst
