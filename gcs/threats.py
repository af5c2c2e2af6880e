"""Threat map: hard threats F (eq. 1-2), soft threats G (eq. 3-4), grad G and terrain masking.

All functions are vectorised over leading axes of the query points. Frame: local ENU metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from gcs import kernel_config, threat_kernels
from gcs.mission import HardThreat, Mission, SoftThreat

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_SOFT_FULL_SUM = 16  # up to this many soft threats, soft_at_least sums them all


@dataclass(frozen=True)
class ThreatMap:
    """Arrays of M1 hard ellipsoids and M2 soft Gaussian threats."""

    hard_center_m: FloatArray  # (M1, 3) A_m
    hard_shape_inv: FloatArray  # (M1, 3, 3) P_m^-1 (1/m^2)
    hard_semi_axes_m: FloatArray  # (M1, 3)
    hard_yaw_rad: FloatArray  # (M1,)
    soft_center_m: FloatArray  # (M2, 2) B_m
    soft_cov_inv: FloatArray  # (M2, 2, 2) Q_m^-1
    soft_intensity: FloatArray  # (M2,) lambda

    @classmethod
    def build(cls, hard: tuple[HardThreat, ...], soft: tuple[SoftThreat, ...]) -> ThreatMap:
        if hard:
            hc = np.array([h.center_m for h in hard], dtype=float)
            hp = np.linalg.inv(np.array([h.shape_matrix for h in hard]))
            ha = np.array([h.semi_axes_m for h in hard], dtype=float)
            hy = np.array([h.yaw_rad for h in hard], dtype=float)
        else:
            hc, hp, ha, hy = np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0)
        if soft:
            sc = np.array([s.center_m for s in soft], dtype=float)
            sq = np.linalg.inv(np.array([np.asarray(s.covariance_m2, float) for s in soft]))
            si = np.array([s.intensity for s in soft], dtype=float)
        else:
            sc, sq, si = np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0)
        tm = cls(hc, hp, ha, hy, sc, sq, si)
        tm.warm_up()
        return tm

    def warm_up(self) -> None:
        """Run both compiled kernels once on this map's own arrays, so that neither the ground
        station nor the emulator compiles (up to a second or more on a fresh install) in the
        middle of a real-time loop: a sensor's first scans used to stall their process that
        long. The calls go through the public methods, so the kernels see exactly the argument
        types (dtype, layout) the loops will pass; a specialisation for tiny stand-in arrays
        would not be the one they use. Milliseconds once compiled; a no-op with the kernels off
        or without hills."""
        if not kernel_config.enabled() or not self.n_hard:
            return
        a = self.hard_center_m[:1] - 1.0
        self.segment_blocked(a, a + 2.0)
        self.hard_clearance_m(self.hard_center_m[:1], 10.0)

    @classmethod
    def from_mission(cls, mission: Mission) -> ThreatMap:
        return cls.build(mission.hard_threats, mission.soft_threats)

    @property
    def n_hard(self) -> int:
        return int(self.hard_center_m.shape[0])

    # ---- hard threats -------------------------------------------------------------------------
    def hard_f(self, p: FloatArray) -> FloatArray:
        """F_m(p) = 1 - (p - A)^T P^-1 (p - A) (eq. 1) for p (..., 3): returns (..., M1).

        Inside (forbidden) where F >= 0.
        """
        d = np.asarray(p, float)[..., None, :] - self.hard_center_m  # (..., M1, 3)
        return 1.0 - np.einsum("...mi,mij,...mj->...m", d, self.hard_shape_inv, d)

    def cross_section(self, z: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Ellipse {A_m(z), P_m(z)} of each hard threat at altitudes z (...,) (eq. 2).

        Returns centres (..., M1, 2), shape matrices P(z) (..., M1, 2, 2) in m^2 and a mask
        (..., M1) that is False where z lies above the top (or below the base) of the ellipsoid.
        The threats rotate about the vertical only, so the section is the horizontal ellipse
        scaled by 1 - ((z - A_z) / c)^2, and its centre is A_m's (x, y) at every height.
        """
        shape, valid = self.section_shape(z)
        centres = np.broadcast_to(self.hard_center_m[:, :2], valid.shape + (2,))
        return centres, shape, valid

    def section_shape(self, z: FloatArray) -> tuple[FloatArray, BoolArray]:
        """The P_m(z) (..., M1, 2, 2) and mask (..., M1) of :meth:`cross_section`, no centres."""
        z = np.asarray(z, float)
        dz = (z[..., None] - self.hard_center_m[:, 2]) / self.hard_semi_axes_m[:, 2]
        scale = 1.0 - dz**2  # (..., M1)
        valid = scale > 0.0
        shape = self._base_section_m2 * np.where(valid, scale, 0.0)[..., None, None]
        return shape, valid

    @cached_property
    def hard_reach_m(self) -> FloatArray:
        """(M1,) each hill's larger horizontal semi-axis: no part of it is farther from A_m."""
        return np.max(self.hard_semi_axes_m[:, :2], axis=1)

    @cached_property
    def _segment_box(self) -> tuple[FloatArray, FloatArray]:
        """segment_blocked's reach (M1,) (each hill's, plus rounding slack) and the (4, M1)
        box bounds x + reach, y + reach, x - reach, y - reach about the hills' centres."""
        reach = self.hard_reach_m * (1.0 + 1e-9) + 1e-6
        cx, cy = self.hard_center_m[:, 0], self.hard_center_m[:, 1]
        return reach, np.stack([cx + reach, cy + reach, cx - reach, cy - reach])

    @cached_property
    def _hard_cos_sin_yaw(self) -> tuple[FloatArray, FloatArray]:
        """(M1,) x2 cos and sin of each hill's yaw (fixed per map)."""
        return np.cos(self.hard_yaw_rad), np.sin(self.hard_yaw_rad)

    @cached_property
    def guidance_hills(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """(cos yaw (M1,), sin yaw (M1,), centres (M1, 3), semi-axes (M1, 3), horizontal
        sections at the centre height (M1, 2, 2)) as contiguous float64 arrays, the hills as
        the guidance's compiled kernels take them (fixed per map)."""
        (c, s), section = self._hard_cos_sin_yaw, self._base_section_m2
        arrays = (c, s, self.hard_center_m, self.hard_semi_axes_m, section)
        a = tuple(np.ascontiguousarray(x, np.float64) for x in arrays)
        return a[0], a[1], a[2], a[3], a[4]

    @cached_property
    def guidance_soft(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(centres (M2, 2), Q^-1 (M2, 2, 2), the coefficients of dx^2, dx dy, dy^2 in
        -1/2 d^T Q^-1 d (M2, 3), intensities (M2,)), contiguous float64: the soft threats as the
        guidance's compiled kernels take them (fixed per map)."""
        quad = np.stack(self._soft_quadratic, axis=-1) if self.soft_intensity.size else None
        c = np.ascontiguousarray
        return (
            c(self.soft_center_m, np.float64).reshape(-1, 2),
            c(self.soft_cov_inv, np.float64).reshape(-1, 2, 2),
            np.zeros((0, 3)) if quad is None else c(quad, np.float64),
            c(self.soft_intensity, np.float64),
        )

    @cached_property
    def _base_section_m2(self) -> FloatArray:
        """(M1, 2, 2) R diag(a^2, b^2) R^T: each hill's horizontal ellipse at its centre height."""
        c, s = np.cos(self.hard_yaw_rad), np.sin(self.hard_yaw_rad)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (M1, 2, 2)
        diag = np.zeros((self.n_hard, 2, 2))
        diag[:, 0, 0] = self.hard_semi_axes_m[:, 0] ** 2
        diag[:, 1, 1] = self.hard_semi_axes_m[:, 1] ** 2
        return rot @ diag @ np.swapaxes(rot, -1, -2)

    def inside_hard(self, p: FloatArray, margin_m: float = 0.0) -> BoolArray:
        """True where a point (..., 3) is inside any hard threat grown by ``margin_m``.

        The margin grows each semi-axis; ``margin_m = 0`` is exactly F_m(p) >= 0 (eq. 1).
        """
        p = np.asarray(p, float)
        if self.n_hard == 0:
            return np.zeros(p.shape[:-1], dtype=bool)
        if margin_m == 0.0:
            return np.any(self.hard_f(p) >= 0.0, axis=-1)
        return np.any(self.grown_f(p, margin_m) >= 0.0, axis=-1)

    def grown_f(
        self,
        p: FloatArray,
        margin_m: float,
        which: NDArray[np.intp] | None = None,
        paired: bool = False,
    ) -> FloatArray:
        """F of the hard threats with each semi-axis grown by ``margin_m``, (..., M1).

        Points p (..., 3); inside the grown threat where F >= 0. ``which`` restricts the
        evaluation to those threats (the last axis is then theirs). With ``paired``, p is
        (..., K, 3) and ``which`` (K,) names one threat per point: the result is (..., K), the
        same values as the matching entries of the unpaired evaluation.
        """
        return self.grown_f_xy(p[..., :2], p[..., 2], margin_m, which, paired)

    def grown_f_xy(
        self,
        xy: FloatArray,
        z: FloatArray,
        margin_m: float,
        which: NDArray[np.intp] | None = None,
        paired: bool = False,
    ) -> FloatArray:
        """:meth:`grown_f` of points given as horizontal positions xy (..., 2) and heights z,
        which need only broadcast against xy's leading axes (a path at one height is one z)."""
        (c, s), centre, axes = self._hard_cos_sin_yaw, self.hard_center_m, self.hard_semi_axes_m
        if which is not None:
            c, s, centre, axes = c[which], s[which], centre[which], axes[which]
        z = np.asarray(z, float)
        x, y = xy[..., 0], xy[..., 1]
        if not paired:  # (..., 1) against the threats' (M1,)
            x, y, z = x[..., None], y[..., None], z[..., None]
        dx, dy, dz = x - centre[:, 0], y - centre[:, 1], z - centre[:, 2]  # (..., M1)
        u = c * dx + s * dy
        v = -s * dx + c * dy
        ax = axes + margin_m
        return 1.0 - (u / ax[:, 0]) ** 2 - (v / ax[:, 1]) ** 2 - (dz / ax[:, 2]) ** 2

    def hard_clearance_m(self, p: FloatArray, cap_m: float = 1000.0) -> FloatArray:
        """Clearance (m) of points p (..., 3) from the hard threats, in the guidance's terms: the
        least, over the threats, margin by which a threat's semi-axes must grow to reach the
        point (the F of :meth:`grown_f` is 0 there); negative inside (down to minus the least
        semi-axis); ``cap_m`` where no threat is nearer (and with no hard threat). Bisection on
        the points and threats within ``cap_m`` only."""
        p = np.asarray(p, float)
        out = np.full(p.shape[:-1], float(cap_m))
        if not self.n_hard:
            return out
        near = self.grown_f(p, cap_m) >= 0.0  # (..., M1): within cap of that threat
        idx = np.nonzero(near)
        if idx[0].size == 0:
            return out
        pts = p[idx[:-1]]  # (K, 3)
        which = idx[-1]
        lo = -self.hard_semi_axes_m[which].min(axis=1) + 1e-6
        hi = np.full(which.size, float(cap_m))
        if kernel_config.enabled():  # the same bisection compiled (bit-identical)
            (c, s), centre, axes = self._hard_cos_sin_yaw, self.hard_center_m, self.hard_semi_axes_m
            clear = threat_kernels.clearance_bisection(pts, which, c, s, centre, axes, lo, hi, 40)
        else:
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                # F >= 0: the point is inside the threat grown by mid, the clearance is below mid
                f = self._grown_f_paired(pts, which, mid)
                hi = np.where(f >= 0.0, mid, hi)
                lo = np.where(f >= 0.0, lo, mid)
            clear = 0.5 * (lo + hi)
        flat = out.reshape(-1)
        lin = np.ravel_multi_index(idx[:-1], p.shape[:-1]) if p.ndim > 1 else np.zeros_like(which)
        np.minimum.at(flat, lin, clear)
        return flat.reshape(out.shape)

    def _grown_f_paired(
        self, p: FloatArray, which: NDArray[np.intp], margin: FloatArray
    ) -> FloatArray:
        """F of threat ``which[k]`` grown by ``margin[k]`` at point p[k] (K, 3) -> (K,)."""
        (c, s), centre, axes = self._hard_cos_sin_yaw, self.hard_center_m, self.hard_semi_axes_m
        c, s, centre, axes = c[which], s[which], centre[which], axes[which]
        dx, dy, dz = (p - centre).T
        u = c * dx + s * dy
        v = -s * dx + c * dy
        ax = axes + margin[:, None]
        return np.asarray(1.0 - (u / ax[:, 0]) ** 2 - (v / ax[:, 1]) ** 2 - (dz / ax[:, 2]) ** 2)

    def segment_blocked(self, a: FloatArray, b: FloatArray) -> BoolArray:
        """True where the segment a -> b (both (..., 3)) crosses any hard ellipsoid (eq. 12).

        Solved exactly: with d = b - a and w = a - A, the quadratic
        (d^T P^-1 d) t^2 + 2 (d^T P^-1 w) t + (w^T P^-1 w - 1) = 0 has a root in [0, 1].
        A threat whose horizontal bounding disc (radius: its larger horizontal semi-axis) the
        segment's ground track misses cannot be crossed; the quadratic is solved only for the
        (segment, threat) pairs that pass this test, which at fleet scale are few. The disc test
        itself runs only on the pairs whose grown bounding box holds the centre (a few
        comparisons per pair, a necessary condition of the disc test).
        """
        a, b = np.asarray(a, float), np.asarray(b, float)
        if a.shape != b.shape:
            a, b = np.broadcast_arrays(a, b)
        shape = a.shape[:-1]
        if self.n_hard == 0:
            return np.zeros(shape, dtype=bool)
        a2, b2 = a.reshape(-1, 3), b.reshape(-1, 3)
        if kernel_config.enabled():  # the same tests compiled, pair by pair
            reach, bounds = self._segment_box
            return threat_kernels.segment_blocked(
                a2, b2, self.hard_center_m, self.hard_shape_inv, reach, bounds
            ).reshape(shape)
        out = np.zeros(a2.shape[0], dtype=bool)
        reach, (x_hi, y_hi, x_lo, y_lo) = self._segment_box
        # coarsest test first, on all (K, M1) pairs: the centre lies in the ground track's
        # bounding box grown by the threat's reach (implied by the disc test below; the reach
        # exceeds the semi-axis by 1e-6 m, so rounding at a box edge cannot drop a crossing)
        lo = np.minimum(a2[:, :2], b2[:, :2])
        hi = np.maximum(a2[:, :2], b2[:, :2])
        box = (x_hi >= lo[:, 0, None]) & (x_lo <= hi[:, 0, None])
        box &= (y_hi >= lo[:, 1, None]) & (y_lo <= hi[:, 1, None])
        k, m = np.nonzero(box)
        if k.size == 0:
            return out.reshape(shape)
        # 2-D distance from each remaining centre to its segment's ground track
        seg = b2[k, :2] - a2[k, :2]
        rel = self.hard_center_m[m, :2] - a2[k, :2]
        len2 = seg[:, 0] ** 2 + seg[:, 1] ** 2
        t = (rel[:, 0] * seg[:, 0] + rel[:, 1] * seg[:, 1]) / np.maximum(len2, 1e-12)
        t = np.minimum(np.maximum(t, 0.0), 1.0)  # np.clip without its wrapper
        ex = rel[:, 0] - t * seg[:, 0]
        ey = rel[:, 1] - t * seg[:, 1]
        near = ex * ex + ey * ey <= reach[m] * reach[m]
        k, m = k[near], m[near]
        if k.size == 0:
            return out.reshape(shape)
        inv = self.hard_shape_inv[m]  # (C, 3, 3)
        w = a2[k] - self.hard_center_m[m]  # (C, 3)
        d = b2[k] - a2[k]
        qa = np.einsum("ci,cij,cj->c", d, inv, d)
        qb = np.einsum("ci,cij,cj->c", d, inv, w)
        qc = np.einsum("ci,cij,cj->c", w, inv, w) - 1.0
        disc = qb**2 - qa * qc
        ok = disc >= 0.0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        qa_safe = np.where(qa > 0.0, qa, 1.0)
        t1 = (-qb - sq) / qa_safe
        t2 = (-qb + sq) / qa_safe
        hit = ok & (qa > 0.0) & (t2 >= 0.0) & (t1 <= 1.0)
        hit |= qc <= 0.0  # an end point inside
        out[k[hit]] = True
        return out.reshape(shape)

    # ---- soft threats -------------------------------------------------------------------------
    def soft_g(self, p2: FloatArray) -> FloatArray:
        """Total soft threat G(p) = sum_m lambda_m exp(-1/2 d^T Q^-1 d) (eq. 3-4), p2 (..., 2+)."""
        d = np.asarray(p2, float)[..., None, :2] - self.soft_center_m
        c_xx, c_xy, c_yy = self._soft_quadratic
        dx, dy = d[..., 0], d[..., 1]
        # -1/2 d^T Q^-1 d written out: a quarter of the einsum's time
        q = c_xx * dx * dx + c_xy * dx * dy + c_yy * dy * dy
        return np.add.reduce(self.soft_intensity * np.exp(q), axis=-1)

    @cached_property
    def _soft_quadratic(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(M2,) x3 coefficients of dx^2, dx dy, dy^2 in -1/2 d^T Q^-1 d (fixed per map)."""
        qi = self.soft_cov_inv
        return -0.5 * qi[:, 0, 0], -0.5 * (qi[:, 0, 1] + qi[:, 1, 0]), -0.5 * qi[:, 1, 1]

    @cached_property
    def soft_sigma_max_m(self) -> FloatArray:
        """(M2,) the largest standard deviation of each soft threat, sqrt(lambda_max(Q))."""
        if self.soft_intensity.size == 0:
            return np.zeros(0)
        return 1.0 / np.sqrt(np.linalg.eigvalsh(self.soft_cov_inv)[:, 0])

    def soft_at_least(
        self, p2: FloatArray, g_th: float, centre_m: FloatArray, radius_m: float
    ) -> BoolArray:
        """G(p) >= g_th for points p2 (..., F, 2+), exactly as ``soft_g(p2) >= g_th``.

        Every point of column f must lie within ``radius_m`` of ``centre_m[f]`` (F, 2), as the
        points of a formation lie on the standoff circle about their target. Threats far from a
        column's centre are then skipped with a bound: a threat m at horizontal distance D_fm
        from centre f is at least D_fm - r from each of the column's points, and since
        d^T Q^-1 d >= |d|^2 / sigma_max^2 its term is at most
        e_fm = lambda_m exp(-(D_fm - r)^2 / (2 sigma_max^2)). Pairs with e_fm <= 1e-8 (about six
        sigma away) are left out of the sum G' of the others; the skipped terms add up to at most
        E_f = sum_m e_fm, so G' <= G <= G' + E_f. The decision is taken from G' only where it is
        clear by a margin, G' >= g_th + 1e-9 or G' + E_f < g_th - 1e-9; the points in between
        (none in practice) get the full sum, so no decision flips. With a few threats
        (``_SOFT_FULL_SUM``) the full sum is cheaper than the bound and is taken directly.
        """
        p2 = np.asarray(p2, float)[..., :2]
        if self.soft_intensity.size <= _SOFT_FULL_SUM:
            return self.soft_g(p2) >= g_th
        n_col = p2.shape[-2]
        flat = p2.reshape(-1, n_col, 2)  # (P, F, 2)
        dc = self.soft_center_m[None, :, :] - np.asarray(centre_m, float)[:, None, :2]
        gap = np.maximum(np.hypot(dc[..., 0], dc[..., 1]) - radius_m, 0.0)  # (F, M2)
        bound = self.soft_intensity * np.exp(-0.5 * (gap / self.soft_sigma_max_m) ** 2)
        keep = bound > 1e-8
        col, thr = np.nonzero(keep)  # the kept (column, threat) pairs, by column
        part = np.zeros(flat.shape[:2])  # (P, F) G' of each point
        if col.size:
            d = flat[:, col, :] - self.soft_center_m[thr]  # (P, K, 2)
            c_xx, c_xy, c_yy = (c[thr] for c in self._soft_quadratic)
            dx, dy = d[..., 0], d[..., 1]
            q = c_xx * dx * dx + c_xy * dx * dy + c_yy * dy * dy  # as in soft_g
            terms = self.soft_intensity[thr] * np.exp(q)
            new = np.empty(col.size, bool)  # each column's first pair
            new[0] = True
            np.not_equal(col[1:], col[:-1], out=new[1:])
            first = np.flatnonzero(new)
            part[:, col[first]] = np.add.reduceat(terms, first, axis=1)
        slack = np.add.reduce(np.where(keep, 0.0, bound), axis=1)  # (F,) E_f
        out = part >= g_th + 1e-9
        close = ~out & (part + slack >= g_th - 1e-9)
        if close.any():
            out[close] = self.soft_g(flat[close]) >= g_th
        return out.reshape(p2.shape[:-1])

    def soft_grad(self, p2: FloatArray) -> FloatArray:
        """Gradient of G with respect to (x, y), (..., 2), in 1/m (used by eq. 47)."""
        d = np.asarray(p2, float)[..., None, :2] - self.soft_center_m  # (..., M2, 2)
        qd = (self.soft_cov_inv @ d[..., None])[..., 0]  # Q^-1 d
        g = self.soft_intensity * np.exp(-0.5 * np.add.reduce(d * qd, axis=-1))  # (..., M2)
        return -np.add.reduce(g[..., None] * qd, axis=-2)
