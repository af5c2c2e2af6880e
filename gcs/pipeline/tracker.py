"""Steps 2-3, recursive: one bearing-only track per target (replaces per-scan ANLSE + eq. 22-27;
docs/method.md, Departures, "A recursive bearing tracker").

State per target n: x_n = [x, y, z, v_x, v_y] (local ENU m, m/s) with covariance P_n (5, 5).
Motion: nearly constant velocity in the horizontal plane (white acceleration, spectral density
``accel_psd``). Measurement: every bearing associated with the target this step, (theta, phi) of
eq. 11 with the scan's own sigmas.

Surface targets: the height is the surface (the height of the target's rough start position in
the mission) plus an offset that is a first-order Gauss-Markov process, standard deviation
``surface_sigma_m``, correlation time ``surface_tau_s``: z - s <- a (z - s) + w, a = exp(-dt /
tau), var w = sigma_s^2 (1 - a^2). So the height never drifts off the surface by more than the
terrain allows, a height the bearings once dragged away returns, and a lost track's height
is the surface's again (:meth:`BearingTracker.predict`). Without it (a random-walk
height) two nearly parallel bearings whose elevations disagree by a degree or two met at a point
hundreds of metres up and kilometres along the rays from the target (missions/hard-clutter.yaml,
seed 100005: a track 1.8 km off at z = 360 m, sigma_z 8 m), and every later fix near the truth,
on the surface, failed the height gate. For the same reason fixes are refined on the surface
(:func:`surface_fix`) before the estimate gate judges them.

Update: an iterated EKF in information form, i.e. Gauss-Newton on the MAP cost

    (x - x_pred)^T P_pred^-1 (x - x_pred) + sum_j r_j^T R_j^-1 r_j,   r_j = z_j - h_j(x)

all J bearings of a step together (J = 1 is enough), all targets batched. Guard: a linearised
update from a prior far wider than a fix converges hundreds of metres off, so where the prior's
horizontal sigma exceeds ``guard_ratio`` times the ANLSE fix's, the iteration starts at the fix
(the MAP cost is the same; only its starting point changes).

Track status (``STATUS``): tentative (no fix yet: only the mission's rough start), confirmed
(updated this step), coasting (not updated, uncertainty below ``lost_unc_m``) and lost (above).
A tentative or lost track is (re-)initiated only by an ANLSE fix accepted by the estimate gate
(:mod:`gcs.pipeline.estimate_gate`); a tentative track only once a second accepted fix within
the target's reach confirms the first (:mod:`gcs.pipeline.initiation`: a lone fix in clutter is
often a tight-looking ghost), a lost one by its first (its fixes are rare and each counts). A
tentative or lost track is never updated from a single bearing (a wide prior and one ray
converge anywhere along it), nor is a track whose prior sigma exceeds ``single_max_m``.

Uncertainty cap: the horizontal position covariance handed on is capped by what the target could
have done since its last update, sigma <= (sigma_last + v_max * age) / sqrt(2) (the RMS radius
of a disc of reach radius); uncapped white-noise growth is cubic in the age and gave ghost
restarts 10-20 km away. A lost track's spread is at least that disc's about its coasted mean,
sigma^2 >= reach^2 + d^2 (d the distance coasted since the last update): its velocity may be why
it was lost (a turn under weak detection), and a gate about the coast alone, its CV spread a few
hundred metres, ran off the target for good (missions/hard-weak.yaml, 2 deg, seed 100004).

Prediction (for guidance): p(k+1|k) = p + v dt, v bounded by ``speed_max_mps``; the heading is
held while the predicted speed is below ``stopped_speed_mps``. A lost track's guidance point
coasts at most ``coast_hold_s`` past the last update, then holds: its followers sweep a ring
there (the pipeline turns the formation) instead of chasing a coast for ever. On
missions/hard-occlusion.yaml (one seed) a hold after 30 / 120 / 300 s left the hidden target
unheld for 276 / 189 / 147 s (ASD 2465 / 1274 / 805 m): targets keep going, so the coast is the
best first guess, bounded.

Frame: local ENU metres, seconds of mission time, angles as :mod:`gcs.pipeline.bearings`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from gcs.pipeline import anlse_kernels, fusion_kernels, kernels
from gcs.pipeline.anlse import _SIGMA_FLOOR_RAD, AssociatedBearings, bearing_weights
from gcs.pipeline.bearings import bearing_jacobian, row_norm, wrap_pi
from gcs.pipeline.initiation import FixConfirmation

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

TENTATIVE, CONFIRMED, COASTING, LOST = 0, 1, 2, 3
STATUS = ("tentative", "confirmed", "coasting", "lost")
_NX = 5


@dataclass(frozen=True)
class TrackState:
    """The N tracks (plain arrays: the daemon checkpoints them field by field)."""

    x: FloatArray  # (N, 5) [x, y, z, vx, vy], ENU m and m/s
    cov: FloatArray  # (N, 5, 5)
    status: IntArray  # (N,) TENTATIVE / CONFIRMED / COASTING / LOST
    last_update_s: FloatArray  # (N,) time of the newest update (NaN: never)
    last_sigma_m: FloatArray  # (N,) horizontal 1-sigma right after that update
    heading_rad: FloatArray  # (N,) last trusted heading (held when slow)
    lost_since_s: FloatArray  # (N,) time the track went lost (NaN: not lost)
    time_s: FloatArray  # (N,) time the state refers to (NaN: mission start, not yet stepped)
    quality: FloatArray  # (N,) fading sum of (associated - expected) detections per step
    surface_m: FloatArray  # (N,) surface height under each target (its rough start's), ENU m
    # a wide track's candidate start: its last accepted fix not yet confirmed by a second one
    # (:mod:`gcs.pipeline.initiation`); NaN: none
    candidate_m: FloatArray  # (N, 3)
    candidate_cov_m2: FloatArray  # (N, 3, 3)
    candidate_time_s: FloatArray  # (N,)

    @property
    def horizontal_sigma_m(self) -> FloatArray:
        """(N,) sqrt(P_xx + P_yy)."""
        return np.asarray(np.sqrt(np.abs(self.cov[:, 0, 0]) + np.abs(self.cov[:, 1, 1])), float)


@dataclass(frozen=True)
class TrackPrediction:
    """The tracks propagated to one time: what association matches and guidance follows."""

    x: FloatArray  # (N, 5)
    cov: FloatArray  # (N, 5, 5) (horizontal block capped by the reach)
    position_m: FloatArray  # (N, 3)
    velocity_mps: FloatArray  # (N, 3) (vz = 0)
    uncertainty_m: FloatArray  # (N,) horizontal 1-sigma, capped
    heading_rad: FloatArray  # (N,)


@dataclass(frozen=True)
class BearingTracker:
    """The recursive tracking stage; parameters in SI units."""

    accel_psd: float = 0.5  # q of the white-acceleration model, m^2/s^3 per horizontal axis
    surface_sigma_m: float = 10.0  # sd of the height about the surface (Gauss-Markov offset)
    surface_tau_s: float = 300.0  # correlation time of that offset
    initial_uncertainty_m: float = 2000.0  # per axis, of the mission's rough start positions
    initial_speed_sigma_mps: float = 20.0  # per axis, of a freshly initiated track's velocity
    min_fix_sigma_m: float = 10.0  # floor on the per-axis sigma a fix initiates with
    speed_max_mps: float = 45.0  # bound on a target's speed (reach and prediction)
    stopped_speed_mps: float = 2.0  # heading held below this predicted speed
    lost_unc_m: float = 1000.0  # horizontal sigma past which a track is lost
    single_max_m: float = 250.0  # prior sigma above which one bearing alone updates nothing
    guard_ratio: float = 3.0  # prior sigma / fix sigma above which the IEKF starts at the fix
    iterations: int = 5  # IEKF iterations at most
    step_tol_m: float = 0.5  # stop iterating when every step is below this
    coast_hold_s: float = 300.0  # a lost track's guidance point coasts this long at most
    # track quality: q <- fade q + (associated - expected detections); a track whose q falls
    # below ``quality_lost`` (about one detection short per step for several steps: it is
    # following something that is not there) is declared lost and must be re-initiated by a fix
    quality_fade: float = 0.7
    quality_lost: float = -2.5
    outlier_nis: float = 9.0  # an update whose mean NIS per measurement exceeds this is refused
    # manoeuvres (the targets turn on the spot at waypoints): an update whose mean NIS per
    # bearing exceeds ``maneuver_nis`` is redone from a prior widened by one step's worth of an
    # unmodelled turn (position and velocity sigmas below), and association always allows for it
    maneuver_nis: float = 3.0
    maneuver_pos_sigma_m: float = 40.0
    maneuver_vel_sigma_mps: float = 15.0
    # (re-)initiation: a wide track starts when this many accepted fixes agree within the
    # window (gcs.pipeline.initiation; 1: its first accepted fix starts it)
    initiation_fixes: int = 2
    initiation_window_s: float = 15.0

    # ---- state ---------------------------------------------------------------------------------
    def start(self, initial_m: FloatArray) -> TrackState:
        """Tentative tracks at the rough start positions (N, 3), at rest, widely uncertain."""
        p = np.asarray(initial_m, float).reshape(-1, 3)
        n = p.shape[0]
        x = np.zeros((n, _NX))
        x[:, :3] = p
        cov = np.zeros((n, _NX, _NX))
        s0 = self.initial_uncertainty_m
        cov[:, 0, 0] = cov[:, 1, 1] = s0 * s0
        cov[:, 2, 2] = self.surface_sigma_m**2
        cov[:, 3, 3] = cov[:, 4, 4] = self.initial_speed_sigma_mps**2
        nan = np.full(n, np.nan)
        return TrackState(
            x,
            cov,
            np.full(n, TENTATIVE, np.int64),
            nan.copy(),
            np.full(n, np.sqrt(2.0) * s0),
            np.zeros(n),
            nan.copy(),
            nan.copy(),
            np.zeros(n),
            p[:, 2].copy(),
            np.full((n, 3), np.nan),
            np.full((n, 3, 3), np.nan),
            nan.copy(),
        )

    # ---- prediction ----------------------------------------------------------------------------
    def predict(self, st: TrackState, time_s: float) -> TrackPrediction:
        """The tracks at ``time_s``: constant velocity, covariance capped by the reach.
        Compiled (:func:`gcs.pipeline.fusion_kernels.track_predict`) where enabled, else
        :meth:`predict_reference`."""
        if kernels.enabled():
            return TrackPrediction(
                *fusion_kernels.track_predict(
                    st.x, st.cov, st.status, st.last_update_s, st.last_sigma_m, st.heading_rad,
                    st.time_s, st.surface_m, time_s, self._predict_params,
                )
            )  # fmt: skip
        return self.predict_reference(st, time_s)

    @cached_property
    def _confirmation(self) -> FixConfirmation:
        """The initiation rule of this tracker's parameters (built once, used every step)."""
        return FixConfirmation(self.initiation_fixes, self.initiation_window_s)

    @property
    def _predict_params(self) -> tuple[float, float, float, float, float, int]:
        return (self.accel_psd, self.surface_sigma_m, self.surface_tau_s, self.speed_max_mps,
                self.stopped_speed_mps, LOST)  # fmt: skip

    def predict_reference(self, st: TrackState, time_s: float) -> TrackPrediction:
        """:meth:`predict` in numpy (the reference the kernel is tested against)."""
        dt = np.where(np.isfinite(st.time_s), time_s - st.time_s, 0.0)
        x, cov = self._propagate(st.x, st.cov, dt, st.surface_m)
        # a lost track's height is as stale as its position: it is the surface again, so the
        # gate judges re-acquiring fixes against the ground, not a height once dragged away
        stale = st.status == LOST
        if np.count_nonzero(stale):
            x[stale, 2] = st.surface_m[stale]
            cov[stale, 2, :] = 0.0
            cov[stale, :, 2] = 0.0
            cov[stale, 2, 2] = self.surface_sigma_m**2
        # the reach: sigma_h <= (sigma_last + v_max age) / sqrt(2); never-updated tracks from t=0
        age = np.where(np.isfinite(st.last_update_s), time_s - st.last_update_s, time_s)
        reach = (st.last_sigma_m + self.speed_max_mps * np.maximum(age, 0.0)) / np.sqrt(2.0)
        cov = _cap_horizontal(cov, np.maximum(reach, 1.0))
        # a lost track's mean coasts on at its last velocity, which may be why it was lost (a
        # turn under weak detection): the target is somewhere in the reach disc about the last
        # updated position, so the spread handed to association and the plausibility gate is
        # at least that disc's about the coasted mean, sigma_h^2 >= reach^2 + d^2, d the
        # coasted distance (a gate about the coast alone ran off the target for good)
        lost = stale & np.isfinite(st.last_update_s)
        if np.count_nonzero(lost):
            d = row_norm(_bound_speed(st.x[lost, 3:5], self.speed_max_mps)) * age[lost]
            want = reach[lost] ** 2 + d**2
            have = cov[lost, 0, 0] + cov[lost, 1, 1]
            f = np.sqrt(np.maximum(want / np.maximum(have, 1e-9), 1.0))
            c = cov[lost]
            c[:, :2, :] *= f[:, None, None]
            c[:, :, :2] *= f[:, None, None]
            cov[lost] = c
        vel = np.zeros((x.shape[0], 3))
        vel[:, :2] = _bound_speed(x[:, 3:5], self.speed_max_mps)
        speed = np.hypot(vel[:, 0], vel[:, 1])
        heading = np.where(
            speed >= self.stopped_speed_mps, np.arctan2(vel[:, 1], vel[:, 0]), st.heading_rad
        )
        unc = np.sqrt(np.abs(cov[:, 0, 0]) + np.abs(cov[:, 1, 1]))
        return TrackPrediction(x, cov, x[:, :3].copy(), vel, unc, heading)

    def guidance_point(self, st: TrackState, pred: TrackPrediction, time_s: float) -> FloatArray:
        """(N, 3) where followers should go at ``time_s``: the prediction, except that a lost or
        never-initiated track coasts at most ``coast_hold_s`` past its last update."""
        pos = pred.position_m.copy()
        age = time_s - st.last_update_s
        hold = (st.status == LOST) & np.isfinite(age) & (age > self.coast_hold_s)
        if np.count_nonzero(hold):
            base = (
                st.x[hold, :2]
                - st.x[hold, 3:5] * (st.time_s[hold] - st.last_update_s[hold])[:, None]
            )  # the state at the last update (constant velocity back-propagated)
            v = _bound_speed(st.x[hold, 3:5], self.speed_max_mps)
            pos[hold, :2] = base + v * self.coast_hold_s
        return pos

    def _maneuver_q(self) -> FloatArray:
        return self._maneuver_q_const.copy()

    @cached_property
    def _maneuver_q_const(self) -> FloatArray:
        """The manoeuvre's added process noise (5, 5), built once (read-only: never mutated)."""
        q = np.zeros((_NX, _NX))
        q[0, 0] = q[1, 1] = self.maneuver_pos_sigma_m**2
        q[3, 3] = q[4, 4] = self.maneuver_vel_sigma_mps**2
        return q

    @cached_property
    def _turn_cov(self) -> FloatArray:
        """(2, 2) one step's worth of an unmodelled turn, built once."""
        return np.eye(2) * self.maneuver_pos_sigma_m**2

    def association_cov(self, pred: TrackPrediction) -> FloatArray:
        """(N, 2, 2) horizontal covariance association uses: the prediction's plus one step's
        worth of an unmodelled turn, so a turning target's bearings still gate."""
        return pred.cov[:, :2, :2] + self._turn_cov

    def _propagate(
        self, x: FloatArray, cov: FloatArray, dt: FloatArray, surface_m: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """CV transition F and white-acceleration Q over dt (N,) (discrete Wiener model); the
        height's offset from ``surface_m`` (N,) decays as a Gauss-Markov process."""
        x2 = x.copy()
        x2[:, 0:2] += x[:, 3:5] * dt[:, None]
        decay = np.exp(-np.abs(dt) / self.surface_tau_s)
        x2[:, 2] = surface_m + decay * (x[:, 2] - surface_m)
        f = np.broadcast_to(np.eye(_NX), (x.shape[0], _NX, _NX)).copy()
        f[:, 0, 3] = f[:, 1, 4] = dt
        f[:, 2, 2] = decay
        q = np.zeros_like(cov)
        a = self.accel_psd
        for i, j in ((0, 3), (1, 4)):
            q[:, i, i] = a * dt**3 / 3.0
            q[:, i, j] = q[:, j, i] = a * dt**2 / 2.0
            q[:, j, j] = a * dt
        q[:, 2, 2] = self.surface_sigma_m**2 * (1.0 - decay * decay)
        cov2 = f @ cov @ f.transpose(0, 2, 1) + q
        return x2, 0.5 * (cov2 + cov2.transpose(0, 2, 1))

    # ---- update --------------------------------------------------------------------------------
    def step(
        self,
        st: TrackState,
        pred: TrackPrediction,
        time_s: float,
        z: AssociatedBearings,
        fix_m: FloatArray,
        fix_cov_m2: FloatArray,
        fix_ok: BoolArray,
        expected: FloatArray | None = None,
    ) -> tuple[TrackState, BoolArray]:
        """Fuse this step's bearings ``z`` (N, J) into the predicted tracks.

        ``fix_m`` / ``fix_cov_m2`` (N, 3) / (N, 3, 3) are ANLSE fixes of the same bearings, NaN
        where none was computed; ``fix_ok`` (N,) the fixes the estimate gate accepted;
        ``expected`` (N,) the detections association expected (None: no quality score). Returns
        the new state and (N,) which tracks were updated (initiated, re-acquired or fused).
        """
        n = pred.x.shape[0]
        x = pred.x.copy()
        cov = pred.cov.copy()
        count = z.mask.sum(axis=1) if z.mask.size else np.zeros(n, np.int64)
        wide = (st.status == TENTATIVE) | (pred.uncertainty_m > self.lost_unc_m)
        # initiation: a tentative track takes the accepted fix as its position once a second
        # accepted fix confirms the first (a lone fix in clutter is often a ghost); a lost track
        # is re-acquired by its first accepted fix (its fixes are rare, and each one counts)
        tentative = st.status == TENTATIVE
        first, cand_m, cand_cov, cand_t = self._confirmation(
            tentative,
            fix_ok,
            fix_m,
            fix_cov_m2,
            time_s,
            st.candidate_m,
            st.candidate_cov_m2,
            st.candidate_time_s,
            self.speed_max_mps,
        )
        init = first | (wide & ~tentative & fix_ok)
        if np.count_nonzero(init):
            # a Kalman update of a prior that knows only the height (the surface: a lost
            # track's own height is as stale as its position) and, for a lost track, its
            # velocity, by the fix (3-D, its own covariance)
            k = int(init.sum())
            x0 = x[init].copy()
            x0[:, 2] = st.surface_m[init]
            keep_v = (st.status[init] != TENTATIVE)[:, None]
            x0[:, 3:5] = np.where(keep_v, _bound_speed(x0[:, 3:5], self.speed_max_mps), 0.0)
            p0 = np.zeros((k, _NX, _NX))
            p0[:, 0, 0] = p0[:, 1, 1] = 1e10
            p0[:, 2, 2] = self.surface_sigma_m**2
            p0[:, 3, 3] = p0[:, 4, 4] = self.initial_speed_sigma_mps**2
            fc = np.nan_to_num(fix_cov_m2[init], nan=0.0) + np.eye(3) * self.min_fix_sigma_m**2
            s_inv = np.linalg.inv(p0[:, :3, :3] + fc)
            gain = p0[:, :, :3] @ s_inv  # (k, 5, 3)
            x[init] = x0 + (gain @ (fix_m[init] - x0[:, :3])[..., None])[..., 0]
            c = p0 - gain @ p0[:, :3, :]
            cov[init] = 0.5 * (c + c.transpose(0, 2, 1))
            log.debug("initiated/re-acquired tracks %s at t=%.1f", np.nonzero(init)[0], time_s)
        # fusion: confirmed or coasting tracks with >= 1 bearing
        # a lone bearing may only refine a tight track: on a wider one, false detections in its
        # (wide) gate would drag it along the ray, step after step
        fuse = ~wide & ((count >= 2) | ((count == 1) & (pred.uncertainty_m <= self.single_max_m)))
        updated = init.copy()
        if (
            np.count_nonzero(fuse) and kernels.enabled()
        ):  # the block below compiled, in place (same rows)
            rows, nis = fusion_kernels.fuse_rows(
                x, cov, updated, fuse, (fix_m, fix_cov_m2, fix_ok), pred.uncertainty_m,
                (z.sensor_m, z.azimuth_rad, z.elevation_rad, z.sigma_az_rad, z.sigma_el_rad,
                 z.mask), self._maneuver_q(),
                (self.guard_ratio, self.iterations, self.step_tol_m, _SIGMA_FLOOR_RAD,
                 self.maneuver_nis, self.outlier_nis),
            )  # fmt: skip
            bad_fit = ~(nis <= self.outlier_nis)
            if np.count_nonzero(bad_fit):
                log.debug("refused updates %s (NIS %s)", rows[bad_fit], nis[bad_fit])
        elif fuse.any():
            rows = np.nonzero(fuse)[0]
            # guard: prior far wider than the fix -> start the iteration at the fix
            fix_sig = np.sqrt(np.abs(fix_cov_m2[rows, 0, 0]) + np.abs(fix_cov_m2[rows, 1, 1]))
            guard = fix_ok[rows] & (pred.uncertainty_m[rows] > self.guard_ratio * fix_sig)
            x0 = x[rows].copy()
            x0[guard, :3] = fix_m[rows][guard]
            zr = _take(z, rows)
            xs, cs, nis = self._iekf(x[rows], cov[rows], x0, zr)
            man = nis > self.maneuver_nis
            if man.any():
                wider = cov[rows[man]] + self._maneuver_q()
                xm, cm, nm = self._iekf(x[rows[man]], wider, x0[man], _take(zr, np.nonzero(man)[0]))
                xs[man], cs[man], nis[man] = xm, cm, nm
            good = nis <= self.outlier_nis
            x[rows[good]] = xs[good]
            cov[rows[good]] = cs[good]
            updated[rows[good]] = True
            if (~good).any():
                log.debug("refused updates %s (NIS %s)", rows[~good], nis[~good])
        if kernels.enabled():  # the rest compiled (bit-identical; the numpy below is its reference)
            x, cov, updated, quality, last_t, last_sig, status, lost_since, bad = (
                fusion_kernels.update_tail(
                    x, cov, (updated, init, count),
                    (st.status, st.quality, st.last_update_s, st.last_sigma_m, st.lost_since_s),
                    expected, time_s,
                    (self.speed_max_mps, self.quality_fade, self.quality_lost, self.lost_unc_m),
                )
            )  # fmt: skip
            if bad.any():
                log.debug("tracks %s declared lost (quality) at t=%.1f", np.nonzero(bad)[0], time_s)
            return self._stepped(st, x, cov, updated, (quality, last_t, last_sig, status,
                                 lost_since), pred, time_s, (cand_m, cand_cov, cand_t))  # fmt: skip
        x[:, 3:5] = _bound_speed(x[:, 3:5], self.speed_max_mps)
        quality = st.quality.copy()
        if expected is not None:
            got = np.where(updated & ~init, count, 0)
            quality = np.where(
                init | (st.status == TENTATIVE),
                0.0,
                self.quality_fade * quality + got - np.asarray(expected, float),
            )
            bad = (quality < self.quality_lost) & ~init & (st.status != TENTATIVE)
            if bad.any():  # declared lost: widen it past lost_unc_m so only a fix restarts it
                s_now = np.sqrt(np.abs(cov[bad, 0, 0]) + np.abs(cov[bad, 1, 1]))
                f = np.maximum(1.0, 1.05 * self.lost_unc_m / np.maximum(s_now, 1e-9))
                cov[bad, :2, :] *= f[:, None, None]
                cov[bad, :, :2] *= f[:, None, None]
                updated[bad] = False
                quality[bad] = 0.0
                log.debug("tracks %s declared lost (quality) at t=%.1f", np.nonzero(bad)[0], time_s)
        sig = np.sqrt(np.abs(cov[:, 0, 0]) + np.abs(cov[:, 1, 1]))
        last_t = np.where(updated, time_s, st.last_update_s)
        last_sig = np.where(updated, sig, st.last_sigma_m)
        status = np.where(
            updated,
            CONFIRMED,
            np.where(
                st.status == TENTATIVE,
                TENTATIVE,
                np.where(sig > self.lost_unc_m, LOST, COASTING),
            ),
        ).astype(np.int64)
        lost_since = np.where(
            status == LOST, np.where(st.status == LOST, st.lost_since_s, time_s), np.nan
        )
        return self._stepped(st, x, cov, updated, (quality, last_t, last_sig, status, lost_since),
                             pred, time_s, (cand_m, cand_cov, cand_t))  # fmt: skip

    def _stepped(
        self,
        st: TrackState,
        x: FloatArray,
        cov: FloatArray,
        updated: BoolArray,
        book: tuple[FloatArray, FloatArray, FloatArray, IntArray, FloatArray],
        pred: TrackPrediction,
        time_s: float,
        cand: tuple[FloatArray, FloatArray, FloatArray],
    ) -> tuple[TrackState, BoolArray]:
        """:meth:`step`'s new state from its updated tracks: ``book`` = (quality, last update
        time, last sigma, status, lost since), ``cand`` = the initiation candidates."""
        quality, last_t, last_sig, status, lost_since = book
        cand_m, cand_cov, cand_t = cand
        n = x.shape[0]
        speed = np.hypot(x[:, 3], x[:, 4])
        heading = np.where(
            updated & (speed >= self.stopped_speed_mps),
            np.arctan2(x[:, 4], x[:, 3]),
            pred.heading_rad,
        )
        new = TrackState(
            x,
            cov,
            status,
            last_t,
            last_sig,
            heading,
            lost_since,
            np.full(n, float(time_s)),
            quality,
            st.surface_m,
            cand_m,
            cand_cov,
            cand_t,
        )
        return new, updated

    def _iekf(
        self, xp: FloatArray, pp: FloatArray, x0: FloatArray, z: AssociatedBearings
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Gauss-Newton on the MAP cost for R rows; returns x, P (information inverse) and the
        mean normalised innovation squared per real bearing at the solution. Compiled
        (:func:`gcs.pipeline.kernels.iekf_rows`) where enabled, else :meth:`_iekf_reference`."""
        if kernels.enabled():
            return kernels.iekf_rows(
                xp, pp, x0, z.sensor_m, z.azimuth_rad, z.elevation_rad, z.sigma_az_rad,
                z.sigma_el_rad, z.mask, self.iterations, self.step_tol_m, _SIGMA_FLOOR_RAD,
            )  # fmt: skip
        return self._iekf_reference(xp, pp, x0, z)

    def _iekf_reference(
        self, xp: FloatArray, pp: FloatArray, x0: FloatArray, z: AssociatedBearings
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`_iekf` in numpy (the reference the kernel is tested against)."""
        w = bearing_weights(z)  # (R, J, 2)
        meas = np.stack([z.azimuth_rad, z.elevation_rad], -1)
        pinv = np.linalg.inv(pp)
        xi = x0.copy()
        info = pinv
        for _ in range(self.iterations):
            h, jac = _h_and_jac(z.sensor_m, xi[:, None, :3])  # (R, J, 2), (R, J, 2, 3)
            r = meas - h
            r[..., 0] = wrap_pi(r[..., 0])
            r = np.where(z.mask[..., None], r, 0.0)
            jw = jac * w[..., None]  # (R, J, 2, 3)
            info = pinv.copy()
            info[:, :3, :3] += np.einsum("rjai,rjak->rik", jw, jac)
            grad = -np.einsum("rik,rk->ri", pinv, xi - xp)
            grad[:, :3] += np.einsum("rjai,rja->ri", jw, r)
            dx = np.linalg.solve(info, grad[..., None])[..., 0]
            xi = xi + dx
            if row_norm(dx[:, :3]).max() < self.step_tol_m:
                break
        h, _ = _h_and_jac(z.sensor_m, xi[:, None, :3])
        r = meas - h
        r[..., 0] = wrap_pi(r[..., 0])
        chi = np.where(z.mask[..., None], r * r * w, 0.0).sum(axis=(1, 2))
        nis = chi / np.maximum(2.0 * z.mask.sum(axis=1), 1.0)
        cov = np.linalg.inv(info)
        return xi, 0.5 * (cov + cov.transpose(0, 2, 1)), nis


def surface_fix(
    z: AssociatedBearings,
    fix_m: FloatArray,
    surface_m: FloatArray,
    sigma_m: float,
    iterations: int = 10,
    tol_m: float = 0.5,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fixes (N, 3) refined on the surface: Gauss-Newton from ``fix_m`` on the MAP cost of the
    bearings ``z`` (N, J) and the surface prior z ~ N(``surface_m`` (N,), ``sigma_m``^2).

    ANLSE solves for a free height; two nearly parallel bearings whose elevations disagree by
    a degree or two then meet hundreds of metres up and kilometres along the rays, with a small
    linearised covariance. On the surface the elevations give the ranges and the fix moves
    back to where the bearings meet the ground (or, for rays that cannot, its chi^2 says so).
    Steps that raise the cost are halved (at most 4 times). Returns the points, their
    covariance (N, 3, 3) (the information's inverse there) and the chi^2 per degree of
    freedom of bearings and height together, over 2J - 2; NaN rows where ``fix_m`` is NaN or
    J < 2.
    """
    if kernels.enabled():  # compiled: gcs.pipeline.anlse_kernels.surface_fix
        return anlse_kernels.surface_fix(
            z.sensor_m, z.azimuth_rad, z.elevation_rad, z.sigma_az_rad, z.sigma_el_rad, z.mask,
            fix_m, surface_m, sigma_m, iterations, tol_m, _SIGMA_FLOOR_RAD,
        )  # fmt: skip
    return surface_fix_reference(z, fix_m, surface_m, sigma_m, iterations, tol_m)


def surface_fix_reference(
    z: AssociatedBearings,
    fix_m: FloatArray,
    surface_m: FloatArray,
    sigma_m: float,
    iterations: int = 10,
    tol_m: float = 0.5,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`surface_fix` in numpy (the reference the kernel is tested against)."""
    n = fix_m.shape[0]
    out_x = np.full((n, 3), np.nan)
    out_c = np.full((n, 3, 3), np.nan)
    out_chi = np.full(n, np.nan)
    have = np.isfinite(fix_m).all(axis=1) & (z.mask.sum(axis=1) >= 2)
    if not have.any():
        return out_x, out_c, out_chi
    rows = np.nonzero(have)[0]
    zr = _take(z, rows)
    w = np.where(zr.mask[..., None], bearing_weights(zr), 0.0)  # (R, J, 2)
    meas = np.stack([zr.azimuth_rad, zr.elevation_rad], -1)
    s = np.asarray(surface_m, float)[rows]
    w_s = 1.0 / max(float(sigma_m), 1e-3) ** 2

    def residuals(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        h, jac = _h_and_jac(zr.sensor_m, x[:, None, :])
        r = meas - h
        r[..., 0] = wrap_pi(r[..., 0])
        r = np.where(zr.mask[..., None], r, 0.0)
        jac = np.where(zr.mask[..., None, None], jac, 0.0)
        chi = (r * r * w).sum(axis=(1, 2)) + w_s * (x[:, 2] - s) ** 2
        return r, jac, chi

    x = fix_m[rows].copy()
    r, jac, chi = residuals(x)
    info = np.zeros((rows.size, 3, 3))
    for _ in range(iterations):
        jw = jac * w[..., None]
        info = np.einsum("rjai,rjak->rik", jw, jac)
        info[:, 2, 2] += w_s
        grad = np.einsum("rjai,rja->ri", jw, r)
        grad[:, 2] += w_s * (s - x[:, 2])
        dx = np.linalg.solve(info, grad[..., None])[..., 0]
        step = np.ones(rows.size)
        for _halving in range(5):
            x_new = x + dx * step[:, None]
            r_new, jac_new, chi_new = residuals(x_new)
            worse = ~(chi_new <= chi)
            if not worse.any():
                break
            step = np.where(worse, 0.5 * step, step)
        keep = chi_new <= chi
        x = np.where(keep[:, None], x_new, x)
        r = np.where(keep[:, None, None], r_new, r)
        jac = np.where(keep[:, None, None, None], jac_new, jac)
        chi = np.where(keep, chi_new, chi)
        if (row_norm(dx * step[:, None]) < tol_m).all():
            break
    jw = jac * w[..., None]
    info = np.einsum("rjai,rjak->rik", jw, jac)
    info[:, 2, 2] += w_s
    cov = np.linalg.inv(info)
    dof = 2.0 * zr.mask.sum(axis=1) - 2.0
    out_x[rows] = x
    out_c[rows] = 0.5 * (cov + cov.transpose(0, 2, 1))
    out_chi[rows] = chi / dof
    return out_x, out_c, out_chi


def _h_and_jac(sensor_m: FloatArray, point_m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """h (..., 2) of eq. 11 and its Jacobian (..., 2, 3)."""
    d = point_m - sensor_m
    hor = np.hypot(d[..., 0], d[..., 1])
    h = np.stack([np.arctan2(d[..., 1], d[..., 0]), np.arctan2(d[..., 2], hor)], -1)
    return h, bearing_jacobian(sensor_m, point_m)


def _take(z: AssociatedBearings, rows: IntArray) -> AssociatedBearings:
    return AssociatedBearings(
        z.sensor_m[rows],
        z.azimuth_rad[rows],
        z.elevation_rad[rows],
        z.sigma_az_rad[rows],
        z.sigma_el_rad[rows],
        z.mask[rows],
    )


def take_rows(z: AssociatedBearings, rows: IntArray) -> AssociatedBearings:
    """The J-tuples of the targets ``rows`` only."""
    return _take(z, rows)


def _cap_horizontal(cov: FloatArray, sigma_max: FloatArray) -> FloatArray:
    """Scale the horizontal position block (and its cross terms) so that sqrt(Pxx + Pyy) <= cap."""
    sig = np.sqrt(np.abs(cov[:, 0, 0]) + np.abs(cov[:, 1, 1]))
    s = np.minimum(1.0, sigma_max / np.maximum(sig, 1e-9))
    if (s >= 1.0).all():
        return cov
    d = np.ones((cov.shape[0], _NX))
    d[:, 0] = d[:, 1] = s
    return cov * d[:, :, None] * d[:, None, :]


def _bound_speed(v: FloatArray, vmax: float) -> FloatArray:
    sp = row_norm(v)[..., None]
    return v * np.where(sp > vmax, vmax / np.maximum(sp, 1e-12), 1.0)


def with_time(st: TrackState, time_s: float) -> TrackState:
    """``st`` stamped at ``time_s`` (no propagation)."""
    return replace(st, time_s=np.full(st.x.shape[0], float(time_s)))
