"""The heading-augmented bound (relaxation (g) of :mod:`gcs.tools.bound`): turn rate and minimum
airspeed after the start, in the fine window about the target.

The plain bound (a) lets a UAV go anywhere within v_max dt in a step: it can reverse at once
and hover. Here the fine window's state is (cell, heading bin) and one step is a true
relaxation of the airframe's motion (premise as in (c): airspeed in [v_min, v_max], |psi'| <=
omega, omega the larger turn-rate limit; the steady wind w and gusts of at most v_gust on top):

* **Heading arc.** Over a step of dt, psi(t) stays in an arc of width omega dt (|psi(t1) -
  psi(t2)| <= omega |t1 - t2|); let mu be the arc's middle. Every psi(t), psi(0) and psi(dt)
  included, is within omega dt / 2 of mu.
* **Air displacement.** a = int v e(psi) dt is a positive sum of unit vectors within omega dt /
  2 of mu: in the cone of that half-angle about mu (convex while it is under 90 deg), |a| <=
  v_max dt and |a| >= a . e(mu) >= cos(omega dt / 2) v_min dt = r_in (the reach annulus).
* **Bins.** Bins of width w_b, centres theta_b. With psi(0) in bin b0 and mu in bin bm,
  |theta_bm - theta_b0| <= w_b / 2 + omega dt / 2 + w_b / 2: so bm is among N(b0) = the bins
  within omega dt / 2 + w_b of b0 (centre to centre), the end heading's bin b1 among N(bm), and
  a is in the sector S(bm) of half-angle beta = omega dt / 2 + w_b / 2 about theta_bm with r_in
  <= |a| <= v_max dt (the turn allowance widened by the bin).
* **Cells.** The ground step d = a + w dt + (gusts, |.| <= v_gust dt, inside a square of that
  half-side); with x in cell c and x' in cell c' (squares of side g) the centres' offset o = c'
  - c lies in d + [-g, g]^2. So o is in O(bm) = the offsets whose square (o - w dt) + [-h, h]^2
  (h = g + v_gust dt) meets S(bm): tested exactly (:func:`_meets`: the square clipped by the
  cone's two half-planes is a convex polygon; it meets the annulus iff its farthest vertex is
  at least r_in and its nearest point at most v_max dt).

Then V_k(c, b0) = s_k(c) + max over bm in N(b0), o in O(bm), b1 in N(bm) of V_k+1(c + o, b1)
bounds the score-to-go of every real path at (c, b0) at step k (by induction, as (a)); three
maxima in turn (bins, offsets per bin, bins: :func:`heading_step`). Outside the window of k + 1
V_k+1 is the plain bound W_k+1 of the coarse cell (any heading: a bound), and V_k is also capped
by the plain fine bound W_k(c) (the least of two bounds is a bound); the coarse cells of the
window take the most of their fine cells' max over bins, so the tightening reaches the start.
Cells beyond ``heading_window_m`` of the target, and beyond the grid, take the plain bound (any
heading), which holds for every heading. At step 0 the heading is the start heading's bin.
PTTR only (the score's first part); |d - R_sf|, ASD and AASD stay the plain bound's. Frame:
ENU metres, seconds, radians (math angle of ENU, as :class:`~gcs.mission.UavSpec`
``heading_rad``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.kernel_config import jit

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

DEFAULT_HEADING_BINS = 24  # 15 deg bins


@dataclass(frozen=True)
class HeadingModel:
    """One UAV's step relaxation on cells of side ``g``: ``n_bins`` heading bins, N(b) = bins
    within ``n_near`` of b, and ``offsets[starts[b]:starts[b + 1]]`` (cells, (i, j)) = O(b)."""

    n_bins: int
    n_near: int
    offsets: IntArray  # (M, 2)
    starts: IntArray  # (n_bins + 1,)
    pad: int  # the largest |offset| on either axis

    def bin_of(self, psi: float) -> int:
        w = 2.0 * math.pi / self.n_bins
        return int(math.floor((psi % (2.0 * math.pi)) / w + 0.5)) % self.n_bins


def _clip(poly: list[tuple[float, float]], nx: float, ny: float) -> list[tuple[float, float]]:
    """The convex polygon ``poly`` cut to the half-plane nx x + ny y <= 0 (Sutherland-Hodgman)."""
    out: list[tuple[float, float]] = []
    n = len(poly)
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        fp, fq = nx * p[0] + ny * p[1], nx * q[0] + ny * q[1]
        if fp <= 0.0:
            out.append(p)
        if (fp < 0.0 < fq) or (fq < 0.0 < fp):
            s = fp / (fp - fq)
            out.append((p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1])))
    return out


def _seg_dist(p: tuple[float, float], q: tuple[float, float]) -> float:
    """Distance from the origin to the segment pq."""
    dx, dy = q[0] - p[0], q[1] - p[1]
    ll = dx * dx + dy * dy
    s = 0.0 if ll == 0.0 else min(max(-(p[0] * dx + p[1] * dy) / ll, 0.0), 1.0)
    return math.hypot(p[0] + s * dx, p[1] + s * dy)


def _meets(
    cx: float, cy: float, h: float, theta: float, beta: float, r_in: float, r_out: float
) -> bool:
    """Whether the square [cx - h, cx + h] x [cy - h, cy + h] meets the sector {a : |angle(a) -
    theta| <= beta, r_in <= |a| <= r_out} (exact up to 1e-9 m; beta >= 90 deg: the annulus)."""
    poly = [(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)]
    if beta < 0.5 * math.pi:
        for side in (1.0, -1.0):  # the cone's edges: normals pointing out of it
            a = theta + side * beta
            poly = _clip(poly, -side * math.sin(a), side * math.cos(a))
            if not poly:
                return False
    far = max(math.hypot(x, y) for x, y in poly)
    if far < r_in - 1e-9:
        return False
    inside = all(
        (q[0] - p[0]) * (0.0 - p[1]) - (q[1] - p[1]) * (0.0 - p[0]) >= -1e-12
        for p, q in zip(poly, poly[1:] + poly[:1], strict=True)
    ) or all(
        (q[0] - p[0]) * (0.0 - p[1]) - (q[1] - p[1]) * (0.0 - p[0]) <= 1e-12
        for p, q in zip(poly, poly[1:] + poly[:1], strict=True)
    )
    near = (
        0.0
        if inside
        else min(_seg_dist(p, q) for p, q in zip(poly, poly[1:] + poly[:1], strict=True))
    )
    return near <= r_out + 1e-9


def heading_model(
    cell_m: float,
    dt: float,
    v_min: float,
    v_max: float,
    omega: float,
    n_bins: int = DEFAULT_HEADING_BINS,
    wind_mps: tuple[float, float] = (0.0, 0.0),
    gust_mps: float = 0.0,
) -> HeadingModel:
    """The relaxation of the module docstring for one airframe on cells of ``cell_m`` (m): speeds
    in m/s, ``omega`` rad/s, ``dt`` s, steady ``wind_mps`` (ENU m/s), gusts up to ``gust_mps``."""
    wb = 2.0 * math.pi / n_bins
    half_turn = 0.5 * omega * dt
    n_near = min(int(math.floor((half_turn + wb) / wb + 1e-12)), n_bins // 2)
    beta = half_turn + 0.5 * wb
    r_out = v_max * dt
    r_in = v_min * dt * math.cos(half_turn) if half_turn < 0.5 * math.pi else 0.0
    h = cell_m + gust_mps * dt
    sx, sy = wind_mps[0] * dt, wind_mps[1] * dt
    reach = int(math.ceil((r_out + h + math.hypot(sx, sy)) / cell_m)) + 1
    rows: list[tuple[int, int]] = []
    starts = [0]
    for b in range(n_bins):
        theta = b * wb
        for i in range(-reach, reach + 1):
            for j in range(-reach, reach + 1):
                if _meets(i * cell_m - sx, j * cell_m - sy, h, theta, beta, r_in, r_out):
                    rows.append((i, j))
        starts.append(len(rows))
    off = np.array(rows, np.intp).reshape(-1, 2)
    pad = int(np.abs(off).max()) if off.size else 0
    return HeadingModel(n_bins, n_near, off, np.array(starts, np.intp), pad)


def step_allowed(model: HeadingModel, b0: int, b1: int, di: int, dj: int) -> bool:
    """Whether the relaxation allows (c, b0) -> (c + (di, dj), b1): some bm in N(b0) with b1 in
    N(bm) and the offset in O(bm)."""
    nb = model.n_bins
    for s in range(-model.n_near, model.n_near + 1):
        bm = (b0 + s) % nb
        gap = abs((b1 - bm + nb // 2) % nb - nb // 2)
        if gap > model.n_near:
            continue
        o = model.offsets[model.starts[bm] : model.starts[bm + 1]]
        if np.any((o[:, 0] == di) & (o[:, 1] == dj)):
            return True
    return False


def _bin_max(v: FloatArray, n_near: int) -> FloatArray:
    """The most of v[b'] (bins on axis 0) over the bins b' within n_near of b (circular)."""
    out = v.copy()
    for s in range(1, n_near + 1):
        np.maximum(out, np.roll(v, s, axis=0), out=out)
        np.maximum(out, np.roll(v, -s, axis=0), out=out)
    return out


@jit
def _offset_max(
    bm: FloatArray,
    offsets: IntArray,
    starts: IntArray,
    pad: int,
    rows: IntArray,
    out: FloatArray,
) -> None:  # pragma: no cover - numba
    """out[b, i, j] = max over o in O(b) of bm[b, i + pad + o_i, j + pad + o_j] (bm: the box
    grown by ``pad`` cells a side) for j in [rows[i, 0], rows[i, 1]) (the active span of row
    i); the rest of ``out`` is left as it is. The inner loop runs along j (contiguous)."""
    nb = out.shape[0]
    ni = out.shape[1]
    for b in range(nb):
        for r in range(starts[b], starts[b + 1]):
            oi = offsets[r, 0] + pad
            oj = offsets[r, 1] + pad
            for i in range(ni):
                j0, j1 = rows[i, 0], rows[i, 1]
                src = bm[b, i + oi]
                dst = out[b, i]
                for j in range(j0, j1):
                    x = src[j + oj]
                    if x > dst[j]:
                        dst[j] = x


def heading_step(model: HeadingModel, nxt: FloatArray, active: BoolArray) -> FloatArray:
    """max over bm in N(b0), o in O(bm), b1 in N(bm) of ``nxt``[b1, c + o] for every cell c of
    the box and bin b0: ``nxt`` (n_bins, P + 2 pad, Q + 2 pad) is V_k+1 on the box grown by the
    model's pad; returns (n_bins, P, Q), +inf at the cells not ``active`` (P, Q)."""
    tmp = np.ascontiguousarray(_bin_max(nxt, model.n_near))
    p, q = nxt.shape[1] - 2 * model.pad, nxt.shape[2] - 2 * model.pad
    rows = np.zeros((p, 2), np.intp)
    any_r = active.any(axis=1)
    rows[any_r, 0] = np.argmax(active[any_r], axis=1)
    rows[any_r, 1] = q - np.argmax(active[any_r, ::-1], axis=1)
    a = np.full((model.n_bins, p, q), -np.inf)
    _offset_max(tmp, model.offsets, model.starts, model.pad, rows, a)
    out = _bin_max(a, model.n_near)
    out[:, ~active] = np.inf
    return out
