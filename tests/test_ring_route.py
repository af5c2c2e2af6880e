"""The ring's per-follower route planner across hills (gcs.pipeline.ring_route, the ring's
``hill_plan_s`` option, off by default)."""

from __future__ import annotations

import math

import numpy as np

from gcs.mission import HardThreat
from gcs.pipeline.case_guidance import UavLimits
from gcs.pipeline.guidance_stage import GuidanceInput
from gcs.pipeline.ring_guidance import RingGuidance
from gcs.pipeline.ring_route import RoutePlanner
from gcs.threats import ThreatMap

W20 = math.radians(20.0)


def _limits(n: int) -> tuple[np.ndarray, ...]:
    one = np.ones(n)
    return (20.0 * one, 50.0 * one, -3.0 * one, 3.0 * one, -W20 * one, W20 * one)


def _hill(x: float, y: float, a: float = 800.0) -> ThreatMap:
    return ThreatMap.build(
        (HardThreat(name="h", center_m=(x, y, 0.0), semi_axes_m=(a, a, 1500.0)),), ()
    )


def test_score_to_go_counts_the_steps_a_cell_can_stay_in_the_disc() -> None:
    """No hill, no weights: the value of the target's own cell at step 1 is every step of the
    horizon (a 10 m/s target, a follower that can keep up), and a cell 3 km ahead of the
    target's path gains the steps after the target reaches it."""
    pl = RoutePlanner(horizon_s=60.0, err_weight=0.0, spacing_weight=0.0)
    empty = ThreatMap.build((), ())
    p = np.array([[0.0, 0.0]])
    w = np.array([[10.0, 0.0]])
    org, val, blocked = pl.values(p, np.array([500.0]), np.array([50.0]), p, w,
                                  np.zeros((1, 0)), math.pi / 2, empty)  # fmt: skip
    assert not blocked.any()
    t = pl.n_steps()
    at = pl.lookup(org, val[:, 1], np.array([[[30.0, 0.0]]]))
    assert at[0, 0] == t
    # 1.6 km ahead of it (one step's reach 150 m on 50 m cells, the target coming 30 m a
    # step: 1750 - 180 j m apart at step j): out of the disc at steps 1-4, in from step 5 on
    far = pl.lookup(org, val[:, 1], np.array([[[1600.0, 0.0]]]))[0, 0]
    assert far == t - 4
    # the window ends 1.8 R_sf + 300 m beyond the path and the follower: blocked outside
    assert pl.lookup(org, val[:, 1], np.array([[[3000.0, 0.0]]]))[0, 0] < -1e5


def test_blocked_cells_are_the_grown_hill_at_the_followers_height() -> None:
    pl = RoutePlanner(horizon_s=30.0)
    tm = _hill(1500.0, 0.0, 600.0)
    p = np.array([[0.0, 0.0], [0.0, 0.0]])
    w = np.array([[10.0, 0.0], [10.0, 0.0]])
    z = np.array([100.0, 1490.0])  # near the top the section is small
    org, _, blocked = pl.values(p, z, np.array([50.0, 50.0]), p, w, np.zeros((2, 0)),
                                math.pi / 2, tm)  # fmt: skip
    i = int(round((1500.0 - org[0, 0]) / pl.cell_m))
    j = int(round((0.0 - org[0, 1]) / pl.cell_m))
    assert blocked[0, i, j] and not blocked[0, 0, 0]
    assert blocked[0].sum() > 3 * blocked[1].sum() > 0
    # grown by the margin and the pad: 600 + 150 m (a cell 700 m from the centre blocked, one
    # 800 m from it not)
    edge = int(round((1500.0 - 700.0 - org[0, 0]) / pl.cell_m))
    assert blocked[0, edge, j] and not blocked[0, edge - 2, j]


def test_a_follower_behind_a_fast_target_chases_at_full_speed() -> None:
    """In the open, 1.2 km behind a 40 m/s target, heading with it: full speed, straight on."""
    pl = RoutePlanner()
    empty = ThreatMap.build((), ())
    vel, _ = pl.plan(
        np.array([[-1200.0, 0.0]]), np.zeros(1), np.array([45.0]), np.array([500.0]),
        _limits(1), np.zeros((1, 2)), np.array([[40.0, 0.0]]), np.zeros((1, 0)), math.pi / 2,
        empty,
    )  # fmt: skip
    assert vel[0, 0] == 50.0 and abs(vel[0, 1]) < 1e-9  # v + a_max dt capped, no turn


def test_the_planned_step_goes_round_a_hill_on_the_free_side() -> None:
    """A follower heading east straight at a hill whose grown edge is 600 m ahead, its target
    beside it going east past the hill's north side: the first primitive turns left (north),
    its path clear of the hill grown by the margin, however the spacing term weighs."""
    tm = _hill(1700.0, -600.0, 700.0)
    for sw in (0.0, 0.1, 0.3):
        pl = RoutePlanner(spacing_weight=sw)
        p = np.array([[0.0, -600.0]])
        vel, score = pl.plan(
            p, np.zeros(1), np.array([40.0]), np.array([500.0]), _limits(1),
            np.array([[0.0, 400.0]]), np.array([[30.0, 0.0]]), np.array([[math.pi / 2]]),
            math.pi / 2, tm,
        )  # fmt: skip
        assert vel[0, 1] > 0.0, sw
        assert score[0] > 0.0


def _stage_input(threats: ThreatMap) -> GuidanceInput:
    """Two followers beside a 40 m/s target driving east (the ring's K = 2 formation)."""
    one = np.ones(2)
    lim = UavLimits(20.0 * one, 50.0 * one, -3.0 * one, 3.0 * one, -W20 * one, W20 * one)
    return GuidanceInput(
        position_m=np.array([[0.0, 500.0, 500.0], [0.0, -500.0, 750.0]]),
        heading_rad=np.zeros(2), speed_mps=np.full(2, 40.0), limits=lim,
        active=np.ones(2, bool), assignment=np.zeros(2, np.int64),
        target_position_m=np.array([[120.0, 0.0, 0.0]]),
        target_velocity_mps=np.array([[40.0, 0.0, 0.0]]), target_heading_rad=np.zeros(1),
        threats=threats, memory=np.full((1, 3), np.nan),
    )  # fmt: skip


def test_the_option_is_off_by_default_and_idle_away_from_hills() -> None:
    """``hill_plan_s`` is 0 by default; on, with no hill on the target's way, the stage's
    commands are the default's (the trigger never fires: only numpy's path is taken)."""
    assert RingGuidance().hill_plan_s == 0.0
    inp = _stage_input(_hill(0.0, 9000.0, 500.0))
    ref = RingGuidance()(inp)
    got = RingGuidance(hill_plan_s=120.0)(inp)
    np.testing.assert_allclose(got.heading_rad, ref.heading_rad, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.speed_mps, ref.speed_mps, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.dummy_m, ref.dummy_m, rtol=0, atol=1e-9)


def test_the_option_plans_the_followers_of_a_target_driving_at_a_hill() -> None:
    """A hill 2 km ahead on the target's path: the planner takes over both followers (their
    commands change), and neither commanded heading is flown into the hill grown by the margin
    within the step."""
    tm = _hill(2500.0, 0.0, 800.0)
    inp = _stage_input(tm)
    ref = RingGuidance()(inp)
    got = RingGuidance(hill_plan_s=120.0, hill_plan_tol=0.0)(inp)
    assert not np.allclose(got.heading_rad, ref.heading_rad)
    end = inp.position_m[:, :2] + 3.0 * got.speed_mps[:, None] * np.stack(
        [np.cos(got.heading_rad), np.sin(got.heading_rad)], -1
    )
    assert not tm.inside_hard(np.column_stack([end, inp.position_m[:, 2]]), 100.0).any()
