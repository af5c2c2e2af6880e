"""The mission: fleet, targets, threats and every algorithm parameter, in SI units.

Frames: positions are local ENU metres about ``origin`` (x east, y north, z up); headings are the
paper's psi, radians counter-clockwise from +x (east). Human units (km, km/h, deg) exist only in the
YAML file; :func:`load_mission` converts them at the edge.

The target *truth* (waypoints and speed profile) is what the emulator flies; the ground station
loads the mission with ``include_truth=False`` and never sees it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


AIRFRAME_SPEED_ENVELOPES_MPS = {"jsbsim": (28.0, 50.0)}
"""Airspeeds (m/s) an emulated airframe flies (``standoff-gcs check --airframe``): jsbsim's c172p
(sim_vehicles.jsbsim_airframe); the kinematic and arduplane airframes fly any mission's limits."""

ARDUPILOT = "ardupilot"
PX4 = "px4"
AUTOPILOTS = (ARDUPILOT, PX4)
"""Autopilots a UAV may have (``UavSpec.autopilot``; told apart on the link by HEARTBEAT)."""


@dataclass(frozen=True)
class GeodeticOrigin:
    """WGS-84 point that is (0, 0, 0) of the local ENU frame."""

    lat_deg: float
    lon_deg: float
    alt_m: float  # metres above the WGS-84 ellipsoid (MAVLink GLOBAL_POSITION_INT.alt is AMSL)


@dataclass(frozen=True)
class UavSpec:
    """One UAV: start state, motion limits (eq. 6-9), autopilot lags and its bearing sensor."""

    name: str
    sysid: int  # MAVLink system id of this vehicle
    position_m: tuple[float, float, float]  # ENU start position; z is its held altitude
    heading_rad: float  # paper psi at start
    speed_mps: float  # airspeed at start
    speed_min_mps: float  # eq. 6
    speed_max_mps: float  # eq. 6
    accel_min_mps2: float  # eq. 7 (negative)
    accel_max_mps2: float  # eq. 7
    turn_rate_min_radps: float  # eq. 8 (negative: right turn)
    turn_rate_max_radps: float  # eq. 8
    climb_rate_max_mps: float  # eq. 9, symmetric bound on |z'|
    altitude_gain_per_s: float  # K_z in u3 = -K_z (z - z_des)
    heading_tau_s: float  # first-order lag of the heading loop
    speed_tau_s: float  # first-order lag of the speed loop
    sigma_az_rad: float  # sensor azimuth noise sigma_mu (eq. 11)
    sigma_el_rad: float  # sensor elevation noise sigma_nu (eq. 11)
    r0_m: float  # detection reference range of eq. 12
    autopilot: str = "ardupilot"  # "ardupilot" | "px4": the autopilot the emulator mimics
    # --- sensor realism (defaults: the paper's ideal sensor) ---
    false_alarms_per_scan: float = 0.0  # Poisson mean of false detections per scan
    p_detect: float | None = None  # constant detection probability (None: exp(-r / r0), eq. 12)
    for_el_min_rad: float = -math.pi / 2  # field of regard: elevation band (all azimuths)
    for_el_max_rad: float = math.pi / 2
    max_range_m: float = math.inf  # field of regard: nothing is detected farther than this

    @property
    def for_area_rad2(self) -> float:
        """Azimuth x elevation extent of the field of regard, rad^2 (clutter is uniform on it)."""
        return 2.0 * math.pi * (self.for_el_max_rad - self.for_el_min_rad)


@dataclass(frozen=True)
class TargetSpec:
    """What the ground station knows of a target at mission start."""

    name: str
    initial_position_m: tuple[float, float, float]  # rough ENU start position


@dataclass(frozen=True)
class TargetTruth:
    """How a target really moves (emulator only): a polyline at a piecewise-linear speed."""

    name: str
    waypoints_m: FloatArray  # (W, 2) ENU x, y; the first is the true start
    speed_times_s: FloatArray  # (T,) strictly increasing, starting at 0
    speeds_mps: FloatArray  # (T,) speed at those times, linear in between, held after the last
    altitude_m: float = 0.0  # surface targets
    loop: bool = False  # after the last waypoint, go back to the first


@dataclass(frozen=True)
class HardThreat:
    """A terrain/no-fly ellipsoid {A, P} (eq. 1), rotated by ``yaw_rad`` about the vertical."""

    name: str
    center_m: tuple[float, float, float]  # A, ENU (z is usually 0: the base of a hill)
    semi_axes_m: tuple[float, float, float]  # a (along yaw), b, c (vertical: the height)
    yaw_rad: float = 0.0  # rotation of the a-axis from +x, counter-clockwise

    @property
    def shape_matrix(self) -> FloatArray:
        """P of eq. 1 (m^2), so that F(p) = 1 - (p - A)^T P^-1 (p - A)."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return rot @ np.diag(np.square(self.semi_axes_m)) @ rot.T


@dataclass(frozen=True)
class SoftThreat:
    """An air defence site G_m (eq. 3) with altitude-independent intensity lambda."""

    name: str
    center_m: tuple[float, float]  # B_m, ENU x, y
    covariance_m2: FloatArray  # Q_m, (2, 2) positive definite
    intensity: float = 1.0  # lambda


@dataclass(frozen=True)
class GustSpec:
    """Random gusts on top of the steady wind: a first-order Gauss-Markov process per UAV and
    axis (east, north), g' = -g / tau + sigma sqrt(2 / tau) w(t), stationary std ``intensity``."""

    intensity_mps: float  # sigma of each horizontal gust component (m/s)
    tau_s: float = 10.0  # correlation time (s)


@dataclass(frozen=True)
class WindSpec:
    """The air mass the emulator flies its UAVs through (the ground station estimates it).

    ``velocity_mps`` is the steady wind as an ENU vector (where the air moves TO, m/s); the
    mission file gives its speed and the compass direction it blows FROM.
    """

    velocity_mps: tuple[float, float] = (0.0, 0.0)  # ENU east, north (m/s)
    gusts: GustSpec | None = None

    @staticmethod
    def from_speed(speed_mps: float, from_deg: float, gusts: GustSpec | None = None) -> WindSpec:
        """Steady wind of ``speed_mps`` blowing FROM compass ``from_deg`` (0 = from the north)."""
        a = math.radians(from_deg)
        # (+ 0.0 turns the -0.0 of still air into 0.0)
        return WindSpec((-speed_mps * math.sin(a) + 0.0, -speed_mps * math.cos(a) + 0.0), gusts)

    @property
    def speed_mps(self) -> float:
        return math.hypot(*self.velocity_mps)

    @property
    def from_deg(self) -> float:
        """Compass direction the steady wind blows from, [0, 360) deg (0 in still air)."""
        vx, vy = self.velocity_mps
        if vx == 0.0 and vy == 0.0:
            return 0.0
        return math.degrees(math.atan2(-vx, -vy)) % 360.0


@dataclass(frozen=True)
class AlgorithmParams:
    """Every parameter of the method (docs/method.md), SI units.

    Defaults are the paper's (Sec. IV-A).
    """

    dt_s: float = 3.0  # pipeline step
    duration_s: float = 1300.0  # t_f
    eps_m: float = 1.0  # Gauss-Newton step tolerance (paper: 0.001 km)
    max_iterations: int = 200  # L_max
    rho_m: float = 2000.0  # divergence threshold on the last step (paper: 2.0 km)
    window: int = 15  # the paper's L (quadratic fit); unused since the recursive tracker
    k_v: float = 0.5  # K_V, eq. 42 speed gain in Case 4
    k_r: float = 0.05  # K_r, position gain in Case 4
    g_th_offset: float = 0.1  # G_TH(alpha) = alpha + offset
    alpha: float = 1.0  # trade-off of eq. 35: dummy target vs soft threat
    standoff_m: float = 500.0  # R_sf
    r_th_m: float = 300.0  # r_TH, closeness threshold of Case 3/4
    psi0_rad: float = 3.0 * math.pi / 4.0  # psi_0 of eq. 32
    coverage_k: int = 2  # K of the K-coverage problem (eq. 31)
    # --- product additions (docs/method.md, "Departures"), each documented there ---
    gate_m: float = 600.0  # estimates farther than this (+3 sigma of the prediction) are refused
    coast_speed_max_mps: float = 45.0  # bound on a coasting (unseen) target's speed
    stopped_speed_mps: float = 2.0  # below this the target heading is held, not re-estimated
    max_estimate_uncertainty_m: float = 400.0  # ANLSE estimates less certain are refused
    threat_margin_m: float = 100.0  # clearance kept from hard-threat ellipses along the arc
    max_pairs: int | None = None  # bound on ANLSE pairs per target (None: all C(J, 2))
    association_gate_sigma: float = 5.0  # chi-style gate on a detection's angular residual
    lost_after_s: float = 5.0  # a vehicle silent this long is marked lost (daemon)
    wind_aware: bool = True  # estimate the wind and fly the guidance through it (gcs.pipeline.wind)
    # steps 5-6: "ring" (ring_guidance) or "paper" (eq. 32-34 + Table 1, with the learned
    # response; reproduces Table 3). Ring by default: 50 runs on paper-4uav and large-12uav, noise
    # 0 and 1 deg, alpha 1 and 0.8, it beats the paper's in every cell (PTTR +0.010 to +0.049,
    # mean |d - R_sf| -19 to -147 m, AASD -0.03 to -0.15, 0 steps above G_TH against up to 5.7
    # per run, 0 incursions; README "What differs from the paper"), keeps 0 incursions and 97 m
    # clearance on the arduplane airframe, and meets the 10 m/s wind goal the paper's misses
    guidance: str = "ring"
    horizontal_separation_m: float = 150.0  # kept between UAVs (ring guidance) ...
    vertical_separation_m: float = 100.0  # ... unless at least this far apart in altitude

    @property
    def g_th(self) -> float:
        """Soft-threat threshold G_TH(alpha) (Sec. III-F)."""
        return self.alpha + self.g_th_offset


@dataclass(frozen=True)
class Mission:
    """A whole mission as the ground station (``truth is None``) or the emulator sees it."""

    name: str
    origin: GeodeticOrigin
    uavs: tuple[UavSpec, ...]
    targets: tuple[TargetSpec, ...]
    hard_threats: tuple[HardThreat, ...]
    soft_threats: tuple[SoftThreat, ...]
    params: AlgorithmParams = field(default_factory=AlgorithmParams)
    truth: tuple[TargetTruth, ...] | None = None  # emulator only; None in the ground station
    wind: WindSpec = field(default_factory=WindSpec)  # what the emulator flies through

    @property
    def n_uavs(self) -> int:
        return len(self.uavs)

    @property
    def n_targets(self) -> int:
        return len(self.targets)


def with_wind(
    mission: Mission,
    speed_mps: float | None = None,
    from_deg: float | None = None,
    wind_aware: bool | None = None,
) -> Mission:
    """The mission with its steady wind's speed and/or direction (compass, blowing FROM)
    replaced (None: keep the mission's; gusts are kept), and ``algorithm.wind_aware`` replaced
    where given: the ``--wind-mps`` / ``--wind-from-deg`` overrides of the command lines."""
    from dataclasses import replace

    w = mission.wind
    if speed_mps is not None or from_deg is not None:
        if speed_mps is not None and not (math.isfinite(speed_mps) and 0.0 <= speed_mps <= 60.0):
            raise ValueError(f"--wind-mps: {speed_mps:g} is not allowed, expected 0..60 m/s")
        if from_deg is not None and not math.isfinite(from_deg):
            raise ValueError(f"--wind-from-deg: {from_deg:g} is not a finite angle")
        w = WindSpec.from_speed(
            w.speed_mps if speed_mps is None else float(speed_mps),
            w.from_deg if from_deg is None else float(from_deg),
            w.gusts,
        )
    params = mission.params
    if wind_aware is not None:
        params = replace(params, wind_aware=bool(wind_aware))
    return replace(mission, wind=w, params=params)
