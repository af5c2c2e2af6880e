"""The closed loop's logged soft threat, now taken for all steps in one vectorised call after the
loop, is World.soft_threat of every step bit for bit (ten soft threats: past numpy's pairwise
summation block of eight)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gcs.mission_file import load_mission
from gcs.tools.closed_loop import run_closed_loop
from sim_vehicles.world import World

ROOT = Path(__file__).resolve().parent.parent


def test_logged_soft_threat_is_the_worlds_of_each_step() -> None:
    mission = load_mission(ROOT / "missions" / "large-12uav.yaml", include_truth=True)
    log, _ = run_closed_loop(mission, 0, noise_sigma_rad=math.radians(1.0), steps=30)
    world = World(mission, seed=0, noise_sigma_rad=math.radians(1.0))
    assert world.threat_map.soft_intensity.size >= 8
    per_step = []
    for k in range(30):  # the world's own property at each logged position
        world.kinematics.position_m = log.uav_position_m[k].copy()
        per_step.append(world.soft_threat)
    assert np.array_equal(np.array(per_step), log.soft_threat)
    assert (log.soft_threat > 0).any()
