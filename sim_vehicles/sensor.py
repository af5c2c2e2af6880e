"""Bearing-only sensor emulation: measurements of eq. 11 with the detection model of eq. 12.

Beyond the paper's ideal sensor (each UAV's ``UavSpec``): a constant detection probability
``p_detect`` instead of exp(-r / r0); a field of regard (an elevation band over all azimuths and a
maximum range) outside which nothing is detected; and false detections, a Poisson number with
mean ``false_alarms_per_scan`` per scan, uniform in azimuth (-pi, pi] and in elevation over the
band, mixed into the scan like any detection (no identity: BEARING_REPORT carries them alike).

Frame: local ENU metres. Azimuth theta is the paper's (radians, CCW from +x/east, wrapped to
(-pi, pi]); elevation phi is radians up from the horizontal plane.

This module only *generates* measurements; the ground station has its own measurement model.

Random streams: each scan draws a fixed number of variates (S*N normals for azimuth, S*N for
elevation, S*N uniforms for detection, S*N uniforms for the shuffle), whatever is detected, so
the streams never depend on the geometry and hence on the guidance commands. False detections
come from a fourth stream (``clutter_rng``), drawn only when some sensor has false alarms, so a
clutter-free mission sees exactly the draws it saw before clutter existed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.frames import wrap_pi
from gcs.kernel_config import enabled as kernels_enabled
from gcs.mission import Mission
from gcs.threats import ThreatMap
from gcs.types import BearingScan
from sim_vehicles import world_kernels

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def bearing(uav_pos: ArrayLike, target_pos: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Noise-free (azimuth, elevation) in rad from sensors (S, 3) to targets (N, 3): (S, N) each.

    theta = atan2(dy, dx), phi = atan2(dz, sqrt(dx^2 + dy^2)) with d = target - sensor (eq. 11).
    """
    d = (
        np.asarray(target_pos, dtype=float)[None, :, :]
        - np.asarray(uav_pos, dtype=float)[:, None, :]
    )
    az = np.arctan2(d[..., 1], d[..., 0])
    el = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1]))
    return az, el


class BearingSensorModel:
    """The S UAVs' bearing sensors over the N targets of a mission.

    ``rng`` drives the measurement noise; ``detection_rng`` and ``shuffle_rng`` (default: ``rng``)
    drive the detection draws and the order of the detections within a scan.
    """

    def __init__(
        self,
        mission: Mission,
        threat_map: ThreatMap,
        rng: np.random.Generator,
        *,
        detection_rng: np.random.Generator | None = None,
        shuffle_rng: np.random.Generator | None = None,
        clutter_rng: np.random.Generator | None = None,
    ) -> None:
        self.threat_map = threat_map
        self.n_uavs = mission.n_uavs
        self.r0_m: FloatArray = np.array([u.r0_m for u in mission.uavs], dtype=float)  # (S,)
        self.sigma_az_rad: FloatArray = np.array([u.sigma_az_rad for u in mission.uavs], float)
        self.sigma_el_rad: FloatArray = np.array([u.sigma_el_rad for u in mission.uavs], float)
        self._noise_rng = rng
        self._detect_rng = rng if detection_rng is None else detection_rng
        self._shuffle_rng = rng if shuffle_rng is None else shuffle_rng
        self._clutter_rng = self._shuffle_rng if clutter_rng is None else clutter_rng
        u = mission.uavs
        self.false_alarms_per_scan: FloatArray = np.array([x.false_alarms_per_scan for x in u])
        self.p_detect: FloatArray = np.array(
            [np.nan if x.p_detect is None else x.p_detect for x in u], float
        )
        self.for_el_min_rad: FloatArray = np.array([x.for_el_min_rad for x in u], float)
        self.for_el_max_rad: FloatArray = np.array([x.for_el_max_rad for x in u], float)
        self.max_range_m: FloatArray = np.array([x.max_range_m for x in u], float)

    @property
    def _kernel_sensor(self) -> tuple[FloatArray, ...]:
        return (
            self.r0_m,
            self.p_detect,
            self.for_el_min_rad,
            self.for_el_max_rad,
            self.max_range_m,
        )

    def detection_probability(self, uav_pos: ArrayLike, target_pos: ArrayLike) -> FloatArray:
        """(S, N) probability exp(-r / r0) (eq. 12), r the 3-D range, or the sensor's constant
        ``p_detect``; 0 when terrain masks or the target is outside the field of regard."""
        u = np.asarray(uav_pos, dtype=float)
        p = np.asarray(target_pos, dtype=float)
        d = p[None, :, :] - u[:, None, :]
        r = np.linalg.norm(d, axis=-1)  # (S, N)
        pd = np.exp(-r / self.r0_m[:, None])
        const = np.isfinite(self.p_detect)
        if const.any():
            pd = np.where(const[:, None], self.p_detect[:, None], pd)
        el = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1]))
        inside = (el >= self.for_el_min_rad[:, None]) & (el <= self.for_el_max_rad[:, None])
        inside &= r <= self.max_range_m[:, None]
        pd = np.where(inside, pd, 0.0)
        shape = (u.shape[0], p.shape[0], 3)  # broadcast both ends explicitly to (S, N, 3)
        blocked = self.threat_map.segment_blocked(
            np.broadcast_to(u[:, None, :], shape), np.broadcast_to(p[None, :, :], shape)
        )  # (S, N)
        return np.where(blocked, 0.0, pd)

    def scan(
        self,
        time_s: float,
        uav_pos: ArrayLike,
        target_pos: ArrayLike,
        sigma_az: ArrayLike | None = None,
        sigma_el: ArrayLike | None = None,
    ) -> tuple[tuple[BearingScan, ...], BoolArray]:
        """One scan of every sensor: S :class:`BearingScan` (one per UAV, maybe empty) and the
        (S, N) truth of which target each UAV detected.

        ``uav_pos`` (S, 3) and ``target_pos`` (N, 3) are ENU metres at ``time_s``; ``sigma_az``,
        ``sigma_el`` (S,) are the noise standard deviations in rad (default: the mission's).
        Detections are shuffled within each scan, so their order carries no identity.
        """
        u = np.asarray(uav_pos, dtype=float).reshape(self.n_uavs, 3)
        p = np.asarray(target_pos, dtype=float).reshape(-1, 3)
        s, n = u.shape[0], p.shape[0]
        sa = self.sigma_az_rad if sigma_az is None else _per_uav(sigma_az, s)
        se = self.sigma_el_rad if sigma_el is None else _per_uav(sigma_el, s)

        # fixed draws per scan, in a fixed order
        z_az = self._noise_rng.standard_normal((s, n))
        z_el = self._noise_rng.standard_normal((s, n))
        u_det = self._detect_rng.random((s, n))
        keys = self._shuffle_rng.random((s, n))

        if kernels_enabled():  # the same arithmetic and order compiled (world_kernels.scan)
            reach, box = self.threat_map._segment_box
            hills = (self.threat_map.hard_center_m, self.threat_map.hard_shape_inv, reach, box)
            az_sorted, el_sorted, counts, detected = world_kernels.scan(
                u, p, sa, se, (z_az, z_el, u_det, keys), self._kernel_sensor, hills
            )
            return self._scans(time_s, u, az_sorted, el_sorted, counts, sa, se), detected
        else:
            az0, el0 = bearing(u, p)
            az = np.asarray(wrap_pi(az0 + sa[:, None] * z_az), dtype=float)  # eq. 11, mu_s
            el = el0 + se[:, None] * z_el  # eq. 11, nu_s
            detected = u_det < self.detection_probability(u, p)  # eq. 12

        order = np.argsort(np.where(detected, keys, np.inf), axis=1)  # detected first, shuffled
        counts = detected.sum(axis=1)
        rows = np.arange(s)[:, None]
        az_sorted = az[rows, order]  # (fresh arrays: the scans below hold views of them)
        el_sorted = el[rows, order]
        return self._scans(time_s, u, az_sorted, el_sorted, counts, sa, se), detected

    def _scans(
        self,
        time_s: float,
        u: FloatArray,
        az_sorted: FloatArray,
        el_sorted: FloatArray,
        counts: NDArray[np.int64],
        sa: FloatArray,
        se: FloatArray,
    ) -> tuple[BearingScan, ...]:
        """The S scans from the ordered detections (the first ``counts[i]`` of row i)."""
        if (self.false_alarms_per_scan > 0).any():
            return self._with_clutter(time_s, u, az_sorted, el_sorted, counts, sa, se)
        s, n = az_sorted.shape
        sig = np.empty((2, s, n))  # each scan's sigmas, one row per sensor
        sig[0] = sa[:, None]
        sig[1] = se[:, None]
        pos = u.copy()
        t = float(time_s)
        scans = tuple(
            BearingScan(
                i, t, pos[i], az_sorted[i, :c], el_sorted[i, :c], sig[0, i, :c], sig[1, i, :c]
            )  # fmt: skip
            for i, c in enumerate(counts.tolist())
        )
        return scans

    def _with_clutter(
        self,
        time_s: float,
        u: FloatArray,
        az: FloatArray,
        el: FloatArray,
        counts: NDArray[np.int64],
        sa: FloatArray,
        se: FloatArray,
    ) -> tuple[BearingScan, ...]:
        """The scans with each sensor's false detections mixed in (see the module docstring)."""
        rng = self._clutter_rng
        n_fa = rng.poisson(self.false_alarms_per_scan)  # (S,)
        out = []
        for i in range(u.shape[0]):
            k = int(n_fa[i])
            f_az = np.pi - rng.random(k) * 2.0 * np.pi  # (-pi, pi]
            lo, hi = self.for_el_min_rad[i], self.for_el_max_rad[i]
            f_el = lo + rng.random(k) * (hi - lo)
            a = np.concatenate([az[i, : counts[i]], f_az])
            e = np.concatenate([el[i, : counts[i]], f_el])
            perm = rng.permutation(a.size)
            out.append(
                BearingScan(
                    uav_index=i,
                    time_s=float(time_s),
                    sensor_position_m=u[i].copy(),
                    azimuth_rad=a[perm],
                    elevation_rad=e[perm],
                    sigma_az_rad=np.full(a.size, float(sa[i])),
                    sigma_el_rad=np.full(a.size, float(se[i])),
                )
            )
        return tuple(out)


def _per_uav(sigma: ArrayLike, s: int) -> FloatArray:
    """``sigma`` broadcast to (s,) float64 (read-only where broadcast); an (s,) float64 array
    is returned as it is (the world passes its own every step: np.broadcast_to's Python
    wrapper is several microseconds)."""
    if isinstance(sigma, np.ndarray) and sigma.shape == (s,) and sigma.dtype == np.float64:
        return sigma
    return np.broadcast_to(np.asarray(sigma, float), (s,))
