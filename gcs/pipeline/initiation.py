"""Track (re-)initiation by two consistent fixes (docs/method.md, "A recursive bearing tracker").

A tentative or lost track used to start from the first ANLSE fix its estimate gate accepted. With
clutter and nearly parallel true rays that fix is often a ghost that looks tight: a false ray from
a near sensor meets the true, nearly parallel rays of far sensors wherever it crosses them, and
two rays always meet, so the fix's chi^2 cannot tell. missions/hard-weak.yaml (2 deg, Pd 0.5,
one false detection per scan), seed 100005: target 2's first fix (a false ray of the sensor 2 km
away at -26 deg elevation with a true ray from 14 km) put its track 2.8 km off with a claimed
sigma of 96 m; the far sensors' true rays, which pass through that point, then kept it
"confirmed" for 150 s while the near sensors' true rays were refused. Seed 100004 started 1.5 km
off the same way, and the bearings that pulled the track back put the error into its velocity
(45 m/s along the lines of sight).

A false detection lands somewhere new on every scan; the target is where it was, give or take
what it can do. So the first accepted fix of a tentative track is only a *candidate*; the track
starts when a later fix, within ``window_s``, lies within the target's reach of it:

    |p_fix - p_cand| <= n_sigma * sqrt(tr C_fix + tr C_cand) + v_max * (t - t_cand)

(horizontal; C the fixes' horizontal covariances). A fix that does not confirm the candidate
replaces it. The track then starts from the new fix (:meth:`gcs.pipeline.tracker.BearingTracker.
step`). With ``fixes = 1`` every accepted fix starts the track at once (the behaviour before).

The tracker asks this of tentative tracks only. A lost track is re-acquired by its first accepted
fix: under weak detection its fixes are rare, and on hard-weak (2 deg, 20 seeds) confirming lost
tracks too left target 1 of seed 100009 lost for good (one fix at 249 s, none within 15 s after)
and raised the mean time lost of target 1 from 35 to 67 s; confirming tentative tracks only cut
target 2's mean p95 error from 487 to 218 m against single-fix starts.

Frame: local ENU metres, seconds of mission time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class FixConfirmation:
    """Which accepted fixes of wide tracks start them, and the candidates carried on."""

    fixes: int = 2  # fixes that must agree before a wide track starts (1: the first starts it)
    window_s: float = 15.0  # a candidate older than this is replaced, not confirmed
    n_sigma: float = 3.0  # times the two fixes' combined horizontal sigma

    def __call__(
        self,
        wide: BoolArray,
        fix_ok: BoolArray,
        fix_m: FloatArray,
        fix_cov_m2: FloatArray,
        time_s: float,
        cand_m: FloatArray,
        cand_cov_m2: FloatArray,
        cand_time_s: FloatArray,
        speed_max_mps: float,
    ) -> tuple[BoolArray, FloatArray, FloatArray, FloatArray]:
        """``wide`` (N,) tracks that need a start, ``fix_ok`` (N,) those with an accepted fix
        ``fix_m`` (N, 3) / ``fix_cov_m2`` (N, 3, 3) at ``time_s``; the candidates ``cand_m``
        (N, 3), ``cand_cov_m2`` (N, 3, 3), ``cand_time_s`` (N,) (NaN: none).

        Returns (N,) which tracks start now and the candidates after this step (cleared for
        the tracks that start and for tracks that are no longer wide)."""
        offer = wide & fix_ok
        n = wide.shape[0]
        if not np.count_nonzero(
            wide
        ):  # (most steps) nothing offered or kept: what the rules below give
            nan = np.full(n, np.nan)
            return offer, np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan), nan
        if self.fixes <= 1:
            nan = np.full(n, np.nan)
            return offer, np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan), nan
        age = time_s - cand_time_s  # NaN where there is no candidate
        fresh = np.isfinite(age) & (age >= 0.0) & (age <= self.window_s)
        d = np.hypot(fix_m[:, 0] - cand_m[:, 0], fix_m[:, 1] - cand_m[:, 1])
        tr = (
            np.abs(fix_cov_m2[:, 0, 0])
            + np.abs(fix_cov_m2[:, 1, 1])
            + np.abs(cand_cov_m2[:, 0, 0])
            + np.abs(cand_cov_m2[:, 1, 1])
        )
        reach = self.n_sigma * np.sqrt(tr) + speed_max_mps * np.where(fresh, age, 0.0)
        agree = offer & fresh & (np.nan_to_num(d, nan=np.inf) <= np.nan_to_num(reach, nan=-1.0))
        # a new candidate where a fix was offered and did not confirm; kept where nothing was
        # offered and the track is still wide; cleared elsewhere
        renew = offer & ~agree
        keep = wide & ~offer & fresh
        c_m = np.where(renew[:, None], fix_m, np.where(keep[:, None], cand_m, np.nan))
        c_cov = np.where(
            renew[:, None, None], fix_cov_m2, np.where(keep[:, None, None], cand_cov_m2, np.nan)
        )
        c_t = np.where(renew, float(time_s), np.where(keep, cand_time_s, np.nan))
        return agree, c_m, c_cov, c_t
