"""The estimate gate: which fixes may (re-)start a track, and which tracks give an estimate.

Before the recursive tracker this logic sat inside ``Pipeline.step`` as magic numbers
(``gate_m + 3.0 * unc``, three refusals in a row restart the track at the mission's start). Now:

* A fix (an ANLSE point) is *plausible* for target n when its horizontal distance to the
  prediction is at most ``gate_m + n_sigma * sigma_pred`` (sigma_pred already capped by the
  target's reach, :mod:`gcs.pipeline.tracker`) and its own horizontal sigma is at most
  ``max_fix_sigma_m`` (two far, nearly parallel bearings say little and are often a ghost). A
  refused fix is never used; no refusal count restarts a track elsewhere: a lost track's gate is
  its reachable region, which grows while it is unseen, so the true target always comes back in.
* A track gives an estimate (``TargetEstimates.position_m``) when it has been initiated and its
  horizontal sigma is at most ``max_estimate_sigma_m``; past that it gives none but stays in
  association.

Frame: local ENU metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.pipeline.bearings import row_norm

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class EstimateGate:
    """The gate stage; distances in metres."""

    gate_m: float = 600.0  # fixed part of the plausibility radius
    n_sigma: float = 3.0  # times the prediction's (capped) horizontal sigma
    max_fix_sigma_m: float = 400.0  # fixes less certain than this are refused
    max_estimate_sigma_m: float = 1000.0  # tracks less certain give no estimate
    max_fix_chi2: float = 6.0  # a fix whose bearings disagree more (chi^2 per dof) is refused
    height_sigma: float = 3.0  # a fix's height within this many prior sigmas (+ height_m)
    height_m: float = 100.0

    def plausible(
        self,
        fix_m: FloatArray,
        fix_sigma_m: FloatArray,
        predicted_m: FloatArray,
        predicted_sigma_m: FloatArray,
        chi2: FloatArray | None = None,
        predicted_height_sigma_m: FloatArray | None = None,
    ) -> BoolArray:
        """(N,) fixes (N, 3) inside the plausibility gate of the predictions (N, 3).

        With ``chi2`` (N,) (:func:`gcs.pipeline.tracker.surface_fix`'s; NaN: one bearing
        short of a check, accepted) the fix's bearings must agree; with
        ``predicted_height_sigma_m`` (N,) its height must be the prediction's within
        ``height_sigma`` of them plus ``height_m``."""
        have = np.isfinite(fix_m).all(axis=1) & np.isfinite(fix_sigma_m)
        dist = row_norm(_nan_to_inf(fix_m[:, :2] - predicted_m[:, :2]))
        radius = self.gate_m + self.n_sigma * predicted_sigma_m
        ok = have & (dist <= radius) & (fix_sigma_m <= self.max_fix_sigma_m)
        if chi2 is not None:
            ok &= ~(np.asarray(chi2) > self.max_fix_chi2)
        if predicted_height_sigma_m is not None:
            dz = np.abs(_nan_to_inf(fix_m[:, 2] - predicted_m[:, 2]))
            ok &= dz <= self.height_m + self.height_sigma * predicted_height_sigma_m
        return ok

    def radius_m(self, predicted_sigma_m: FloatArray) -> FloatArray:
        """(N,) the plausibility radius about each prediction."""
        return self.gate_m + self.n_sigma * np.asarray(predicted_sigma_m, float)

    def estimate(
        self, position_m: FloatArray, sigma_m: FloatArray, initiated: BoolArray
    ) -> FloatArray:
        """(N, 3) the tracks' positions where they count as estimates, NaN elsewhere."""
        ok = initiated & np.isfinite(sigma_m) & (sigma_m <= self.max_estimate_sigma_m)
        return np.where(ok[:, None], position_m, np.nan)


_FMAX = float(np.finfo(np.float64).max)


def _nan_to_inf(x: FloatArray) -> FloatArray:
    """``np.nan_to_num(x, nan=np.inf)`` (NaN -> inf, +-inf -> +-max float), in fewer calls."""
    return np.where(np.isnan(x), np.inf, np.minimum(np.maximum(x, -_FMAX), _FMAX))
