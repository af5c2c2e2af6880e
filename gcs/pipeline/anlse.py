"""Step 2: average nonlinear least-squares estimation (ANLSE, Sec. III-B, eq. 14-21).

For each target with J >= 2 associated bearings, every pair of bearings gives an initial point by
two-ray triangulation (eq. 15-17); Gauss-Newton on all J bearings (eq. 18) refines each; the
estimate is the mean of the runs that converged (eq. 20-21) or of the initial points when none
did (eq. 19). All targets and all pairs are iterated together as one batch.

Frame: local ENU metres; bearings in the paper's convention (see :mod:`gcs.pipeline.bearings`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from gcs import kernel_config
from gcs.pipeline import anlse_kernels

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
        out: IntArray = self.mask.sum(axis=1).astype(np.int64)
        return out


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
    """The ANLSE stage. Parameters are docs/method.md's (SI units)."""

    eps_m: float = 1.0  # stop when the Gauss-Newton step is below this (paper 0.001 km)
    max_iterations: int = 200  # L_max
    rho_m: float = 2000.0  # a run whose last step exceeds this diverged (eq. 21)
    max_pairs: int | None = None  # keep at most this many best-conditioned pairs per target

    def __call__(self, z: AssociatedBearings, prior_m: FloatArray | None = None) -> AnlseResult:
        """Estimate the N targets from their J-tuples ``z``.

        ``prior_m`` (N, 3), the predicted positions, is used only with ``max_pairs``: it picks
        which sensors' pairs are triangulated at all (see :meth:`_bounded_pairs`).

        Compiled (:func:`gcs.pipeline.anlse_kernels.anlse`, the same steps in one loop) where
        the kernels are enabled, else :meth:`reference`.
        """
        n_targets, j_max = z.mask.shape
        if kernel_config.enabled() and j_max >= 2 and n_targets > 0:
            est, cov, runs, conv, iters = anlse_kernels.anlse(
                z.sensor_m, z.azimuth_rad, z.elevation_rad, z.sigma_az_rad, z.sigma_el_rad,
                z.mask, prior_m, self.max_pairs, self.eps_m, self.max_iterations, self.rho_m,
                _SIGMA_FLOOR_RAD,
            )  # fmt: skip
            return AnlseResult(est, cov, runs, conv, iters)
        return self.reference(z, prior_m)

    def reference(self, z: AssociatedBearings, prior_m: FloatArray | None = None) -> AnlseResult:
        """:meth:`__call__` in numpy (the reference the kernel is tested against)."""
        n_targets, j_max = z.mask.shape
        if j_max < 2 or n_targets == 0:
            return AnlseResult(
                np.full((n_targets, 3), np.nan),
                np.full((n_targets, 3, 3), np.nan),
                np.zeros(n_targets, np.int64),
                np.zeros(n_targets, np.int64),
                0,
            )
        if self.max_pairs is None:
            init, usable, _ = triangulate_pairs(z, *pair_indices(j_max), with_score=False)
        else:
            init, usable = self._bounded_pairs(z, prior_m)
        w = bearing_weights(z)
        final, conv, iters = self._gauss_newton(z, init, usable, w)
        n_runs = usable.sum(axis=1)
        n_conv = conv.sum(axis=1)
        # eq. 20: mean of converged runs; eq. 19: mean of initial points when none converged
        # (converged runs and usable initial points are finite: the masked sums add only them)
        # (the counts are floored at 1 for the division; est takes neither mean where it is 0)
        mean_conv = np.where(conv[..., None], final, 0.0).sum(1) / np.maximum(n_conv, 1)[:, None]
        mean_init = np.where(usable[..., None], init, 0.0).sum(1) / np.maximum(n_runs, 1)[:, None]
        est = np.where((n_conv > 0)[:, None], mean_conv, mean_init)
        est[n_runs == 0] = np.nan
        cov = information_covariance(z, est, w)
        return AnlseResult(
            est,
            cov,
            n_runs.astype(np.int64, copy=False),
            n_conv.astype(np.int64, copy=False),
            iters,
        )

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
        ii, jj = pair_indices(j_max)
        ranked = ii.size > k
        init, usable, score = triangulate_pairs(z, ii, jj, ranked)  # (N, P, 3), (N, P) x2
        if score is not None:
            # keep the best-conditioned pairs: widest crossing angle for the shortest range
            order = np.argsort(np.where(usable, -score, np.inf), axis=1)[:, :k]
            init = np.take_along_axis(init, order[..., None], axis=1)
            usable = np.take_along_axis(usable, order, axis=1)
        return init, usable

    def _gauss_newton(
        self,
        z: AssociatedBearings,
        init: FloatArray,
        usable: BoolArray,
        weights: FloatArray | None = None,
    ) -> tuple[FloatArray, BoolArray, int]:
        """Eq. 18 for every usable (target, pair) run; returns final points and c_m.

        At a few UAVs each iteration is bound by numpy's per-call overhead, not arithmetic, so
        the loop body is written with few calls. The azimuth and elevation rows of all J
        bearings, each with its residual appended as a fourth column, live in one (A, J, 2, 4)
        buffer ``g`` = [H | r] (the row layout of :func:`bearing_jacobian`; the d(theta)/dz
        entries stay 0), rewritten in full every iteration. One batched matmul
        [H | r]^T R^-1 [H | r] then gives H^T R^-1 H (the 3x3 block) and H^T R^-1 r (its fourth
        column) at once, and the 3x3 system is solved in closed form (:func:`_solve_3x3`). The
        working set is cut down only on iterations where some run stopped. ``weights`` is
        :func:`bearing_weights` of ``z`` when the caller has it already.
        """
        tgt, pair = np.nonzero(usable)
        p = init[tgt, pair]  # (R, 3), a copy (fancy indexing)
        n_runs, j_max = p.shape[0], z.mask.shape[1]
        # R^-1 diagonal (R, 1, 2J), interleaved (theta, phi) per bearing like the rows of g
        w = (bearing_weights(z) if weights is None else weights)[tgt].reshape(n_runs, 1, 2 * j_max)
        converged = np.zeros(n_runs, bool)
        # the working set: the runs still iterating (run index ``active``) and their data, cut
        # down only on the iterations where some run stopped (most iterations stop none). The
        # per-bearing data travel as one (A, J, 5) array [s | phi | pi - theta] (pi - theta for
        # the wrapped azimuth residual), so a cut is one gather; the buffers g and e are rewritten
        # in full every iteration and are only ever used as their first A rows.
        data = np.empty((n_runs, j_max, 5))
        data[..., :3] = z.sensor_m[tgt]
        data[..., 3] = z.elevation_rad[tgt]
        np.subtract(np.pi, z.azimuth_rad[tgt], out=data[..., 4])
        s, m_el, pi_az = data[..., :3], data[..., 3], data[..., 4]
        active = np.arange(n_runs)
        q = p.copy()
        q0 = p.copy()
        g_buf = np.zeros((n_runs, j_max, 2, 4))  # [d(theta, phi)/dp | residual] of each bearing
        e_buf = np.empty((n_runs, j_max, 4))  # (dx, dy, dz, h): q - s and its horizontal range
        g, e = g_buf, e_buf
        eps2, rho2, far2 = self.eps_m**2, self.rho_m**2, _FAR_M * _FAR_M
        # every step taken is at most rho, so a run can only get far if L_max rho exceeds it
        check_far = self.max_iterations * self.rho_m > _FAR_M
        iters = 0
        for _ in range(self.max_iterations):
            n_act = active.size
            if n_act == 0:
                break
            iters += 1
            _bearing_rows(q[:, None, :], s, e, g, pi_az, m_el)
            gm = g.reshape(n_act, 2 * j_max, 4)
            normal = (gm.transpose(0, 2, 1) * w) @ gm  # (A, 4, 4): [H^T R^-1 H | H^T R^-1 r]
            step, ok = _solve_3x3(normal)
            q = q + step
            # keep iterating: a usable step neither below the tolerance (converged) nor above
            # rho, nor NaN, nor far from the start (diverged); an unusable step is 0 (or NaN)
            n2 = np.add.reduce(step * step, axis=-1)
            going = (n2 >= eps2) & (n2 <= rho2)
            if eps2 <= 0.0:
                going &= ok
            if check_far:
                moved = q - q0
                going &= np.add.reduce(moved * moved, axis=-1) <= far2
            if not going.all():
                done = ~going
                converged[active[done & ok & (n2 < eps2)]] = True
                p[active[done]] = q[done]
                active = active[going]
                data, w, q = data[going], w[going], q[going]
                s, m_el, pi_az = data[..., :3], data[..., 3], data[..., 4]
                if check_far:
                    q0 = q0[going]
                g, e = g_buf[: active.size], e_buf[: active.size]
        p[active] = q  # runs stopped by the cap
        # runs still active at L_max stopped on the cap, not on the tolerance: c_m = 0
        final = np.full(init.shape, np.nan)
        conv = np.zeros(usable.shape, bool)
        final[tgt, pair] = p
        conv[tgt, pair] = converged
        return final, conv, iters


_AZ_SIGN = np.array([-1.0, 1.0])  # d(theta)/d(x, y) = (-dy, dx) / h^2, from (dy, dx) / h^2


def _bearing_rows(
    q: FloatArray,
    s: FloatArray,
    e: FloatArray,
    g: FloatArray,
    pi_az: FloatArray | None = None,
    m_el: FloatArray | None = None,
) -> None:
    """Eq. 11's Jacobian at points q (A, 1, 3) seen from sensors s (A, J, 3), written into g.

    g (A, J, 2, 4) gets the azimuth row (-dy, dx, 0) / h^2 and the elevation row
    (-dx dz, -dy dz, h^2) / (h r^2) of each bearing (the layout of
    :func:`~gcs.pipeline.bearings.bearing_jacobian`; the d(theta)/dz entries are left as they
    are, 0); with the measurements given (``pi_az`` = pi - theta and ``m_el`` = phi, (A, J)),
    the fourth column gets the residuals wrap_pi(theta - theta(q)) and phi - phi(q). e (A, J, 4)
    is scratch space: q - s and the horizontal range. Few numpy calls: at a few UAVs the cost is
    their overhead, not arithmetic.
    """
    d = e[..., :3]
    np.subtract(q, s, out=d)
    d2 = d * d
    dz = d[..., 2]
    h2 = np.maximum(d2[..., 0] + d2[..., 1], 1e-12)
    r2 = h2 + d2[..., 2]
    h = np.sqrt(h2, out=e[..., 3])
    np.multiply(d[..., 1::-1], _AZ_SIGN / h2[..., None], out=g[..., 0, :2])
    np.multiply(d[..., :2], (-dz / (h * r2))[..., None], out=g[..., 1, :2])
    np.divide(h, r2, out=g[..., 1, 2])
    if pi_az is not None and m_el is not None:
        # (theta, phi) = (atan2(dy, dx), atan2(dz, h)) in one call
        ang = np.arctan2(e[..., 1:3], e[..., ::3])
        np.subtract(np.pi, np.mod(pi_az + ang[..., 0], 2.0 * np.pi), out=g[..., 0, 3])
        np.subtract(m_el, ang[..., 1], out=g[..., 1, 3])


# flat indices into a row-major 4x4 of the products a*b - c*d that form the adjugate of its
# leading 3x3 block, rows (a, b, c, d): adj[i, j] = cofactor[j, i] with cyclic indices, so no
# signs are needed
_ADJ_INDEX = np.array(
    [
        [4 * ((j + 1) % 3) + (i + 1) % 3 for i in range(3) for j in range(3)],
        [4 * ((j + 2) % 3) + (i + 2) % 3 for i in range(3) for j in range(3)],
        [4 * ((j + 1) % 3) + (i + 2) % 3 for i in range(3) for j in range(3)],
        [4 * ((j + 2) % 3) + (i + 1) % 3 for i in range(3) for j in range(3)],
    ]
).reshape(2, 2, 9)  # ((a, b), (c, d))


def _adjugate_3x3(normal: FloatArray) -> FloatArray:
    """adj(A) (K, 3, 3) of the leading 3x3 blocks A of a batch (K, 4, 4), so adj(A) A = det(A) I."""
    k = normal.shape[0]
    f = normal.reshape(k, 16)[:, _ADJ_INDEX]  # (K, 2, 2, 9)
    prod = f[:, :, 0] * f[:, :, 1]  # (K, 2, 9): a b, c d
    return (prod[:, 0] - prod[:, 1]).reshape(k, 3, 3)


def _solve_3x3(normal: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Gauss-Newton steps A^-1 b for a batch (K, 4, 4) of [A | b] blocks; and where |det A| > 0.

    Cramer's rule through the adjugate: adj(A) applied to A's first column gives det(A) in its
    first entry, and adj(A) b / det(A) is the step; both come from one matmul. Where
    |det A| <= 1e-30 (a singular system) the step is 0 (a finite adj(A) b over inf).
    """
    x = _adjugate_3x3(normal) @ normal[:, :3, ::3]  # (K, 3, 2): [adj(A) A e_0 | adj(A) b]
    det = x[:, 0, 0]
    ok = np.abs(det) > 1e-30
    return x[:, :, 1] / np.where(ok, det, np.inf)[:, None], ok


_SIGMA_FLOOR_RAD = 1e-6  # exact (noise-free) bearings still get a finite weight


def bearing_weights(z: AssociatedBearings) -> FloatArray:
    """R^-1 diagonal (N, J, 2) of eq. 18, (theta, phi) of each bearing (0 for padding).

    1 / sigma^2 for real measurements, sigma floored at ``_SIGMA_FLOOR_RAD``; a NaN sigma counts
    as 1 rad.
    """
    sigma = np.stack([z.sigma_az_rad, z.sigma_el_rad], -1)
    real = z.mask[..., None]
    sig = np.where(real & ~np.isnan(sigma), np.maximum(sigma, _SIGMA_FLOOR_RAD), 1.0)
    return np.where(real, 1.0 / np.square(sig), 0.0)


@lru_cache(maxsize=128)
def pair_indices(j: int) -> tuple[IntArray, IntArray]:
    """``np.triu_indices(j, 1)``: the C(j, 2) bearing pairs (i < j), cached read-only per j."""
    ii, jj = np.triu_indices(j, 1)
    ii.flags.writeable = False
    jj.flags.writeable = False
    return ii, jj


def triangulate_pairs(
    z: AssociatedBearings, ii: IntArray, jj: IntArray, with_score: bool = True
) -> tuple[FloatArray, BoolArray, FloatArray | None]:
    """Initial points of eq. 15-17 for the bearing pairs (ii, jj) of every target.

    Eq. 15-16 intersect the two horizontal rays in tangent form, which is singular at
    theta = +-90 deg; the same intersection is solved here in vector form:
    s_i + t_i u_i = s_j + t_j u_j with u = (cos theta, sin theta). Eq. 17 then lifts it with the
    first ray's elevation: z = z_i + t_i tan(phi_i), t_i being the horizontal range from s_i.
    Returns points (N, P, 3), a usable mask (both real, rays cross ahead of both sensors at more
    than 1 deg) and a conditioning score sin(crossing) / max range used to bound the pairs
    (None unless ``with_score``). The trigonometry is done once per bearing (N, J) and
    gathered per pair.
    """
    az, el = z.azimuth_rad, z.elevation_rad
    cos_el = np.cos(el)
    # per bearing: (cos theta, sin theta, cos phi cos theta, cos phi sin theta, sin phi, tan phi)
    trig = np.empty(az.shape + (6,))
    np.cos(az, out=trig[..., 0])
    np.sin(az, out=trig[..., 1])
    np.multiply(cos_el[..., None], trig[..., :2], out=trig[..., 2:4])
    np.sin(el, out=trig[..., 4])
    np.tan(el, out=trig[..., 5])
    si, sj = z.sensor_m[:, ii], z.sensor_m[:, jj]  # (N, P, 3)
    gi, gj = trig[:, ii], trig[:, jj]  # (N, P, 6)
    ui, uj = gi[..., :2], gj[..., :2]
    cross = ui[..., 0] * uj[..., 1] - ui[..., 1] * uj[..., 0]  # sin(theta_j - theta_i)
    dsp = sj[..., :2] - si[..., :2]
    abs_cross = np.abs(cross)
    safe = np.where(abs_cross > 1e-12, cross, 1.0)
    t_i = (dsp[..., 0] * uj[..., 1] - dsp[..., 1] * uj[..., 0]) / safe
    t_j = (dsp[..., 0] * ui[..., 1] - dsp[..., 1] * ui[..., 0]) / safe
    pts = np.empty(si.shape)
    np.add(si[..., :2], t_i[..., None] * ui, out=pts[..., :2])
    np.add(si[..., 2], t_i * gi[..., 5], out=pts[..., 2])  # eq. 17
    planar_ok = (abs_cross > _MIN_CROSSING_SIN) & (t_i > 0.0) & (t_j > 0.0)
    real = z.mask[:, ii] & z.mask[:, jj]
    # Where the horizontal rays (nearly) coincide, as for sensors in line with the target, eq. 15-17
    # has no solution, but the elevations still fix the range: take the midpoint of the common
    # perpendicular of the two 3-D rays instead (an extension of the paper, same geometry). Only
    # the real pairs that need it are solved so.
    ok = planar_ok
    need = real & ~planar_ok
    if need.any():
        at = np.nonzero(need)
        pts[at], ok3 = _closest_approach(si[at], sj[at], gi[at][..., 2:5], gj[at][..., 2:5])
        ok = planar_ok.copy()
        ok[at] = ok3
    usable = real & ok & np.isfinite(pts).all(axis=-1)
    if not with_score:
        return pts, usable, None
    return pts, usable, abs_cross / np.maximum(np.maximum(t_i, t_j), 1.0)


def _closest_approach(
    si: FloatArray, sj: FloatArray, di: FloatArray, dj: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """Midpoint of the shortest segment between two 3-D rays s + t d (unit d), and where valid."""
    w = si - sj
    b = np.add.reduce(di * dj, axis=-1)
    d = np.add.reduce(di * w, axis=-1)
    e = np.add.reduce(dj * w, axis=-1)
    den = 1.0 - b * b
    safe = np.where(den > 1e-12, den, 1.0)
    t_i = (b * e - d) / safe
    t_j = (e - b * d) / safe
    mid = 0.5 * ((si + t_i[..., None] * di) + (sj + t_j[..., None] * dj))
    ok = (den > _MIN_CROSSING_SIN**2) & (t_i > 0.0) & (t_j > 0.0)
    return mid, ok


def information_covariance(
    z: AssociatedBearings, p: FloatArray, weights: FloatArray | None = None
) -> FloatArray:
    """(H^T R^-1 H)^-1 of eq. 18 at points p (N, 3): the estimate's covariance, m^2.

    ``weights`` is :func:`bearing_weights` of ``z`` when the caller has it already.
    """
    n = p.shape[0]
    cov = np.full((n, 3, 3), np.nan)
    good = np.isfinite(p).all(axis=1)
    if not good.any():
        return cov
    sub_z = z.sensor_m[good]
    n_good, j_max = sub_z.shape[:2]
    # the normal matrix as in Anlse._gauss_newton: [H | 0]^T R^-1 [H | 0] by one matmul
    g = np.zeros((n_good, j_max, 2, 4))
    _bearing_rows(p[good][:, None, :], sub_z, np.empty((n_good, j_max, 4)), g)
    w = (bearing_weights(z) if weights is None else weights)[good].reshape(n_good, 1, 2 * j_max)
    gm = g.reshape(n_good, 2 * j_max, 4)
    normal = (gm.transpose(0, 2, 1) * w) @ gm
    adj = _adjugate_3x3(normal)
    det = (adj[:, 0, :] * normal[:, :3, 0]).sum(axis=-1)  # first row of adj(A) A = det(A) I
    ok = np.abs(det) > 1e-30
    cov[good] = adj / np.where(ok, det, np.nan)[:, None, None]  # NaN where singular
    return cov
