"""The jsbsim airframe: JSBSim's c172p behind our autopilot, in the world and in ``check``."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs.cli import main
from gcs.frames import wrap_pi
from gcs.mission import Mission, with_wind
from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline
from sim_vehicles.airframe import make_airframe
from sim_vehicles.jsbsim_airframe import ENVELOPE_MPS, JsbsimAirframe
from sim_vehicles.world import World

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=True)


def test_autopilot_turns_holds_speed_and_height(mission: Mission) -> None:
    a = make_airframe("jsbsim", mission.uavs)
    assert isinstance(a, JsbsimAirframe)
    want_h = np.asarray(wrap_pi(a.heading_rad + np.radians([90.0, -90.0, 45.0, 180.0])))
    want_v = np.array([32.0, 45.0, 35.0, 40.0])
    want_z = a.position_m[:, 2] + np.array([0.0, 60.0, -40.0, 0.0])
    a.set_commands(want_h, want_v, want_z)
    bank, beta = [], []
    for _ in range(180):  # 90 s
        a.step(0.5)
        bank.append([abs(f["attitude/phi-rad"]) for f in a.fdms])
        beta.append([abs(f["aero/beta-rad"]) for f in a.fdms])
    # the 45 deg limit (measured peaks 49.6 deg at 32 m/s, 46.4 / 45.7 deg at 45 / 40 m/s)
    assert np.max(bank) <= math.radians(51.0)
    # the rudder coordinates the turns: sideslip within 5.8 deg measured (8.4 deg without)
    assert np.max(beta) <= math.radians(7.0)
    assert np.all(np.abs(wrap_pi(a.heading_rad - want_h)) < math.radians(3.0))
    assert np.all(np.abs(a.speed_mps - want_v) < 1.0)  # measured: 0.1 m/s
    assert np.all(np.abs(a.position_m[:, 2] - want_z) < 10.0)  # measured: 1.2 m
    # speed targets are kept inside the c172p's envelope
    a.set_commands(np.nan, 20.0, np.nan)
    assert np.all(a.cmd_speed_mps >= ENVELOPE_MPS[0])


def test_world_flies_jsbsim_through_the_wind(mission: Mission) -> None:
    m = with_wind(mission, 10.0, 0.0)
    world = World(m, seed=1, airframe="jsbsim")
    still = World(mission, seed=1, airframe="jsbsim")
    pipe = Pipeline(m)
    for _ in range(3):
        out = pipe.step(world.observe())
        world.advance(out.commands)
        still.advance(out.commands)
    assert out.wind_mps is not None  # estimated from the jsbsim airframe's telemetry
    # sideslip (no rudder coordination) and climb put the air velocity off the heading and below
    # the true airspeed: the 3 s filter's error after 3 steps measured up to 3.2 m/s
    np.testing.assert_allclose(out.wind_mps, world.wind_mps, atol=4.0)
    drift = world.uav_position_m - still.uav_position_m  # the same flight through the air
    np.testing.assert_allclose(drift[:, :2], np.tile([0.0, -90.0], (4, 1)), atol=1e-6)


def test_check_says_when_the_speed_limits_do_not_fit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["check", str(MISSION), "--airframe", "jsbsim"]) == 2
    err = capsys.readouterr().err
    assert "fleet.uavs[0].speed" in err and "jsbsim" in err and "100.8..180 km/h" in err
    assert main(["check", str(MISSION), "--airframe", "arduplane"]) == 0
    data = yaml.safe_load(MISSION.read_text(encoding="utf-8"))
    fit = copy.deepcopy(data)
    fit["fleet"]["defaults"]["speed"] = {"min_kmh": 110.0, "max_kmh": 175.0}
    fit["fleet"]["defaults"]["speed_kmh"] = 120.0
    path = tmp_path / "fit.yaml"
    path.write_text(yaml.safe_dump(fit), encoding="utf-8")
    assert main(["check", str(path), "--airframe", "jsbsim"]) == 0
