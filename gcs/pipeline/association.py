"""Step 1: data association by sequential 2-D assignment (Sec. III-A, eq. 13).

Reports carry no target identity. The N targets are known from mission start, so each has a
predicted position p_hat(k|k-1) with an uncertainty. Sensor by sensor, a 2-D assignment matches
that sensor's detections to the target list (the fixed first dimension of the S-tuples), each
target also having the dummy "missed" measurement z_s0. Costs are negative log-likelihoods:

  detection d for target n:  1/2 r^T C^-1 r + 1/2 log det(2 pi C) - log Pd_sn + log lambda_s
  missed (z_s0) for target n: -log(1 - Pd_sn)

with r the (wrapped) azimuth/elevation residual, C the sensor noise plus the prediction's
position uncertainty seen as angle, and Pd_sn = exp(-r_sn / r0) (eq. 12) or the sensor's constant
``p_detect``, small where the threat map's terrain hides the predicted target, and scaled by the
probability that the target is inside the sensor's field of regard (:func:`in_regard_probability`:
its range within ``max_range_m``, its elevation within the sensor's band, given the prediction's
uncertainty; a sensor cannot be expected to see beyond its reach). lambda_s is the
sensor's clutter density (false detections per rad^2 of azimuth x elevation over its field of
regard): a detection left to no target is clutter, cost 0, so the detection cost is the negative
log likelihood *ratio* target vs clutter (a likelihood-ratio GNN). Without ``clutter_density``
lambda = 1 rad^-2 (the costs before clutter was modelled).

Why GNN and not JPDA: the tracker downstream (:mod:`gcs.pipeline.tracker`) runs an iterated EKF
whose guard and re-initiation need hard bearing-to-target decisions, and with clutter densities of
a few false detections per scan over a whole sphere (lambda ~ 0.1 rad^-2) against 1-degree
sensors the gate holds a false detection with probability ~1e-4: JPDA's soft weights would
change almost nothing at many times the cost. A detection outside a ``gate_sigma`` gate cannot be
assigned. scipy's linear_sum_assignment solves each 2-D problem optimally (with the kernels on,
:mod:`gcs.pipeline.assignment`, the same algorithm compiled, inside one compiled call for the
whole stage); the result is one S-tuple per target, returned as the padded J-tuples of eq. 14.

Malformed detections (NaN/inf angle or sigma, non-positive sigma) are dropped and counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment
from scipy.special import ndtr

from gcs.pipeline import fusion_kernels, kernels
from gcs.pipeline.anlse import AssociatedBearings
from gcs.pipeline.bearings import row_norm, wrap_pi
from gcs.threats import ThreatMap
from gcs.types import BearingScan

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

_FORBIDDEN = 1.0e9
_SIGMA_FLOOR_RAD = 1e-4
_FIELDS = ("azimuth_rad", "elevation_rad", "sigma_az_rad", "sigma_el_rad")
# with the kernels on, a step's association (covariance given, no field of regard) runs as one
# compiled call (SequentialAssociator._fused); False: the general path, kernels stage by stage
# and scipy's assignment (what the fused call is tested against)
FUSED = True


@dataclass(frozen=True)
class AssociationResult:
    bearings: AssociatedBearings  # (N, J) per target, J = sensors that saw it (padded)
    sensor_index: IntArray  # (N, J) index of the scan's UAV for each entry (-1: padding)
    # (D, 8) every well-formed detection [sensor position | theta, phi, sigma_theta, sigma_phi |
    # UAV index], scan order, and the target each went to (-1: left over, i.e. clutter so far)
    detections: FloatArray
    assigned_to: IntArray
    # (N,) sum over the scans with a detection of each target's Pd (terrain masking included):
    # how many detections it should have got; the tracker's quality score compares
    expected_detections: FloatArray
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
        *,
        predicted_cov_m2: FloatArray | None = None,
        clutter_density: FloatArray | None = None,
        p_detect: FloatArray | None = None,
        field_of_regard: FloatArray | None = None,
    ) -> AssociationResult:
        """Associate each scan's detections with the N predicted targets (N, 3).

        ``predicted_cov_m2`` (N, 2, 2), the horizontal covariance of the predictions, replaces
        the isotropic ``predicted_unc_m`` where given (its component across and along each line
        of sight becomes the azimuth and elevation spread). ``clutter_density`` (S,) per UAV,
        rad^-2; ``p_detect`` (S,) a constant detection probability per UAV (NaN: eq. 12);
        ``field_of_regard`` (S, 3) per UAV [max range m (inf: none), lowest, highest elevation
        rad] (None: the whole sphere at any range).

        All sensors' cost matrices are built in one batched pass over the stacked detections
        (:meth:`_costs`); only the 2-D assignments themselves run sensor by sensor, and only for
        the sensors whose assignment is not forced (:meth:`_forced`).
        """
        n_tgt = predicted_m.shape[0]
        if (
            FUSED
            and predicted_cov_m2 is not None
            and field_of_regard is None
            and n_tgt
            and scans
            and kernels.enabled()
        ):
            fused = self._fused(
                scans, predicted_m, predicted_cov_m2, r0_m, threats, clutter_density, p_detect
            )
            if fused is not None:
                return fused
        dropped = {"malformed": 0}
        # ---- well-formed detections of every scan, stacked (scan j owns rows off[j]:off[j+1]);
        # the checks run once over all scans' detections
        fields_ = ("azimuth_rad", "elevation_rad", "sigma_az_rad", "sigma_el_rad")
        valid: list[BearingScan] = []
        if scans:
            positions = np.array([sc.sensor_position_m for sc in scans], float)  # (S, 3)
            finite = np.isfinite(positions).all(axis=1).tolist()
            for scan, ok in zip(scans, finite, strict=True):
                if ok:
                    valid.append(scan)
                else:
                    dropped["malformed"] += int(np.size(scan.azimuth_rad))
        try:
            sizes = [[len(getattr(sc, f)) for f in fields_] for sc in valid]
        except TypeError:  # a 0-d field: one value
            sizes = [[int(np.size(getattr(sc, f))) for f in fields_] for sc in valid]
        if any(min(row) != max(row) for row in sizes):
            raise ValueError("a BearingScan's azimuth, elevation and sigma arrays differ in length")
        sizes_all = [row[0] for row in sizes]
        # (D0, 4) [theta, phi, sigma_theta, sigma_phi] of every detection, each scan's flattened
        det_all = np.empty((sum(sizes_all), 4))
        for i, f in enumerate(fields_):
            if valid:
                np.concatenate([getattr(sc, f) for sc in valid], axis=None, out=det_all[:, i])
        az, el, sa, se = det_all.T
        good = np.isfinite(det_all).all(axis=1)
        good &= (sa >= 0) & (se >= 0) & (np.abs(el) <= np.pi / 2)
        n_det = int(np.count_nonzero(good))
        dropped["malformed"] += good.size - n_det
        if n_det == 0 or n_tgt == 0:
            none = np.zeros(0, np.int64)
            rows0 = np.zeros((0, 8))
            if n_det:
                sc_of = np.repeat(np.arange(len(valid)), sizes_all)[good]
                sp = np.array([sc.sensor_position_m for sc in valid], float)[sc_of]
                ui = np.array([sc.uav_index for sc in valid], float)[sc_of]
                rows0 = np.concatenate([sp, det_all[good], ui[:, None]], axis=1)
            return self._pack(
                n_tgt,
                none,
                none,
                rows0,
                n_det,
                n_det,
                dropped,
                np.full(n_det, -1, np.int64),
                np.zeros(n_tgt),
            )
        # the scans with a well-formed detection, in order, and each detection's index among them
        scan_of = np.repeat(np.arange(len(valid)), sizes_all)
        if n_det < good.size:
            scan_of = scan_of[good]
        per_scan = np.bincount(scan_of, minlength=len(valid))
        if n_det == sum(sizes_all) and min(sizes_all) > 0:  # every scan has a good detection
            used, sid = valid, scan_of
        else:
            has = per_scan > 0
            used = [valid[i] for i in np.nonzero(has)[0]]
            sid = (np.cumsum(has) - 1)[scan_of]
            per_scan = per_scan[has]
        off = np.zeros(len(used) + 1, np.int64)
        np.cumsum(per_scan, out=off[1:])
        det = det_all[good]
        raw = dict(zip(fields_, det.T, strict=True))
        sensor = np.array([sc.sensor_position_m for sc in used], float)  # (J, 3)
        uav_index = np.array([sc.uav_index for sc in used], np.int64)
        r0 = np.asarray(r0_m, float)[uav_index]
        lam = None if clutter_density is None else np.asarray(clutter_density, float)[uav_index]
        pdc = None if p_detect is None else np.asarray(p_detect, float)[uav_index]
        regard = None if field_of_regard is None else np.asarray(field_of_regard, float)[uav_index]
        if predicted_cov_m2 is not None and regard is None and kernels.enabled():
            # _costs and _forced below as one compiled call (the same kernels, chained)
            reach, box = threats._segment_box
            cost_det, gate, miss, expected, forced, take_det, take_tgt = (
                fusion_kernels.association_core(
                    sensor, sid, off[:-1],
                    (raw["azimuth_rad"], raw["elevation_rad"],
                     np.maximum(raw["sigma_az_rad"], _SIGMA_FLOOR_RAD),
                     np.maximum(raw["sigma_el_rad"], _SIGMA_FLOOR_RAD)),
                    predicted_m, predicted_cov_m2, r0, pdc, self.gate_sigma,
                    (threats.hard_center_m, threats.hard_shape_inv, reach, box), lam,
                    (self.masked_pd, self.min_pd, self.max_pd), _FORBIDDEN,
                )
            )  # fmt: skip
        else:
            cost_det, gate, miss, expected = self._costs(
                sensor,
                sid,
                off[:-1],
                raw,
                predicted_m,
                predicted_unc_m,
                r0,
                threats,
                predicted_cov_m2,
                lam,
                pdc,
                regard,
            )
            # ---- the assignments: forced ones in one pass, the others by linear_sum_assignment
            forced, take_det, take_tgt = self._forced(cost_det, gate, miss, sid, off[:-1])
        tgt_l: list[IntArray] = []
        det_l: list[IntArray] = []
        for j in np.nonzero(~forced)[0]:
            a, b = off[j], off[j + 1]
            miss_j = np.full((n_tgt, n_tgt), _FORBIDDEN)
            np.fill_diagonal(miss_j, miss[j])
            cost = np.concatenate([cost_det[a:b].T, miss_j], axis=1)
            rows, cols = linear_sum_assignment(cost)
            hit = (cols < b - a) & (cost[rows, cols] < _FORBIDDEN)
            tgt_l.append(rows[hit].astype(np.int64))
            det_l.append(a + cols[hit].astype(np.int64))
        tgt = np.concatenate([take_tgt, *tgt_l])
        pick = np.concatenate([take_det, *det_l])
        order = np.argsort(pick, kind="stable")  # scan order, as the sequential pass packs them
        n_unassoc = int(off[-1]) - tgt.size
        # (D, 8) rows of the J-tuples: [sensor position | theta, phi, sigma_theta, sigma_phi | UAV]
        rows_all = np.concatenate([sensor[sid], det, uav_index[sid, None]], axis=1)
        assigned = np.full(int(off[-1]), -1, np.int64)
        assigned[pick] = tgt
        return self._pack(
            n_tgt, tgt[order], pick[order], rows_all, n_det, n_unassoc, dropped, assigned, expected
        )

    def _fused(
        self,
        scans: tuple[BearingScan, ...],
        predicted_m: FloatArray,
        predicted_cov_m2: FloatArray,
        r0_m: FloatArray,
        threats: ThreatMap,
        clutter_density: FloatArray | None,
        p_detect: FloatArray | None,
    ) -> AssociationResult | None:
        """:meth:`__call__` (with a covariance, no field of regard) as one compiled call
        (:func:`gcs.pipeline.fusion_kernels.association_all`: the same kernels, and scipy's
        assignment algorithm, chained; bit-identical). None where the general path must run:
        a scan at a non-finite position, arrays of unequal length, no well-formed detection, a
        UAV index outside the per-UAV tables, or an assignment without a finite solution (the
        general path raises numpy's or scipy's error)."""
        positions = np.array([sc.sensor_position_m for sc in scans], float)  # (S, 3)
        if not np.isfinite(positions).all():
            return None
        try:
            sizes = [
                (len(sc.azimuth_rad), len(sc.elevation_rad), len(sc.sigma_az_rad),
                 len(sc.sigma_el_rad))
                for sc in scans
            ]  # fmt: skip
        except TypeError:  # a 0-d field
            return None
        size = [z[0] for z in sizes]
        if any(z != (n, n, n, n) for z, n in zip(sizes, size, strict=True)):
            return None
        det4 = np.empty((4, sum(size)))
        for i, f in enumerate(_FIELDS):
            np.concatenate([getattr(sc, f) for sc in scans], axis=None, out=det4[i])
        reach, box = threats._segment_box
        out, mask, rows, assigned, expected, n_det, n_unassoc, n_bad, status = (
            fusion_kernels.association_all(
                positions, np.array([sc.uav_index for sc in scans], np.int64), det4,
                np.array(size, np.int64), predicted_m, predicted_cov_m2,
                (r0_m, clutter_density, p_detect), self.gate_sigma,
                (threats.hard_center_m, threats.hard_shape_inv, reach, box),
                (self.masked_pd, self.min_pd, self.max_pd), _FORBIDDEN, _SIGMA_FLOOR_RAD,
            )
        )  # fmt: skip
        if status:
            return None
        return SequentialAssociator._packed_result(
            out, mask, rows, assigned, expected, n_det, n_unassoc, {"malformed": n_bad}
        )

    def _costs(
        self,
        sensor: FloatArray,
        sid: IntArray,
        start: IntArray,
        raw: dict[str, FloatArray],
        pred: FloatArray,
        unc: FloatArray,
        r0: FloatArray,
        threats: ThreatMap,
        cov: FloatArray | None = None,
        lam: FloatArray | None = None,
        pd_const: FloatArray | None = None,
        regard: FloatArray | None = None,
    ) -> tuple[FloatArray, BoolArray, FloatArray, FloatArray]:
        """Every sensor's costs at once: detections (D, N), their gate (D, N), misses (J, N), and
        the expected detection count of each target (N,), sum of Pd over these sensors.

        Row d of the detection costs is the column of detection d in its sensor's 2-D problem;
        ``miss[j]`` the diagonal of sensor j's z_s0 block. Element by element the arithmetic is
        the per-sensor formula of the module docstring.
        """
        az, el = raw["azimuth_rad"], raw["elevation_rad"]
        # an exact (sigma 0) bearing still needs a finite variance in the likelihood
        sa = np.maximum(raw["sigma_az_rad"], _SIGMA_FLOOR_RAD)
        se = np.maximum(raw["sigma_el_rad"], _SIGMA_FLOOR_RAD)
        if cov is not None and kernels.enabled():  # the geometry below, compiled
            m2, gate, var_az, var_el, pd, gated = kernels.association_terms(
                sensor, sid, start, az, el, sa, se, pred, cov, r0, pd_const, self.gate_sigma
            )
            if regard is not None:
                pd = pd * in_regard_probability(sensor, pred, unc, regard)
            return self._costs_rest(sensor, sid, pred, threats, lam, m2, gate, var_az, var_el,
                                    pd, gated)  # fmt: skip
        s3 = sensor[:, None, :]  # (J, 1, 3)
        d = pred[None] - s3
        h_xy = np.hypot(d[..., 0], d[..., 1])
        az_hat, el_hat = np.arctan2(d[..., 1], d[..., 0]), np.arctan2(d[..., 2], h_xy)  # bearing()
        horiz = np.maximum(h_xy, 1.0)
        rng = np.maximum(row_norm(d), 1.0)
        # the prediction's horizontal uncertainty seen as angle: d theta = dh / h,
        # d phi = |dz| dh / r^2 (from phi = atan2(dz, h))
        if cov is None:
            ang_az2 = (unc[None, :] / horiz) ** 2
            ang_el2 = (unc[None, :] * np.abs(d[..., 2]) / (rng * rng)) ** 2
        else:
            # across the line of sight (unit (-sin, cos)) for theta, along it for phi
            c, s = d[..., 0] / horiz, d[..., 1] / horiz
            pxx, pxy, pyy = cov[None, :, 0, 0], cov[None, :, 0, 1], cov[None, :, 1, 1]
            across = s * s * pxx - 2 * s * c * pxy + c * c * pyy
            along = c * c * pxx + 2 * s * c * pxy + s * s * pyy
            ang_az2 = np.maximum(across, 0.0) / (horiz * horiz)
            ang_el2 = np.maximum(along, 0.0) * (d[..., 2] / (rng * rng)) ** 2
        var_az = sa[:, None] ** 2 + ang_az2[sid]  # (D, N)
        var_el = se[:, None] ** 2 + ang_el2[sid]
        r_az = wrap_pi(az[:, None] - az_hat[sid])
        r_el = el[:, None] - el_hat[sid]
        m2 = r_az**2 / var_az + r_el**2 / var_el
        gate = m2 <= self.gate_sigma**2
        pd = np.exp(-rng / r0[:, None])  # eq. 12, (J, N)
        if pd_const is not None:
            pd = np.where(np.isfinite(pd_const)[:, None], pd_const[:, None], pd)
        if regard is not None:
            pd = pd * in_regard_probability(sensor, pred, unc, regard)
        # terrain masking only matters for (sensor, target) pairs some detection of the sensor
        # could be assigned to: a target with every detection outside the gate takes its miss
        # whatever its Pd, so the line-of-sight test (the costly part at fleet scale) is run for
        # the others only, all sensors in one call
        gated = np.logical_or.reduceat(gate, start, axis=0)  # (J, N)
        return self._costs_rest(
            sensor, sid, pred, threats, lam, m2, gate, var_az, var_el, pd, gated
        )

    def _costs_rest(
        self,
        sensor: FloatArray,
        sid: IntArray,
        pred: FloatArray,
        threats: ThreatMap,
        lam: FloatArray | None,
        m2: FloatArray,
        gate: BoolArray,
        var_az: FloatArray,
        var_el: FloatArray,
        pd: FloatArray,
        gated: BoolArray,
    ) -> tuple[FloatArray, BoolArray, FloatArray, FloatArray]:
        """:meth:`_costs` from the terrain masking on: Pd (J, N) before masking and the
        (sensor, target) pairs some detection gates to (J, N) given."""
        if kernels.enabled():  # one line-of-sight call for every pair, the rest compiled
            jj, nn = np.divmod(np.arange(gated.size), gated.shape[1])
            hidden = threats.segment_blocked(sensor[jj], pred[nn]).reshape(gated.shape)
            cost_k, miss_k, expected_k = fusion_kernels.association_costs(
                m2, gate, var_az, var_el, pd, hidden, sid, lam,
                (self.masked_pd, self.min_pd, self.max_pd), _FORBIDDEN,
            )  # fmt: skip
            return cost_k, gate, miss_k, expected_k
        jj, nn = np.nonzero(gated)
        hidden = np.zeros(gated.shape, bool)
        if jj.size:
            hidden[jj, nn] = threats.segment_blocked(sensor[jj], pred[nn])
        rest = ~gated
        if rest.any():  # the expected detection count needs the masking everywhere
            jj, nn = np.nonzero(rest)
            hidden[jj, nn] = threats.segment_blocked(sensor[jj], pred[nn])
        pd = np.clip(np.where(hidden, self.masked_pd, pd), self.min_pd, self.max_pd)
        cost_det = 0.5 * m2 + 0.5 * np.log((2 * np.pi) ** 2 * var_az * var_el) - np.log(pd)[sid]
        if lam is not None:  # likelihood ratio against clutter
            cost_det = cost_det + np.log(lam)[sid, None]
        cost_det = np.where(gate, cost_det, _FORBIDDEN)
        return cost_det, gate, -np.log1p(-pd), pd.sum(axis=0)

    @staticmethod
    def _forced(
        cost_det: FloatArray, gate: BoolArray, miss: FloatArray, sid: IntArray, start: IntArray
    ) -> tuple[BoolArray, IntArray, IntArray]:
        """Sensors whose 2-D assignment is forced, and the (detection, target) pairs it makes.

        A sensor's assignment is forced when each of its detections gates to at most one target
        and each target has at most one gated detection. Proof that it then equals
        linear_sum_assignment's: every row n of the cost matrix has two finite entries at most,
        its private miss column (z_s0 of n) and its own gated detection, which no other row can
        take; so every choice per row is feasible together and the total cost is a sum of
        independent per-row terms, minimised by each row taking the cheaper of the two (the
        forbidden 1e9 entries are never optimal). With a tie the optimum is not unique and the
        solver's choice would decide: such a sensor is left to the solver.
        Returns ``forced`` (J,) and the detection rows / targets of the pairs made by them.
        """
        if kernels.enabled():
            return fusion_kernels.association_forced(cost_det, gate, miss, sid, start, _FORBIDDEN)
        per_det = gate.sum(axis=1)  # (D,) targets each detection gates to
        per_tgt = np.add.reduceat(gate.astype(np.int64), start, axis=0)  # (J, N)
        single = per_det == 1
        n = np.argmax(gate, axis=1)  # the one target of a single-gated detection
        c_det = cost_det[np.arange(gate.shape[0]), n]
        c_miss = miss[sid, n]
        tie = single & (c_det == c_miss)
        bad = (per_det > 1) | tie
        forced = ~np.logical_or.reduceat(bad, start) & (per_tgt <= 1).all(axis=1)
        take = single & forced[sid] & (c_det < c_miss) & (c_det < _FORBIDDEN)
        d = np.nonzero(take)[0]
        return forced, d.astype(np.int64), n[d].astype(np.int64)

    @staticmethod
    def _pack(
        n_tgt: int,
        tgt: IntArray,
        det: IntArray,
        rows: FloatArray,
        n_det: int,
        n_unassoc: int,
        dropped: dict[str, int],
        assigned: IntArray,
        expected: FloatArray,
    ) -> AssociationResult:
        """The (N, J) padded J-tuples of eq. 14, entries in scan order per target.

        ``det`` indexes the detections' ``rows`` (D, 8) (see ``__call__``), ascending (scan
        order), ``tgt`` gives each one's target; J is the most sensors any target got. All
        fields are scattered at once into one (N, J, 8) array, of which the result holds views.
        """
        if kernels.enabled():
            out, mask = fusion_kernels.association_pack(n_tgt, tgt, det, rows)
        else:
            out, mask = SequentialAssociator._pack_reference(n_tgt, tgt, det, rows)
        return SequentialAssociator._packed_result(
            out, mask, rows, assigned, expected, n_det, n_unassoc, dropped
        )

    @staticmethod
    def _packed_result(
        out: FloatArray,
        mask: NDArray[np.bool_],
        rows: FloatArray,
        assigned: IntArray,
        expected: FloatArray,
        n_det: int,
        n_unassoc: int,
        dropped: dict[str, int],
    ) -> AssociationResult:
        """The result whose fields are views of the packed (N, J, 8) ``out`` (sensor ENU m,
        azimuth, elevation, their sigmas (rad), the UAV) and its ``mask`` (N, J); both paths'."""
        return AssociationResult(
            AssociatedBearings(
                out[..., :3], out[..., 3], out[..., 4], out[..., 5], out[..., 6], mask
            ),
            out[..., 7].astype(np.int64),
            rows,
            assigned,
            expected,
            n_det,
            n_unassoc,
            dropped,
        )

    @staticmethod
    def _pack_reference(
        n_tgt: int, tgt: IntArray, det: IntArray, rows: FloatArray
    ) -> tuple[FloatArray, BoolArray]:
        """:meth:`_pack`'s scatter in numpy (the reference the kernel is tested against)."""
        counts = np.bincount(tgt, minlength=n_tgt) if n_tgt else np.zeros(0, np.int64)
        j_max = int(counts.max()) if n_tgt else 0
        out = np.zeros((n_tgt, j_max, 8))
        out[..., 5:7] = 1.0  # padding sigmas
        out[..., 7] = -1.0  # padding: no UAV
        mask = np.zeros((n_tgt, j_max), bool)
        if tgt.size:
            # column of each pair: how many earlier (in scan order) pairs its target already has
            by_tgt = np.argsort(tgt, kind="stable")
            col = np.empty_like(tgt)
            col[by_tgt] = np.arange(tgt.size) - (np.cumsum(counts) - counts)[tgt[by_tgt]]
            out[tgt, col] = rows[det]
            mask[tgt, col] = True
        return out, mask


def in_regard_probability(
    sensor_m: FloatArray, pred_m: FloatArray, unc_m: FloatArray, regard: FloatArray
) -> FloatArray:
    """(J, N) probability that target n is inside sensor j's field of regard, given its
    prediction ``pred_m`` (N, 3) with horizontal 1-sigma ``unc_m`` (N,): the product of
    Phi((R - r) / sigma) for the range r against the sensor's maximum range R and the same
    normal margins for the elevation against the band (``regard`` (J, 3): [R m (inf: none),
    lowest, highest elevation rad]), sigma the prediction's spread seen along the range
    (floored at 1 m) and as elevation (sigma |dz| / r^2, floored at 1e-4 rad).

    Without it a sensor beyond its reach still counted as a 0.5 chance of detection under a
    constant ``p_detect``: on missions/hard-weak.yaml (2 of 4 sensors beyond their 15 km) the
    expected count was twice what could come, the track quality score fell by about 1 per
    step and declared held tracks lost every few steps.
    """
    d = pred_m[None, :, :] - sensor_m[:, None, :]  # (J, N, 3)
    h = np.hypot(d[..., 0], d[..., 1])
    r = np.sqrt(h * h + d[..., 2] ** 2)
    sig = np.maximum(np.asarray(unc_m, float)[None, :], 1.0)
    r_max = regard[:, 0:1]
    p = np.where(np.isfinite(r_max), ndtr((r_max - r) / sig), 1.0)
    el = np.arctan2(d[..., 2], h)
    s_el = np.maximum(sig * np.abs(d[..., 2]) / np.maximum(r * r, 1.0), 1e-4)
    lo, hi = regard[:, 1:2], regard[:, 2:3]
    p_lo = np.where(lo > -np.pi / 2, ndtr((el - lo) / s_el), 1.0)
    p_hi = np.where(hi < np.pi / 2, ndtr((hi - el) / s_el), 1.0)
    return np.asarray(p * p_lo * p_hi, float)
