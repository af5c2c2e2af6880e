"""The ``jsbsim`` airframe: each emulated UAV flown by JSBSim through a small autopilot of ours.

Aircraft: JSBSim's shipped ``c172p`` (Cessna 172P). Of the aircraft the ``jsbsim`` package
ships, it is the one whose envelope covers most of a 20-50 m/s UAV's: it trims from about 26 m/s
(flaps up, near the stall) to beyond 50 m/s in level flight, and it is JSBSim's best-validated
model. (The J3 Cub stalls lower but cannot reach 50 m/s level; the jets, gliders and airliners
are far outside.) :data:`ENVELOPE_MPS` is what this autopilot flies it at; ``standoff-gcs check
--airframe jsbsim`` says when a mission's speed limits do not fit it.

Autopilot (per UAV, at the FDM's 60 Hz; angles in JSBSim's convention: bank positive right wing
down, compass heading):

* heading: turn rate omega = clip(wrap(psi_c - psi) / tau, +-omega_max) (tau = the mission's
  ``heading_tau_s``, at least 3 s; omega_max its turn-rate limit), flown as the coordinated
  bank phi_c = atan(V omega / g) within ``bank_limit_deg``, by a PD loop on the ailerons;
* speed and height, TECS-like: the throttle follows the specific total-energy error
  g (z_c - z) + (V_c^2 - V^2) / 2 (PI, with the energy rate as damping), the pitch demand the
  energy-balance error g (z_c - z) - (V_c^2 - V^2) / 2 (within ``pitch_limit_deg`` of the trim
  pitch), flown by a PD loop on the elevator; both with integrators (the trim is that of the
  start speed).

Wind: the FDM flies in still air and the world carries it with the air mass
(:meth:`sim_vehicles.world.World._fly`): for a uniform wind that is the same motion, since the
dynamics relative to the air do not depend on a steady wind; gusts enter only as the air mass's
displacement. Position is integrated in the mission's ENU frame from the FDM's air velocity.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.frames import wrap_pi
from gcs.mission import AIRFRAME_SPEED_ENVELOPES_MPS, UavSpec
from sim_vehicles.kinematics import apply_guided_targets

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

AIRCRAFT = "c172p"
ENVELOPE_MPS = AIRFRAME_SPEED_ENVELOPES_MPS["jsbsim"]
"""Airspeeds (m/s) this autopilot flies the ``c172p`` at (flaps up, level flight)."""

FT = 0.3048
G = 9.80665


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class JsbsimAirframe:
    """S JSBSim aircraft behind the autopilot of the module docstring (the Airframe protocol)."""

    def __init__(
        self,
        uavs: tuple[UavSpec, ...],
        substep_s: float = 0.05,
        fdm_rate_hz: float = 60.0,
        bank_limit_deg: float = 45.0,
        pitch_limit_deg: float = 15.0,
    ) -> None:
        import jsbsim  # the optional dependency (pyproject extra "jsbsim")

        self.n = len(uavs)
        self.substep_s = float(substep_s)
        self.fdm_dt = 1.0 / float(fdm_rate_hz)
        self.bank_limit = math.radians(bank_limit_deg)
        self.pitch_limit = math.radians(pitch_limit_deg)

        def col(attr: str) -> FloatArray:
            return np.array([float(getattr(u, attr)) for u in uavs], dtype=float)

        self.speed_min_mps = np.maximum(col("speed_min_mps"), ENVELOPE_MPS[0])
        self.speed_max_mps = np.minimum(col("speed_max_mps"), ENVELOPE_MPS[1])
        self.turn_max_radps = np.minimum(
            np.abs(col("turn_rate_min_radps")), col("turn_rate_max_radps")
        )
        self.heading_tau_s = np.maximum(col("heading_tau_s"), 3.0)
        self.position_m: FloatArray = np.array([u.position_m for u in uavs], float).reshape(
            self.n, 3
        )
        self.fdms = []
        for i, u in enumerate(uavs):
            fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            fdm.load_model(AIRCRAFT)
            fdm["ic/h-sl-ft"] = max(self.position_m[i, 2], 100.0) / FT
            fdm["ic/vt-fps"] = float(np.clip(u.speed_mps, *ENVELOPE_MPS)) / FT
            fdm["ic/psi-true-deg"] = (90.0 - math.degrees(u.heading_rad)) % 360.0
            fdm.set_dt(self.fdm_dt)
            fdm.run_ic()
            fdm["propulsion/set-running"] = -1
            fdm["simulation/do_simple_trim"] = 1
            self.fdms.append(fdm)
        self.trim_theta = np.array([f["attitude/theta-rad"] for f in self.fdms])
        self.trim_throttle = np.array([f["fcs/throttle-cmd-norm"] for f in self.fdms])
        self.energy_i = np.zeros(self.n)  # integrators of the energy and the balance loops
        self.balance_i = np.zeros(self.n)
        self.heading_rad: FloatArray = np.zeros(self.n)
        self.speed_mps: FloatArray = np.zeros(self.n)
        self._vel = np.zeros((self.n, 3))
        self._read()
        self.cmd_heading_rad: FloatArray = self.heading_rad.copy()
        self.cmd_speed_mps: FloatArray = np.clip(
            col("speed_mps"), self.speed_min_mps, self.speed_max_mps
        )
        self.cmd_altitude_m: FloatArray = self.position_m[:, 2].copy()
        self.loitering: BoolArray = np.zeros(self.n, bool)
        self.distance_flown_m: FloatArray = np.zeros(self.n)
        self.turn_rate_radps: FloatArray = np.zeros(self.n)
        self.accel_mps2: FloatArray = np.zeros(self.n)
        self.climb_rate_mps: FloatArray = np.zeros(self.n)
        self.time_s = 0.0

    def _read(self) -> None:
        for i, f in enumerate(self.fdms):
            self.heading_rad[i] = math.pi / 2.0 - f["attitude/psi-rad"]
            self.speed_mps[i] = f["velocities/vtrue-fps"] * FT
            self._vel[i] = (
                f["velocities/v-east-fps"] * FT,
                f["velocities/v-north-fps"] * FT,
                -f["velocities/v-down-fps"] * FT,
            )
        self.heading_rad = np.asarray(wrap_pi(self.heading_rad), float)

    # ---- commands (as the other airframes) -----------------------------------------------------
    def set_commands(
        self,
        heading_rad: ArrayLike,
        speed_mps: ArrayLike,
        altitude_m: ArrayLike,
        mask: ArrayLike | None = None,
    ) -> None:
        """New targets (NaN or masked out: keep); a heading ends a loiter; speeds clipped to
        the mission's limits within :data:`ENVELOPE_MPS`."""
        apply_guided_targets(self, heading_rad, speed_mps, altitude_m, mask)

    def loiter(self, mask: ArrayLike) -> None:
        """Masked UAVs circle left at 0.8 of the turn-rate limit until a heading target."""
        self.loitering = self.loitering | np.broadcast_to(np.asarray(mask, bool), (self.n,))

    # ---- the autopilot and the FDM -------------------------------------------------------------
    def _control(self, h: float) -> None:
        for i, f in enumerate(self.fdms):
            v = max(float(self.speed_mps[i]), 10.0)
            w_max = float(self.turn_max_radps[i])
            if self.loitering[i]:
                omega = 0.8 * w_max
            else:
                err = math.remainder(self.cmd_heading_rad[i] - self.heading_rad[i], 2 * math.pi)
                omega = _clip(err / float(self.heading_tau_s[i]), -w_max, w_max)
            # paper psi' > 0 is a left turn: a negative (left-wing-down) JSBSim bank
            phi_c = _clip(-math.atan(v * omega / G), -self.bank_limit, self.bank_limit)
            phi, p = f["attitude/phi-rad"], f["velocities/p-rad_sec"]
            f["fcs/aileron-cmd-norm"] = _clip(4.0 * (phi_c - phi) - 0.5 * p, -1.0, 1.0)
            # TECS-like: throttle on the total energy, pitch on the balance
            v_c = float(self.cmd_speed_mps[i])
            dz = float(self.cmd_altitude_m[i] - self.position_m[i, 2])
            zdot = float(self._vel[i, 2])
            vdot = float(f["accelerations/udot-ft_sec2"]) * FT
            e_pot, e_kin = G * dz, 0.5 * (v_c * v_c - v * v)
            e_rate = G * zdot + v * vdot
            self.energy_i[i] = _clip(self.energy_i[i] + 4e-4 * (e_pot + e_kin) * h, -0.5, 0.5)
            thr = self.trim_throttle[i] + 2e-3 * (e_pot + e_kin) - 0.02 * e_rate + self.energy_i[i]
            f["fcs/throttle-cmd-norm"] = _clip(thr, 0.0, 1.0)
            b_rate = G * zdot - v * vdot
            lim = self.pitch_limit
            self.balance_i[i] = _clip(self.balance_i[i] + 1e-4 * (e_pot - e_kin) * h, -lim, lim)
            theta_c = self.trim_theta[i] + _clip(
                5e-4 * (e_pot - e_kin) - 4e-3 * b_rate + self.balance_i[i], -lim, lim
            )
            theta_c /= max(math.cos(phi), 0.5)
            theta, q = f["attitude/theta-rad"], f["velocities/q-rad_sec"]
            # positive elevator is nose down
            f["fcs/elevator-cmd-norm"] = _clip(-5.0 * (theta_c - theta) + 1.0 * q, -1.0, 1.0)

    def step(self, dt_s: float, substeps: int | None = None) -> FloatArray:
        """Advance by ``dt_s`` in equal substeps (None: of at most ``substep_s``), the FDM at its
        own rate inside each; returns the (n_sub, S, 3) positions at the substeps' ends."""
        if dt_s <= 0.0:
            return np.empty((0, self.n, 3))
        n_sub = max(1, math.ceil(dt_s / self.substep_s - 1e-9)) if substeps is None else substeps
        h = dt_s / n_sub
        k = max(1, round(h / self.fdm_dt))
        hk = h / k
        for f in self.fdms:
            f.set_dt(hk)
        path = np.empty((n_sub, self.n, 3))
        for j in range(n_sub):
            psi0, v0 = self.heading_rad.copy(), self.speed_mps.copy()
            for _ in range(k):
                self._control(hk)
                v_before = self._vel.copy()
                for f in self.fdms:
                    f.run()
                self._read()
                d = 0.5 * (v_before + self._vel) * hk
                self.position_m = self.position_m + d
                self.distance_flown_m = self.distance_flown_m + np.linalg.norm(d, axis=1)
            path[j] = self.position_m
            self.turn_rate_radps = np.asarray(wrap_pi(self.heading_rad - psi0), float) / h
            self.accel_mps2 = (self.speed_mps - v0) / h
            self.climb_rate_mps = self._vel[:, 2].copy()
        self.time_s += dt_s
        return path

    @property
    def velocity_mps(self) -> FloatArray:
        """(S, 3) ENU velocity relative to the air."""
        return self._vel.copy()
