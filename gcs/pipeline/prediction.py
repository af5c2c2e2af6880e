"""Step 3: second-order trajectory approximation (Sec. III-C, eq. 22-27).

Each target keeps its latest L position estimates. A quadratic p(t) = p0 + v0 tau + a0 tau^2 / 2 is
fitted by least squares (eq. 24-25), with tau centred on the newest sample for conditioning, and
evaluated at t_{k+1} (eq. 26-27). Fewer than three samples fit a line or a constant.

Product changes (docs/method.md, "Departures"): a target not seen this step coasts at
constant, bounded velocity instead of extrapolating its acceleration; predicted speed is bounded;
the heading of a (nearly) stopped target is held; the prediction carries an uncertainty that grows
while the target is unseen, so association and gating re-open and the track can re-acquire.

Frame: local ENU metres, seconds of mission time.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from gcs.pipeline.bearings import row_norm

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class TrackHistory:
    """The estimates each of N targets keeps for the fit (a ring of L slots per target)."""

    time_s: FloatArray  # (N, L) estimate times (NaN: empty slot)
    position_m: FloatArray  # (N, L, 3)
    uncertainty_m: FloatArray  # (N, L) 1-sigma horizontal uncertainty of each estimate
    heading_rad: FloatArray  # (N,) last trusted heading
    initial_m: FloatArray  # (N, 3) rough start positions (used until a first estimate)

    @classmethod
    def start(cls, initial_m: FloatArray, window: int) -> TrackHistory:
        n = initial_m.shape[0]
        return cls(
            np.full((n, window), np.nan),
            np.full((n, window, 3), np.nan),
            np.full((n, window), np.nan),
            np.zeros(n),
            np.asarray(initial_m, float).copy(),
        )

    @property
    def newest_s(self) -> FloatArray:
        """(N,) time of each target's newest estimate (NaN: never estimated)."""
        return _newest(self.time_s)[1]


@dataclass(frozen=True)
class Prediction:
    """p_hat(k+1|k), v_hat(k+1|k) (eq. 26-27) and what goes with them, for N targets."""

    position_m: FloatArray  # (N, 3)
    velocity_mps: FloatArray  # (N, 3)
    uncertainty_m: FloatArray  # (N,) 1-sigma horizontal
    heading_rad: FloatArray  # (N,) heading for the dummy targets (held when stopped)
    seen_recently: BoolArray  # (N,) the newest estimate is from the current step


@dataclass(frozen=True)
class QuadraticPredictor:
    """The prediction stage; parameters in SI units."""

    window: int = 15  # L
    speed_max_mps: float = 45.0  # bound on predicted target speed
    stopped_speed_mps: float = 2.0  # below this the heading is held
    initial_uncertainty_m: float = 2000.0  # of the rough start positions
    min_uncertainty_m: float = 15.0  # floor on a fresh track's uncertainty
    growth_mps: float = 25.0  # uncertainty growth per second since the newest estimate
    max_age_s: float = 90.0  # estimates older than this (relative to the newest) are not fitted

    def update(
        self, hist: TrackHistory, time_s: float, est_m: FloatArray, est_unc_m: FloatArray
    ) -> TrackHistory:
        """Push this step's estimates (N, 3; NaN rows: none) into the ring (eq. 24's stack)."""
        ok = np.isfinite(est_m).all(axis=1)
        if not ok.any():
            return hist
        t = hist.time_s.copy()
        p = hist.position_m.copy()
        u = hist.uncertainty_m.copy()
        # overwrite the oldest (or an empty) slot of each updated target
        slot = np.argmin(np.where(np.isfinite(t), t, -np.inf), axis=1)
        rows = np.nonzero(ok)[0]
        t[rows, slot[rows]] = time_s
        p[rows, slot[rows]] = est_m[rows]
        u[rows, slot[rows]] = np.where(np.isfinite(est_unc_m[rows]), est_unc_m[rows], 100.0)
        return replace(hist, time_s=t, position_m=p, uncertainty_m=u)

    def fit(
        self, hist: TrackHistory
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Least-squares Theta_n (eq. 25) about each target's newest sample time.

        Returns (t_ref (N,), p0 (N, 3), v0 (N, 3), a0 (N, 3), horizontal fit residual RMS (N,));
        NaN where never estimated.
        """
        return self._fit(hist, hist.newest_s)

    def _fit(
        self, hist: TrackHistory, t_ref: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """:meth:`fit` with the newest sample times ``t_ref`` (N,) already known."""
        n = hist.time_s.shape[0]
        tau = hist.time_s - t_ref[:, None]
        use = np.isfinite(tau) & (tau >= -self.max_age_s)
        count = use.sum(axis=1)
        p0 = np.full((n, 3), np.nan)
        v0 = np.zeros((n, 3))
        a0 = np.zeros((n, 3))
        resid = np.zeros(n)
        fit_order = np.minimum(count, 3)
        # constant, line, quadratic: one batched solve each; in the steady state every target
        # has a full window, and its rows are then taken as views, not gathered
        orders = (3,) if (fit_order == 3).all() else (1, 2, 3)
        for order in orders:
            rows: NDArray[np.intp] | slice
            if len(orders) == 1:
                rows = slice(None)
            else:
                rows = np.nonzero(fit_order == order)[0]
                if rows.size == 0:
                    continue
            use_r, pos_r = use[rows], hist.position_m[rows]
            ta = np.where(use_r, tau[rows], 0.0)
            basis = np.empty(ta.shape + (order,))  # A(t), (R, L, order)
            basis[..., 0] = 1.0
            if order >= 2:
                basis[..., 1] = ta
            if order == 3:
                np.multiply(0.5 * ta, ta, out=basis[..., 2])
            bt_w = basis.transpose(0, 2, 1) * use_r[:, None, :]  # A^T W, (R, order, L)
            normal = bt_w @ basis
            rhs = bt_w @ np.where(use_r[..., None], pos_r, 0.0)
            theta = np.linalg.solve(normal, rhs)  # eq. 25, (R, order, 3)
            p0[rows] = theta[:, 0]
            if order >= 2:
                v0[rows] = theta[:, 1]
            if order == 3:
                a0[rows] = theta[:, 2]
            fitted = basis @ theta
            res = np.where(use_r[..., None], pos_r - fitted, 0.0)[..., :2]
            dof = np.maximum(count[rows] - order, 1)
            resid[rows] = np.sqrt(np.sum(res * res, axis=(1, 2)) / dof)
        # surface targets move horizontally: no vertical rate, the mean height of the window
        v0[:, 2] = 0.0
        a0[:, 2] = 0.0
        zsum = np.sum(np.where(use, hist.position_m[..., 2], 0.0), axis=1)  # used slots: finite
        p0[:, 2] = np.where(count > 0, zsum / np.maximum(count, 1), p0[:, 2])
        return t_ref, p0, v0, a0, resid

    def predict(self, hist: TrackHistory, time_s: float, next_time_s: float) -> Prediction:
        """Eq. 26-27 at ``next_time_s``; a target unseen at ``time_s`` coasts at bounded speed."""
        slot, t_ref = _newest(hist.time_s)
        _, p0, v0, a0, resid = self._fit(hist, t_ref)
        never = np.isnan(t_ref)
        seen_now = np.abs(t_ref - time_s) < 1e-6  # (False where never)
        gap = np.where(never, 0.0, next_time_s - t_ref)  # since the newest fit
        tau = gap[:, None]
        # seen now: the quadratic (eq. 26-27); unseen: constant velocity from the last fit
        acc = np.where(seen_now[:, None], a0, 0.0)
        vel = v0 + acc * tau
        vel = _bound_speed(vel, self.speed_max_mps)
        pos = np.where(
            seen_now[:, None],
            p0 + v0 * tau + 0.5 * acc * tau * tau,
            p0 + _bound_speed(v0, self.speed_max_mps) * tau,
        )
        if not np.isfinite(pos).all():  # never estimated (p0 NaN), or a fit that overflowed
            bad = ~np.isfinite(pos).all(axis=1) & ~never
            pos[bad] = p0[bad]
            pos[never] = hist.initial_m[never]
            vel[never] = 0.0
        # uncertainty: the newest estimate's, growing while the target goes unseen
        newest_unc = np.where(
            never,
            self.initial_uncertainty_m,
            hist.uncertainty_m[np.arange(slot.size), slot],
        )
        base = np.maximum(np.hypot(newest_unc, resid), self.min_uncertainty_m)
        unc = base + self.growth_mps * gap
        speed = np.hypot(vel[:, 0], vel[:, 1])
        heading = np.where(
            speed >= self.stopped_speed_mps, np.arctan2(vel[:, 1], vel[:, 0]), hist.heading_rad
        )
        return Prediction(pos, vel, unc, heading, seen_now)


def _newest(time_s: FloatArray) -> tuple[NDArray[np.intp], FloatArray]:
    """Slot (N,) of each target's newest estimate in the ring ``time_s`` (N, L), and its time
    (NaN where every slot is empty; the slot is then 0)."""
    slot = np.argmax(np.where(np.isnan(time_s), -np.inf, time_s), axis=1)
    return slot, time_s[np.arange(slot.size), slot]


def _bound_speed(vel: FloatArray, vmax: float) -> FloatArray:
    speed = row_norm(vel)[..., None]
    scale = np.where(speed > vmax, vmax / np.maximum(speed, 1e-12), 1.0)
    return vel * scale
