"""True target motion: each target follows its polyline at a piecewise-linear speed profile.

Frame: local ENU metres (x east, y north, z up), time in mission seconds, speeds in m/s.

For target n the speed v(t) is linear between the knots ``speed_times_s`` and held after the
last one (and before 0 the target waits at its first waypoint). The arc length travelled is the
exact integral of that profile: on the knot interval [t_k, t_k+1]
    s(t) = S_k + v_k tau + (v_k+1 - v_k) tau^2 / (2 (t_k+1 - t_k)),   tau = t - t_k,
with S_k the trapezoid sums of the earlier intervals. s is then mapped onto the polyline: modulo
the closed loop length when ``loop`` (the closing segment last -> first is part of the path), or
clamped at the end of the path (the target stops there, velocity 0) otherwise.

All N targets are evaluated together on padded arrays (no per-target Python loop per call).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gcs.kernel_config import enabled as kernels_enabled
from gcs.mission import TargetTruth
from gcs.types import TruthOverride
from sim_vehicles import world_kernels

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


class TargetMotion:
    """Positions (N, 3) and velocities (N, 3) of all targets at any time t >= 0."""

    def __init__(self, truth: tuple[TargetTruth, ...]) -> None:
        self.n = len(truth)
        n = self.n
        # ---- speed profiles, padded by holding the last speed at later fake knots ----
        t_max = max((len(np.atleast_1d(tr.speed_times_s)) for tr in truth), default=1)
        t_max = max(t_max, 2)  # at least one knot interval
        times = np.zeros((n, t_max))
        speeds = np.zeros((n, t_max))
        for i, tr in enumerate(truth):
            tk = np.atleast_1d(np.asarray(tr.speed_times_s, dtype=float))
            vk = np.atleast_1d(np.asarray(tr.speeds_mps, dtype=float))
            if tk.shape != vk.shape or tk.size == 0:
                raise ValueError(f"target {tr.name}: speed_times_s and speeds_mps must match")
            if np.any(np.diff(tk) <= 0.0):
                raise ValueError(f"target {tr.name}: speed_times_s must increase strictly")
            if np.any(vk < 0.0):
                raise ValueError(f"target {tr.name}: speeds must be >= 0")
            pad = t_max - tk.size
            times[i] = np.concatenate([tk, tk[-1] + np.arange(1, pad + 1, dtype=float)])
            speeds[i] = np.concatenate([vk, np.full(pad, vk[-1])])
        self._times = times  # (N, T)
        self._speeds = speeds  # (N, T)
        seg_dt = np.diff(times, axis=1)  # (N, T-1)
        self._slope = np.diff(speeds, axis=1) / np.where(seg_dt > 0.0, seg_dt, 1.0)  # (N, T-1)
        trap = 0.5 * (speeds[:, 1:] + speeds[:, :-1]) * seg_dt
        self._s_knot = np.concatenate([np.zeros((n, 1)), np.cumsum(trap, axis=1)], axis=1)

        # ---- polylines, padded with zero-length segments at the end ----
        paths: list[FloatArray] = []
        for tr in truth:
            w = np.asarray(tr.waypoints_m, dtype=float).reshape(-1, 2)
            if w.shape[0] == 0:
                raise ValueError(f"target {tr.name}: needs at least one waypoint")
            paths.append(np.vstack([w, w[:1]]) if tr.loop else w)
        k_max = max((p.shape[0] for p in paths), default=1)
        k_max = max(k_max, 2)  # at least one (maybe zero-length) segment
        verts = np.zeros((n, k_max, 2))
        for i, p in enumerate(paths):
            verts[i, : p.shape[0]] = p
            verts[i, p.shape[0] :] = p[-1]
        seg = np.diff(verts, axis=1)  # (N, K, 2)
        seg_len = np.linalg.norm(seg, axis=-1)  # (N, K)
        self._verts = verts
        self._recent: dict[float, tuple[FloatArray, FloatArray]] = {}  # t -> state (state())
        self._seg_len = seg_len
        self._seg_dir = seg / np.where(seg_len > 0.0, seg_len, 1.0)[..., None]
        self._cum = np.concatenate([np.zeros((n, 1)), np.cumsum(seg_len, axis=1)], axis=1)
        self.path_length_m: FloatArray = self._cum[:, -1].copy()  # (N,)
        self.loop: BoolArray = np.array([tr.loop for tr in truth], dtype=bool)
        self.altitude_m: FloatArray = np.array([tr.altitude_m for tr in truth], dtype=float)
        self._tables = tuple(
            np.ascontiguousarray(a)
            for a in (
                self._times,
                self._speeds,
                self._slope,
                self._s_knot,
                self.path_length_m,
                self.loop,
                self._seg_len,
                self._cum,
                self._verts,
                self._seg_dir,
                self.altitude_m,
            )
        )

    # ---- speed profile -------------------------------------------------------------------------
    def _knot(self, t: float) -> tuple[IntArray, FloatArray]:
        """Index k of the knot interval holding t (clamped to the last) and tau = t - t_k."""
        k = np.sum(self._times <= t, axis=1) - 1  # (N,)
        k = np.clip(k, 0, self._times.shape[1] - 1)
        tau = t - self._times[np.arange(self.n), k]
        return k.astype(np.int64), tau

    def profile_speed(self, t: float) -> FloatArray:
        """(N,) speed of the profile at t (m/s), ignoring whether the path has ended."""
        t = max(float(t), 0.0)
        k, tau = self._knot(t)
        rows = np.arange(self.n)
        last = k >= self._times.shape[1] - 1
        slope = np.where(last, 0.0, self._slope[rows, np.minimum(k, self._slope.shape[1] - 1)])
        return self._speeds[rows, k] + slope * tau

    def arc_length(self, t: float) -> FloatArray:
        """(N,) distance travelled along the path by time t (m): the integral of the profile."""
        t = max(float(t), 0.0)
        k, tau = self._knot(t)
        rows = np.arange(self.n)
        last = k >= self._times.shape[1] - 1
        slope = np.where(last, 0.0, self._slope[rows, np.minimum(k, self._slope.shape[1] - 1)])
        return self._s_knot[rows, k] + self._speeds[rows, k] * tau + 0.5 * slope * tau**2

    # ---- path ----------------------------------------------------------------------------------
    def _on_path(self, s: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Point (N, 2), unit tangent (N, 2) and 'stopped at the end' (N,) for arc lengths s."""
        total = self.path_length_m
        looped = np.where(total > 0.0, np.mod(s, np.where(total > 0.0, total, 1.0)), 0.0)
        s_eff = np.where(self.loop, looped, np.minimum(s, total))
        ended = ~self.loop & (s >= total)
        n_seg = self._seg_len.shape[1]
        i = np.clip(np.sum(self._cum[:, 1:] < s_eff[:, None], axis=1), 0, n_seg - 1)
        rows = np.arange(self.n)
        length = self._seg_len[rows, i]
        frac = np.where(
            length > 0.0, (s_eff - self._cum[rows, i]) / np.where(length > 0.0, length, 1.0), 0.0
        )
        frac = np.clip(frac, 0.0, 1.0)
        p0 = self._verts[rows, i]
        point = p0 + frac[:, None] * (self._verts[rows, i + 1] - p0)
        return point, self._seg_dir[rows, i], ended

    def state(self, t: float) -> tuple[FloatArray, FloatArray]:
        """True (position (N, 3), velocity (N, 3)) at time t (s); ENU metres and m/s.

        The motion is fixed, so the states of the last few times asked are kept (a step asks
        for the same time several times: scan, log, truth) and handed out as copies."""
        key = float(t)
        hit = self._recent.get(key)
        if hit is None:
            hit = self._state(key)
            if len(self._recent) >= 4:
                self._recent.pop(next(iter(self._recent)))
            self._recent[key] = hit
        return hit[0].copy(), hit[1].copy()

    def _state(self, t: float) -> tuple[FloatArray, FloatArray]:
        if kernels_enabled():  # the same arithmetic compiled (sim_vehicles.world_kernels)
            return world_kernels.target_state(t, self._tables)
        return self._state_reference(t)

    def _state_reference(self, t: float) -> tuple[FloatArray, FloatArray]:
        """:meth:`_state` in numpy (the reference the kernel is tested against)."""
        point, tangent, ended = self._on_path(self.arc_length(t))
        speed = np.where(ended, 0.0, self.profile_speed(t)) if t >= 0.0 else np.zeros(self.n)
        pos = np.column_stack([point, self.altitude_m])
        vel = np.column_stack([tangent * speed[:, None], np.zeros(self.n)])
        return pos, vel

    def position(self, t: float) -> FloatArray:
        """(N, 3) true ENU position at t (m)."""
        return self.state(t)[0]

    def velocity(self, t: float) -> FloatArray:
        """(N, 3) true ENU velocity at t (m/s); 0 once a non-looping target has arrived."""
        return self.state(t)[1]

    def truth_override(self, t_k: float, dt_s: float) -> TruthOverride:
        """The "true trajectories" mode input: positions at t_k, state at t_{k+1} = t_k + dt."""
        p_k = self.position(t_k)
        p_next, v_next = self.state(t_k + dt_s)
        return TruthOverride(position_m=p_k, next_position_m=p_next, next_velocity_mps=v_next)
