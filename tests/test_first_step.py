"""A fleet that joins one by one: a first step on one scan must not poison the pipeline.

The geometry of tests/test_sensors_only.py's scoring flight, offline: UAVs 1 and 2 of
missions/paper-4uav.yaml fly straight east at 30 m/s (stand-in autopilots that ignore the
commands), UAVs 3 and 4 are absent, and the emulator's sensor model draws every step's bearings.
In that flight a first step on one scan (the second plane's clock not yet mapped) was followed by
no confirmed track in 21 steps; offline the pipeline confirms at the same step either way. The
daemon flights differed in the second plane's noise draws, not in the pipeline: its sensor's random
stream starts at its first scan, so a plane that joins one scan late gets every later draw shifted
by one, and in this two-plane geometry almost every fix is wider than the estimate gate's 400 m,
so whether one passes within 21 steps depends on the draws (6 of 20 seeds never confirm even with
every scan).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcs.mission import Mission
from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.tracker import CONFIRMED, TENTATIVE, TrackState
from gcs.types import FleetState, StepInput
from sim_vehicles.world import World

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"
SPEED_MPS = 30.0


def _fly(
    mission: Mission, steps: int, late_from: int = 0, seed: int = 0
) -> tuple[list[TrackState], list[float]]:
    """Step a fresh pipeline; before step ``late_from`` UAV 2 is unheard (no telemetry, no scan).

    Every step draws all four sensors (so UAV 2's later bearings are the same draws whether or
    not it was heard at first). Returns the track state after each step and the steps' times."""
    world = World(mission, seed=seed)
    pipe = Pipeline(mission)
    p0 = np.array([u.position_m for u in mission.uavs], float)
    s = mission.n_uavs
    out: list[TrackState] = []
    times: list[float] = []
    for k in range(steps):
        t = k * mission.params.dt_s
        truth_pos = p0 + np.array([SPEED_MPS * t, 0.0, 0.0])
        scans, _ = world.sensor.scan(
            t, truth_pos, world.targets.position(t), world.sigma_az_rad, world.sigma_el_rad
        )
        heard = np.arange(s) < (1 if k < late_from else 2)
        pos = np.where(heard[:, None], truth_pos, np.nan)
        fleet = FleetState(
            t,
            pos,
            np.where(heard, 0.0, np.nan),
            np.where(heard, SPEED_MPS, np.nan),
            heard.copy(),
        )
        kept = tuple(sc for sc in scans if heard[sc.uav_index])
        res = pipe.step(StepInput(t, fleet, kept))
        times.append(res.time_s)
        out.append(pipe.state.track)  # frozen; each step makes a new one
    return out, times


def _first_confirmed(states: list[TrackState], times: list[float]) -> list[float | None]:
    n = states[0].status.size
    return [
        next((t for st, t in zip(states, times, strict=True) if st.status[i] == CONFIRMED), None)
        for i in range(n)
    ]


def test_first_step_on_one_scan_confirms_at_the_same_step() -> None:
    """Step 0 on UAV 1's scan alone (UAV 2 joins at step 1) against both from the start: the same
    tracks, confirmed at the same time (seed 4: target 2 at t = 3 s; since fixes are refined on
    the surface most seeds confirm at t = 0 with both scans, so the one-scan step cannot be
    compared there), and after the last step the same state to rounding."""
    m = load_mission(MISSION, include_truth=True)
    steps = 17  # t = 0 .. 48 s
    both, t_both = _fly(m, steps, seed=4)
    late, t_late = _fly(m, steps, late_from=1, seed=4)
    assert t_late == t_both and t_late[0] == 0.0
    # the one-scan step left the tracks tentative, stamped at its time, never updated
    assert (late[0].status == TENTATIVE).all()
    assert np.isnan(late[0].last_update_s).all() and (late[0].time_s == 0.0).all()
    conf_both = _first_confirmed(both, t_both)
    conf_late = _first_confirmed(late, t_late)
    assert conf_both[1] is not None, conf_both  # the flight confirms something (non-vacuous)
    assert conf_late == conf_both
    a, b = both[-1], late[-1]
    np.testing.assert_array_equal(b.status, a.status)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.cov, a.cov, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(b.last_update_s, a.last_update_s)


def test_steps_with_one_sensor_missing_before_initiation_change_nothing_later() -> None:
    """UAV 2 unheard for the first three steps (t = 0, 3, 6 s; seed 0): one plane's steps start
    nothing, the track is confirmed at the second step with both (t = 12 s; with both from the
    start: t = 3; a tentative track's first fix is only a candidate, gcs.pipeline.initiation),
    and 36 s on both flights hold it at the same place within tens of metres."""
    m = load_mission(MISSION, include_truth=True)
    steps = 17
    both, t_both = _fly(m, steps)
    late, t_late = _fly(m, steps, late_from=3)
    conf_both = _first_confirmed(both, t_both)
    assert conf_both[1] is not None, conf_both
    join = t_late[3]
    dt = m.params.dt_s  # the first fix with both is a candidate, the next confirms it
    assert _first_confirmed(late, t_late) == [
        None if c is None else max(c, join + dt) for c in conf_both
    ]
    np.testing.assert_array_equal(late[-1].status, both[-1].status)
    d = np.linalg.norm(late[-1].x[:, :2] - both[-1].x[:, :2], axis=1)
    assert (d < 50.0).all(), d  # measured 28 m
