"""Typed messages between the edges (MAVLink, the offline world) and the pipeline.

The pipeline consumes one :class:`StepInput` per step and returns one :class:`StepOutput`.
Frames: local ENU metres (x east, y north, z up); angles are the paper's: azimuth and heading
counter-clockwise from +x (east), elevation up from the horizontal. Conversions to MAVLink's
compass/NED conventions live in :mod:`gcs.frames`, at the edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class FleetState:
    """Telemetry of all S UAVs at ``time_s``, in mission order."""

    time_s: float  # mission time
    position_m: FloatArray  # (S, 3) ENU
    heading_rad: FloatArray  # (S,) paper psi
    speed_mps: FloatArray  # (S,) airspeed
    active: BoolArray  # (S,) online and commandable (GUIDED); inactive UAVs get no task
    # (S, 2) ENU ground velocity (GLOBAL_POSITION_INT vx/vy), None where not known
    ground_velocity_mps: FloatArray | None = None
    # (S, 2) ENU wind the autopilot reports (ArduPilot WIND, where the air moves to); NaN rows
    # for vehicles that send none; None: no vehicle does
    reported_wind_mps: FloatArray | None = None
    # (S,) climb rate, m/s up (GLOBAL_POSITION_INT vz), None where not known
    climb_rate_mps: FloatArray | None = None


@dataclass(frozen=True)
class BearingScan:
    """One sensor's scan: 0..N detections without target identity, in arbitrary order."""

    uav_index: int  # index into the mission's UAVs
    time_s: float  # scan time (mission time)
    sensor_position_m: FloatArray  # (3,) ENU position of the sensor at scan time
    azimuth_rad: FloatArray  # (n,) theta of eq. 11, CCW from +x
    elevation_rad: FloatArray  # (n,) phi of eq. 11
    sigma_az_rad: FloatArray  # (n,) standard deviation of each azimuth
    sigma_el_rad: FloatArray  # (n,) standard deviation of each elevation


@dataclass(frozen=True)
class TruthOverride:
    """The "true trajectories" mode: target states at t_k and t_{k+1} replace the estimates."""

    position_m: FloatArray  # (N, 3) at t_k
    next_position_m: FloatArray  # (N, 3) at t_{k+1}
    next_velocity_mps: FloatArray  # (N, 3) at t_{k+1}


@dataclass(frozen=True)
class StepInput:
    """Everything a ground station knows at step k."""

    time_s: float
    fleet: FleetState
    scans: tuple[BearingScan, ...]
    truth: TruthOverride | None = None  # only in the offline "true trajectories" mode


@dataclass(frozen=True)
class TargetEstimates:
    """Fusion output for the N targets at t_k (NaN where a value does not exist)."""

    position_m: FloatArray  # (N, 3) ANLSE estimate at t_k (NaN: none this step)
    n_sensors: IntArray  # (N,) detections associated with each target this step
    uncertainty_m: FloatArray  # (N,) 1-sigma horizontal position uncertainty (NaN: none)
    predicted_position_m: FloatArray  # (N, 3) p_hat(k+1|k), eq. 26
    predicted_velocity_mps: FloatArray  # (N, 3) v_hat(k+1|k), eq. 27
    heading_rad: FloatArray  # (N,) target heading used for dummy points (held when stopped)
    # (N,) track status (gcs.pipeline.tracker.STATUS: 0 tentative, 1 confirmed, 2 coasting,
    # 3 lost); empty where the producer has no tracks
    track_status: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    # (N,) horizontal 1-sigma of each track, also where it gives no estimate (m); empty: none
    track_sigma_m: FloatArray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class GuidanceCommands:
    """Setpoints for the S UAVs (paper frame); NaN rows for inactive UAVs."""

    heading_rad: FloatArray  # (S,) commanded psi
    speed_mps: FloatArray  # (S,) commanded airspeed
    altitude_m: FloatArray  # (S,) commanded altitude (ENU z)
    case: IntArray  # (S,) Table 1 case 1..4 (0: inactive)
    # (S,) the course over ground the heading makes good in the estimated wind (wind-aware
    # guidance; the daemon then commands the course); None: plan in still air, command headings
    course_rad: FloatArray | None = None


@dataclass(frozen=True)
class StepOutput:
    """One pipeline step's result: commands and the picture behind them."""

    time_s: float
    estimates: TargetEstimates
    assignment: IntArray  # (S,) allocated target index per UAV (-1: none)
    dummy_position_m: FloatArray  # (S, 2) dummy point (eq. 32) of each UAV, predicted to t_{k+1}
    commands: GuidanceCommands
    stage_ms: dict[str, float] = field(default_factory=dict)  # wall time per stage
    dropped: dict[str, int] = field(default_factory=dict)  # inputs dropped this step, by reason
    wind_mps: FloatArray | None = None  # (S, 2) estimated ENU wind per UAV (gcs.pipeline.wind)
