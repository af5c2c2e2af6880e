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
  ``heading_tau_s``, at least 2 s; omega_max its turn-rate limit), flown as the coordinated
  bank phi_c = atan(V omega / g) within ``bank_limit_deg``; the bank error sets a roll-rate
  demand (within ``roll_rate_max_degps``) that the ailerons fly, with a slow trim integrator
  that runs only within 6 deg of the demand (so the roll-in does not wind it up and overshoot
  the bank limit: the c172p's propeller rolls it left at full power);
* turn coordination: the rudder flies the body yaw rate of a level coordinated turn,
  r = g sin(phi) cos(theta) / V, and damps the sideslip beta (with an integrator), so the
  heading the autopilot reports stays on the air track (the wind triangle needs that);
* speed and height, TECS: the height error asks for a climb rate (``HEIGHT_GAIN``, within the
  mission's ``climb_rate_max_mps``), the speed error for an acceleration (``SPEED_GAIN``, within
  ``accel_max_mps2``); the throttle flies the specific total-energy rate g z' + V V' (feed-
  forward by the c172p's specific power per throttle, plus PI on the rate error) and the pitch
  the energy-balance rate g z' - V V' (feed-forward / (g V), plus PI, within
  ``pitch_limit_deg`` of the trim pitch, pulled up by the bank's load factor), flown by a PD
  loop on the elevator. V' is the airspeed's rate, filtered over ``VDOT_TAU_S``.

Measured (``tests/test_jsbsim_airframe.py``, 40 m/s): a 90-degree turn in about 9 s peaking at
about 46.5 deg of bank (limit 45), sideslip within 2.5 deg, height within 10 m.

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
from sim_vehicles.kinematics import apply_guided_targets, start_guided_targets, with_loiter

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

AIRCRAFT = "c172p"
ENVELOPE_MPS = AIRFRAME_SPEED_ENVELOPES_MPS["jsbsim"]
"""Airspeeds (m/s) this autopilot flies the ``c172p`` at (flaps up, level flight)."""

FT = 0.3048
G = 9.80665
ROLL_GAIN = 3.0  # roll-rate demand per bank error (1/s)
HEIGHT_GAIN = 0.15  # climb-rate demand per height error (1/s)
SPEED_GAIN = 0.25  # acceleration demand per speed error (1/s)
VDOT_TAU_S = 0.3  # filter of the airspeed rate the TECS loops damp with (s)
THRUST_POWER = 60.0  # specific power per unit of throttle about the trim (m^2/s^3), c172p


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class JsbsimAirframe:
    """S JSBSim aircraft behind the autopilot of the module docstring (the Airframe protocol)."""

    true_airspeed = True  # speed_mps is the true 3-D airspeed (climbs are not in V's heading)

    def __init__(
        self,
        uavs: tuple[UavSpec, ...],
        substep_s: float = 0.05,
        fdm_rate_hz: float = 60.0,
        bank_limit_deg: float = 45.0,
        pitch_limit_deg: float = 15.0,
        roll_rate_max_degps: float = 30.0,
        accel_max_mps2: float = 1.5,
    ) -> None:
        import jsbsim  # the optional dependency (pyproject extra "jsbsim")

        self.n = len(uavs)
        self.substep_s = float(substep_s)
        self.fdm_dt = 1.0 / float(fdm_rate_hz)
        self.bank_limit = math.radians(bank_limit_deg)
        self.pitch_limit = math.radians(pitch_limit_deg)
        self.roll_rate_max = math.radians(roll_rate_max_degps)
        self.accel_max_mps2 = float(accel_max_mps2)

        def col(attr: str) -> FloatArray:
            return np.array([float(getattr(u, attr)) for u in uavs], dtype=float)

        self.speed_min_mps = np.maximum(col("speed_min_mps"), ENVELOPE_MPS[0])
        self.speed_max_mps = np.minimum(col("speed_max_mps"), ENVELOPE_MPS[1])
        self.turn_max_radps = np.minimum(
            np.abs(col("turn_rate_min_radps")), col("turn_rate_max_radps")
        )
        self.heading_tau_s = np.maximum(col("heading_tau_s"), 2.0)
        self.climb_max_mps = float(np.min(col("climb_rate_max_mps")))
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
        self.roll_i = np.zeros(self.n)  # integrators of the roll-rate and sideslip loops
        self.yaw_i = np.zeros(self.n)
        self._vdot = np.zeros(self.n)  # airspeed rate, filtered (m/s^2)
        self.heading_rad: FloatArray = np.zeros(self.n)
        self.speed_mps: FloatArray = np.zeros(self.n)
        self._vel = np.zeros((self.n, 3))
        self._read()
        self.cmd_heading_rad, self.cmd_speed_mps, self.cmd_altitude_m, self.loitering = (
            start_guided_targets(
                self.heading_rad,
                np.clip(col("speed_mps"), self.speed_min_mps, self.speed_max_mps),
                self.position_m,
            )
        )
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
        self.loitering = with_loiter(self.loitering, mask)

    # ---- the autopilot and the FDM -------------------------------------------------------------
    def _control(self, h: float) -> None:
        for i, f in enumerate(self.fdms):
            v = max(float(self.speed_mps[i]), 10.0)
            w_max = float(self.turn_max_radps[i])
            phi, theta = float(f["attitude/phi-rad"]), float(f["attitude/theta-rad"])
            p, q, r = (
                f["velocities/p-rad_sec"],
                f["velocities/q-rad_sec"],
                f["velocities/r-rad_sec"],
            )
            # ---- lateral: heading -> turn rate -> coordinated bank -> roll rate -> ailerons
            if self.loitering[i]:
                omega = 0.8 * w_max
            else:
                err = math.remainder(self.cmd_heading_rad[i] - self.heading_rad[i], 2 * math.pi)
                omega = _clip(err / float(self.heading_tau_s[i]), -w_max, w_max)
            # paper psi' > 0 is a left turn: a negative (left-wing-down) JSBSim bank
            phi_c = _clip(-math.atan(v * omega / G), -self.bank_limit, self.bank_limit)
            p_c = _clip(ROLL_GAIN * (phi_c - phi), -self.roll_rate_max, self.roll_rate_max)
            if abs(phi_c - phi) < 0.1:  # the trim integrator, within 6 deg of the demand only
                self.roll_i[i] = _clip(self.roll_i[i] + 0.5 * (phi_c - phi) * h, -0.3, 0.3)
            f["fcs/aileron-cmd-norm"] = _clip(2.0 * (p_c - p) + self.roll_i[i], -1.0, 1.0)
            # rudder: turn coordination (body yaw rate of a level coordinated turn, g sin(phi) /
            # V) and a sideslip damper; positive rudder command yaws the c172p's nose left
            beta = float(f["aero/beta-rad"])
            r_c = G * math.sin(phi) * math.cos(theta) / v
            self.yaw_i[i] = _clip(self.yaw_i[i] + 2.0 * beta * h, -0.3, 0.3)
            f["fcs/rudder-cmd-norm"] = _clip(
                -1.5 * (r_c - r) - 3.0 * beta - self.yaw_i[i], -1.0, 1.0
            )
            # ---- longitudinal, TECS: the throttle flies the total energy rate, the pitch the
            # balance between height and speed; demands from the height and speed errors
            v_c = float(self.cmd_speed_mps[i])
            dz = float(self.cmd_altitude_m[i] - self.position_m[i, 2])
            zdot = float(self._vel[i, 2])
            vdot = float(self._vdot[i])
            zdot_d = _clip(HEIGHT_GAIN * dz, -self.climb_max_mps, self.climb_max_mps)
            vdot_d = _clip(SPEED_GAIN * (v_c - v), -self.accel_max_mps2, self.accel_max_mps2)
            ste_d, ste = G * zdot_d + v * vdot_d, G * zdot + v * vdot  # specific power, m^2/s^3
            seb_d, seb = G * zdot_d - v * vdot_d, G * zdot - v * vdot
            self.energy_i[i] = _clip(self.energy_i[i] + 2e-3 * (ste_d - ste) * h, -0.6, 0.6)
            thr = self.trim_throttle[i] + ste_d / THRUST_POWER + 6e-3 * (ste_d - ste)
            f["fcs/throttle-cmd-norm"] = _clip(thr + self.energy_i[i], 0.0, 1.0)
            lim = self.pitch_limit
            gv = G * v
            self.balance_i[i] = _clip(self.balance_i[i] + 0.4 * (seb_d - seb) / gv * h, -lim, lim)
            theta_c = self.trim_theta[i] + _clip(
                seb_d / gv + 1.0 * (seb_d - seb) / gv + self.balance_i[i], -lim, lim
            )
            # in a bank the lift must carry the weight: pull up by the load factor's share
            theta_c += (1.0 / max(math.cos(phi), 0.5) - 1.0) * 0.2
            # positive elevator is nose down
            f["fcs/elevator-cmd-norm"] = _clip(-4.0 * (theta_c - theta) + 1.5 * q, -1.0, 1.0)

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
                v_before, s_before = self._vel.copy(), self.speed_mps.copy()
                for f in self.fdms:
                    f.run()
                self._read()
                a = min(1.0, hk / VDOT_TAU_S)
                self._vdot += a * ((self.speed_mps - s_before) / hk - self._vdot)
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
