"""The offline world: UAV kinematics, true target motion and bearing sensors in one clock.

Frame: local ENU metres (x east, y north, z up); paper angles (radians, CCW from +x). Time
starts at 0 and advances by the mission's ``params.dt_s`` per :meth:`World.advance`.

Random streams: ``np.random.SeedSequence(seed).spawn(4)`` gives independent generators for the
measurement noise, the detection draws, the shuffle of each scan and the false detections. Each
scan consumes a fixed
number of variates from each, so two runs with the same seed (for instance with estimated and
with true target trajectories) see the same target motion and the same noise draws, whatever
their commands. Target motion itself is deterministic.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gcs.kernel_config import enabled as kernels_enabled
from gcs.mission import Mission, WindSpec
from gcs.threats import ThreatMap
from gcs.types import FleetState, GuidanceCommands, StepInput, TruthOverride
from sim_vehicles import world_kernels
from sim_vehicles.airframe import Airframe, make_airframe
from sim_vehicles.sensor import BearingSensorModel
from sim_vehicles.targets import TargetMotion
from sim_vehicles.wind import WindField

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class World:
    """Ground truth of one simulated mission, stepped by the pipeline's commands."""

    def __init__(
        self,
        mission: Mission,
        seed: int,
        noise_sigma_rad: float | None = None,
        substep_s: float = 0.05,
        airframe: str = "kinematic",
        wind: WindSpec | None = None,
    ) -> None:
        """``noise_sigma_rad`` overrides every sensor's sigma_az and sigma_el (0: exact).

        ``wind``: the air mass the UAVs fly through (None: the mission's ``wind``); ground
        velocity = airspeed along the heading + wind (:class:`sim_vehicles.wind.WindField`).

        ``airframe``: how the UAVs respond to their targets, one of
        :data:`sim_vehicles.airframe.AIRFRAMES` (ValueError for another name).
        """
        if mission.truth is None:
            raise ValueError("the world needs the mission's target truth (include_truth=True)")
        if len(mission.truth) != mission.n_targets:
            raise ValueError("mission.truth must hold one TargetTruth per target")
        self.mission = mission
        self.seed = seed
        self.dt_s = float(mission.params.dt_s)
        self.threat_map = ThreatMap.from_mission(mission)
        self.airframe = airframe
        self.kinematics: Airframe = make_airframe(airframe, mission.uavs, substep_s=substep_s)
        self.targets = TargetMotion(mission.truth)
        self.wind = WindField(mission.wind if wind is None else wind, mission.n_uavs, seed)
        # spawn(4)'s first three children are spawn(3)'s: the clutter stream changes none of them
        noise_ss, detect_ss, shuffle_ss, clutter_ss = np.random.SeedSequence(seed).spawn(4)
        self.sensor = BearingSensorModel(
            mission,
            self.threat_map,
            np.random.default_rng(noise_ss),
            detection_rng=np.random.default_rng(detect_ss),
            shuffle_rng=np.random.default_rng(shuffle_ss),
            clutter_rng=np.random.default_rng(clutter_ss),
        )
        s = mission.n_uavs
        if noise_sigma_rad is None:
            self.sigma_az_rad: FloatArray = self.sensor.sigma_az_rad.copy()
            self.sigma_el_rad: FloatArray = self.sensor.sigma_el_rad.copy()
        else:
            self.sigma_az_rad = np.full(s, float(noise_sigma_rad))
            self.sigma_el_rad = np.full(s, float(noise_sigma_rad))
        self.step_index = 0
        self.incursion_check_s = 0.5  # how often the path is checked against the hard threats
        self.incursion_during_step: BoolArray = np.zeros(s, dtype=bool)
        # least hard-threat clearance (m, ThreatMap.hard_clearance_m) on the same check grid
        self.clearance_during_step: FloatArray = self.threat_map.hard_clearance_m(
            self.kinematics.position_m
        )
        self.last_detected: BoolArray = np.zeros((s, mission.n_targets), dtype=bool)
        tm = self.threat_map
        c_yaw, s_yaw, centre, axes, _ = tm.guidance_hills
        # the hills as world_kernels.path_checks takes them (fixed per map)
        self._hills = (centre, np.ascontiguousarray(tm.hard_shape_inv, np.float64), c_yaw, s_yaw,
                       axes)  # fmt: skip
        # still air without gusts: the air mass carries nothing (World._fly skips its drift)
        self._calm = not self.wind.gusty and not self.wind.steady_mps.any()
        self._observed: StepInput | None = None  # scan of the current step, drawn once
        world_kernels.warm_up()  # compiled once per process, before the first step

    # ---- clock and truth -----------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Mission time (s); k * dt exactly, without accumulated rounding."""
        return self.step_index * self.dt_s

    @property
    def uav_position_m(self) -> FloatArray:
        """(S, 3) true ENU UAV positions (m)."""
        return self.kinematics.position_m.copy()

    @property
    def uav_heading_rad(self) -> FloatArray:
        """(S,) true paper headings (rad)."""
        return self.kinematics.heading_rad.copy()

    @property
    def uav_speed_mps(self) -> FloatArray:
        """(S,) true airspeeds (m/s)."""
        return self.kinematics.speed_mps.copy()

    @property
    def wind_mps(self) -> FloatArray:
        """(S, 2) true ENU wind at each UAV now (m/s, where the air moves to)."""
        return self.wind.velocity(self.kinematics.time_s)

    @property
    def uav_ground_velocity_mps(self) -> FloatArray:
        """(S, 2) true ENU ground velocity (m/s): air velocity + wind."""
        return self.kinematics.velocity_mps[:, :2] + self.wind_mps

    @property
    def distance_flown_m(self) -> FloatArray:
        """(S,) path length flown since t = 0 (m)."""
        return self.kinematics.distance_flown_m.copy()

    @property
    def target_position_m(self) -> FloatArray:
        """(N, 3) true ENU target positions at the current time (m)."""
        return self.targets.position(self.time_s)

    @property
    def target_velocity_mps(self) -> FloatArray:
        """(N, 3) true ENU target velocities at the current time (m/s)."""
        return self.targets.velocity(self.time_s)

    @property
    def hard_incursion(self) -> BoolArray:
        """(S,) True where a UAV is inside a hard threat now (F_m >= 0, eq. 1)."""
        if kernels_enabled() and self.threat_map.n_hard:
            return world_kernels.inside_hard(self.kinematics.position_m, self._hills)
        return self.threat_map.inside_hard(self.kinematics.position_m)

    @property
    def soft_threat(self) -> FloatArray:
        """(S,) total soft threat G at each UAV now (eq. 4)."""
        return self.threat_map.soft_g(self.kinematics.position_m)

    @property
    def min_separation_m(self) -> float:
        """Smallest 3-D distance between two UAVs now (m); inf with fewer than two."""
        p = self.kinematics.position_m
        if p.shape[0] < 2:
            return float("inf")
        d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
        iu = np.triu_indices(p.shape[0], k=1)
        return float(d[iu].min())

    def fleet_state(self) -> FleetState:
        """Telemetry of all UAVs at the current time (all active)."""
        k = self.kinematics
        # uav_ground_velocity_mps, the same operations without the vertical column
        ground = np.empty((k.n, 2))
        ground[:, 0] = k.speed_mps * np.cos(k.heading_rad)
        ground[:, 1] = k.speed_mps * np.sin(k.heading_rad)
        ground += self.wind_mps
        return FleetState(
            time_s=self.time_s,
            position_m=k.position_m.copy(),
            heading_rad=k.heading_rad.copy(),
            speed_mps=k.speed_mps.copy(),
            active=np.ones(k.n, dtype=bool),
            ground_velocity_mps=ground,
            # the climb rate where the airframe's speed is the true (3-D) airspeed, as VFR_HUD's
            # is (JSBSim); the kinematic model's V is horizontal whatever it climbs
            climb_rate_mps=(
                np.asarray(k.climb_rate_mps, float).copy()
                if getattr(k, "true_airspeed", False)
                else None
            ),
        )

    def truth_now(self) -> TruthOverride:
        """Target truth at t_k and at t_{k+1} = t_k + dt (positions and velocities)."""
        return self.targets.truth_override(self.time_s, self.dt_s)

    # ---- step ----------------------------------------------------------------------------------
    def observe(self, include_truth: bool = False) -> StepInput:
        """Fleet telemetry and every sensor's scan at the current time.

        The scan is drawn once per step: repeated calls in the same step return the same
        measurements. ``include_truth`` attaches :meth:`truth_now` ("true trajectories" mode).
        """
        if self._observed is None:
            scans, detected = self.sensor.scan(
                self.time_s,
                self.kinematics.position_m,
                self.target_position_m,
                self.sigma_az_rad,
                self.sigma_el_rad,
            )
            self.last_detected = detected
            self._observed = StepInput(time_s=self.time_s, fleet=self.fleet_state(), scans=scans)
        if include_truth:
            o = self._observed
            return StepInput(time_s=o.time_s, fleet=o.fleet, scans=o.scans, truth=self.truth_now())
        return self._observed

    def advance(self, commands: GuidanceCommands) -> None:
        """Apply the commands (NaN entries keep the previous setpoint) and integrate one dt.

        A step that was never observed still draws (and discards) its scan, so the random
        streams stay aligned with the step count.
        """
        if self._observed is None:
            self.observe()
        self.kinematics.set_commands(commands.heading_rad, commands.speed_mps, commands.altitude_m)
        # integrate in slices and check the threat map after each, so that an incursion between
        # two steps is seen too (the metrics count incursions over the whole path)
        n_check = max(1, int(np.ceil(self.dt_s / self.incursion_check_s - 1e-9)))
        kin = self.kinematics
        per_check = max(1, math.ceil(self.dt_s / n_check / kin.substep_s - 1e-9))
        path = self._fly(self.dt_s, substeps=n_check * per_check)  # one closed-form step
        at_checks = path[per_check - 1 :: per_check]  # (n_check, S, 3)
        if kernels_enabled() and self.threat_map.n_hard:  # the same checks compiled
            inside, clear = world_kernels.path_checks(at_checks, self._hills)
            self.incursion_during_step, self.clearance_during_step = inside, clear
        else:
            tm = self.threat_map
            self.incursion_during_step = np.asarray(tm.inside_hard(at_checks).any(axis=0))
            self.clearance_during_step = tm.hard_clearance_m(at_checks).min(axis=0)
        self.step_index += 1
        self._observed = None

    def _fly(self, dt_s: float, substeps: int | None = None) -> FloatArray:
        """Step the airframes through the air by ``dt_s`` and carry them with the air mass;
        returns the (n_sub, S, 3) ground positions at the substeps' ends."""
        kin = self.kinematics
        t0 = kin.time_s
        path = kin.step(dt_s, substeps=substeps)
        n_sub = path.shape[0]
        if n_sub == 0:
            return path
        if self._calm:  # no drift to add (adding its zeros changes no position)
            kin.position_m = path[-1].copy()
            return path
        drift = self.wind.drift(t0, dt_s / n_sub, n_sub)  # (n_sub, S, 2)
        path[:, :, :2] += drift
        kin.position_m = path[-1].copy()
        return path

    def loiter(self, mask: NDArray[np.bool_]) -> None:
        """Masked UAVs circle where they are until their next heading command (GCS failsafe)."""
        self.kinematics.loiter(mask)
