"""Input building: one scan time's pipeline input from the vehicles' telemetry, and the step's
commands as setpoints.

:meth:`InputBuilder.build` turns a ready :class:`~gcs.daemon.scans.Bucket` (fleet time F_k) into
a :class:`StepPlan`: the :class:`~gcs.types.StepInput` at mission time t = F_k - epoch (the fleet
of every online vehicle interpolated to F_k in its own clock, each scan's sensor position at the
scan's own stamp) and the UAVs to command (online and in their guided mode). Scans whose sensor
has no position then are left out and counted in the plan.

:meth:`InputBuilder.setpoints` turns the pipeline's commands for the commanded UAVs into
:class:`~gcs.daemon.setpoints.Setpoint` values (compass heading or the planned course over
ground, airspeed clipped to the UAV's limits, altitude above the vehicle's own home).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.daemon.scans import Bucket
from gcs.daemon.setpoints import Setpoint
from gcs.daemon.vehicles import VehicleRegistry
from gcs.frames import LocalFrame, compass_to_paper, paper_to_compass_deg
from gcs.mission import Mission
from gcs.types import BearingScan, FleetState, StepInput, StepOutput

FloatArray = NDArray[np.float64]


def enu_z_to_relative_alt(
    frame: LocalFrame, position_m: FloatArray, z_m: float, home_amsl_m: float | None = None
) -> float:
    """Height above the vehicle's home (m) of the point at ENU z ``z_m`` above ``position_m``'s
    x, y: its AMSL altitude minus ``home_amsl_m`` (the vehicle's HOME_POSITION altitude, AMSL),
    or minus the mission origin's altitude while no HOME_POSITION was heard."""
    _, _, h = frame.to_geodetic(float(position_m[0]), float(position_m[1]), float(z_m))
    home = frame.origin.alt_m if home_amsl_m is None else float(home_amsl_m)
    return float(h) - home


@dataclass(frozen=True)
class StepPlan:
    """One step's pipeline input, the UAV indices to command, and the scans left out."""

    input: StepInput
    commanded: list[int]
    scans_without_position: int = 0


class InputBuilder:
    """Builds the pipeline input of a scan time and the setpoints of its commands."""

    def __init__(self, mission: Mission, registry: VehicleRegistry, frame: LocalFrame) -> None:
        self.mission = mission
        self.registry = registry
        self.frame = frame
        self.speed_min = np.array([u.speed_min_mps for u in mission.uavs], float)
        self.speed_max = np.array([u.speed_max_mps for u in mission.uavs], float)
        self.speed_min_l: list[float] = self.speed_min.tolist()
        self.speed_max_l: list[float] = self.speed_max.tolist()
        self.sysids = [int(u.sysid) for u in mission.uavs]

    def build(self, bucket: Bucket, now: float, epoch_f: float) -> StepPlan:
        """The input of ``bucket`` at ground time ``now``; mission time 0 is fleet time
        ``epoch_f``."""
        m = self.mission
        clock = self.registry.clock
        t = bucket.time_s - epoch_f
        s = m.n_uavs
        pos = np.full((s, 3), np.nan)
        hdg = np.full(s, np.nan)
        spd = np.full(s, np.nan)
        vg = np.full((s, 2), np.nan)  # ground velocity and reported wind (gcs.pipeline.wind)
        wind = np.full((s, 2), np.nan)
        climb = np.full(s, np.nan)  # GLOBAL_POSITION_INT vz (up): the wind's horizontal airspeed
        active = np.zeros(s, dtype=bool)
        commanded: list[int] = []
        for v in self.registry.online(now):
            tau = clock.to_vehicle(v.sysid, bucket.time_s)
            st = None if tau is None else v.state_at(tau)
            if st is None:
                continue
            pos[v.index] = st.position_m
            hdg[v.index] = st.heading_rad
            spd[v.index] = st.speed_mps
            if st.ground_velocity_mps is not None:
                vg[v.index] = st.ground_velocity_mps
            if st.climb_rate_mps is not None:
                climb[v.index] = st.climb_rate_mps
            if v.wind_mps is not None:
                wind[v.index] = v.wind_mps
            if v.guided:
                active[v.index] = True
                commanded.append(v.index)
        scans: list[BearingScan] = []
        missing = 0
        kept = []  # (index, scan, sensor state) of the scans whose sensor has a position then
        for idx in sorted(bucket.scans):
            sc = bucket.scans[idx]
            sensor = self.registry.by_index(idx)
            st = None if sensor is None else sensor.state_at(sc.time_usec * 1e-6)
            if st is None:
                missing += 1
                continue
            kept.append((idx, sc, st))
        if kept:
            # every scan's azimuths in one compass -> paper conversion (elementwise: the same
            # numbers as one call a scan), then each scan's slice of it
            az_all = np.concatenate([sc.azimuth_compass_rad for _, sc, _ in kept])
            psi_all = np.asarray(compass_to_paper(az_all), float)
            i0 = 0
            for idx, sc, st in kept:
                i1 = i0 + sc.azimuth_compass_rad.shape[0]
                f_scan = bucket.fleet_time_s.get(idx, bucket.time_s)
                scans.append(
                    BearingScan(
                        uav_index=idx,
                        time_s=f_scan - epoch_f,
                        sensor_position_m=st.position_m.copy(),
                        azimuth_rad=psi_all[i0:i1].copy(),
                        elevation_rad=sc.elevation_rad.copy(),
                        sigma_az_rad=sc.azimuth_std_rad.copy(),
                        sigma_el_rad=sc.elevation_std_rad.copy(),
                    )
                )
                i0 = i1
        fleet = FleetState(
            t, pos, hdg, spd, active, vg, wind, climb if np.isfinite(climb).any() else None
        )
        return StepPlan(StepInput(time_s=t, fleet=fleet, scans=tuple(scans)), commanded, missing)

    def setpoints(self, plan: StepPlan, out: StepOutput) -> list[tuple[int, Setpoint]]:
        """(system id, setpoint) of every commanded UAV whose command is finite."""
        cmd = out.commands
        fleet = plan.input.fleet
        result: list[tuple[int, Setpoint]] = []
        if not plan.commanded:
            return result
        # the commands as Python floats once (float(a[i]) of each, without numpy's scalars)
        heading, speed, alt = (
            cmd.heading_rad.tolist(),
            cmd.speed_mps.tolist(),
            cmd.altitude_m.tolist(),
        )
        courses = None if cmd.course_rad is None else cmd.course_rad.tolist()
        position = fleet.position_m.tolist()
        origin_alt = self.frame.origin.alt_m
        for i in plan.commanded:
            h, v, z = heading[i], speed[i], alt[i]
            if not (math.isfinite(h) and math.isfinite(v) and math.isfinite(z)):
                continue
            sysid = self.sysids[i]
            veh = self.registry.by_sysid.get(sysid)
            home = None if veh is None else veh.home_amsl_m
            px, py, _ = position[i]
            _, _, h_amsl = self.frame.to_geodetic(px, py, z)
            rel = h_amsl - (origin_alt if home is None else float(home))  # enu_z_to_relative_alt
            course = None if courses is None else courses[i]
            steer_course = course is not None and math.isfinite(course)
            if steer_course:
                h = course  # the course over ground the guidance planned (wind-aware)
            sp = Setpoint(
                heading_deg=paper_to_compass_deg(h),
                # np.clip's value: min(max(v, lo), hi)
                airspeed_mps=min(max(v, self.speed_min_l[i]), self.speed_max_l[i]),
                altitude_rel_m=rel,
                # above the vehicle's own home (HOME_POSITION), else the mission origin
                altitude_amsl_m=rel + (origin_alt if home is None else home),
                course=steer_course,
            )
            result.append((sysid, sp))
        return result


__all__ = ["InputBuilder", "StepPlan", "enu_z_to_relative_alt"]
