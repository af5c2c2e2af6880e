"""``standoff-gcs bound``: how well any following law could do on a mission (a true bound).

For each UAV s, with the allocation n(s, k) of a run (its :class:`~gcs.metrics.RunLog`, or a
true-states run flown here) and the targets' true positions T_n(k), a backward dynamic
programme over square cells bounds the best score of any *real path*, i.e. any sequence x_k
with x_0 the UAV's start, |x_k+1 - x_k| <= v dt (v = v_max + the steady wind's speed: a ground
speed), every x_k outside every hill grown by ``margin_m`` at the UAV's own (held) height and,
with ``soft`` (the default), every x_k for k >= 1 where the air defences' total G is below the
run's G_TH (the rule a law with no step above G_TH keeps; (h) below).
``margin_m`` defaults to 0.9 of the mission's threat margin: the closed loop's hill filter holds
the margin only to within its step (least clearance, true states: ring 96 m and paper 123 m of
100 on paper-4uav; tests/test_bound.py checks the premise on every run it compares). The
start state (speed, heading) with the acceleration and turn-rate limits bounds where x_k can be
(c); after that minimum speed, acceleration, turn rate and the autopilot's lags are dropped, and
UAVs are bounded one by one (no separation), except AASD below.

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
(c) reach from the start (does not accumulate): x_k is in the start reach S_k, outside the
    hills (a square wholly inside one grown hill -- its 4 corners inside; a hill's section at one
    height is an ellipse, convex -- holds no real point) and one step from x_k-1. So x_k's cells
    are in R_k = free & {squares that meet S_k} & reach(R_k-1), and W_k = -inf outside R_k is
    still a bound. S_k (:func:`_start_reach`): the UAV flies v (cos psi, sin psi) through the
    air with psi(0) = psi_0, |psi'| <= omega (the larger turn-rate limit) and v between max(v_min,
    v_0 + a_min t) and min(v_max, v_0 + a_max t) (v_0 the start airspeed), and the air moves by
    the steady wind w (gusts: 3 sigma on top in any direction). So y = x_k - x_0 - w t_k is at
    most D_k = int min(v_max, v_0 + a_max t) dt from 0, and for every direction u at angle phi
    from psi_0, y . u <= int f dt with f(t) = the most of v cos(max(|phi| - omega t, 0)) over
    those speeds (psi(t) is within omega t of psi_0, so cos(psi - phi) <= cos(max(|phi| -
    omega t, 0))). f does not decrease (v_max's limit grows, the angle shrinks; where the cosine
    is negative the least speed, which does not grow, is the most), so right-hand sums bound
    the integrals. S_k is the disc D_k cut by 72 half-planes (kept for the first 120 s; the disc
    after). Premise: the airframe keeps the mission's turn-rate and acceleration limits (the
    kinematic and JSBSim airframes clip to them; the ArduPlane model's coordinated turn at its
    45 deg bank, g / V, exceeds 20 deg/s below 28 m/s: it starts at 30 m/s and slows at
    0.3 m/s^2, but ``dynamics=False`` / ``--no-start-state`` drops the premise). A square
    meets a half-plane iff its least point along u does. Without (c) the
    grid's slack of about one cell per step accumulated from the start: a 100 m grid flew the
    approach at up to 97 m/s instead of 50.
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
(f) blocks (``block`` m > 1; default 1, off: on paper-4uav and the knoll test it was looser,
    0.9407 at m = 2 against 0.9401): W only at anchors k = 0, m, 2m, ..., moving m v dt between
    them (the slack of one cell per block instead of per step), and a step k + r in between
    scored from both anchors at once: its best score within r steps of x_k (resp. m - r of
    x_k+m) among its own R cells is a bound from either side, so is their mean weighted
    (m - r) / m and r / m, which is separable.
(g) heading (``heading_bins`` > 0; off by default, minutes of CPU): in the fine window the PTTR
    part of W is refined over (cell, heading bin) with the turn-rate limit and the minimum
    airspeed kept after the start (a reach annulus sector per step, widened by the bin and the
    cell), capped by the plain fine W and fed back into the coarse cells; proof in
    :mod:`gcs.tools.bound_heading`. Same premise as (c). :mod:`gcs.tools.bound_flyable` flies
    the matching witness (a path with the minimum speed and turn rate kept).
(h) soft threats (``soft``, on by default): a law that keeps every step below G_TH (the goal
    of 0 steps above it; :func:`gcs.metrics.steps_above_gth` counts G >= G_TH at the steps) is
    never at a step in a square where G >= G_TH everywhere, so such cells leave the free set
    from k = 1 (the start is where it is). Each term lambda_m exp(-1/2 d^T Q_m^-1 d) takes
    its least over a square at a corner (its exponent is concave, a square convex), and the
    sum of the terms' least values is no more than the least of the sum: a cell is dropped
    where that sum is >= G_TH (:func:`_soft_free_cells`). A UAV that starts at G >= G_TH
    cannot keep the rule; it is bounded without it (logged).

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
centre at most v dt apart, no segment into a grown hill (:func:`_segment_safe`), inside S_k), a
member of the relaxed set, so a lower estimate of the relaxed optimum; the bound must not be
below it (tests) and their distance is the bound's remaining slack. Vectorised numpy/scipy;
paper-4uav takes under a minute on one core.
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
DEFAULT_BLOCK = 1  # steps per block of (f)
DEFAULT_WITNESS_WINDOW_M = 3000.0  # the witness path keeps this near its target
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
    soft_g_th: float = math.nan  # (h) every step kept below this G (NaN: soft threats not used)
    block: int = 1  # steps per block of (f)
    heading_bins: int = 0  # (g): heading bins (0: off)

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
                    "soft_g_th": self.soft_g_th,
                    "block": self.block,
                    "heading_bins": self.heading_bins,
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


def _soft_free_cells(threats: ThreatMap, grid: _Grid, g_th: float) -> BoolArray:
    """(h): cells with a point where the air defences' G is below ``g_th`` (all, where
    ``g_th`` is NaN or there are none). A cell is dropped where the sum over the threats of
    each term's least over its square (at one of its 4 corners: the term's exponent is
    concave) is >= ``g_th``, a lower bound of G everywhere in it. A term is left out (0, so the
    sum stays a lower bound) more than 7 of its largest standard deviations from its centre."""
    free = np.ones(grid.shape, bool)
    if threats.soft_intensity.size == 0 or not math.isfinite(g_th):
        return free
    half = 0.5 * grid.g
    cx = np.concatenate([grid.xs - half, grid.xs[-1:] + half])  # corner lines
    cy = np.concatenate([grid.ys - half, grid.ys[-1:] + half])
    low = np.zeros(grid.shape)
    for m in range(threats.soft_intensity.size):  # each threat over its own box of corners
        c = threats.soft_center_m[m, :2]
        r = 7.0 * float(threats.soft_sigma_max_m[m])
        i0, i1 = np.searchsorted(cx, [c[0] - r, c[0] + r])
        j0, j1 = np.searchsorted(cy, [c[1] - r, c[1] + r])
        if i1 - i0 < 2 or j1 - j0 < 2:
            continue
        dx = (cx[i0:i1] - c[0])[:, None]
        dy = (cy[j0:j1] - c[1])[None, :]
        qi = threats.soft_cov_inv[m]
        q = qi[0, 0] * dx * dx + (qi[0, 1] + qi[1, 0]) * dx * dy + qi[1, 1] * dy * dy
        term = threats.soft_intensity[m] * np.exp(-0.5 * q)  # eq. 3 at the corners
        least = np.minimum(
            np.minimum(term[:-1, :-1], term[1:, :-1]), np.minimum(term[:-1, 1:], term[1:, 1:])
        )
        low[i0 : i1 - 1, j0 : j1 - 1] += least
    free &= low < g_th
    return free


def _keeps_soft_rule(threats: ThreatMap, x0: FloatArray, g_th: float, name: str) -> bool:
    """(h) applies to a UAV whose start is below G_TH (else it is bounded without it)."""
    if threats.soft_intensity.size == 0 or not math.isfinite(g_th):
        return False
    if float(threats.soft_g(np.asarray(x0, float)[:2])) < g_th:
        return True
    log.warning("bound: %s starts at G >= G_TH %.3g; bounded without the soft rule", name, g_th)
    return False


@dataclass(frozen=True)
class _StartReach:
    """(c) with the start state: where x_k can be (module docstring). ``dist[k]``: the farthest
    x_k can be from the drifted start x0 + w t_k; ``h[k, d]``: the most of (x_k - x0 - w t_k)
    . u_d for the directions ``u[d]`` (steps k < h.shape[0]); ``dt`` the step (s)."""

    x0: FloatArray  # (2,) start, ENU m
    wind: FloatArray  # (2,) steady wind, m/s
    dt: float
    dist: FloatArray  # (K,)
    h: FloatArray  # (KH, D)
    u: FloatArray  # (D, 2)

    def ok(self, grid: _Grid, k: int, sl: tuple[slice, slice] | None = None) -> BoolArray:
        """Cells of ``grid`` whose closed squares may hold x_k (all constraints at once)."""
        c = self.x0 + self.wind * (k * self.dt)
        dmin, _ = grid.square_dist(c)
        ok: BoolArray = dmin <= self.dist[k] + 1e-6
        if k < self.h.shape[0] and ok.any():
            ii, jj = np.nonzero(ok)  # only the cells inside the disc
            i0, i1, j0, j1 = ii.min(), ii.max() + 1, jj.min(), jj.max() + 1
            dx = (grid.xs[i0:i1] - c[0])[:, None]
            dy = (grid.ys[j0:j1] - c[1])[None, :]
            half = 0.5 * grid.g
            box = ok[i0:i1, j0:j1]
            for d in range(self.u.shape[0]):
                ux, uy = self.u[d]
                # the square's least (p - c) . u: its centre's less half a side per axis
                box &= dx * ux + dy * uy - half * (abs(ux) + abs(uy)) <= self.h[k, d] + 1e-6
        return ok


def _start_reach(
    u: Any,
    wind_mps: FloatArray,
    extra_mps: float,
    dt: float,
    k_steps: int,
    dynamics: bool,
    heading_s: float = 120.0,
    n_dir: int = 72,
    sub_s: float = 0.01,
) -> _StartReach:
    """The start reach of (c) for UAV ``u`` (a :class:`~gcs.mission.UavSpec`). Air-relative
    velocity v (cos psi, sin psi) with psi within omega t of the start heading psi_0 (omega the
    larger turn-rate limit) and v between max(v_min, v_0 + a_min t) and min(v_max, v_0 + a_max
    t); the ground moves by the steady wind w on top, and by at most ``extra_mps`` (gusts) in
    any direction. For a direction u at angle phi from psi_0, v . u <= f(t) = the most of v
    cos(max(|phi| - omega t, 0)) over the speeds; f does not decrease in t, so the right-hand
    sums of f over ``sub_s`` bound its integral. With ``dynamics`` off: v_max from the start,
    any heading (the plain disc)."""
    n = int(math.ceil(k_steps * dt / sub_s))
    tau = sub_s * np.arange(1, n + 1)
    if dynamics:
        v_hi = np.minimum(u.speed_max_mps, u.speed_mps + u.accel_max_mps2 * tau)
        v_lo = np.maximum(u.speed_min_mps, u.speed_mps + u.accel_min_mps2 * tau)
    else:
        v_hi = np.full(n, float(u.speed_max_mps))
        v_lo = np.zeros(n)
    per = int(round(dt / sub_s))
    at = np.minimum(per * np.arange(k_steps), n)  # sums up to t_k
    cum = np.concatenate([[0.0], np.cumsum(v_hi * sub_s)])
    t_k = dt * np.arange(k_steps)
    dist = cum[at] + extra_mps * t_k
    kh = min(k_steps, int(heading_s / dt) + 1) if dynamics else 0
    omega = max(abs(u.turn_rate_min_radps), abs(u.turn_rate_max_radps))
    phi = 2.0 * np.pi * np.arange(n_dir) / n_dir
    rel = np.abs((phi + np.pi) % (2.0 * np.pi) - np.pi)  # |phi| from the heading, [0, pi]
    h = np.zeros((kh, n_dir))
    if kh:
        m = per * (kh - 1)
        cosv = np.cos(np.maximum(rel[None, :] - omega * tau[:m, None], 0.0))
        f = np.where(cosv >= 0.0, v_hi[:m, None] * cosv, v_lo[:m, None] * cosv)
        cf = np.concatenate([np.zeros((1, n_dir)), np.cumsum(f * sub_s, axis=0)])
        h = cf[per * np.arange(kh)] + extra_mps * t_k[:kh, None]
    ang = u.heading_rad + phi
    dirs = np.stack([np.cos(ang), np.sin(ang)], -1)
    return _StartReach(np.asarray(u.position_m[:2], float), wind_mps, dt, dist, h, dirs)


def _scores(sub: _Grid, t: FloatArray, r_sf: float) -> FloatArray:
    """(3, X, Y) best score of each cell's square at one step, as maximised: [within 1.8 R_sf,
    -|d - R_sf|, -max(d, R_sf)] (module docstring, (b))."""
    dmin, dmax = sub.square_dist(t)
    c_err = np.maximum(np.maximum(dmin - r_sf, r_sf - dmax), 0.0)
    return np.stack([(dmin <= PTTR_FACTOR * r_sf).astype(float), -c_err, -np.maximum(dmin, r_sf)])


def _forward_reach(
    grid: _Grid,
    free: BoolArray,
    x0: FloatArray,
    start: _StartReach | None,
    step_m: float,
    k_steps: int,
) -> list[BoolArray]:
    """Cells a real path from x0 can be in at each step k (a superset; module docstring, (c)):
    free, within the start reach (``start``; None: not used) and within one step of the set
    before. The list ends (its last set holds for every later step) once the sets stop
    changing and the start reach holds the whole grid from then on."""
    dmin0, _ = grid.square_dist(x0)
    reach = [dmin0 <= 0.0]
    far = float(np.hypot(np.ptp(grid.xs) + grid.g, np.ptp(grid.ys) + grid.g))
    rects = _reach_rects(step_m / grid.g)
    for k in range(1, k_steps):
        cur = free & _grow_max(reach[-1].view(np.uint8), rects, 0.0).astype(bool)
        settled = True
        if start is not None:
            cur &= start.ok(grid, k)
            w = float(np.hypot(*start.wind))
            # the drifted disc holds the whole grid now and later (it grows faster than it drifts)
            grows = start.dist[-1] - start.dist[k] >= w * start.dt * (k_steps - 1 - k) - 1e-6
            settled = k >= start.h.shape[0] and start.dist[k] - w * k * start.dt >= far and grows
        if settled and np.array_equal(cur, reach[-1]):
            break
        reach.append(cur)
    return reach


def _blocks(k_steps: int, block: int) -> list[tuple[int, list[tuple[int, int, float]]]]:
    """Anchors k = 0, m, 2m, ... (m = ``block``) and the steps each scores, as (step, offset
    from the anchor, weight): the anchor itself with weight 1; a step r steps after an anchor
    and m - r before the next one with weight (m - r) / m at the first and r / m at the second
    (the least of two bounds is at most their weighted mean, module docstring (f)); the last
    anchor takes every step after it with weight 1."""
    m = max(int(block), 1)
    anchors = list(range(0, k_steps, m))
    members: list[list[tuple[int, int, float]]] = [[] for _ in anchors]
    for kk in range(k_steps):
        b, r = divmod(kk, m)
        if r == 0 or b + 1 >= len(anchors):
            members[b].append((kk, r, 1.0))
        else:
            members[b].append((kk, r, (m - r) / m))
            members[b + 1].append((kk, r - m, r / m))
    return list(zip(anchors, members, strict=True))


def _pad(rects: list[tuple[int, int]]) -> int:
    return max(max(ra, rb) for ra, rb in rects)


def compute_bound(
    mission: Mission,
    run: RunLog,
    cell_m: float = 100.0,
    fine_m: float | None = None,
    window_m: float = DEFAULT_WINDOW_M,
    use_start: bool = True,
    margin_m: float | None = None,
    block: int = DEFAULT_BLOCK,
    dynamics: bool = True,
    heading_bins: int = 0,
    heading_window_m: float | None = None,
    soft: bool = True,
) -> Bound:
    """The bound for ``mission`` with the allocation and true target positions of ``run``.

    ``cell_m``: the coarse grid; ``fine_m``: the fine grid about the allocated target (default
    ``cell_m`` / 4; ``cell_m`` or more: none), ``window_m`` its half-width; ``use_start``: keep
    each step's cells within the reach of the start (c); ``dynamics``: that reach with the start
    speed, heading, acceleration and turn-rate limits (else v_max in any direction);
    ``margin_m``: the hills' growth (default 0.9 of the mission's threat margin); ``block``:
    steps per block of (f). ``fine_m=cell_m, use_start=False, block=1`` is the plain one-step
    programme of the coarse grid. ``heading_bins`` > 0: the heading-augmented PTTR bound (g) in
    the fine window with that many heading bins (:mod:`gcs.tools.bound_heading`; needs the fine
    grid and ``block`` 1), over the fine cells within ``heading_window_m`` of the target on
    each axis (default the whole fine window; elsewhere the plain fine bound, any heading).
    ``soft``: keep every step k >= 1 out of the cells where G >= the run's G_TH throughout (h);
    False: the bound of any path, air defences or not."""
    p = mission.params
    dt = p.dt_s
    r_sf = p.standoff_m
    margin = MARGIN_SHARE * p.threat_margin_m if margin_m is None else float(margin_m)
    grid = _grid(mission, run, cell_m, margin)
    g = grid.g
    f = int(round(cell_m / (cell_m / DEFAULT_FINE if fine_m is None else fine_m)))
    fine = f >= 2
    gf = cell_m / f
    fgrid = grid
    if fine:
        lo = grid.xs[0] - 0.5 * g + 0.5 * gf, grid.ys[0] - 0.5 * g + 0.5 * gf
        fgrid = _Grid(
            lo[0] + gf * np.arange(f * grid.xs.size), lo[1] + gf * np.arange(f * grid.ys.size), gf
        )
    half_c = int(math.ceil(window_m / g))  # window half-width, coarse cells
    tgt = run.target_true_m[..., :2]  # (K, N, 2)
    k_steps = run.n_steps
    threats = ThreatMap.from_mission(mission)
    g_th = float(run.g_th) if soft and threats.soft_intensity.size else math.nan
    soft_ok = _soft_free_cells(threats, grid, g_th)
    soft_ok_f = _soft_free_cells(threats, fgrid, g_th) if fine else soft_ok
    wind = mission.wind
    v_gust = 0.0
    if wind.gusts is not None:
        v_gust = 3.0 * math.sqrt(2.0) * wind.gusts.intensity_mps
        log.warning("bound: gusts are unbounded; ground speed taken as v_max + wind + 3 sigma")
    v_extra = wind.speed_mps + v_gust
    wind_v = np.asarray(wind.velocity_mps, float)
    n_uav = mission.n_uavs
    nx, ny = grid.shape
    blocks = _blocks(k_steps, block)
    if heading_bins and (not fine or block != 1):
        raise ValueError("compute_bound: heading_bins needs the fine grid and block 1")
    pttr_s = np.zeros(n_uav)
    err_s = np.full(n_uav, np.nan)
    asd_s = np.full(n_uav, np.nan)
    reach_sets: list[list[BoolArray]] = []
    for s, u in enumerate(mission.uavs):
        step_m = (u.speed_max_mps + v_extra) * dt
        x0 = np.asarray(u.position_m[:2], float)
        z = float(u.position_m[2])
        sr = _start_reach(u, wind_v, v_gust, dt, k_steps, dynamics) if use_start else None
        keep_soft = _keeps_soft_rule(threats, x0, g_th, u.name)
        free = _free_cells(threats, grid, z, margin)
        if keep_soft:
            free &= soft_ok
        reach = _forward_reach(grid, free, x0, sr, step_m, k_steps)

        a = run.assignment[:, s]
        valid = (a >= 0) & (a < run.n_targets)
        free_f = _free_cells(threats, fgrid, z, margin) if fine else free
        if fine and keep_soft:
            free_f &= soft_ok_f
        rects_b = _reach_rects(block * step_m / g)
        rects_bf = _reach_rects(block * step_m / gf)
        pad_b = _pad(rects_bf)
        hm = None
        if heading_bins:
            from gcs.tools.bound_heading import heading_model

            omega = max(abs(u.turn_rate_min_radps), abs(u.turn_rate_max_radps))
            hm = heading_model(
                gf,
                dt,
                u.speed_min_mps,
                u.speed_max_mps,
                omega,
                heading_bins,
                (float(wind_v[0]), float(wind_v[1])),
                v_gust,
            )
        v_h: FloatArray | None = None  # the heading bound (g) at the next anchor, on box_f
        start_h = math.inf

        w_c: FloatArray | None = None  # W at the next anchor, coarse grid
        w_f: FloatArray | None = None  # W at the next anchor, on the fine box box_f
        box_f = (0, 0, 0, 0)
        start_f = np.zeros(0, bool)
        for k, members in reversed(blocks):
            fwd = reach[min(k, len(reach) - 1)]
            own = np.zeros((3, nx, ny))
            for kk, j, wt in members:
                if not valid[kk]:
                    continue
                sc = _scores(grid, tgt[kk, a[kk]], r_sf)
                if j:  # (f): x_kk is within |j| steps of x_k
                    sc[:, ~reach[min(kk, len(reach) - 1)]] = -np.inf
                    sc = _grow_max(sc, _reach_rects(abs(j) * step_m / g), -np.inf)
                own += wt * sc
            nxt_c = w_c
            w_c = own if nxt_c is None else own + _grow_max(nxt_c, rects_b, -np.inf)
            new_f: FloatArray | None = None
            if fine and valid[k]:
                # the fine window: coarse cells within half_c of the target, f x f fine each
                ci = np.clip(np.floor((tgt[k, a[k]] - (grid.xs[0], grid.ys[0])) / g + 0.5), 0, None)
                c0 = np.maximum(ci.astype(int) - half_c, 0)
                c1 = np.minimum(ci.astype(int) + half_c + 1, (nx, ny))
                i0, j0, i1, j1 = f * c0[0], f * c0[1], f * c1[0], f * c1[1]
                sub = _Grid(fgrid.xs[i0:i1], fgrid.ys[j0:j1], gf)
                own_f = np.zeros((3, i1 - i0, j1 - j0))
                for kk, j, wt in members:
                    if not valid[kk]:
                        continue
                    if not j:
                        own_f += wt * _scores(sub, tgt[kk, a[kk]], r_sf)
                        continue
                    rj = _reach_rects(abs(j) * step_m / gf)
                    pj = _pad(rj)
                    p0, q0 = max(i0 - pj, 0), max(j0 - pj, 0)
                    p1, q1 = min(i1 + pj, f * nx), min(j1 + pj, f * ny)
                    big = _Grid(fgrid.xs[p0:p1], fgrid.ys[q0:q1], gf)
                    sc = _scores(big, tgt[kk, a[kk]], r_sf)  # -inf where x_kk cannot be
                    fk = reach[min(kk, len(reach) - 1)]
                    ok = (
                        free_f[p0:p1, q0:q1] & fk[np.arange(p0, p1) // f][:, np.arange(q0, q1) // f]
                    )
                    if sr is not None:
                        ok &= sr.ok(big, kk)
                    sc[:, ~ok] = -np.inf
                    sc = _grow_max(sc, rj, -np.inf)
                    own_f += wt * sc[:, i0 - p0 : i1 - p0, j0 - q0 : j1 - q0]
                if nxt_c is not None:
                    # W at the next anchor on the box grown by the reach: fine where known,
                    # else coarse
                    p0, q0 = max(i0 - pad_b, 0), max(j0 - pad_b, 0)
                    p1, q1 = min(i1 + pad_b, f * nx), min(j1 + pad_b, f * ny)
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
                    grown = _grow_max(nxt, rects_bf, -np.inf)
                    own_f = own_f + grown[:, i0 - p0 : i1 - p0, j0 - q0 : j1 - q0]
                ok = free_f[i0:i1, j0:j1] & fwd[np.arange(i0, i1) // f][:, np.arange(j0, j1) // f]
                if sr is not None:
                    ok &= sr.ok(sub, k)
                own_f[:, ~ok] = -np.inf
                if hm is not None:
                    v_h = _heading_tighten(
                        hm,
                        own_f,
                        v_h if w_f is not None else None,
                        box_f,
                        nxt_c,
                        (i0, i1, j0, j1),
                        f,
                        _scores(sub, tgt[k, a[k]], r_sf)[0],
                        _near(sub, tgt[k, a[k]], heading_window_m),
                    )
                    if k == 0:
                        sf = sub.square_dist(x0)[0] <= 0.0
                        if sf.any():
                            start_h = float(v_h[hm.bin_of(u.heading_rad)][sf].min())
                new_f = own_f
                # the coarse cells of the box: the most of their fine cells' bounds
                blk = own_f.reshape(3, c1[0] - c0[0], f, c1[1] - c0[1], f).max(axis=(2, 4))
                view = w_c[:, c0[0] : c1[0], c0[1] : c1[1]]
                np.minimum(view, blk, out=view)
                box_f = (i0, i1, j0, j1)
                if k == 0:
                    start_f = sub.square_dist(x0)[0] <= 0.0
            w_f = new_f
            if new_f is None:
                v_h = None
            w_c[:, ~fwd] = -np.inf
        assert w_c is not None
        start = reach[0]
        w0 = w_c[:, start].min(axis=1)
        if w_f is not None and start_f.any():
            w0 = np.minimum(w0, w_f[:, start_f].min(axis=1))
        cnt = int(valid.sum())
        pttr_s[s] = min(float(w0[0]), start_h) / k_steps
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
        fine_m=gf if fine else cell_m,
        margin_m=margin,
        soft_g_th=g_th,
        block=block,
        heading_bins=heading_bins,
    )


def _heading_tighten(
    hm: Any,
    own_f: FloatArray,
    v_next: FloatArray | None,
    box_next: tuple[int, int, int, int],
    w_c_next: FloatArray | None,
    box: tuple[int, int, int, int],
    f: int,
    score: FloatArray,
    near: BoolArray,
) -> FloatArray:
    """(g) at one step on the fine box ``box``: V_k(c, b) = ``score`` + the heading step of
    V_k+1 (``v_next`` on ``box_next``, the coarse ``w_c_next`` elsewhere, any heading), capped
    by the plain fine bound ``own_f[0]``, which is then lowered to the most over bins (in
    place); only at the cells ``near`` the target that the plain bound does not rule out (the
    rest: the plain bound, any heading). Returns V_k (bins, P, Q). :mod:`gcs.tools.bound_heading`
    proves it."""
    from gcs.tools.bound_heading import heading_step

    i0, i1, j0, j1 = box
    cap = own_f[0][None]
    if w_c_next is None:  # the last step: the score alone
        v = np.minimum(np.repeat(score[None], hm.n_bins, axis=0), cap)
    else:
        pad = hm.pad
        nfx, nfy = f * w_c_next.shape[1], f * w_c_next.shape[2]
        p0, q0, p1, q1 = i0 - pad, j0 - pad, i1 + pad, j1 + pad
        big = np.full((p1 - p0, q1 - q0), np.inf)  # beyond the grid: no bound (capped below)
        a0, b0_, a1, b1_ = max(p0, 0), max(q0, 0), min(p1, nfx), min(q1, nfy)
        big[a0 - p0 : a1 - p0, b0_ - q0 : b1_ - q0] = w_c_next[0][np.arange(a0, a1) // f][
            :, np.arange(b0_, b1_) // f
        ]
        nxt = np.repeat(big[None], hm.n_bins, axis=0)
        if v_next is not None:
            c0, c1, d0, d1 = box_next
            u0, u1, w0, w1 = max(c0, p0), min(c1, p1), max(d0, q0), min(d1, q1)
            if u0 < u1 and w0 < w1:
                nxt[:, u0 - p0 : u1 - p0, w0 - q0 : w1 - q0] = v_next[
                    :, u0 - c0 : u1 - c0, w0 - d0 : w1 - d0
                ]
        active = near & np.isfinite(own_f[0])
        step: FloatArray = heading_step(hm, nxt, active)
        v = np.minimum(score[None] + step, cap)
    own_f[0] = v.max(axis=0)
    return v


def _near(sub: _Grid, t: FloatArray, within_m: float | None) -> BoolArray:
    """Cells of ``sub`` whose centres are within ``within_m`` of t on both axes (None: all)."""
    if within_m is None:
        return np.ones(sub.shape, bool)
    out: BoolArray = (np.abs(sub.xs - t[0]) <= within_m)[:, None] & (
        np.abs(sub.ys - t[1]) <= within_m
    )[None, :]
    return out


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
    p.add_argument(
        "--no-start-state",
        action="store_true",
        help="start reach at v_max in any direction (drop the start speed, heading, "
        "acceleration and turn-rate limits of (c); to see what they cost)",
    )
    p.add_argument(
        "--no-soft-threats",
        action="store_true",
        help="let the paths through the air defences (drop (h): by default every step is kept "
        "below G_TH, as a law with no step above G_TH must)",
    )
    p.add_argument(
        "--heading-bins",
        type=int,
        default=0,
        help="the heading-augmented PTTR bound (g): turn rate and minimum speed after the start "
        "in the fine window, with this many heading bins (e.g. 24; default 0: off, it costs "
        "minutes of CPU a mission)",
    )
    p.add_argument(
        "--heading-window-m",
        type=float,
        default=None,
        help="(g) only within this of the target on each axis (default: the fine window)",
    )
    p.add_argument(
        "--flyable",
        action="store_true",
        help="also fly the flyable witness (a real path with the minimum speed and turn rate: "
        "the other side of the interval; gcs/tools/bound_flyable.py)",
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
        ("--heading-window-m", args.heading_window_m, 0.0),
    ):
        if val is not None and not (math.isfinite(val) and val > least):
            want = ">= 0" if least < 0 else "> 0"
            print(f"standoff-gcs bound: {key}: {val:g}, expected {want}", file=sys.stderr)
            return 2
    if args.heading_bins < 0 or args.heading_bins == 1 or args.heading_bins > 720:
        print(
            f"standoff-gcs bound: --heading-bins: {args.heading_bins}, expected 0 or 2..720",
            file=sys.stderr,
        )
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
        dynamics=not args.no_start_state,
        heading_bins=args.heading_bins,
        heading_window_m=args.heading_window_m,
        soft=not args.no_soft_threats,
    )
    print(format_bound(mission.name, b))
    out = b.as_dict()
    if args.flyable:
        fw = flyable_witness(mission, runlog, margin_m=args.margin_m, soft=not args.no_soft_threats)
        clear = "clear of" if fw.clear else "NOT clear of"
        print(
            f"  a flyable path reaches PTTR {fw.pttr:.3f} ({clear} the grown hills, "
            f"{fw.soft_steps} steps at G >= G_TH)"
        )
        out["flyable_pttr"] = fw.pttr
        out["flyable_clear"] = fw.clear
        out["flyable_soft_steps"] = fw.soft_steps
    if args.json is not None:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2, allow_nan=False)
            fh.write("\n")
    return 0


def format_bound(name: str, b: Bound) -> str:
    return (
        f"{name}: bound over {b.steps} steps, {b.cell_m:g} m grid ({b.fine_m:g} m about the "
        f"targets), hills + {b.margin_m:g} m"
        + (f", every step below G_TH {b.soft_g_th:g}" if math.isfinite(b.soft_g_th) else "")
        + f": PTTR <= {b.pttr:.3f}, "
        f"mean |d - R_sf| >= {b.standoff_error_m:.0f} m, ASD floor {b.asd_floor_m:.0f} m, "
        f"AASD >= {b.aasd_rad:.3f} rad"
        + (
            f" (PTTR with turn and speed limits, {b.heading_bins} heading bins)"
            if b.heading_bins
            else ""
        )
    )


# ---- a real path (a lower estimate of the relaxed optimum) -------------------------------------


@dataclass(frozen=True)
class Witness:
    """Best real paths found by a strict programme on cell centres (see :func:`witness`)."""

    pttr: float  # mean over UAVs of the paths' PTTR
    per_uav_pttr: FloatArray  # (S,)
    paths_m: FloatArray | None  # (K, S, 2) the paths (with ``trace``), else None
    cell_m: float
    # with ``trace``: per UAV, per step k >= 1, the score-to-go on the cell centres of boxes[k]
    values: list[list[FloatArray]] | None = None
    boxes: list[list[tuple[int, int, int, int]]] | None = None
    origin_m: FloatArray | None = None  # the centre of cell (0, 0)


def witness(
    mission: Mission,
    run: RunLog,
    cell_m: float = 25.0,
    margin_m: float | None = None,
    trace: bool = False,
    dynamics: bool = True,
    window_m: float | None = DEFAULT_WITNESS_WINDOW_M,
    soft: bool = True,
) -> Witness:
    """The best PTTR of real paths of a strict programme: from each UAV's start, then from cell
    centre to cell centre at most v_max dt apart (a straight segment flown at up to v_max), on
    centres from which no segment of v_max dt can enter a hill grown by the bound's margin
    (:func:`_segment_safe`; :func:`path_clearance_m` checks it) and inside the bound's start
    reach (c) (``dynamics`` as there), scored exactly at the centres. So the path is in the
    bound's relaxed set and the bound must not be below it (the relaxed optimum lies between
    the two); turn and speed limits after the start are dropped as in the bound, so it is no
    bound of a following law. ``window_m``: the path keeps within this of its target (and,
    until it can have arrived, of its start) on each axis; None: anywhere on the grid.
    ``soft``: only centres where G is below the run's G_TH (as the bound's (h))."""
    p = mission.params
    dt = p.dt_s
    r_pttr = PTTR_FACTOR * p.standoff_m
    margin = MARGIN_SHARE * p.threat_margin_m if margin_m is None else float(margin_m)
    grid = _grid(mission, run, cell_m, margin)
    nx, ny = grid.shape
    threats = ThreatMap.from_mission(mission)
    tgt = run.target_true_m[..., :2]
    k_steps = run.n_steps
    far = float(np.hypot(np.ptp(grid.xs), np.ptp(grid.ys)))
    per = np.zeros(mission.n_uavs)
    paths = np.zeros((k_steps, mission.n_uavs, 2)) if trace else None
    org = np.array([grid.xs[0], grid.ys[0]])
    all_hist: list[list[FloatArray]] = []
    all_boxes: list[list[tuple[int, int, int, int]]] = []
    for s, u in enumerate(mission.uavs):
        step_m = u.speed_max_mps * dt
        if cell_m > step_m:
            raise ValueError(f"witness: cell_m {cell_m:g} m, expected at most v_max dt {step_m:g}")
        x0 = np.asarray(u.position_m[:2], float)
        z = np.asarray(u.position_m[2], float)
        if not _segment_safe(threats, x0, z, margin, step_m):
            raise ValueError(f"witness: {u.name} starts within a step of a hill")
        keep_soft = soft and _keeps_soft_rule(threats, x0, float(run.g_th), u.name)
        ok = np.zeros(grid.shape, bool)
        for i in range(0, nx, 256):  # in row chunks (memory)
            xy = np.stack(np.meshgrid(grid.xs[i : i + 256], grid.ys, indexing="ij"), -1)
            ok[i : i + 256] = _segment_safe(threats, xy, z, margin, step_m)
            if keep_soft:  # (h): centres below G_TH only
                ok[i : i + 256] &= threats.soft_g(xy) < float(run.g_th)
        sr = _start_reach(u, np.zeros(2), 0.0, dt, k_steps, dynamics)
        # the bound's start reach (c) can exclude a centre at k < k_bind only
        k_bind = max(sr.h.shape[0], int(np.searchsorted(sr.dist, far)))
        rects = [(a - 1, b - 1) for a, b in _reach_rects(step_m / cell_m)]  # centre distance
        pad = max(max(ra, rb) for ra, rb in rects)
        a = run.assignment[:, s]
        valid = (a >= 0) & (a < run.n_targets)
        boxes: list[tuple[int, int, int, int]] = []
        last_t = x0
        for k in range(k_steps):
            if window_m is None:
                boxes.append((0, nx, 0, ny))
                continue
            t = tgt[k, a[k]] if valid[k] else last_t
            last_t = t
            lo, hi = t - window_m, t + window_m
            if sr.dist[k] < np.hypot(*(x0 - t)) - 0.5 * window_m:  # not yet arrived
                lo, hi = np.minimum(lo, x0 - window_m), np.maximum(hi, x0 + window_m)
            i0, j0 = np.clip(np.floor((lo - org) / cell_m).astype(int), 0, (nx, ny))
            i1, j1 = np.clip(np.ceil((hi - org) / cell_m).astype(int) + 1, 0, (nx, ny))
            boxes.append((int(i0), int(i1), int(j0), int(j1)))
        v = np.zeros(0)
        hist: list[FloatArray] = [np.zeros(0)] * k_steps
        for k in range(k_steps - 1, 0, -1):
            i0, i1, j0, j1 = boxes[k]
            sub = _Grid(grid.xs[i0:i1], grid.ys[j0:j1], 0.0)  # the centres as points
            if k < k_steps - 1:
                b0, b1, d0, d1 = boxes[k + 1]
                p0, p1 = max(i0 - pad, 0), min(i1 + pad, nx)
                q0, q1 = max(j0 - pad, 0), min(j1 + pad, ny)
                big = np.full((p1 - p0, q1 - q0), -np.inf)
                u0, u1, v0, v1 = max(b0, p0), min(b1, p1), max(d0, q0), min(d1, q1)
                if u0 < u1 and v0 < v1:
                    big[u0 - p0 : u1 - p0, v0 - q0 : v1 - q0] = v[
                        u0 - b0 : u1 - b0, v0 - d0 : v1 - d0
                    ]
                v = _grow_max(big, rects, -np.inf)[i0 - p0 : i1 - p0, j0 - q0 : j1 - q0]
            else:
                v = np.zeros((i1 - i0, j1 - j0))
            if valid[k]:
                t = tgt[k, a[k]]
                d = np.hypot((sub.xs - t[0])[:, None], (sub.ys - t[1])[None, :])
                v = v + (d <= r_pttr)
            mask = ok[i0:i1, j0:j1]
            if k < k_bind:
                mask = mask & sr.ok(sub, k)
            v = np.where(mask, v, -np.inf)
            if trace:
                hist[k] = v.astype(np.float32)
        i0, i1, j0, j1 = boxes[1] if k_steps > 1 else boxes[0]
        d0 = np.hypot((grid.xs[i0:i1] - x0[0])[:, None], (grid.ys[j0:j1] - x0[1])[None, :])
        first = (d0 <= step_m) & np.isfinite(v) if k_steps > 1 else np.zeros(d0.shape, bool)
        s0 = float(valid[0] and np.hypot(*(x0 - tgt[0, a[0]])) <= r_pttr)
        best = float(v[first].max()) if first.any() else 0.0
        per[s] = (s0 + best) / k_steps
        if paths is not None:
            all_hist.append(hist)
            all_boxes.append(boxes)
            paths[:, s] = x0
            if not first.any():
                continue
            cur = np.flatnonzero(np.where(first, v, -np.inf) == best)[0]
            ci, cj = np.unravel_index(cur, first.shape)
            i, j = int(ci) + i0, int(cj) + j0
            oi, oj = np.meshgrid(np.arange(-pad, pad + 1), np.arange(-pad, pad + 1), indexing="ij")
            off = np.stack([oi.ravel(), oj.ravel()], -1)
            off = off[np.hypot(off[:, 0], off[:, 1]) * cell_m <= step_m + 1e-9]
            for k in range(1, k_steps):
                paths[k, s] = (grid.xs[i], grid.ys[j])
                if k == k_steps - 1:
                    break
                b0, b1, d0_, d1 = boxes[k + 1]
                nxt = hist[k + 1]  # W_{k+1} on its box
                ii, jj = i + off[:, 0], j + off[:, 1]
                inb = (ii >= b0) & (ii < b1) & (jj >= d0_) & (jj < d1)
                val = np.full(off.shape[0], -np.inf)
                val[inb] = nxt[ii[inb] - b0, jj[inb] - d0_]
                # among the best next centres the one nearest straight on (a smooth path)
                vel = paths[k, s] - paths[k - 1, s]
                turn = np.hypot(*(off * cell_m - vel).T)
                pick = int(np.argmin(np.where(val == val.max(), turn, np.inf)))
                i, j = int(ii[pick]), int(jj[pick])
    if not trace:
        return Witness(float(np.mean(per)), per, paths, cell_m)
    return Witness(float(np.mean(per)), per, paths, cell_m, all_hist, all_boxes, org)


def _segment_safe(
    threats: ThreatMap, xy: FloatArray, z: FloatArray, margin_m: float, seg_m: float
) -> BoolArray:
    """Points (..., 2) at height z from which every segment of at most ``seg_m`` to another
    such point stays outside every hill grown by ``margin_m``. The hill's section at z is an
    ellipse E (semi-axes A >= B, in the grown F: (u/a)^2 + (v/b)^2 < q, q = 1 - (dz/c)^2, a, b, c
    the grown semi-axes); the map (u/A, v/B) takes E to the unit disc and shortens no segment
    less than 1/B, and a segment from outside the disc of radius lambda to outside it that meets
    the unit disc is at least 2 sqrt(lambda^2 - 1) long. So points with (u/A)^2 + (v/B)^2 >
    lambda^2 = 1 + (seg / 2B)^2, i.e. F < -(seg / 2 min(a, b))^2 (q cancels), are safe."""
    out = np.ones(xy.shape[:-1], bool)
    if not threats.n_hard:
        return out
    f = threats.grown_f_xy(np.asarray(xy, float), np.asarray(z, float), margin_m)
    ax = threats.hard_semi_axes_m + margin_m
    q = 1.0 - ((np.asarray(z, float) - threats.hard_center_m[:, 2]) / ax[:, 2]) ** 2
    need = (seg_m / (2.0 * np.minimum(ax[:, 0], ax[:, 1]))) ** 2
    safe = (q <= 0.0) | (f < -need)
    out &= safe.all(axis=-1)
    return out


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


def flyable_witness(
    mission: Mission,
    run: RunLog,
    cell_m: float = 25.0,
    margin_m: float | None = None,
    soft: bool = True,
    **fly: Any,
) -> Any:
    """The flyable witness (:func:`gcs.tools.bound_flyable.fly_witness`, a
    :class:`~gcs.tools.bound_flyable.FlyableWitness`): each UAV flown with the mission's limits,
    guided by :func:`witness`'s score-to-go on ``cell_m`` cells (no start reach: the flight
    keeps the start state itself), hills grown by ``margin_m`` (default the bound's); ``fly``
    goes to :func:`~gcs.tools.bound_flyable.fly_witness` (depth, n_turn, buffer_m, sub_s);
    ``soft``: the witness and the flight keep every step below the run's G_TH."""
    from gcs.tools.bound_flyable import fly_witness

    margin = MARGIN_SHARE * mission.params.threat_margin_m if margin_m is None else float(margin_m)
    wit = witness(mission, run, cell_m, margin_m=margin, trace=True, dynamics=False, soft=soft)
    return fly_witness(mission, run, wit, margin, soft=soft, **fly)
