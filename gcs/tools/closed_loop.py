"""The offline closed loop: the emulator's world and the pipeline stepped together, no network.

This is one of the few places where ``sim_vehicles`` and the pipeline meet. The pipeline sees only
what a ground station would see (``World.observe``: telemetry and bearing scans) plus, in the
"true trajectories" mode, the true target states in place of its estimates.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gcs.metrics import RunLog
from gcs.mission import Mission, WindSpec
from gcs.pipeline.bearings import row_norm
from gcs.pipeline.pipeline import Pipeline
from sim_vehicles.world import World


def with_alpha(mission: Mission, alpha: float) -> Mission:
    """The mission with the trade-off alpha (and so G_TH = alpha + 0.1) replaced."""
    return replace(mission, params=replace(mission.params, alpha=float(alpha)))


def run_closed_loop(
    mission: Mission,
    seed: int,
    noise_sigma_rad: float | None = None,
    true_trajectories: bool = False,
    steps: int | None = None,
    airframe: str = "kinematic",
    pipeline: Pipeline | None = None,
    wind: WindSpec | None = None,
) -> tuple[RunLog, dict[str, list[float]]]:
    """Fly one whole mission; returns its :class:`RunLog` and per-stage step times (ms).

    ``noise_sigma_rad`` overrides every sensor's noise (None: the mission's own). With
    ``true_trajectories`` the pipeline is fed the true target states (the paper's noise level 0).
    ``airframe`` names the world's airframe (:data:`sim_vehicles.airframe.AIRFRAMES`);
    ``pipeline`` replaces the default ``Pipeline(mission)`` (e.g. with response learning off).
    ``wind`` replaces the mission's wind (None: ``mission.wind``).
    """
    world = World(mission, seed=seed, noise_sigma_rad=noise_sigma_rad, airframe=airframe, wind=wind)
    pipe = Pipeline(mission) if pipeline is None else pipeline
    p = mission.params
    k_steps = int(round(p.duration_s / p.dt_s)) + 1 if steps is None else steps
    s, n = mission.n_uavs, mission.n_targets
    time_s = np.zeros(k_steps)
    uav_p = np.zeros((k_steps, s, 3))
    uav_h = np.zeros((k_steps, s))
    uav_v = np.zeros((k_steps, s))
    tgt_true = np.zeros((k_steps, n, 3))
    tgt_est = np.full((k_steps, n, 3), np.nan)
    tgt_pred = np.full((k_steps, n, 3), np.nan)
    assign = np.full((k_steps, s), -1, np.int64)
    case = np.zeros((k_steps, s), np.int64)
    n_sens = np.zeros((k_steps, n), np.int64)
    detected = np.zeros((k_steps, s, n), bool)
    soft = np.zeros((k_steps, s))
    hard = np.zeros((k_steps, s), bool)
    clearance = np.zeros((k_steps, s))
    wind_err = np.full((k_steps, s), np.nan)
    timings: dict[str, list[float]] = {}
    prev_pred = np.full((n, 3), np.nan)
    for k in range(k_steps):
        inp = world.observe(include_truth=true_trajectories)
        out = pipe.step(inp)
        time_s[k] = world.time_s
        kin = world.kinematics  # (read, not kept: the rows below are copies)
        uav_p[k] = kin.position_m
        uav_h[k] = kin.heading_rad
        uav_v[k] = kin.speed_mps
        tgt_true[k] = world.target_position_m
        tgt_est[k] = out.estimates.position_m
        tgt_pred[k] = prev_pred
        prev_pred = out.estimates.predicted_position_m
        assign[k] = out.assignment
        case[k] = out.commands.case
        n_sens[k] = out.estimates.n_sensors
        detected[k] = world.last_detected
        if out.wind_mps is not None:
            wind_err[k] = row_norm(out.wind_mps - world.wind_mps)  # (np.linalg.norm's sums)
        for name, ms in out.stage_ms.items():
            timings.setdefault(name, []).append(ms)
        world.advance(out.commands)
        hard[k] = world.incursion_during_step | world.hard_incursion
        clearance[k] = world.clearance_during_step
    # the soft threat G at each UAV's logged position (World.soft_threat of every step), all
    # steps in one vectorised call: the same elementwise arithmetic and per-row sums
    if k_steps:
        soft[:] = world.threat_map.soft_g(uav_p)
    log = RunLog(
        time_s=time_s,
        uav_position_m=uav_p,
        uav_heading_rad=uav_h,
        uav_speed_mps=uav_v,
        target_true_m=tgt_true,
        target_estimate_m=tgt_est,
        target_predicted_m=tgt_pred,
        assignment=assign,
        case=case,
        n_sensors=n_sens,
        detected=detected,
        soft_threat=soft,
        g_th=p.g_th,
        hard_incursion=hard,
        standoff_m=p.standoff_m,
        true_trajectories=true_trajectories,
        hard_clearance_m=clearance,
        wind_error_mps=wind_err,
    )
    return log, timings
