"""Airframes of the emulated fleet: how S UAVs respond to heading, speed and altitude targets.

Frame: local ENU metres (x east, y north, z up); heading psi is the paper's (radians, CCW from
+x, wrapped to (-pi, pi]); speed is airspeed in m/s (no wind, so it is also ground speed).

:class:`Airframe` is the small interface the world, the emulated autopilot and the fleet use
(``set_commands``, ``loiter``, ``step`` and the state arrays). Two satisfy it:

* ``kinematic`` (:class:`~sim_vehicles.kinematics.FleetKinematics`): the paper's model, eq. 5-9,
  behind first-order lags with the mission's ``heading_tau_s`` and ``speed_tau_s``.
* ``arduplane`` (:class:`ArduPlaneAirframe`): what an ArduPlane 4.x aircraft does in GUIDED with
  MAV_CMD_GUIDED_CHANGE_HEADING / _SPEED / _ALTITUDE, from ArduPlane's documented defaults (see
  :class:`ArduPlaneParams`): bank-to-turn with a roll limit and a roll lag, a PID heading loop
  (proportional only by default) whose integrator is reset at every heading command, and
  TECS-like speed and height responses whose rate limits come from the energy-rate limits.

* ``jsbsim`` (:class:`sim_vehicles.jsbsim_airframe.JsbsimAirframe`): JSBSim's c172p behind a
  small autopilot of ours (heading, TECS-like speed and height; bank and pitch limits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.frames import wrap_pi
from gcs.link.codec import DEFAULT_HEADING_ACCEL_MSS, GRAVITY_MSS
from gcs.mission import UavSpec
from sim_vehicles.kinematics import (
    FleetKinematics,
    apply_guided_targets,
    start_guided_targets,
    with_loiter,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

AIRFRAMES = ("kinematic", "arduplane", "jsbsim")
"""Names accepted by ``--airframe`` and :func:`make_airframe`."""


class Airframe(Protocol):
    """What the world, the emulated autopilot and the fleet need from S simulated airframes.

    State arrays are (S,) or (S, 3), SI units, ENU frame, paper headings; ``*_radps`` /
    ``accel_mps2`` / ``climb_rate_mps`` are the mean rates over the last integration substep.
    """

    n: int
    substep_s: float  # longest integration substep (s)
    time_s: float
    position_m: FloatArray  # (S, 3) ENU m
    heading_rad: FloatArray  # (S,) paper psi
    speed_mps: FloatArray  # (S,) airspeed
    distance_flown_m: FloatArray  # (S,)
    turn_rate_radps: FloatArray  # (S,) psi'
    accel_mps2: FloatArray  # (S,) V'
    climb_rate_mps: FloatArray  # (S,) z'
    cmd_heading_rad: FloatArray  # (S,) current autopilot targets
    cmd_speed_mps: FloatArray
    cmd_altitude_m: FloatArray
    loitering: BoolArray

    def set_commands(
        self,
        heading_rad: ArrayLike,
        speed_mps: ArrayLike,
        altitude_m: ArrayLike,
        mask: ArrayLike | None = None,
    ) -> None:
        """New targets (NaN or masked out: keep the previous one); a heading ends a loiter."""

    def loiter(self, mask: ArrayLike) -> None:
        """Make the masked UAVs circle where they are until their next heading target."""

    def step(self, dt_s: float, substeps: int | None = None) -> FloatArray:
        """Advance every UAV by ``dt_s`` seconds in ``substeps`` equal substeps (None: each at
        most ``substep_s``); returns the (n_sub, S, 3) ENU positions at the end of each."""

    @property
    def velocity_mps(self) -> FloatArray:
        """(S, 3) ENU velocity."""
        ...


@dataclass(frozen=True)
class ArduPlaneParams:
    """ArduPlane 4.x parameters the ``arduplane`` airframe flies with (defaults = ArduPlane's).

    * ``roll_limit_deg``: ROLL_LIMIT_DEG (45 deg).
    * ``guided_p`` / ``guided_i`` / ``guided_imax``: GUID_P, GUID_I, GUID_IMAX of the GUIDED
      heading PID ``g2.guidedHeading`` (AC_PID defaults 5000, 0, 10: centidegrees of bank per
      radian of heading error; GUID_D = GUID_FF = 0). The bank demand is
      ``P * wrap(psi_c - psi) + I``, limited to min(ROLL_LIMIT_DEG, atan(param3 / g)), and
      the integrator is reset when a MAV_CMD_GUIDED_CHANGE_HEADING arrives
      (``guidedHeading.reset_I()`` in GCS_Mavlink.cpp).
    * ``heading_accel_mss``: param3 of CHANGE_HEADING, the lateral acceleration limit the ground
      station sends (gcs.link.codec.DEFAULT_HEADING_ACCEL_MSS, a 45 deg bank).
    * ``roll_tau_s``: RLL2SRV_TCONST (0.5 s), the roll attitude loop's time constant: the bank
      follows the demand as a first-order lag (RLL_RATE_MAX = 0: no roll-rate limit).
    * Coordinated turn: psi' = g tan(phi) / V.
    * ``tecs_time_const_s``: TECS_TIME_CONST (5 s), the time constant of TECS's energy loops: a
      speed or height error left after the rate-limited demand decays with it.
    * ``tecs_climb_max_mps``: TECS_CLMB_MAX (5 m/s), ``tecs_sink_min_mps``: TECS_SINK_MIN
      (2 m/s), ``tecs_sink_max_mps``: TECS_SINK_MAX (5 m/s). TECS rate-limits the airspeed
      demand to 0.5 STEdot_max / V = 0.5 g TECS_CLMB_MAX / V when speeding up and
      0.5 STEdot_min / V = 0.5 g TECS_SINK_MIN / V when slowing down (AP_TECS
      ``_update_speed_demand``), and the height demand to TECS_CLMB_MAX up, TECS_SINK_MAX down;
      the aircraft follows the rate-limited demand (TECS feeds its rate forward) plus the lag.
    * AIRSPEED_MIN / AIRSPEED_MAX: the mission's ``speed_min`` / ``speed_max`` of each UAV.
    * ``loiter_radius_m``: WP_LOITER_RAD (60 m): a loiter (failsafe, other modes) is a left
      circle of that radius, flown at no more than the roll limit.
    """

    roll_limit_deg: float = 45.0
    guided_p: float = 5000.0
    guided_i: float = 0.0
    guided_imax: float = 10.0
    heading_accel_mss: float = DEFAULT_HEADING_ACCEL_MSS
    roll_tau_s: float = 0.5
    tecs_time_const_s: float = 5.0
    tecs_climb_max_mps: float = 5.0
    tecs_sink_min_mps: float = 2.0
    tecs_sink_max_mps: float = 5.0
    loiter_radius_m: float = 60.0

    @property
    def bank_limit_rad(self) -> float:
        """min(ROLL_LIMIT_DEG, atan(param3 / g)) in radians."""
        return min(
            math.radians(self.roll_limit_deg), math.atan(self.heading_accel_mss / GRAVITY_MSS)
        )


class ArduPlaneAirframe:
    """S aircraft flying like ArduPlane in GUIDED (see :class:`ArduPlaneParams`), vectorised.

    State beyond the kinematic one: bank angle ``roll_rad`` (positive = left turn, psi' > 0),
    the heading PID's integrator (centidegrees), and TECS's rate-limited speed and height
    demands. Each lag is advanced with its exact exponential over a substep h (default 0.05 s;
    ArduPlane runs these loops at 50 Hz), position along the substep's arc.
    """

    def __init__(
        self,
        uavs: tuple[UavSpec, ...],
        substep_s: float = 0.05,
        params: ArduPlaneParams | None = None,
    ) -> None:
        if substep_s <= 0.0:
            raise ValueError("substep_s must be positive")
        self.params = params or ArduPlaneParams()
        self.substep_s = float(substep_s)
        self.n = len(uavs)

        def col(attr: str) -> FloatArray:
            return np.array([float(getattr(u, attr)) for u in uavs], dtype=float)

        self.speed_min_mps = col("speed_min_mps")  # AIRSPEED_MIN
        self.speed_max_mps = col("speed_max_mps")  # AIRSPEED_MAX
        self.position_m: FloatArray = np.array([u.position_m for u in uavs], dtype=float).reshape(
            self.n, 3
        )
        self.heading_rad: FloatArray = np.asarray(wrap_pi(col("heading_rad")), dtype=float)
        self.speed_mps: FloatArray = np.clip(
            col("speed_mps"), self.speed_min_mps, self.speed_max_mps
        )
        self.roll_rad: FloatArray = np.zeros(self.n)
        self.heading_integrator_cd: FloatArray = np.zeros(self.n)
        self.speed_demand_mps: FloatArray = self.speed_mps.copy()  # TECS _TAS_dem_adj
        self.height_demand_m: FloatArray = self.position_m[:, 2].copy()  # TECS _hgt_dem_adj
        self.distance_flown_m: FloatArray = np.zeros(self.n)
        self.turn_rate_radps: FloatArray = np.zeros(self.n)
        self.accel_mps2: FloatArray = np.zeros(self.n)
        self.climb_rate_mps: FloatArray = np.zeros(self.n)
        self.time_s = 0.0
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
        """New GUIDED targets (paper psi rad, airspeed m/s, ENU altitude m), each (S,).

        NaN or masked-out entries keep the previous target. A finite heading is a new
        CHANGE_HEADING: it resets the heading PID's integrator and ends a loiter. Speeds are
        clipped to AIRSPEED_MIN..AIRSPEED_MAX.
        """
        use_h = apply_guided_targets(self, heading_rad, speed_mps, altitude_m, mask)
        self.heading_integrator_cd = np.where(use_h, 0.0, self.heading_integrator_cd)

    def loiter(self, mask: ArrayLike) -> None:
        """Masked UAVs circle left (WP_LOITER_RAD, within the roll limit) until a heading."""
        self.loitering = with_loiter(self.loitering, mask)

    # ---- integration ---------------------------------------------------------------------------
    def step(self, dt_s: float, substeps: int | None = None) -> FloatArray:
        """Advance every UAV by ``dt_s`` seconds in equal substeps of at most ``substep_s``
        (or ``substeps`` of them); returns the (n_sub, S, 3) positions at each substep's end."""
        if dt_s <= 0.0:
            return np.empty((0, self.n, 3))
        n_sub = max(1, math.ceil(dt_s / self.substep_s - 1e-9)) if substeps is None else substeps
        h = dt_s / n_sub
        pr = self.params
        g = GRAVITY_MSS
        bank_max = pr.bank_limit_rad
        k_roll = -math.expm1(-h / pr.roll_tau_s)
        k_tecs = -math.expm1(-h / pr.tecs_time_const_s)
        p_gain = math.radians(pr.guided_p / 100.0)  # cd/rad -> rad of bank per rad of error
        path = np.empty((n_sub, self.n, 3))
        for j in range(n_sub):
            v0 = self.speed_mps
            # lateral: GUIDED heading PID -> bank demand -> roll lag -> coordinated turn
            err = np.asarray(wrap_pi(self.cmd_heading_rad - self.heading_rad), dtype=float)
            self.heading_integrator_cd = np.clip(
                self.heading_integrator_cd + pr.guided_i * err * h,
                -pr.guided_imax,
                pr.guided_imax,
            )
            bank_cmd = p_gain * err + np.radians(self.heading_integrator_cd / 100.0)
            loiter_bank = np.arctan(v0 * v0 / (g * pr.loiter_radius_m))
            bank_cmd = np.where(self.loitering, loiter_bank, bank_cmd)
            bank_cmd = np.clip(bank_cmd, -bank_max, bank_max)
            roll0 = self.roll_rad
            roll1 = roll0 + (bank_cmd - roll0) * k_roll
            # speed (TECS): rate-limited airspeed demand, followed with the energy loop's lag
            v_target = np.clip(self.cmd_speed_mps, self.speed_min_mps, self.speed_max_mps)
            up = 0.5 * g * pr.tecs_climb_max_mps / np.maximum(v0, 1.0)
            down = 0.5 * g * pr.tecs_sink_min_mps / np.maximum(v0, 1.0)
            dem0 = self.speed_demand_mps
            dem1 = dem0 + np.clip(v_target - dem0, -down * h, up * h)
            v1 = v0 + (dem1 - dem0) + (dem1 - (v0 + dem1 - dem0)) * k_tecs
            v1 = np.clip(v1, self.speed_min_mps, self.speed_max_mps)
            # height (TECS): rate-limited height demand, followed with the same lag
            z0 = self.position_m[:, 2]
            hd0 = self.height_demand_m
            hd1 = hd0 + np.clip(
                self.cmd_altitude_m - hd0, -pr.tecs_sink_max_mps * h, pr.tecs_climb_max_mps * h
            )
            z1 = z0 + (hd1 - hd0) + (hd1 - (z0 + hd1 - hd0)) * k_tecs
            dz = np.clip(z1 - z0, -pr.tecs_sink_max_mps * h, pr.tecs_climb_max_mps * h)
            # turn at the substep's mean bank and speed, position along that arc (eq. 5)
            v_mean = 0.5 * (v0 + v1)
            w = g * np.tan(0.5 * (roll0 + roll1)) / np.maximum(v_mean, 1.0)
            dpsi = w * h
            chord = v_mean * h * np.sinc(dpsi / (2.0 * math.pi))
            mid = self.heading_rad + 0.5 * dpsi
            self.position_m = self.position_m + np.stack(
                [chord * np.cos(mid), chord * np.sin(mid), dz], axis=-1
            )
            self.heading_rad = np.asarray(wrap_pi(self.heading_rad + dpsi), dtype=float)
            self.roll_rad = roll1
            self.speed_mps = v1
            self.speed_demand_mps = dem1
            self.height_demand_m = hd1
            self.distance_flown_m = self.distance_flown_m + np.hypot(v_mean * h, dz)
            self.turn_rate_radps = w
            self.accel_mps2 = (v1 - v0) / h
            self.climb_rate_mps = dz / h
            path[j] = self.position_m
        self.time_s += dt_s
        return path

    @property
    def velocity_mps(self) -> FloatArray:
        """(S, 3) ENU velocity (horizontal from heading and speed, vertical from the last z')."""
        return np.stack(
            [
                self.speed_mps * np.cos(self.heading_rad),
                self.speed_mps * np.sin(self.heading_rad),
                self.climb_rate_mps,
            ],
            axis=-1,
        )


ARDUPLANE_ENVELOPE = ArduPlaneParams(guided_p=50000.0, roll_tau_s=0.05, tecs_time_const_s=0.05)
"""ArduPlane's envelope with near-ideal loops: the same roll limit and TECS rate limits as
:class:`ArduPlaneParams` (so the same turn rate g tan(45 deg) / V and the same energy-rate
limits on the airspeed), but a heading loop ten times as stiff, a 0.05 s roll lag and a 0.05 s
TECS lag. What no ground station can beat on an ArduPlane with the default limits: a measuring
tool (``make_airframe("arduplane-envelope", ...)``), not an ``--airframe`` choice."""


def make_airframe(name: str, uavs: tuple[UavSpec, ...], substep_s: float = 0.05) -> Airframe:
    """The airframe called ``name`` (one of :data:`AIRFRAMES`, or ``arduplane-envelope``:
    :data:`ARDUPLANE_ENVELOPE`) for ``uavs``; ValueError else."""
    if name == "kinematic":
        return FleetKinematics(uavs, substep_s=substep_s)
    if name == "arduplane":
        return ArduPlaneAirframe(uavs, substep_s=substep_s)
    if name == "arduplane-envelope":
        return ArduPlaneAirframe(uavs, substep_s=substep_s, params=ARDUPLANE_ENVELOPE)
    if name == "jsbsim":
        from sim_vehicles.jsbsim_airframe import JsbsimAirframe

        return JsbsimAirframe(uavs, substep_s=substep_s)
    raise ValueError(f"airframe {name!r} is not known, expected one of {', '.join(AIRFRAMES)}")
