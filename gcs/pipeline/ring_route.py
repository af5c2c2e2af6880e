"""A short-horizon route planner for the ring's followers across hills (``hill_plan_s``).

While a follower's target's predicted path (constant velocity, the ring's own prediction) meets
a hill grown by the margin, the ring's slot law (a fixed formation slot, a detour towards the
slot's exit point) loses the most tracking time: the followers of a 40 m/s target gain on it at
only v_max - |w| = 10 m/s, so a detour started late, or on the side the formation happens to
hold, is paid for in steps out of the 1.8 R_sf disc. Here, per follower, the next step's
velocity is chosen by a score-to-go over a horizon instead:

1. A local grid (``cell_m`` cells, the follower's own window covering its target's path over
   the horizon and the follower) holds, per step j = 1..T of dt, the reward of being in a cell
   at t + j dt: 1 inside 1.8 R_sf of the predicted target, less ``err_weight`` |d - R_sf| / R_sf
   (capped at 3), less ``spacing_weight`` times the spacing deviation against the follower's
   team-mates, taken at their bearings from the target now (K = 2: |min(g, 2 pi - g) - pi/2|,
   the AASD's; K > 2: the nearest team-mate's gap against 2 pi / K). Cells whose centre lies
   in a hill grown by the margin and ``block_pad_m`` at the follower's height are blocked.
2. The score-to-go, backwards: V_T = r_T, V_j = r_j + max over one step's reach of V_{j+1}
   (the cell offsets within v_max dt, a max-filter: no turn or speed limit); blocked cells
   get -1e6.
3. The follower flies, with its own limits (airspeed in [v_min, v_max] at the acceleration
   limits, turn rate within its limits, wind drift; ``sub_s`` integration), every pair of
   primitives (``n_turn`` turn rates x {a_min, 0, a_max}, each held dt): a primitive scores
   r_1 at its end plus the best V_2 after a second primitive whose path (and its own) stays
   ``path_pad_m`` outside the hills grown by the margin (:mod:`gcs.tools.bound_flyable`'s
   choice, on this value). The command is the best first primitive's end heading and speed,
   as a ground velocity (of those within ``follow_tol`` of the best, the one nearest the
   ring's own desired velocity, so the planner overrides the ring only where that gains):
   the ring's safety filters see it as any desired velocity. Cells where the soft threats'
   G reaches ``soft_block`` are blocked too (the soft filter would refuse them).

Vectorised over followers (one window shape for all; a few per step). Frame: ENU metres,
seconds, radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.threats import ThreatMap

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

PTTR_FACTOR = 1.8  # the PTTR disc, in R_sf (gcs.metrics.PTTR_FACTOR)
_BLOCKED = -1e6


@dataclass(frozen=True)
class RoutePlanner:
    """The planner of the module docstring. SI units."""

    dt_s: float = 3.0
    standoff_m: float = 500.0
    margin_m: float = 100.0
    horizon_s: float = 90.0  # T = horizon / dt steps of the score-to-go
    cell_m: float = 50.0  # v_max dt = 150 m is three cells (100 m: too coarse)
    block_pad_m: float = 50.0  # cells within the hill grown by the margin and this: blocked
    path_pad_m: float = 10.0  # flown primitives kept this far outside the grown hills
    err_weight: float = 0.05  # per step, per R_sf of |d - R_sf|
    spacing_weight: float = 0.1  # per step, per rad of spacing deviation
    soft_block: float = 1.05  # cells where the soft threats' G reaches this: blocked (0: none)
    follow_tol: float = 0.5  # of the primitives within this of the best score, the one
    # nearest the ring's own desired velocity (the planner overrides the ring only to gain)
    n_turn: int = 9
    sub_s: float = 0.5

    def plan(
        self,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        z: FloatArray,
        limits: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
        tgt0: FloatArray,
        tgt_w: FloatArray,
        mates: FloatArray,
        spacing_rad: float,
        threats: ThreatMap,
        wind: FloatArray | None = None,
        ring_vel: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Desired ground velocities (L, 2) and the planned value of each (L,) for L followers
        at ``p`` (L, 2) now, heading ``psi``, airspeed ``v``, height ``z`` (L,), limits (v_min,
        v_max, a_min, a_max, w_min, w_max) (L,) each; their targets at ``tgt0`` (L, 2) now
        moving at ``tgt_w`` (L, 2); ``mates`` (L, M) the team-mates' bearings from the target
        (rad; NaN: none); ``spacing_rad`` the ring's spacing; ``wind`` (L, 2) or None;
        ``ring_vel`` (L, 2) the ring's own desired ground velocities (ties go to the nearest)."""
        val = self.values(p, z, limits[1], tgt0, tgt_w, mates, spacing_rad, threats)
        return self.choose(p, psi, v, z, limits, tgt0, tgt_w, mates, spacing_rad, threats,
                           val, wind, ring_vel)  # fmt: skip

    # ---- the grid and its score-to-go -----------------------------------------------------
    def n_steps(self) -> int:
        return max(int(round(self.horizon_s / self.dt_s)), 2)

    def windows(
        self, p: FloatArray, tgt0: FloatArray, tgt_w: FloatArray
    ) -> tuple[FloatArray, int, int]:
        """Each follower's window origin (L, 2) (the centre of cell (0, 0)) and the common
        shape (NX, NY): the target's path over the horizon and the follower, grown by
        1.8 R_sf and 300 m."""
        t_h = self.n_steps() * self.dt_s
        end = tgt0 + t_h * tgt_w
        pad = PTTR_FACTOR * self.standoff_m + 300.0
        lo = np.minimum(np.minimum(tgt0, end), p) - pad
        hi = np.maximum(np.maximum(tgt0, end), p) + pad
        size = np.ceil((hi - lo) / self.cell_m).astype(np.int64).max(axis=0) + 1
        return lo, int(size[0]), int(size[1])

    def rewards(
        self,
        xy: FloatArray,
        tgt0: FloatArray,
        tgt_w: FloatArray,
        mates: FloatArray,
        spacing_rad: float,
        steps: FloatArray,
    ) -> FloatArray:
        """The reward (L, J, ...) of points ``xy`` (L, ..., 2) at the steps ``steps`` (J,)
        (t + j dt) for followers whose targets are at ``tgt0`` (L, 2) now moving at ``tgt_w``."""
        r = self.standoff_m
        n_l = xy.shape[0]
        extra = xy.ndim - 2
        shp = (n_l, 1) + (1,) * extra
        t = (steps * self.dt_s).reshape((1, -1) + (1,) * extra)
        cx = tgt0[:, 0].reshape(shp) + t * tgt_w[:, 0].reshape(shp)
        cy = tgt0[:, 1].reshape(shp) + t * tgt_w[:, 1].reshape(shp)
        dx = xy[:, None, ..., 0] - cx
        dy = xy[:, None, ..., 1] - cy
        d = np.hypot(dx, dy)
        out = (d <= PTTR_FACTOR * r).astype(float)
        out -= self.err_weight * np.minimum(np.abs(d - r) / r, 3.0)
        if self.spacing_weight > 0.0 and mates.size and np.isfinite(mates).any():
            # the angle to the nearest team-mate's bearing: the largest cosine
            inv = 1.0 / np.maximum(d, 1e-9)
            best = np.full(d.shape, -np.inf)
            for m in range(mates.shape[1]):
                mm = mates[:, m].reshape(shp)
                c = (dx * np.cos(mm) + dy * np.sin(mm)) * inv
                best = np.maximum(best, np.where(np.isfinite(mm), c, -np.inf))
            gap = np.arccos(np.clip(best, -1.0, 1.0))
            dev = np.where(np.isfinite(best), np.abs(gap - spacing_rad), 0.0)
            out -= self.spacing_weight * dev
        return out

    def values(
        self,
        p: FloatArray,
        z: FloatArray,
        v_max: FloatArray,
        tgt0: FloatArray,
        tgt_w: FloatArray,
        mates: FloatArray,
        spacing_rad: float,
        threats: ThreatMap,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(origins (L, 2), V (L, T + 1, NX, NY) the score-to-go from step j on (V[:, 0]
        unused), blocked (L, NX, NY))."""
        n_t = self.n_steps()
        org, nx, ny = self.windows(p, tgt0, tgt_w)
        n_l = p.shape[0]
        gx = np.arange(nx) * self.cell_m
        gy = np.arange(ny) * self.cell_m
        xy = np.empty((n_l, nx, ny, 2))
        xy[..., 0] = org[:, 0, None, None] + gx[None, :, None]
        xy[..., 1] = org[:, 1, None, None] + gy[None, None, :]
        blocked = np.zeros((n_l, nx, ny), bool)
        if threats.n_hard:
            f = threats.grown_f_xy(xy, z[:, None, None], self.margin_m + self.block_pad_m)
            blocked = np.any(f >= 0.0, axis=-1)
        if threats.soft_intensity.size and self.soft_block > 0.0:
            blocked |= threats.soft_g(xy) >= self.soft_block
        rew = self.rewards(xy, tgt0, tgt_w, mates, spacing_rad, np.arange(1, n_t + 1, dtype=float))
        # one step's reach, exact on the grid (not the bound's relaxation by a cell: 100 m
        # cells grown by half a cell let a 50 m/s follower gain on a 40 m/s target at 27 m/s)
        reach = float(np.max(v_max)) * self.dt_s / self.cell_m + 1e-9
        rr = int(np.floor(reach))
        offs = [(i, j) for i in range(-rr, rr + 1) for j in range(-rr, rr + 1)
                if i * i + j * j <= reach * reach]  # fmt: skip
        val = np.full((n_l, n_t + 1, nx, ny), _BLOCKED)
        nxt = np.where(blocked, _BLOCKED, rew[:, n_t - 1])
        val[:, n_t] = nxt
        pad = np.full((n_l, nx + 2 * rr, ny + 2 * rr), _BLOCKED)
        for j in range(n_t - 1, 0, -1):
            pad[:, rr : rr + nx, rr : rr + ny] = nxt
            best = np.full((n_l, nx, ny), _BLOCKED)
            for di, dj in offs:
                np.maximum(best, pad[:, rr + di : rr + di + nx, rr + dj : rr + dj + ny], out=best)
            nxt = np.where(blocked, _BLOCKED, rew[:, j - 1] + best)
            val[:, j] = nxt
        return org, val, blocked

    def lookup(self, org: FloatArray, grid: FloatArray, e: FloatArray) -> FloatArray:
        """Values of the cells holding points ``e`` (L, ..., 2) in per-follower grids ``grid``
        (L, NX, NY) with origins ``org`` (L, 2); outside the window: blocked."""
        n_l, nx, ny = grid.shape
        shp = (n_l,) + (1,) * (e.ndim - 2)
        ii = np.rint((e[..., 0] - org[:, 0].reshape(shp)) / self.cell_m).astype(np.int64)
        jj = np.rint((e[..., 1] - org[:, 1].reshape(shp)) / self.cell_m).astype(np.int64)
        inb = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
        li = np.broadcast_to(np.arange(n_l).reshape(shp), ii.shape)
        out: FloatArray = np.where(
            inb, grid[li, np.clip(ii, 0, nx - 1), np.clip(jj, 0, ny - 1)], _BLOCKED
        )
        return out

    # ---- the flown primitives ---------------------------------------------------------------
    def choose(
        self,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        z: FloatArray,
        limits: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
        tgt0: FloatArray,
        tgt_w: FloatArray,
        mates: FloatArray,
        spacing_rad: float,
        threats: ThreatMap,
        values: tuple[FloatArray, FloatArray, FloatArray],
        wind: FloatArray | None = None,
        ring_vel: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """The best first primitive's end velocity (L, 2) (ground) and its score (L,); with
        ``ring_vel``, of those within ``follow_tol`` of the best, the nearest to it."""
        org, val, _ = values
        v_min, v_max, a_min, a_max, w_min, w_max = limits
        n_l = p.shape[0]
        n_w = self.n_turn
        frac = np.linspace(0.0, 1.0, n_w)
        w_p = w_min[:, None] + frac[None, :] * (w_max - w_min)[:, None]  # (L, W)
        w_p = np.repeat(w_p, 3, axis=1)  # (L, P)
        a_p = np.tile(np.stack([a_min, np.zeros(n_l), a_max], -1), (1, n_w))  # (L, P)
        n_p = w_p.shape[1]
        lo, hi = v_min[:, None], v_max[:, None]
        wd = None if wind is None else (wind[:, 0, None], wind[:, 1, None])
        per = max(int(round(self.dt_s / self.sub_s)), 1)
        h = self.dt_s / per
        e1, p1, v1, pts1 = fly_primitives(
            p[:, None, :], np.repeat(psi[:, None], n_p, 1), np.repeat(v[:, None], n_p, 1), w_p,
            a_p, lo, hi, wd, per, h,
        )  # fmt: skip
        lo2, hi2 = lo[:, :, None], hi[:, :, None]
        wd2 = None if wd is None else (wd[0][:, :, None], wd[1][:, :, None])
        e2, _, _, pts2 = fly_primitives(
            e1[:, :, None, :], np.repeat(p1[:, :, None], n_p, 2), np.repeat(v1[:, :, None], n_p, 2),
            np.broadcast_to(w_p[:, None, :], (n_l, n_p, n_p)),
            np.broadcast_to(a_p[:, None, :], (n_l, n_p, n_p)), lo2, hi2, wd2, per, h,
        )  # fmt: skip
        safe1 = np.ones((n_l, n_p), bool)
        safe2 = np.ones((n_l, n_p, n_p), bool)
        if threats.n_hard:
            grow = self.margin_m + self.path_pad_m
            f1 = threats.grown_f_xy(pts1, z[:, None, None], grow)  # (L, P, n, M1)
            safe1 = f1.max(axis=(2, 3)) < 0.0
            f2 = threats.grown_f_xy(pts2[:, :, :, 1::2], z[:, None, None, None], grow)
            safe2 = f2.max(axis=(3, 4)) < 0.0
        r1 = self.rewards(e1, tgt0, tgt_w, mates, spacing_rad, np.array([1.0]))[:, 0]  # (L, P)
        v2 = self.lookup(org, val[:, 2], e2.reshape(n_l, -1, 2)).reshape(n_l, n_p, n_p)
        v2 = np.where(safe2, v2, _BLOCKED).max(axis=2)
        score = r1 + v2
        ok: BoolArray = safe1 & np.any(safe2, axis=2)
        ok = np.where(np.any(ok, axis=1)[:, None], ok, safe1)
        score = np.where(ok, score, _BLOCKED * 10.0)
        ends = np.stack([v1 * np.cos(p1), v1 * np.sin(p1)], -1)  # (L, P, 2) ground
        if wind is not None:
            ends = ends + wind[:, None, :]
        pick = np.argmax(score, axis=1)
        rows = np.arange(n_l)
        if ring_vel is not None and self.follow_tol > 0.0:
            good = score >= score[rows, pick][:, None] - self.follow_tol
            gap = np.hypot(*(ends - ring_vel[:, None, :]).transpose(2, 0, 1))
            pick = np.argmin(np.where(good, gap, np.inf), axis=1)
        return ends[rows, pick], score[rows, pick]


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
    speed and the sub-step points (..., per, 2). The planner's and the flyable witness's
    (:mod:`gcs.tools.bound_flyable`) flights."""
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
