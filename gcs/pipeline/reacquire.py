"""Re-acquisition: a second association for lost targets over the left-over detections.

A lost (or never initiated) track has a wide prior, so the first association may hand it a false
detection, or give its true detections nowhere. Here, for each such target, the detections the
first pass left to no confirmed track are searched for a *consistent multi-sensor ray
intersection inside the plausibility gate* (a small RANSAC): every pair of rays from two
different sensors is triangulated (eq. 15-17, :func:`gcs.pipeline.anlse.triangulate_pairs`);
points outside the gate disc about the prediction are dropped; each remaining point is scored by
how many sensors have a ray through it within ``n_sigma`` (azimuth and elevation); the best point
(most sensors, then the smallest summed squared residual) keeps each sensor's best ray. Those
rays form the target's J-tuple, from which ANLSE makes the fix that the estimate gate judges.

Frame: local ENU metres; detection rows as :class:`gcs.pipeline.association.AssociationResult`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.pipeline.anlse import AssociatedBearings, pair_indices, triangulate_pairs
from gcs.pipeline.bearings import bearing, wrap_pi

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

_SIGMA_FLOOR_RAD = 1e-4


@dataclass(frozen=True)
class RayReacquirer:
    """The re-acquisition stage."""

    n_sigma: float = 3.0  # a ray supports a point within this many sigma in az and el
    min_sensors: int = 2  # a point needs rays from at least this many sensors
    max_rays: int = 24  # candidate rays per target at most (nearest in azimuth first)
    max_height_offset_m: float = 400.0  # ray intersections this far off the predicted height

    def __call__(
        self,
        detections: FloatArray,
        free: BoolArray,
        targets: IntArray,
        predicted_m: FloatArray,
        radius_m: FloatArray,
    ) -> tuple[AssociatedBearings, IntArray]:
        """J-tuples (len(targets), J) for the ``targets`` from the ``free`` rows of
        ``detections`` (D, 8); also the detection rows used, (len(targets), J), -1 padding."""
        chosen: list[IntArray] = []
        for n in targets.tolist():
            chosen.append(self._one(detections, free, predicted_m[n], float(radius_m[n])))
        j = max([c.size for c in chosen] + [0])
        t = len(chosen)
        rows = np.full((t, j), -1, np.int64)
        for i, c in enumerate(chosen):
            rows[i, : c.size] = c
        mask = rows >= 0
        d = detections[np.where(mask, rows, 0)] if detections.size else np.zeros((t, j, 8))
        d = d.reshape(t, j, 8)
        z = AssociatedBearings(
            np.where(mask[..., None], d[..., :3], 0.0),
            np.where(mask, d[..., 3], 0.0),
            np.where(mask, d[..., 4], 0.0),
            np.where(mask, d[..., 5], 1.0),
            np.where(mask, d[..., 6], 1.0),
            mask,
        )
        return z, rows

    def _one(self, det: FloatArray, free: BoolArray, pred: FloatArray, radius: float) -> IntArray:
        idx = np.nonzero(free)[0]
        if idx.size < 2:
            return np.zeros(0, np.int64)
        sen, az = det[idx, :3], det[idx, 3]
        az_hat, _ = bearing(sen, pred[None, :])
        h = np.maximum(np.hypot(pred[0] - sen[:, 0], pred[1] - sen[:, 1]), 1.0)
        half = _window_rad(radius, h, self.n_sigma * det[idx, 5])
        off = np.abs(wrap_pi(az - az_hat))
        keep = off <= half
        idx, off = idx[keep], off[keep]
        if np.unique(det[idx, 7]).size < self.min_sensors:
            return np.zeros(0, np.int64)
        if idx.size > self.max_rays:
            idx = idx[np.argsort(off)[: self.max_rays]]
        c = det[idx]
        j = idx.size
        z = AssociatedBearings(
            c[None, :, :3], c[None, :, 3], c[None, :, 4], c[None, :, 5], c[None, :, 6],
            np.ones((1, j), bool),
        )  # fmt: skip
        ii, jj = pair_indices(j)
        diff = c[ii, 7] != c[jj, 7]
        pts, usable, _ = triangulate_pairs(z, ii, jj, with_score=False)
        pts, usable = pts[0], usable[0] & diff
        inside = np.hypot(pts[:, 0] - pred[0], pts[:, 1] - pred[1]) <= radius
        inside &= np.abs(pts[:, 2] - pred[2]) <= self.max_height_offset_m
        cand = np.nonzero(usable & inside)[0]
        if cand.size == 0:
            return np.zeros(0, np.int64)
        p = pts[cand]  # (P, 3)
        a_hat, e_hat = bearing(c[None, :, :3], p[:, None, :])  # (P, J)
        sa = np.maximum(c[:, 5], _SIGMA_FLOOR_RAD)
        se = np.maximum(c[:, 6], _SIGMA_FLOOR_RAD)
        m2 = (wrap_pi(c[None, :, 3] - a_hat) / sa) ** 2 + ((c[None, :, 4] - e_hat) / se) ** 2
        ok = m2 <= 2.0 * self.n_sigma**2
        uavs = np.unique(c[:, 7])
        # per point and sensor: the best supporting ray
        best_m2 = np.full((p.shape[0], uavs.size), np.inf)
        best_j = np.full((p.shape[0], uavs.size), -1, np.int64)
        for k, u in enumerate(uavs.tolist()):
            cols = np.nonzero(c[:, 7] == u)[0]
            sub = np.where(ok[:, cols], m2[:, cols], np.inf)
            arg = np.argmin(sub, axis=1)
            best_m2[:, k] = sub[np.arange(p.shape[0]), arg]
            best_j[:, k] = np.where(np.isfinite(best_m2[:, k]), cols[arg], -1)
        support = np.isfinite(best_m2).sum(axis=1)
        score = support * 1e6 - np.where(np.isfinite(best_m2), best_m2, 0.0).sum(axis=1)
        b = int(np.argmax(score))
        if support[b] < self.min_sensors:
            return np.zeros(0, np.int64)
        js = best_j[b][best_j[b] >= 0]
        return np.asarray(idx[np.sort(js)], np.int64)


def _window_rad(radius_m: float, horizontal_m: FloatArray, noise_rad: FloatArray) -> FloatArray:
    """Half-width (rad) of the azimuth window about the prediction's bearing from each sensor
    that a ray of a target inside the gate disc (``radius_m`` about the prediction, at
    horizontal distance ``horizontal_m`` from the sensor) can fall in, widened by
    ``noise_rad``. A sensor inside the disc (radius >= distance) can see the target in any
    direction: the window is then the whole circle (pi). arcsin(min(1, radius / distance))
    alone stopped at 90 degrees there, and a lost target behind its followers, who fly about
    its (coasted) prediction, had every ray thrown out (missions/hard-weak.yaml, 2 deg, seed
    100004: rays 85-105 m from the truth refused for 35 s, then the target was 10 km away).
    """
    inside = radius_m >= horizontal_m
    ratio = np.minimum(1.0, radius_m / np.maximum(horizontal_m, 1e-9))
    return np.where(inside, np.pi, np.arcsin(ratio) + noise_rad)
