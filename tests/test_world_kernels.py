"""The emulator's compiled kernels (sim_vehicles.world_kernels) against the numpy code they
replace (run with the kernels switched off, gcs.kernel_config)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from gcs import kernel_config
from gcs.mission import Mission, TargetTruth
from gcs.mission_file import load_mission
from gcs.threats import ThreatMap
from sim_vehicles import world_kernels
from sim_vehicles.kinematics import FleetKinematics, apply_guided_targets
from sim_vehicles.sensor import BearingSensorModel
from sim_vehicles.targets import TargetMotion

pytestmark = pytest.mark.skipif(not kernel_config.enabled(), reason="STANDOFF_KERNELS=numpy")

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)


@pytest.fixture
def kernels_on() -> Iterator[None]:
    before = kernel_config.use_kernels(True)
    yield
    kernel_config.use_kernels(before)


def _numpy(f, *a):  # type: ignore[no-untyped-def]
    before = kernel_config.use_kernels(False)
    try:
        return f(*a)
    finally:
        kernel_config.use_kernels(before)


_STATE = ("position_m", "heading_rad", "speed_mps", "distance_flown_m", "turn_rate_radps",
          "accel_mps2", "climb_rate_mps")  # fmt: skip


def test_fleet_step_kernel_matches_the_closed_form(mission: Mission, kernels_on: None) -> None:
    """Random commands (saturating and not, loitering, NaN kept targets), several steps of odd
    lengths: the compiled step and numpy's closed form agree to the last bits of sin/cos."""
    rng = np.random.default_rng(3)
    for _trial in range(40):
        ref, got = FleetKinematics(mission.uavs), FleetKinematics(mission.uavs)
        for k in range(4):
            hdg = rng.uniform(-4.0, 4.0, 4)
            hdg[rng.random(4) < 0.2] = np.nan
            cmd = (hdg, rng.uniform(5.0, 70.0, 4), rng.uniform(300.0, 3000.0, 4))
            loiter = rng.random(4) < 0.2
            for kin in (ref, got):
                kin.set_commands(*cmd)
                kin.loiter(loiter)
            dt = [3.0, 0.7, 3.0, 10.0][k]
            p_ref = _numpy(ref.step, dt)
            p_got = got.step(dt)
            np.testing.assert_allclose(p_got, p_ref, rtol=1e-13, atol=1e-9)
            for f in _STATE:
                np.testing.assert_allclose(getattr(got, f), getattr(ref, f), rtol=1e-13,
                                           atol=1e-12, err_msg=f)  # fmt: skip
        assert got.time_s == ref.time_s


def test_fleet_step_kernel_is_what_the_substep_loop_integrates(mission: Mission) -> None:
    """The model's definition (step_reference's substep loop) against the compiled step."""
    got, ref = FleetKinematics(mission.uavs), FleetKinematics(mission.uavs)
    for kin in (got, ref):
        kin.set_commands(np.array([3.0, -3.0, 0.2, 1.0]), np.full(4, 40.0), np.full(4, 1500.0))
    for _ in range(10):
        got.step(3.0)
        ref.step_reference(3.0)
    for f in _STATE:
        np.testing.assert_allclose(getattr(got, f), getattr(ref, f), rtol=1e-9, atol=1e-9)


def test_target_state_kernel_matches_reference(mission: Mission, kernels_on: None) -> None:
    """The mission's (looping) targets, one that stops at its path's end and one at rest at a
    single waypoint: positions and velocities bit-identical, before t = 0 included."""
    assert mission.truth is not None
    extra = (
        TargetTruth("stops", np.array([[0.0, 0.0], [500.0, 0.0], [500.0, 800.0]]),
                    np.array([0.0, 30.0, 60.0]), np.array([5.0, 12.0, 0.5]), 2.0, False),
        TargetTruth("still", np.array([[100.0, -50.0]]), np.array([0.0]), np.array([0.0])),
    )  # fmt: skip
    motion = TargetMotion((*mission.truth, *extra))
    for t in np.concatenate([[-3.0, 0.0], np.linspace(0.1, 6000.0, 997)]):
        ref = motion._state_reference(float(t))
        got = motion._state(float(t))
        assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1]), t
    assert np.array_equal(motion.velocity(6000.0)[-2], np.zeros(3))  # stopped at its end


def test_scan_kernel_detects_and_measures_as_reference(mission: Mission, kernels_on: None) -> None:
    """Same seeds, random geometry among the mission's hills (masking), constant and range
    dependent Pd: identical detections and counts, angles equal to rounding."""
    tmap = ThreatMap.from_mission(mission)
    rng = np.random.default_rng(7)
    ref = BearingSensorModel(mission, tmap, np.random.default_rng(11))
    got = BearingSensorModel(mission, tmap, np.random.default_rng(11))
    for sm in (ref, got):
        sm.p_detect = np.array([np.nan, 0.7, np.nan, np.nan])
        sm.max_range_m = np.array([np.inf, np.inf, 15e3, np.inf])
    n_det = 0
    for k in range(400):
        u = np.column_stack([rng.uniform(-15e3, 15e3, (4, 2)), rng.uniform(100.0, 3000.0, 4)])
        p = np.column_stack([rng.uniform(-15e3, 15e3, (3, 2)), np.zeros(3)])
        s_ref, d_ref = _numpy(ref.scan, 3.0 * k, u, p)
        s_got, d_got = got.scan(3.0 * k, u, p)
        assert np.array_equal(d_ref, d_got)
        n_det += int(d_ref.sum())
        for a, b in zip(s_ref, s_got, strict=True):
            assert (a.uav_index, a.time_s) == (b.uav_index, b.time_s)
            assert np.array_equal(a.sensor_position_m, b.sensor_position_m)
            for f in ("azimuth_rad", "elevation_rad"):
                np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=0, atol=1e-14)
            assert np.array_equal(a.sigma_az_rad, b.sigma_az_rad)
            assert np.array_equal(a.sigma_el_rad, b.sigma_el_rad)
    assert 0 < n_det < 400 * 12  # some detected, some masked or missed


def test_world_warm_up_compiles_what_a_step_uses(mission: Mission) -> None:
    """After World() the closed loop adds no specialisation to the world's kernels."""
    from gcs.tools.closed_loop import run_closed_loop
    from sim_vehicles.world import World

    World(mission, seed=0)
    kernels = (world_kernels._fleet_step, world_kernels._target_state, world_kernels._scan,
               world_kernels._path_checks, world_kernels._inside_any,
               world_kernels._guided_targets)  # fmt: skip
    before = [len(k.signatures) for k in kernels]
    assert all(n >= 1 for n in before)
    run_closed_loop(mission, 0, noise_sigma_rad=math.radians(1.0), steps=5)
    run_closed_loop(mission, 0, true_trajectories=True, noise_sigma_rad=0.0, steps=5)
    assert [len(k.signatures) for k in kernels] == before


def _hills(tmap: ThreatMap) -> tuple[np.ndarray, ...]:
    c, s, centre, axes, _ = tmap.guidance_hills
    return (centre, np.ascontiguousarray(tmap.hard_shape_inv), c, s, axes)


def test_path_checks_kernel_matches_the_threat_map(mission: Mission, kernels_on: None) -> None:
    """Points round the mission's hills (inside, near and far; several checks per UAV): the
    compiled incursion flags equal ThreatMap.inside_hard's and the least clearance is
    ThreatMap.hard_clearance_m's bit for bit (its numpy bisection)."""
    tmap = ThreatMap.from_mission(mission)
    rng = np.random.default_rng(5)
    centre, axes = tmap.hard_center_m, tmap.hard_semi_axes_m
    n_in = n_near = 0
    for _ in range(300):
        hill = rng.integers(0, tmap.n_hard, (6, 4))
        off = rng.normal(0.0, 1.0, (6, 4, 3)) * axes[hill] * rng.uniform(0.2, 2.5)
        pts = centre[hill] + off
        pts[..., 2] = np.abs(pts[..., 2])
        ref_in = _numpy(lambda p=pts: tmap.inside_hard(p).any(axis=0))
        ref_cl = _numpy(lambda p=pts: tmap.hard_clearance_m(p).min(axis=0))
        got_in, got_cl = world_kernels.path_checks(pts, _hills(tmap))
        assert np.array_equal(got_in, ref_in)
        assert np.array_equal(got_cl, ref_cl)
        now = world_kernels.inside_hard(pts[-1], _hills(tmap))
        assert np.array_equal(now, _numpy(tmap.inside_hard, pts[-1]))
        n_in += int(ref_in.sum())
        n_near += int((ref_cl < 1000.0).sum())
    assert 0 < n_in < 1200 and n_near > n_in  # both outcomes seen, clearances bisected


def test_guided_targets_kernel_merges_as_numpy(mission: Mission, kernels_on: None) -> None:
    """Random commands with NaN (kept) entries, masks and loiters: the compiled merge gives
    numpy's targets, loiter flags and new-heading mask exactly."""
    rng = np.random.default_rng(9)
    ref, got = FleetKinematics(mission.uavs), FleetKinematics(mission.uavs)
    for _ in range(200):
        cmd = [rng.uniform(-9.0, 9.0, 4), rng.uniform(0.0, 90.0, 4), rng.uniform(0.0, 3e3, 4)]
        for c in cmd:
            c[rng.random(4) < 0.3] = np.nan
        mask = None if rng.random() < 0.3 else rng.random(4) < 0.7
        loiter = rng.random(4) < 0.3
        ref.loiter(loiter)
        got.loiter(loiter)
        use_ref = _numpy(apply_guided_targets, ref, *cmd, mask)
        use_got = apply_guided_targets(got, *cmd, mask)
        assert np.array_equal(use_ref, use_got)
        for f in ("cmd_heading_rad", "cmd_speed_mps", "cmd_altitude_m", "loitering"):
            assert np.array_equal(getattr(ref, f), getattr(got, f)), f
