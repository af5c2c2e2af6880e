"""Step 1: data association by sequential 2-D assignment (Sec. III-A, eq. 13).

Reports carry no target identity. The N targets are known from mission start, so each has a
predicted position p_hat(k|k-1) with an uncertainty. Sensor by sensor, a 2-D assignment matches
that sensor's detections to the target list (the fixed first dimension of the S-tuples), each
target also having the dummy "missed" measurement z_s0. Costs are negative log-likelihoods:

  detection d for target n:  1/2 r^T C^-1 r + 1/2 log det(2 pi C) - log Pd_sn
  missed (z_s0) for target n: -log(1 - Pd_sn)

with r the (wrapped) azimuth/elevation residual, C the sensor noise plus the prediction's
position uncertainty seen as angle, and Pd_sn = exp(-r_sn / r0) (eq. 12), small where the threat
map's terrain hides the predicted target. A detection outside a ``gate_sigma`` gate cannot be
assigned. scipy's linear_sum_assignment solves each 2-D problem optimally; the result is one
S-tuple per target, returned as the padded J-tuples of eq. 14.

Malformed detections (NaN/inf angle or sigma, non-positive sigma) are dropped and counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from gcs.pipeline.anlse import AssociatedBearings
from gcs.pipeline.bearings import bearing, wrap_pi
from gcs.threats import ThreatMap
from gcs.types import BearingScan

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_FORBIDDEN = 1.0e9
_SIGMA_FLOOR_RAD = 1e-4


@dataclass(frozen=True)
class AssociationResult:
    bearings: AssociatedBearings  # (N, J) per target, J = sensors that saw it (padded)
    sensor_index: IntArray  # (N, J) index of the scan's UAV for each entry (-1: padding)
    n_detections: int  # well-formed detections received
    n_unassociated: int  # well-formed detections matched to no target
    dropped: dict[str, int]  # counts of dropped input, by reason


@dataclass(frozen=True)
class SequentialAssociator:
    """The association stage."""

    gate_sigma: float = 5.0  # a detection farther than this many sigma cannot be assigned
    masked_pd: float = 0.05  # Pd assumed where the threat map says terrain hides the target
    min_pd: float = 1e-3  # floor/ceiling keep log(Pd) and log(1 - Pd) finite
    max_pd: float = 0.999

    def __call__(
        self,
        scans: tuple[BearingScan, ...],
        predicted_m: FloatArray,
        predicted_unc_m: FloatArray,
        r0_m: FloatArray,
        threats: ThreatMap,
    ) -> AssociationResult:
        """Associate each scan's detections with the N predicted targets (N, 3)."""
        n_tgt = predicted_m.shape[0]
        dropped = {"malformed": 0}
        entries: list[tuple[int, IntArray, IntArray, BearingScan]] = []
        n_det = 0
        n_unassoc = 0
        for scan in scans:
            sensor = np.asarray(scan.sensor_position_m, float)
            if not np.all(np.isfinite(sensor)):
                dropped["malformed"] += int(len(scan.azimuth_rad))
                continue
            az = np.asarray(scan.azimuth_rad, float)
            el = np.asarray(scan.elevation_rad, float)
            sa = np.asarray(scan.sigma_az_rad, float)
            se = np.asarray(scan.sigma_el_rad, float)
            good = np.isfinite(az) & np.isfinite(el) & np.isfinite(sa) & np.isfinite(se)
            good &= (sa >= 0) & (se >= 0) & (np.abs(el) <= np.pi / 2)
            dropped["malformed"] += int((~good).sum())
            az, el = az[good], el[good]
            # an exact (sigma 0) bearing still needs a finite variance in the likelihood
            sa, se = np.maximum(sa[good], _SIGMA_FLOOR_RAD), np.maximum(se[good], _SIGMA_FLOOR_RAD)
            n_det += az.size
            if az.size == 0 or n_tgt == 0:
                continue
            tgt, det = self._assign_scan(
                sensor,
                az,
                el,
                sa,
                se,
                predicted_m,
                predicted_unc_m,
                float(r0_m[scan.uav_index]),
                threats,
            )
            n_unassoc += az.size - tgt.size
            kept = np.nonzero(good)[0][det]
            entries.append((scan.uav_index, tgt, kept, scan))
        # pack into (N, J) with J the most sensors any target got
        counts = np.zeros(n_tgt, np.int64)
        for _, tgt, _, _ in entries:
            counts[tgt] += 1
        j_max = int(counts.max()) if n_tgt else 0
        shape = (n_tgt, max(j_max, 0))
        sensor_m = np.zeros(shape + (3,))
        az_o, el_o = np.zeros(shape), np.zeros(shape)
        sa_o, se_o = np.ones(shape), np.ones(shape)
        mask = np.zeros(shape, bool)
        sidx = np.full(shape, -1, np.int64)
        fill = np.zeros(n_tgt, np.int64)
        for uav, tgt, kept, scan in entries:
            col = fill[tgt]
            sensor_m[tgt, col] = scan.sensor_position_m
            az_o[tgt, col] = np.asarray(scan.azimuth_rad, float)[kept]
            el_o[tgt, col] = np.asarray(scan.elevation_rad, float)[kept]
            sa_o[tgt, col] = np.asarray(scan.sigma_az_rad, float)[kept]
            se_o[tgt, col] = np.asarray(scan.sigma_el_rad, float)[kept]
            mask[tgt, col] = True
            sidx[tgt, col] = uav
            fill[tgt] += 1
        return AssociationResult(
            AssociatedBearings(sensor_m, az_o, el_o, sa_o, se_o, mask),
            sidx,
            n_det,
            n_unassoc,
            dropped,
        )

    def _assign_scan(
        self,
        sensor: FloatArray,
        az: FloatArray,
        el: FloatArray,
        sa: FloatArray,
        se: FloatArray,
        pred: FloatArray,
        unc: FloatArray,
        r0: float,
        threats: ThreatMap,
    ) -> tuple[IntArray, IntArray]:
        """One sensor's 2-D assignment; returns matched (target, detection) index pairs."""
        n_tgt, n_det = pred.shape[0], az.size
        az_hat, el_hat = bearing(sensor, pred)  # (N,)
        d = pred - sensor
        horiz = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1.0)
        rng = np.maximum(np.linalg.norm(d, axis=1), 1.0)
        # the prediction's horizontal uncertainty seen as angle: d theta = dh / h,
        # d phi = |dz| dh / r^2 (from phi = atan2(dz, h))
        ang_az = unc / horiz
        ang_el = unc * np.abs(d[:, 2]) / (rng * rng)
        var_az = sa[None, :] ** 2 + (ang_az**2)[:, None]  # (N, D)
        var_el = se[None, :] ** 2 + (ang_el**2)[:, None]
        r_az = wrap_pi(az[None, :] - az_hat[:, None])
        r_el = el[None, :] - el_hat[:, None]
        m2 = r_az**2 / var_az + r_el**2 / var_el
        pd = np.exp(-rng / r0)  # eq. 12
        # terrain masking only matters for targets some detection could be assigned to: a target
        # with every detection outside the gate takes its miss whatever its Pd, so the
        # line-of-sight test (the costly part at fleet scale) is run for the others only
        gated = np.any(m2 <= self.gate_sigma**2, axis=1)
        hidden = np.zeros(n_tgt, bool)
        if np.any(gated):
            hidden[gated] = threats.segment_blocked(
                np.broadcast_to(sensor, pred[gated].shape), pred[gated]
            )
        pd = np.clip(np.where(hidden, self.masked_pd, pd), self.min_pd, self.max_pd)
        cost_det = 0.5 * m2 + 0.5 * np.log((2 * np.pi) ** 2 * var_az * var_el) - np.log(pd)[:, None]
        cost_det = np.where(m2 <= self.gate_sigma**2, cost_det, _FORBIDDEN)
        miss = np.full((n_tgt, n_tgt), _FORBIDDEN)
        np.fill_diagonal(miss, -np.log1p(-pd))
        cost = np.concatenate([cost_det, miss], axis=1)
        rows, cols = linear_sum_assignment(cost)
        hit = (cols < n_det) & (cost[rows, cols] < _FORBIDDEN)
        return rows[hit].astype(np.int64), cols[hit].astype(np.int64)
