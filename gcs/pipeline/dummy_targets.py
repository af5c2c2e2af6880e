"""Step 5: dummy targets for UAV cooperation (Sec. III-E, eq. 32-34).

Target n with S_n followers gets S_n points on a circle of radius R_sf about its predicted
position, p_n,i = p_n + R_sf [cos(psi_n + psi0 + (i-1) dpsi), sin(...)] (eq. 32), moving with the
target (eq. 33), dpsi = pi/2 for two followers and 2 pi / S_n otherwise (eq. 34): the geometry that
maximises the bearing-only Fisher information. Which follower takes which point is an assignment
(nearest overall, so paths do not cross).

Product change (docs/method.md, "Departures"): a dummy point inside a hard threat, or in a soft
threat above G_TH, is no place to send a UAV. The whole formation is then turned about the target
by the smallest extra angle that clears it (which keeps eq. 34's spacing), preferring the previous
turn so the points do not jump from step to step.

Frame: local ENU metres; angles counter-clockwise from +x.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from gcs.pipeline import guidance_kernels, kernels
from gcs.threats import ThreatMap

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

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
    """The cooperation stage.

    All targets are planned together: each allocated UAV is a follower f of target n(f), and the
    formation points, the threat checks of the candidate turns and the choice of turn are arrays
    over followers (grouped by target, in UAV order within a target) and reduced per target.
    """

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
        """Dummy points for UAVs at ``uav_m`` (S, 3) allocated by ``assignment`` (S,; -1: none)
        to targets predicted at ``target_m`` (N, 2+) moving at ``target_vel_mps`` (N, 3) with
        heading ``target_heading_rad`` (N,); ``prev_offset_rad`` (N,) is the last step's turn."""
        n_uav, n_tgt = uav_m.shape[0], target_m.shape[0]
        if kernels.enabled():  # target by target in one compiled loop, where it applies
            prev_k = np.zeros(n_tgt) if prev_offset_rad is None else prev_offset_rad
            (c, s, centre, axes, _), (sc, _, quad, lam) = (
                threats.guidance_hills,
                threats.guidance_soft,
            )
            params = (self.avoid_threats, self.standoff_m, self.psi0_rad, self.threat_margin_m,
                      self.g_th)  # fmt: skip
            pos, vel, turn, done = guidance_kernels.dummy_plan(
                uav_m, np.asarray(assignment), target_m, target_vel_mps, target_heading_rad,
                prev_k, params, (centre, c, s, axes, threats.hard_reach_m), (sc, quad, lam),
                _OFFSETS,
            )  # fmt: skip
            if done:
                return DummyTargets(pos, vel, turn)
        pos = np.full((n_uav, 2), np.nan)
        vel = np.full((n_uav, 3), np.nan)
        prev = np.zeros(n_tgt) if prev_offset_rad is None else np.asarray(prev_offset_rad, float)
        offsets = prev.copy()
        assignment = np.asarray(assignment)
        fol = np.nonzero((assignment >= 0) & (assignment < n_tgt))[0]
        if fol.size == 0:
            return DummyTargets(pos, vel, offsets)
        fol = fol[np.argsort(assignment[fol], kind="stable")]  # grouped by target, UAV order
        tgt_f = assignment[fol]  # (F,) n(f)
        s_n = np.bincount(tgt_f, minlength=n_tgt)  # (N,) S_n
        start = np.cumsum(s_n) - s_n  # first follower of each target
        tgts = np.nonzero(s_n)[0]  # the targets with followers
        dpsi = np.where(s_n == 2, np.pi / 2.0, 2.0 * np.pi / np.maximum(s_n, 1))  # eq. 34
        slot = np.arange(fol.size) - start[tgt_f]  # i - 1 of eq. 32
        base = target_heading_rad[tgt_f] + self.psi0_rad + dpsi[tgt_f] * slot  # eq. 32
        if self.avoid_threats:
            rank = (np.cumsum(s_n > 0) - 1)[tgt_f]  # (F,) index of n(f) among ``tgts``
            offsets[tgts] = self._clear_offsets(
                base, tgt_f, rank, start[tgts], target_m, uav_m[fol, 2], threats, prev[tgts]
            )
        else:
            offsets[tgts] = 0.0
        pts = self._circle_points(target_m[tgt_f, :2], base + offsets[tgt_f])  # (F, 2)
        uav_f = uav_m[fol, :2]
        # which follower takes which point of its formation: least total distance, per target
        for size in sorted(set(s_n[tgts].tolist())):
            group = tgts[s_n[tgts] == size]
            rows = start[group][:, None] + np.arange(size)  # (G, size) followers of each target
            if size == 1:
                pos[fol[rows[:, 0]]] = pts[rows[:, 0]]
                continue
            dxy = uav_f[rows][:, :, None, :] - pts[rows][:, None, :, :]  # (G, follower, point, 2)
            dist = np.hypot(dxy[..., 0], dxy[..., 1])
            choice = _least_total_assignment(dist)  # (G, size) point of each follower
            pos[fol[rows]] = pts[start[group][:, None] + choice]
        vel[fol] = target_vel_mps[tgt_f]  # eq. 33
        return DummyTargets(pos, vel, offsets)

    def _clear_offsets(
        self,
        base: FloatArray,
        tgt_f: IntArray,
        rank: IntArray,
        first: IntArray,
        target_m: FloatArray,
        altitude_m: FloatArray,
        threats: ThreatMap,
        prev: FloatArray,
    ) -> FloatArray:
        """Smallest formation turn (rad) of each target with followers, clear of the threats.

        ``base`` (F,) are eq. 32's angles of the followers, ``tgt_f`` (F,) their targets and
        ``rank`` (F,) those targets' indices among the T targets with followers, ``first`` (T,)
        the first follower of each target with followers, ``altitude_m`` (F,)
        the followers' heights, ``prev`` (T,) the targets' previous turns. A turn is clear when
        no point of the turned formation is inside a hard threat grown by the margin, at the
        height of the target's lowest follower (which sees the widest hill sections), nor in a
        soft threat at G >= G_TH. A target that was not turned and is clear at turn 0 stays at
        0; the others take the smallest clear turn of ``_OFFSETS``, the previous one preferred.
        Usually turn 0 is checked first and only the targets that do not stay check every
        candidate; when a quarter or more of the formations are turned (and so check every
        candidate anyway), all targets are checked in one pass, which gives the same turns.
        """
        z_f = np.minimum.reduceat(altitude_m, first)[rank]  # (F,) its target's lowest follower
        if threats.n_hard and self.threat_margin_m != 0.0:
            # (target, hill) pairs whose grown ellipse can reach the standoff circle (exact)
            grown = threats.hard_reach_m + self.threat_margin_m  # (M1,)
            dc = threats.hard_center_m[None, :, :2] - target_m[tgt_f[first], None, :2]  # (T, M1, 2)
            near = np.hypot(dc[..., 0], dc[..., 1]) <= self.standoff_m + grown + 1.0  # (T, M1)
        else:
            near = np.zeros((first.size, 0), bool)
        turned = np.abs(prev) >= 1e-9  # (T,) these check every candidate turn in any case
        out = np.zeros(first.size)
        one_pass = 4 * np.count_nonzero(turned) >= first.size
        if one_pass:
            # many turned formations: every candidate for every target in one pass (turn 0 is
            # the first candidate, so the stay test below reads the same flags)
            redo = np.arange(first.size)
            sel = np.arange(tgt_f.size)
            sub_first = first
        else:
            # turn 0 first: a target clear there and not turned before keeps its formation
            at0 = self._blocked(base[None, :], tgt_f, z_f, near[rank], target_m, threats)
            bad0 = np.logical_or.reduceat(at0[0], first)  # (T,)
            stay = ~bad0 & ~turned
            if stay.all():
                return out
            # every candidate turn for the other targets' followers
            redo = np.nonzero(~stay)[0]
            sel = np.nonzero(~stay[rank])[0]  # their followers, still grouped by target
            sub_first = _group_starts(rank[sel])
        ang = base[sel][None, :] + _OFFSETS[:, None]  # (C, F')
        blocked = self._blocked(ang, tgt_f[sel], z_f[sel], near[rank[sel]], target_m, threats)
        bad = np.bitwise_or.reduceat(blocked, sub_first, axis=1)  # (C, T') bit flags
        change = np.abs(np.angle(np.exp(1j * (_OFFSETS[:, None] - prev[redo][None, :]))))
        score = (
            4.0 * (bad & 1 > 0)
            + 2.0 * (bad & 2 > 0)
            + (np.abs(_OFFSETS) / (2.0 * np.pi))[:, None]
            + change / (4.0 * np.pi)
        )
        best = _OFFSETS[np.argmin(score, axis=0)]
        if one_pass:  # the stay rule, from the turn-0 flags of the same pass
            best = np.where((bad[0] == 0) & ~turned, 0.0, best)
        out[redo] = best
        return out

    def _blocked(
        self,
        ang: FloatArray,
        tgt_f: IntArray,
        z_f: FloatArray,
        near: BoolArray,
        target_m: FloatArray,
        threats: ThreatMap,
    ) -> NDArray[np.int8]:
        """Threat flags (C, F) of the formation points at angles ``ang`` (C, F) about each
        follower's target: 1 inside a hard threat grown by the margin (at height ``z_f`` (F,);
        only the hills of ``near`` (F, M1) are looked at), 2 in a soft threat at G >= G_TH."""
        centre_f = target_m[tgt_f, :2]  # (F, 2)
        pts = self._circle_points(centre_f, ang)  # (C, F, 2)
        hard = np.zeros(ang.shape, bool)
        if threats.n_hard and self.threat_margin_m == 0.0:
            p3 = np.concatenate([pts, np.broadcast_to(z_f[None, :, None], ang.shape + (1,))], -1)
            hard = threats.inside_hard(p3, 0.0)  # F >= 0 of eq. 1 itself
        elif near.any():
            col, hill = np.nonzero(near)  # (follower, hill) pairs, by follower
            p3 = np.empty((ang.shape[0], col.size, 3))  # (C, K, 3) each pair's points
            p3[..., :2] = pts[:, col]
            p3[..., 2] = z_f[col]
            inside = threats.grown_f(p3, self.threat_margin_m, hill, paired=True) >= 0.0
            starts = _group_starts(col)
            hard[:, col[starts]] = np.logical_or.reduceat(inside, starts, axis=1)
        soft = threats.soft_at_least(pts, self.g_th, centre_f, self.standoff_m + 1.0)  # (C, F)
        out: NDArray[np.int8] = (hard + 2 * soft).astype(np.int8)
        return out

    def _circle_points(self, centre_m: FloatArray, ang: FloatArray) -> FloatArray:
        """centre + R_sf (cos ang, sin ang) (eq. 32): points (..., 2) for angles (...) about
        centres broadcast against them."""
        pts = np.empty(ang.shape + (2,))
        np.cos(ang, out=pts[..., 0])
        np.sin(ang, out=pts[..., 1])
        pts *= self.standoff_m
        pts += centre_m
        return pts


_PERMUTATIONS = {k: np.array(list(permutations(range(k))), np.intp) for k in (2, 3)}


def _group_starts(keys: IntArray) -> NDArray[np.intp]:
    """Index of the first entry of each run of equal values in ``keys`` (grouped, non-empty)."""
    new = np.empty(keys.size, bool)
    new[0] = True
    np.not_equal(keys[1:], keys[:-1], out=new[1:])
    return np.flatnonzero(new)


def _least_total_assignment(dist: FloatArray) -> NDArray[np.intp]:
    """For G square cost matrices (G, k, k), the column of each row in an assignment of least
    total cost, (G, k). Small k: every permutation at once; larger: scipy's solver per matrix."""
    n_grp, k = dist.shape[:2]
    perms = _PERMUTATIONS.get(k)
    if perms is not None:
        total = dist[:, np.arange(k), perms].sum(axis=-1)  # (G, k!)
        best: NDArray[np.intp] = perms[np.argmin(total, axis=1)]
        return best
    choice = np.empty((n_grp, k), np.intp)
    for g in range(n_grp):
        r, c = linear_sum_assignment(dist[g])
        choice[g, r] = c
    return choice
