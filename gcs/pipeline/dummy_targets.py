"""Step 5: dummy targets for UAV cooperation (Sec. III-E, eq. 32-34).

Target n with S_n followers gets S_n points on a circle of radius R_sf about its predicted
position, p_n,i = p_n + R_sf [cos(psi_n + psi0 + (i-1) dpsi), sin(...)] (eq. 32), moving with the
target (eq. 33), dpsi = pi/2 for two followers and 2 pi / S_n otherwise (eq. 34): the geometry that
maximises the bearing-only Fisher information. Which follower takes which point is an assignment
(nearest overall, so paths do not cross).

Product change (ALGORITHM.md): a dummy point inside a hard threat, or in a soft threat above
G_TH, is no place to send a UAV. The whole formation is then turned about the target by the
smallest extra angle that clears it (which keeps eq. 34's spacing), preferring the previous turn
so the points do not jump from step to step.

Frame: local ENU metres; angles counter-clockwise from +x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from gcs.threats import ThreatMap

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_OFFSETS = np.deg2rad(
    np.concatenate([[0.0], np.repeat(np.arange(10, 181, 10), 2) * np.tile([1, -1], 18)])
)


def formation_spacing(n_followers: int) -> float:
    """dpsi of eq. 34 (rad)."""
    return np.pi / 2.0 if n_followers == 2 else 2.0 * np.pi / max(n_followers, 1)


@dataclass(frozen=True)
class DummyTargets:
    """Points and velocities each UAV should follow, plus the formation turn used per target."""

    position_m: FloatArray  # (S, 2) predicted dummy point q_hat_s(k+1|k); NaN: no task
    velocity_mps: FloatArray  # (S, 3) w_hat_s(k+1|k) = the target's predicted velocity (eq. 33)
    offset_rad: FloatArray  # (N,) extra formation turn chosen to clear threats


@dataclass(frozen=True)
class DummyTargetPlanner:
    """The cooperation stage."""

    standoff_m: float = 500.0  # R_sf
    psi0_rad: float = 3.0 * np.pi / 4.0  # psi_0
    threat_margin_m: float = 100.0  # clearance from hard threats
    g_th: float = 1.1  # soft-threat threshold G_TH(alpha)
    avoid_threats: bool = True  # the product change above; False is the paper as written

    def __call__(
        self,
        uav_m: FloatArray,
        assignment: IntArray,
        target_m: FloatArray,
        target_vel_mps: FloatArray,
        target_heading_rad: FloatArray,
        threats: ThreatMap,
        prev_offset_rad: FloatArray | None = None,
    ) -> DummyTargets:
        n_uav, n_tgt = uav_m.shape[0], target_m.shape[0]
        pos = np.full((n_uav, 2), np.nan)
        vel = np.full((n_uav, 3), np.nan)
        prev = np.zeros(n_tgt) if prev_offset_rad is None else np.asarray(prev_offset_rad, float)
        offsets = prev.copy()
        # horizontal reach of each hill grown by the margin (the same for every target)
        grown = threats.hard_semi_axes_m[:, :2].max(axis=1) + self.threat_margin_m
        for n in range(n_tgt):
            followers = np.nonzero(assignment == n)[0]
            s_n = followers.size
            if s_n == 0:
                continue
            dpsi = formation_spacing(s_n)
            base = target_heading_rad[n] + self.psi0_rad + dpsi * np.arange(s_n)  # eq. 32
            off = self._clear_offset(
                base, target_m[n], uav_m[followers, 2], threats, grown, prev[n]
            )
            offsets[n] = off
            ang = base + off
            pts = target_m[n, :2] + self.standoff_m * np.stack([np.cos(ang), np.sin(ang)], -1)
            dxy = uav_m[followers, None, :2] - pts[None]
            d = np.hypot(dxy[..., 0], dxy[..., 1])
            r, c = linear_sum_assignment(d)
            pos[followers[r]] = pts[c]
            vel[followers] = target_vel_mps[n]  # eq. 33
        return DummyTargets(pos, vel, offsets)

    def _clear_offset(
        self,
        base: FloatArray,
        centre: FloatArray,
        altitudes: FloatArray,
        threats: ThreatMap,
        grown: FloatArray,
        prev: float,
    ) -> float:
        """Smallest formation turn (rad) whose points are clear of hard and soft threats.

        ``grown`` (M1,) is each hill's largest horizontal semi-axis plus ``threat_margin_m``.
        """
        if not self.avoid_threats:
            return 0.0
        ang = base[None, :] + _OFFSETS[:, None]  # (C, S_n)
        pts = centre[:2] + self.standoff_m * np.stack([np.cos(ang), np.sin(ang)], -1)
        z = float(np.min(altitudes))  # the lowest follower sees the widest hill sections
        p3 = np.concatenate([pts, np.full(pts.shape[:-1] + (1,), z)], -1)
        # only hills whose grown ellipse can reach the standoff circle are looked at (exact)
        dc = threats.hard_center_m[:, :2] - centre[:2]
        near = np.nonzero(np.hypot(dc[:, 0], dc[:, 1]) <= self.standoff_m + grown + 1.0)[0]
        hard = np.zeros(ang.shape[0], bool)
        if self.threat_margin_m == 0.0:
            hard = np.any(threats.inside_hard(p3, 0.0), axis=1)  # F >= 0 of eq. 1 itself
        elif near.size:
            f = threats._grown_f(p3, self.threat_margin_m, near)  # (C, S_n, M1')
            hard = np.any(f >= 0.0, axis=(1, 2))
        soft = np.any(threats.soft_at_least(pts, self.g_th), axis=1)  # = soft_g >= g_th
        if not (hard[0] or soft[0]) and abs(prev) < 1e-9:
            return 0.0
        change = np.abs(np.angle(np.exp(1j * (_OFFSETS - prev))))
        score = 4.0 * hard + 2.0 * soft + np.abs(_OFFSETS) / (2.0 * np.pi) + change / (4.0 * np.pi)
        return float(_OFFSETS[int(np.argmin(score))])
