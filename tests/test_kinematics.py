"""The closed-form fleet step against the substep loop it solves (sim_vehicles.kinematics)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.mission_file import load_mission
from sim_vehicles.kinematics import FleetKinematics, _lag_increments

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize(("dt_s", "substeps"), [(3.0, None), (0.5, None), (0.37, None), (3.0, 7)])
def test_closed_form_step_is_the_substep_loop(dt_s: float, substeps: int | None) -> None:
    """Random heading, speed and altitude commands and loiters, 12 UAVs, 300 steps: the closed
    form stays within 1e-8 m / 1e-11 rad of the loop (measured: 7e-10 m, 1.2e-13 rad over 430
    steps of 3 s), so it is the same model, not an approximation of it."""
    m = load_mission(ROOT / "missions" / "large-12uav.yaml", include_truth=True)
    rng = np.random.default_rng(5)
    fast, ref = FleetKinematics(m.uavs), FleetKinematics(m.uavs)
    for k in range(300):
        hdg = rng.uniform(-np.pi, np.pi, fast.n)
        spd = rng.uniform(10.0, 60.0, fast.n)
        alt = fast.position_m[:, 2] + rng.normal(0.0, 80.0, fast.n)
        keep = rng.random(fast.n) < 0.2  # some UAVs keep their last setpoint
        loiter = rng.random(fast.n) < (0.3 if k % 40 == 5 else 0.0)
        for kin in (fast, ref):
            kin.set_commands(hdg, spd, alt, mask=~keep)
            kin.loiter(loiter)
        path = fast.step(dt_s, substeps)
        ref.step_reference(dt_s, substeps)
        np.testing.assert_allclose(fast.position_m, ref.position_m, rtol=0, atol=1e-8)
        np.testing.assert_array_equal(path[-1], fast.position_m)
        dpsi = np.angle(np.exp(1j * (fast.heading_rad - ref.heading_rad)))
        assert np.abs(dpsi).max() < 1e-11
        np.testing.assert_allclose(fast.speed_mps, ref.speed_mps, rtol=0, atol=1e-10)
        np.testing.assert_allclose(fast.distance_flown_m, ref.distance_flown_m, rtol=1e-12)
        for attr in ("turn_rate_radps", "accel_mps2", "climb_rate_mps"):
            np.testing.assert_allclose(getattr(fast, attr), getattr(ref, attr), atol=1e-9)
    assert fast.time_s == pytest.approx(ref.time_s)


def test_lag_increments_saturate_then_decay() -> None:
    """e0 = 10, limit 1 per substep, k = 0.5: eight substeps at the limit (while k e > 1, until
    e = 2), then halving: the discrete lag written out by hand."""
    d = _lag_increments(np.array([10.0, -10.0, 1.0]), np.full(3, 0.5), -1.0, 1.0, 12)
    np.testing.assert_allclose(d[:8, 0], 1.0)
    np.testing.assert_allclose(d[8:, 0], [1.0, 0.5, 0.25, 0.125])
    np.testing.assert_allclose(d[:, 1], -d[:, 0])
    np.testing.assert_allclose(d[:, 2], 0.5 ** np.arange(1, 13))
    # whatever the start, the sum never passes the target
    for e0 in np.linspace(-25.0, 25.0, 101):
        s = _lag_increments(np.array([e0]), np.array([0.3]), -2.0, 2.0, 50).sum()
        assert abs(s) <= abs(e0) + 1e-12 and np.sign(s) in (0.0, np.sign(e0))
