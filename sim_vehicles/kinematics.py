"""Fleet kinematics: the paper's UAV model (eq. 5-9) behind a first-order-lag autopilot.

Frame: local ENU metres (x east, y north, z up); heading psi is the paper's (radians, CCW from
+x, wrapped to (-pi, pi]); speed is airspeed in m/s (no wind, so it is also ground speed).

Per UAV s, with commanded heading psi_c, speed V_c and altitude z_c (eq. 5):
    x' = V cos psi,  y' = V sin psi,  z' = u3,  psi' = u2,  V' = a
    u2 = clip(wrap(psi_c - psi) / tau_psi, w_min, w_max)               (eq. 8)
    a  = clip((V_c - V) / tau_V, a_min, a_max),  V in [V_min, V_max]     (eq. 6-7)
    u3 = clip(-K_z (z - z_c), -c_max, c_max)                           (eq. 9)
Integration uses a fixed internal substep h (default 0.05 s). Each lag is advanced with its
exact exponential solution over h and the increment is then clamped to the rate limit, so even
the paper's 0.01 s speed lag can neither overshoot nor go unstable. Position advances along the
exact circular arc of the substep's mean turn rate at its mean speed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.frames import wrap_pi
from gcs.kernel_config import enabled as kernels_enabled
from gcs.mission import UavSpec
from sim_vehicles import world_kernels

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class FleetKinematics:
    """S UAVs integrated together; all state is held in (S,) / (S, 3) numpy arrays."""

    def __init__(
        self,
        uavs: tuple[UavSpec, ...],
        substep_s: float = 0.05,
        loiter_turn_fraction: float = 0.8,
    ) -> None:
        """``loiter_turn_fraction``: loiter turn rate as a fraction of ``turn_rate_max``."""
        if substep_s <= 0.0:
            raise ValueError("substep_s must be positive")
        self.substep_s = float(substep_s)
        self.n = len(uavs)

        def col(attr: str) -> FloatArray:
            return np.array([float(getattr(u, attr)) for u in uavs], dtype=float)

        # limits (S,)
        self.speed_min_mps = col("speed_min_mps")
        self.speed_max_mps = col("speed_max_mps")
        self.accel_min_mps2 = col("accel_min_mps2")
        self.accel_max_mps2 = col("accel_max_mps2")
        self.turn_rate_min_radps = col("turn_rate_min_radps")
        self.turn_rate_max_radps = col("turn_rate_max_radps")
        self.climb_rate_max_mps = col("climb_rate_max_mps")
        self.altitude_gain_per_s = col("altitude_gain_per_s")
        self.heading_tau_s = col("heading_tau_s")
        self.speed_tau_s = col("speed_tau_s")
        self.loiter_rate_radps = loiter_turn_fraction * self.turn_rate_max_radps

        # state
        self.position_m: FloatArray = np.array([u.position_m for u in uavs], dtype=float).reshape(
            self.n, 3
        )
        self.heading_rad: FloatArray = np.asarray(wrap_pi(col("heading_rad")), dtype=float)
        self.speed_mps: FloatArray = np.clip(
            col("speed_mps"), self.speed_min_mps, self.speed_max_mps
        )
        self.distance_flown_m: FloatArray = np.zeros(self.n)
        self.turn_rate_radps: FloatArray = np.zeros(self.n)  # mean u2 of the last substep
        self.accel_mps2: FloatArray = np.zeros(self.n)  # mean V' of the last substep
        self.climb_rate_mps: FloatArray = np.zeros(self.n)  # mean u3 of the last substep
        self.time_s = 0.0

        # autopilot targets: hold the start state until commanded
        self.cmd_heading_rad, self.cmd_speed_mps, self.cmd_altitude_m, self.loitering = (
            start_guided_targets(self.heading_rad, self.speed_mps, self.position_m)
        )

    # ---- commands ------------------------------------------------------------------------------
    def set_commands(
        self,
        heading_rad: ArrayLike,
        speed_mps: ArrayLike,
        altitude_m: ArrayLike,
        mask: ArrayLike | None = None,
    ) -> None:
        """New autopilot targets (paper psi rad, airspeed m/s, ENU altitude m), each (S,).

        Where a value is NaN, or ``mask`` is False, the previous target is kept. A finite heading
        command ends a loiter. Speed commands are clipped to [speed_min, speed_max].
        """
        apply_guided_targets(self, heading_rad, speed_mps, altitude_m, mask)

    def loiter(self, mask: ArrayLike) -> None:
        """Make the masked UAVs circle where they are, as ArduPlane's GCS failsafe does.

        They turn left at ``loiter_turn_fraction * turn_rate_max`` holding the commanded speed
        and altitude, so the circle (radius V / rate) passes through the loiter-entry point,
        until a finite heading command arrives through :meth:`set_commands`.
        """
        self.loitering = with_loiter(self.loitering, mask)

    # ---- integration ---------------------------------------------------------------------------
    def step(self, dt_s: float, substeps: int | None = None) -> FloatArray:
        """Advance every UAV by ``dt_s`` seconds in ``substeps`` equal substeps; returns the
        (n_sub, S, 3) ENU positions at the end of each substep (for threat checks along the path).

        ``substeps=None`` picks ceil(dt / substep_s) so that each is at most ``substep_s``.

        The substep recurrence (see the module docstring) is solved in closed form over the whole
        step, vectorised over substeps x UAVs: a rate-limited lag first moves at its limit, then
        decays geometrically (:func:`_lag_increments`); positions are the cumulative sums of the
        substeps' arc chords. It gives the substep loop's numbers (:meth:`step_reference`, kept as
        the reference it is tested against) to floating-point rounding, at a fraction of the calls.
        """
        if dt_s <= 0.0:
            return np.empty((0, self.n, 3))
        n_sub = max(1, math.ceil(dt_s / self.substep_s - 1e-9)) if substeps is None else substeps
        h = dt_s / n_sub
        if kernels_enabled():  # the same arithmetic compiled (sim_vehicles.world_kernels)
            return self._step_compiled(dt_s, h, n_sub)
        k_psi = -np.expm1(-h / self.heading_tau_s)
        k_v = -np.expm1(-h / self.speed_tau_s)
        k_z = -np.expm1(-h * self.altitude_gain_per_s)
        e_psi = np.asarray(wrap_pi(self.cmd_heading_rad - self.heading_rad), dtype=float)
        dpsi = _lag_increments(
            e_psi, k_psi, self.turn_rate_min_radps * h, self.turn_rate_max_radps * h, n_sub
        )
        dpsi = np.where(self.loitering, self.loiter_rate_radps * h, dpsi)  # (n_sub, S)
        v0 = self.speed_mps
        dv = _lag_increments(
            self.cmd_speed_mps - v0, k_v, self.accel_min_mps2 * h, self.accel_max_mps2 * h, n_sub
        )
        z0 = self.position_m[:, 2]
        climb = self.climb_rate_max_mps * h
        dz = _lag_increments(self.cmd_altitude_m - z0, k_z, -climb, climb, n_sub)
        # speed and heading at the start and end of each substep
        v_end = np.clip(v0 + np.cumsum(dv, axis=0), self.speed_min_mps, self.speed_max_mps)
        v_start = np.vstack([v0[None, :], v_end[:-1]])
        psi_start = self.heading_rad + np.vstack([np.zeros((1, self.n)), np.cumsum(dpsi, 0)[:-1]])
        # position (eq. 5): chord of each substep's arc at mean speed and constant turn rate
        v_mean = 0.5 * (v_start + v_end)
        chord = v_mean * h * np.sinc(dpsi / (2.0 * math.pi))  # np.sinc(x) = sin(pi x)/(pi x)
        mid = psi_start + 0.5 * dpsi
        step_xyz = np.stack([chord * np.cos(mid), chord * np.sin(mid), dz], axis=-1)
        path = self.position_m + np.cumsum(step_xyz, axis=0)  # (n_sub, S, 3)
        self.position_m = path[-1].copy()
        self.heading_rad = np.asarray(wrap_pi(psi_start[-1] + dpsi[-1]), dtype=float)
        self.speed_mps = v_end[-1].copy()
        self.distance_flown_m = self.distance_flown_m + np.hypot(v_mean * h, dz).sum(axis=0)
        self.turn_rate_radps = dpsi[-1] / h
        self.accel_mps2 = (v_end[-1] - v_start[-1]) / h
        self.climb_rate_mps = dz[-1] / h
        self.time_s += dt_s
        return path

    def _step_compiled(self, dt_s: float, h: float, n_sub: int) -> FloatArray:
        """:meth:`step`'s closed form in one compiled loop (:func:`world_kernels.fleet_step`)."""
        path, hdg, spd, dist, turn, accel, climb = world_kernels.fleet_step(
            self.position_m,
            self.heading_rad,
            self.speed_mps,
            self.distance_flown_m,
            (self.cmd_heading_rad, self.cmd_speed_mps, self.cmd_altitude_m, self.loitering),
            self._kernel_limits,
            h,
            n_sub,
        )
        self.position_m = path[-1].copy()
        self.heading_rad, self.speed_mps, self.distance_flown_m = hdg, spd, dist
        self.turn_rate_radps, self.accel_mps2, self.climb_rate_mps = turn, accel, climb
        self.time_s += dt_s
        return path

    @property
    def _kernel_limits(self) -> tuple[FloatArray, ...]:
        return (
            self.loiter_rate_radps,
            self.heading_tau_s,
            self.speed_tau_s,
            self.altitude_gain_per_s,
            self.turn_rate_min_radps,
            self.turn_rate_max_radps,
            self.accel_min_mps2,
            self.accel_max_mps2,
            self.speed_min_mps,
            self.speed_max_mps,
            self.climb_rate_max_mps,
        )

    def step_reference(self, dt_s: float, substeps: int | None = None) -> None:
        """The substep-by-substep integration :meth:`step` solves in closed form (the reference
        for its tests, and the definition of the model)."""
        if dt_s <= 0.0:
            return
        n_sub = max(1, math.ceil(dt_s / self.substep_s - 1e-9)) if substeps is None else substeps
        h = dt_s / n_sub
        # exact decay factors of the three lags over one substep
        k_psi = -np.expm1(-h / self.heading_tau_s)
        k_v = -np.expm1(-h / self.speed_tau_s)
        k_z = -np.expm1(-h * self.altitude_gain_per_s)
        for _ in range(n_sub):
            # heading (eq. 8): lag to the command, or a constant loiter turn
            dpsi = np.clip(
                wrap_pi(self.cmd_heading_rad - self.heading_rad) * k_psi,
                self.turn_rate_min_radps * h,
                self.turn_rate_max_radps * h,
            )
            dpsi = np.where(self.loitering, self.loiter_rate_radps * h, dpsi)
            # speed (eq. 6-7)
            v0 = self.speed_mps
            dv = np.clip(
                (self.cmd_speed_mps - v0) * k_v, self.accel_min_mps2 * h, self.accel_max_mps2 * h
            )
            v1 = np.clip(v0 + dv, self.speed_min_mps, self.speed_max_mps)
            # altitude hold (eq. 9)
            z0 = self.position_m[:, 2]
            dz = np.clip(
                (self.cmd_altitude_m - z0) * k_z,
                -self.climb_rate_max_mps * h,
                self.climb_rate_max_mps * h,
            )
            # position (eq. 5): chord of the arc at mean speed and constant turn rate
            v_mean = 0.5 * (v0 + v1)
            chord = v_mean * h * np.sinc(dpsi / (2.0 * math.pi))  # np.sinc(x) = sin(pi x)/(pi x)
            mid = self.heading_rad + 0.5 * dpsi
            self.position_m = self.position_m + np.stack(
                [chord * np.cos(mid), chord * np.sin(mid), dz], axis=-1
            )
            self.heading_rad = np.asarray(wrap_pi(self.heading_rad + dpsi), dtype=float)
            self.speed_mps = v1
            self.distance_flown_m = self.distance_flown_m + np.hypot(v_mean * h, dz)
            self.turn_rate_radps = dpsi / h
            self.accel_mps2 = (v1 - v0) / h
            self.climb_rate_mps = dz / h
        self.time_s += dt_s

    @property
    def velocity_mps(self) -> FloatArray:
        """(S, 3) ENU velocity (horizontal from heading and speed, vertical from the last u3)."""
        return np.stack(
            [
                self.speed_mps * np.cos(self.heading_rad),
                self.speed_mps * np.sin(self.heading_rad),
                self.climb_rate_mps,
            ],
            axis=-1,
        )


def _lag_increments(
    e0: FloatArray, k: FloatArray, lo: FloatArray, hi: FloatArray, n: int
) -> FloatArray:
    """The n increments d_j of the rate-limited discrete lag e_{j+1} = e_j - d_j,
    d_j = clip(k e_j, lo, hi) (lo <= 0 <= hi, 0 < k <= 1), for S lags at once: (n, S).

    While k e_j is past a limit the lag moves at that limit, so e_j = e0 - j * limit for the
    first J = ceil((e0 - limit / k) / limit) substeps; from there on e_j = e_J (1 - k)^(j - J).
    """
    e0 = np.asarray(e0, dtype=float)
    rate = np.where(k * e0 > hi, hi, np.where(k * e0 < lo, lo, 0.0))  # the limit that binds
    with np.errstate(divide="ignore", invalid="ignore"):
        n_sat = np.where(rate != 0.0, np.ceil((e0 - rate / k) / rate), 0.0)
    n_sat = np.clip(n_sat, 0.0, float(n))
    j = np.arange(n, dtype=float)[:, None]  # (n, 1)
    e_free = e0 - n_sat * rate  # the error when the limit stops binding
    decay = np.power(1.0 - k, np.maximum(j - n_sat, 0.0))
    return np.where(j < n_sat, rate, k * e_free * decay)


def start_guided_targets(
    heading_rad: FloatArray, speed_mps: FloatArray, position_m: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
    """An airframe's GUIDED targets before any command: hold the start heading (paper psi rad),
    speed (m/s) and ENU altitude (m) of each UAV (S,), none loitering. Shared by every airframe;
    :func:`apply_guided_targets` then merges commands into them."""
    return (
        heading_rad.copy(),
        speed_mps.copy(),
        position_m[:, 2].copy(),
        np.zeros(heading_rad.shape[0], dtype=bool),
    )


def with_loiter(loitering: BoolArray, mask: ArrayLike) -> BoolArray:
    """``loitering`` (S,) with the masked UAVs added: they circle until a finite heading command
    (:func:`apply_guided_targets` ends a loiter)."""
    return loitering | np.broadcast_to(np.asarray(mask, dtype=bool), loitering.shape)


def apply_guided_targets(
    ap: Any,
    heading_rad: ArrayLike,
    speed_mps: ArrayLike,
    altitude_m: ArrayLike,
    mask: ArrayLike | None,
) -> BoolArray:
    """Merge new GUIDED targets into an airframe's ``cmd_heading_rad`` / ``cmd_speed_mps`` /
    ``cmd_altitude_m`` (paper psi rad, airspeed m/s, ENU altitude m; each (S,)): NaN or masked-out
    entries keep the previous target, speeds are clipped to the airframe's limits and a finite
    heading ends a loiter. Returns the mask of the UAVs that got a new heading. Shared by every
    airframe (kinematic, arduplane, jsbsim)."""
    n = ap.n
    m = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    m = _as_n(m, n)
    hdg = _as_n(np.asarray(heading_rad, dtype=float), n)
    spd = _as_n(np.asarray(speed_mps, dtype=float), n)
    alt = _as_n(np.asarray(altitude_m, dtype=float), n)
    if kernels_enabled():  # the same merge compiled (sim_vehicles.world_kernels)
        old = (ap.cmd_heading_rad, ap.cmd_speed_mps, ap.cmd_altitude_m, ap.loitering)
        h, v, z, loiter, use = world_kernels.guided_targets(
            m, (hdg, spd, alt), old, ap.speed_min_mps, ap.speed_max_mps
        )
        ap.cmd_heading_rad, ap.cmd_speed_mps, ap.cmd_altitude_m, ap.loitering = h, v, z, loiter
        return use
    use_h = m & np.isfinite(hdg)
    use_v = m & np.isfinite(spd)
    use_z = m & np.isfinite(alt)
    ap.cmd_heading_rad = np.where(use_h, wrap_pi(np.where(use_h, hdg, 0.0)), ap.cmd_heading_rad)
    ap.cmd_speed_mps = np.where(
        use_v,
        np.clip(np.where(use_v, spd, 0.0), ap.speed_min_mps, ap.speed_max_mps),
        ap.cmd_speed_mps,
    )
    ap.cmd_altitude_m = np.where(use_z, alt, ap.cmd_altitude_m)
    ap.loitering = ap.loitering & ~use_h
    return use_h


def _as_n(x: NDArray[Any], n: int) -> NDArray[Any]:
    """``np.broadcast_to(x, (n,))``, without its cost where x is already (n,)."""
    return x if x.shape == (n,) else np.broadcast_to(x, (n,))
