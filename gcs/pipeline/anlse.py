"""Step 2: average nonlinear least-squares estimation (ANLSE, Sec. III-B, eq. 14-21).

For each target with J >= 2 associated bearings, every pair of bearings gives an initial point by
two-ray triangulation (eq. 15-17); Gauss-Newton on all J bearings (eq. 18) refines each; the
estimate is the mean of the runs that converged (eq. 20-21) or of the initial points when none
did (eq. 19). All targets and all pairs are iterated together as one batch.

Frame: local ENU metres; bearings in the paper's convention (see :mod:`gcs.pipeline.bearings`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.pipeline.bearings import bearing_jacobian, nan_to_num, row_norm

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

_MIN_CROSSING_SIN = np.sin(np.deg2rad(1.0))  # rays closer than 1 deg to parallel meet nowhere
_FAR_M = 1.0e6  # a run that wanders farther than this from its start has diverged


@dataclass(frozen=True)
class AssociatedBearings:
    """The J-tuples of eq. 14 for N targets, padded to ``J_max`` columns.

    Entries where ``mask`` is False are padding and ignored.
    """

    sensor_m: FloatArray  # (N, J, 3) ENU position of the sensor of each bearing
    azimuth_rad: FloatArray  # (N, J) theta
    elevation_rad: FloatArray  # (N, J) phi
    sigma_az_rad: FloatArray  # (N, J)
    sigma_el_rad: FloatArray  # (N, J)
    mask: BoolArray  # (N, J) a real (non-dummy) measurement

    @property
    def count(self) -> IntArray:
        return self.mask.sum(axis=1).astype(np.int64)


@dataclass(frozen=True)
class AnlseResult:
    """Estimates for N targets (NaN rows: fewer than two bearings or no usable pair)."""

    position_m: FloatArray  # (N, 3) p_hat_n(k), eq. 19-20
    covariance_m2: FloatArray  # (N, 3, 3) (H^T R^-1 H)^-1 at the estimate (NaN if none)
    runs: IntArray  # (N,) M, the number of usable pairs started
    converged: IntArray  # (N,) runs that stopped on the step tolerance (c_m = 1, eq. 21)
    iterations: int  # Gauss-Newton iterations the batch needed


@dataclass(frozen=True)
class Anlse:
    """The ANLSE stage. Parameters are ALGORITHM.md's (SI units)."""

    eps_m: float = 1.0  # stop when the Gauss-Newton step is below this (paper 0.001 km)
    max_iterations: int = 200  # L_max
    rho_m: float = 2000.0  # a run whose last step exceeds this diverged (eq. 21)
    max_pairs: int | None = None  # keep at most this many best-conditioned pairs per target

    def __call__(self, z: AssociatedBearings, prior_m: FloatArray | None = None) -> AnlseResult:
        """Estimate the N targets from their J-tuples ``z``.

        ``prior_m`` (N, 3), the predicted positions, is used only with ``max_pairs``: it picks
        which sensors' pairs are triangulated at all (see :meth:`_bounded_pairs`).
        """
        n_targets, j_max = z.mask.shape
        nan3 = np.full((n_targets, 3), np.nan)
        empty = AnlseResult(
            nan3,
            np.full((n_targets, 3, 3), np.nan),
            np.zeros(n_targets, np.int64),
            np.zeros(n_targets, np.int64),
            0,
        )
        if j_max < 2 or n_targets == 0:
            return empty
        if self.max_pairs is None:
            ii, jj = np.triu_indices(j_max, 1)  # all C(J_max, 2) pairs
            init, usable, _ = triangulate_pairs(z, ii, jj)  # (N, P, 3), (N, P), (N, P)
        else:
            init, usable = self._bounded_pairs(z, prior_m)
        final, conv, iters = self._gauss_newton(z, init, usable)
        n_runs = usable.sum(axis=1)
        n_conv = conv.sum(axis=1)
        # eq. 20: mean of converged runs; eq. 19: mean of initial points when none converged
        w_conv = conv.astype(float)
        w_init = usable.astype(float)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_conv = (w_conv[..., None] * nan_to_num(final)).sum(1) / w_conv.sum(1)[:, None]
            mean_init = (w_init[..., None] * nan_to_num(init)).sum(1) / w_init.sum(1)[:, None]
        est = np.where((n_conv > 0)[:, None], mean_conv, mean_init)
        est[n_runs == 0] = np.nan
        cov = information_covariance(z, est)
        return AnlseResult(est, cov, n_runs.astype(np.int64), n_conv.astype(np.int64), iters)

    def _bounded_pairs(
        self, z: AssociatedBearings, prior_m: FloatArray | None
    ) -> tuple[FloatArray, BoolArray]:
        """Initial points of at most ``max_pairs`` best-conditioned pairs per target.

        Triangulating all C(J, 2) pairs to rank them grows with J^2, so the candidates are first
        cut by geometry: the J' sensors nearest the prior position (those give the shortest
        ranges, and followers spread around their target give wide crossings), J' the smallest
        number with C(J', 2) >= 2 max_pairs. Only their C(J', 2) pairs are triangulated and ranked
        by sin(crossing) / max range; the best ``max_pairs`` are kept. Targets with J <= J', or
        calls without a prior, rank all their pairs (the cut changes nothing there). The
        Gauss-Newton refinement still uses all J bearings of the target: its cost is linear in J.
        """
        k = int(self.max_pairs or 0)
        n_targets, j_max = z.mask.shape
        j_cand = max(2, int(np.ceil((1.0 + np.sqrt(1.0 + 16.0 * k)) / 2.0)))  # C(J', 2) >= 2k
        if prior_m is not None and j_max > j_cand:
            prior = np.asarray(prior_m, float)
            d = z.sensor_m - prior[:, None, :]
            rng = np.where(z.mask, np.sum(d * d, axis=-1), np.inf)  # padding last
            lost = ~np.isfinite(prior).all(axis=1)  # no prior: its first J' real sensors
            rng[lost] = np.where(z.mask[lost], 0.0, np.inf)
            cand = np.argsort(rng, axis=1, kind="stable")[:, :j_cand]  # (N, J')
            z = AssociatedBearings(
                np.take_along_axis(z.sensor_m, cand[..., None], axis=1),
                np.take_along_axis(z.azimuth_rad, cand, axis=1),
                np.take_along_axis(z.elevation_rad, cand, axis=1),
                np.take_along_axis(z.sigma_az_rad, cand, axis=1),
                np.take_along_axis(z.sigma_el_rad, cand, axis=1),
                np.take_along_axis(z.mask, cand, axis=1),
            )
            j_max = j_cand
        ii, jj = np.triu_indices(j_max, 1)
        init, usable, score = triangulate_pairs(z, ii, jj)  # (N, P, 3), (N, P), (N, P)
        if usable.shape[1] > k:
            # keep the best-conditioned pairs: widest crossing angle for the shortest range
            order = np.argsort(np.where(usable, -score, np.inf), axis=1)[:, :k]
            init = np.take_along_axis(init, order[..., None], axis=1)
            usable = np.take_along_axis(usable, order, axis=1)
        return init, usable

    def _gauss_newton(
        self, z: AssociatedBearings, init: FloatArray, usable: BoolArray
    ) -> tuple[FloatArray, BoolArray, int]:
        """Eq. 18 for every usable (target, pair) run; returns final points and c_m.

        At a few UAVs each iteration is bound by numpy's per-call overhead, not arithmetic, so
        the loop body is written with few calls: the Jacobian of all J bearings lives in one
        (A, J, 2, 3) buffer (the layout of :func:`bearing_jacobian`; its d(theta)/dz entries stay
        0), rewritten in full every iteration, and H^T R^-1 H, H^T R^-1 r are formed for the
        azimuth and elevation rows at once. The arithmetic is that of the einsum form
        sum_j (h_ji w_j) h_jk, term for term and in the same order, so results are bit-identical
        (a matmul would be fewer calls but rounds differently, and the closed loop amplifies that).
        The working set is cut down only on iterations where some run stopped.
        """
        tgt, pair = np.nonzero(usable)
        p = init[tgt, pair].copy()  # (R, 3)
        n_runs, j_max = p.shape[0], z.mask.shape[1]
        mask = z.mask[tgt]
        w = np.stack(
            [_weights(z.sigma_az_rad[tgt], mask), _weights(z.sigma_el_rad[tgt], mask)], -1
        )  # (R, J, 2) R^-1 diagonal, (theta, phi) of each bearing
        converged = np.zeros(n_runs, bool)
        # the working set: the runs still iterating (run index ``active``) and their data, cut
        # down only on the iterations where some run stopped (most iterations stop none)
        active = np.arange(n_runs)
        s, m_az, m_el = z.sensor_m[tgt], z.azimuth_rad[tgt], z.elevation_rad[tgt]
        q, q0 = p.copy(), p.copy()
        jac = np.zeros((n_runs, j_max, 2, 3))  # d(theta, phi)/dp of each bearing
        res = np.empty((n_runs, j_max, 2))  # (theta, phi) residual of each bearing
        far2 = _FAR_M * _FAR_M
        iters = 0
        for _ in range(self.max_iterations):
            if active.size == 0:
                break
            iters += 1
            n_act = active.size
            # eq. 11 and its Jacobian at q (as bearing() and bearing_jacobian(), inlined)
            d = q[:, None, :] - s
            dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
            res[..., 0] = np.pi - np.mod(np.pi - (m_az - np.arctan2(dy, dx)), 2.0 * np.pi)
            res[..., 1] = m_el - np.arctan2(dz, np.hypot(dx, dy))
            h2 = np.maximum(dx * dx + dy * dy, 1e-12)
            h = np.sqrt(h2)
            r2 = h2 + dz * dz
            hr2 = h * r2
            jac[..., 0, 0] = -dy / h2
            jac[..., 0, 1] = dx / h2
            jac[..., 1, 0] = -dx * dz / hr2
            jac[..., 1, 1] = -dy * dz / hr2
            jac[..., 1, 2] = h / r2
            r = res * w  # R^-1 r
            # sum over j of (h_ji w_j) h_jk and h_ji (w_j r_j), az and el rows apart, then added
            info_ae = np.add.reduce(jac[..., :, None] * w[..., None, None] * jac[..., None, :], 1)
            grad_ae = np.add.reduce(jac * r[..., None], 1)
            info = info_ae[:, 0] + info_ae[:, 1]  # (A, 3, 3)
            grad = (grad_ae[:, 0] + grad_ae[:, 1])[..., None]  # (A, 3, 1)
            ok = np.abs(np.linalg.det(info)) > 1e-30
            if ok.all():
                step = np.linalg.solve(info, grad)[..., 0]
            else:
                step = np.zeros((n_act, 3))
                if ok.any():
                    step[ok] = np.linalg.solve(info[ok], grad[ok])[..., 0]
            norm = row_norm(step)
            q = q + step
            moved = q - q0
            # keep iterating: a usable step neither below the tolerance (converged) nor above
            # rho, nor NaN, nor far from the start (diverged)
            going = ok & (norm >= self.eps_m) & (norm <= self.rho_m)
            going &= np.add.reduce(moved * moved, axis=-1) <= far2
            if not going.all():
                done = ~going
                converged[active[done & ok & (norm < self.eps_m)]] = True
                p[active[done]] = q[done]
                active = active[going]
                s, m_az, m_el, w = s[going], m_az[going], m_el[going], w[going]
                q, q0, jac, res = q[going], q0[going], jac[going], res[going]
        p[active] = q  # runs stopped by the cap
        # runs still active at L_max stopped on the cap, not on the tolerance: c_m = 0
        final = np.full(init.shape, np.nan)
        conv = np.zeros(usable.shape, bool)
        final[tgt, pair] = p
        conv[tgt, pair] = converged
        return final, conv, iters


_SIGMA_FLOOR_RAD = 1e-6  # exact (noise-free) bearings still get a finite weight


def _weights(sigma: FloatArray, mask: BoolArray) -> FloatArray:
    """R^-1 diagonal of eq. 18: 1 / sigma^2 for real measurements, 0 for padding."""
    sig = np.where(mask, np.maximum(nan_to_num(sigma, nan=1.0), _SIGMA_FLOOR_RAD), 1.0)
    return np.where(mask, 1.0 / np.square(sig), 0.0)


def triangulate_pairs(
    z: AssociatedBearings, ii: IntArray, jj: IntArray
) -> tuple[FloatArray, BoolArray, FloatArray]:
    """Initial points of eq. 15-17 for the bearing pairs (ii, jj) of every target.

    Eq. 15-16 intersect the two horizontal rays in tangent form, which is singular at
    theta = +-90 deg; the same intersection is solved here in vector form:
    s_i + t_i u_i = s_j + t_j u_j with u = (cos theta, sin theta). Eq. 17 then lifts it with the
    first ray's elevation: z = z_i + t_i tan(phi_i), t_i being the horizontal range from s_i.
    Returns points (N, P, 3), a usable mask (both real, rays cross ahead of both sensors at more
    than 1 deg) and a conditioning score sin(crossing) / max range used to bound the pairs.
    """
    si, sj = z.sensor_m[:, ii], z.sensor_m[:, jj]  # (N, P, 3)
    ti_, tj_ = z.azimuth_rad[:, ii], z.azimuth_rad[:, jj]
    ui = np.stack([np.cos(ti_), np.sin(ti_)], -1)
    uj = np.stack([np.cos(tj_), np.sin(tj_)], -1)
    cross = ui[..., 0] * uj[..., 1] - ui[..., 1] * uj[..., 0]  # sin(theta_j - theta_i)
    dsp = sj[..., :2] - si[..., :2]
    safe = np.where(np.abs(cross) > 1e-12, cross, 1.0)
    t_i = (dsp[..., 0] * uj[..., 1] - dsp[..., 1] * uj[..., 0]) / safe
    t_j = (dsp[..., 0] * ui[..., 1] - dsp[..., 1] * ui[..., 0]) / safe
    xy = si[..., :2] + t_i[..., None] * ui
    zz = si[..., 2] + t_i * np.tan(z.elevation_rad[:, ii])  # eq. 17
    pts = np.concatenate([xy, zz[..., None]], -1)
    planar_ok = (np.abs(cross) > _MIN_CROSSING_SIN) & (t_i > 0.0) & (t_j > 0.0)
    # Where the horizontal rays (nearly) coincide, as for sensors in line with the target, eq. 15-17
    # has no solution, but the elevations still fix the range: take the midpoint of the common
    # perpendicular of the two 3-D rays instead (an extension of the paper, same geometry).
    pts3, ok3 = _closest_approach(si, sj, ti_, tj_, z.elevation_rad[:, ii], z.elevation_rad[:, jj])
    pts = np.where(planar_ok[..., None], pts, pts3)
    usable = z.mask[:, ii] & z.mask[:, jj] & (planar_ok | ok3) & np.isfinite(pts).all(axis=-1)
    score = np.abs(cross) / np.maximum(np.maximum(t_i, t_j), 1.0)
    return pts, usable, score


def _closest_approach(
    si: FloatArray,
    sj: FloatArray,
    az_i: FloatArray,
    az_j: FloatArray,
    el_i: FloatArray,
    el_j: FloatArray,
) -> tuple[FloatArray, BoolArray]:
    """Midpoint of the shortest segment between two 3-D bearing rays, and where it is valid."""

    def unit(az: FloatArray, el: FloatArray) -> FloatArray:
        return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)

    di, dj = unit(az_i, el_i), unit(az_j, el_j)
    w = si - sj
    b = np.sum(di * dj, -1)
    d = np.sum(di * w, -1)
    e = np.sum(dj * w, -1)
    den = 1.0 - b * b
    safe = np.where(den > 1e-12, den, 1.0)
    t_i = (b * e - d) / safe
    t_j = (e - b * d) / safe
    mid = 0.5 * ((si + t_i[..., None] * di) + (sj + t_j[..., None] * dj))
    ok = (den > _MIN_CROSSING_SIN**2) & (t_i > 0.0) & (t_j > 0.0)
    return mid, ok


def information_covariance(z: AssociatedBearings, p: FloatArray) -> FloatArray:
    """(H^T R^-1 H)^-1 of eq. 18 at points p (N, 3): the estimate's covariance, m^2."""
    n = p.shape[0]
    cov = np.full((n, 3, 3), np.nan)
    good = np.isfinite(p).all(axis=1)
    if not good.any():
        return cov
    jac = bearing_jacobian(z.sensor_m[good], p[good][:, None, :])  # (G, J, 2, 3)
    w_az = _weights(z.sigma_az_rad[good], z.mask[good])
    w_el = _weights(z.sigma_el_rad[good], z.mask[good])
    info = np.einsum("gji,gj,gjk->gik", jac[:, :, 0], w_az, jac[:, :, 0])
    info += np.einsum("gji,gj,gjk->gik", jac[:, :, 1], w_el, jac[:, :, 1])
    ok = np.abs(np.linalg.det(info)) > 1e-30
    sub = np.full((int(good.sum()), 3, 3), np.nan)
    if ok.any():
        sub[ok] = np.linalg.inv(info[ok])
    cov[good] = sub
    return cov
