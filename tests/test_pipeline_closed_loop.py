"""The whole pipeline (docs/method.md, "The pipeline, once per step") in the offline loop."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs.metrics import RunLog, armse_m, hard_threat_incursions, run_metrics
from gcs.mission import Mission
from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline
from gcs.tools.closed_loop import run_closed_loop
from gcs.types import BearingScan, StepInput
from sim_vehicles.world import World

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper-4uav.yaml"
STEPS = 120
NOISE = np.deg2rad(1.0)


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=True)


@pytest.fixture(scope="module")
def noisy_log(mission: Mission) -> RunLog:
    log, _ = run_closed_loop(mission, seed=0, noise_sigma_rad=NOISE, steps=STEPS)
    return log


def test_estimated_run_is_safe_and_tracks(noisy_log: RunLog) -> None:
    """Sigma 1 deg, 120 steps: no hard-threat incursion (eq. 1, F < 0 along the whole path),
    every UAV allocated at every step (eq. 30), an estimate of both targets at most steps, ARMSE
    and following near what was measured.

    Measured on seeds 0-3: ARMSE 51-71 / 95-149 m, estimates in 84-85% / 76-78% of steps, PTTR
    0.80-0.84, Case 4 (on station) in 66-72% of UAV-steps. The bounds leave about a third of
    margin, so a real regression fails."""
    log = noisy_log
    assert log.n_steps == STEPS
    assert hard_threat_incursions(log) == 0
    assert not log.hard_incursion.any()
    assert (log.assignment >= 0).all()
    # K = 2 coverage (eq. 31) with S = 4, N = 2: each target followed by two UAVs
    counts = np.stack([np.bincount(a, minlength=2) for a in log.assignment])
    assert (counts >= 2).all()
    have = np.isfinite(log.target_estimate_m).all(axis=-1).mean(axis=0)
    assert (have >= 0.7).all(), have
    armse = armse_m(log)
    assert np.all(armse < 200.0), armse
    on_station = float((log.case == 4).mean())
    assert 0.55 <= on_station, on_station  # the UAVs reach their dummy points and stay (Case 4)
    assert (log.case == 3).any()  # and got there by Case 3 approaches
    assert run_metrics(log)["pttr"] >= 0.72


def test_true_trajectory_run_is_safe(mission: Mission) -> None:
    """The paper's "true trajectories" mode (noise level 0): no incursion either, and the UAVs
    follow (measured over 120 steps: PTTR 0.848, ASD 749 m, AASD 0.39 rad)."""
    log, _ = run_closed_loop(mission, seed=0, true_trajectories=True, steps=STEPS)
    assert hard_threat_incursions(log) == 0
    assert (log.assignment >= 0).all()
    m = run_metrics(log)
    assert m["pttr"] >= 0.78, m["pttr"]
    assert m["asd_m"] <= 850.0, m["asd_m"]
    assert m["aasd_rad"] <= 0.5, m["aasd_rad"]


def test_same_seed_same_run(mission: Mission, noisy_log: RunLog) -> None:
    """Determinism: the same seed gives an identical log; another seed does not."""
    again, _ = run_closed_loop(mission, seed=0, noise_sigma_rad=NOISE, steps=STEPS)
    assert np.array_equal(again.uav_position_m, noisy_log.uav_position_m)
    assert np.array_equal(again.target_estimate_m, noisy_log.target_estimate_m, equal_nan=True)
    assert np.array_equal(again.assignment, noisy_log.assignment)
    other, _ = run_closed_loop(mission, seed=1, noise_sigma_rad=NOISE, steps=20)
    assert not np.array_equal(
        other.target_estimate_m, noisy_log.target_estimate_m[:20], equal_nan=True
    )


def test_step_survives_malformed_input(mission: Mission) -> None:
    """Pipeline.step with a NaN telemetry row (that UAV becomes inactive: NaN command, case 0,
    no task) and NaN detections (dropped, counted) still commands the healthy UAVs."""
    world = World(mission, seed=3, noise_sigma_rad=NOISE)
    pipe = Pipeline(mission)
    for _ in range(5):  # a few clean steps first so tracks exist
        out = pipe.step(world.observe())
        world.advance(out.commands)
    inp = world.observe()
    pos = inp.fleet.position_m.copy()
    pos[1] = np.nan
    fleet = replace(inp.fleet, position_m=pos)
    scans = list(inp.scans)
    s0 = scans[0]
    n_bad = 2
    scans[0] = BearingScan(
        s0.uav_index,
        s0.time_s,
        s0.sensor_position_m,
        np.r_[s0.azimuth_rad, np.nan, 0.2],
        np.r_[s0.elevation_rad, -0.1, np.inf],
        np.r_[s0.sigma_az_rad, NOISE, NOISE],
        np.r_[s0.sigma_el_rad, NOISE, NOISE],
    )
    bad = StepInput(inp.time_s, fleet, tuple(scans))
    out = pipe.step(bad)
    healthy = np.array([0, 2, 3])
    c = out.commands
    assert np.isfinite(c.heading_rad[healthy]).all()
    assert np.isfinite(c.speed_mps[healthy]).all()
    assert np.isfinite(c.altitude_m[healthy]).all()
    assert np.isnan(c.heading_rad[1]) and np.isnan(c.speed_mps[1]) and np.isnan(c.altitude_m[1])
    assert c.case[1] == 0
    assert out.assignment[1] == -1
    assert (out.assignment[healthy] >= 0).all()
    assert out.dropped["malformed"] == n_bad
    assert out.dropped["malformed_telemetry"] == 1
    assert np.isfinite(out.estimates.predicted_position_m).all()
    # and the loop goes on: the world keeps the old setpoint for the NaN row
    world.advance(out.commands)
    nxt = pipe.step(world.observe())
    assert np.isfinite(nxt.commands.heading_rad).all()
