"""The ring's quality repairs: the shift-time cost's scope and the soft filter's turn-back."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.response import ResponseLearner
from gcs.pipeline.ring_guidance import RingGuidance, _Ctx
from gcs.threats import ThreatMap
from gcs.tools.closed_loop import run_closed_loop, with_alpha

PAPER = Path(__file__).resolve().parent.parent / "missions" / "paper-4uav.yaml"


def _ctx(speed_mps: float, k: int = 2) -> _Ctx:
    """One target at the origin moving along +x at ``speed_mps``, K followers 20-50 m/s."""
    ang = np.arange(k) * (np.pi / 2.0 if k == 2 else 2.0 * np.pi / k)
    return _Ctx(
        tgt_m=np.zeros((1, 2)), tgt_w=np.array([[speed_mps, 0.0]]), z_f=np.full((1, k), 500.0),
        v_min=np.full((1, k), 20.0), v_max=np.full((1, k), 50.0), slot_ang=ang[None, :],
        threats=ThreatMap.build((), ()),
    )  # fmt: skip


def test_shift_time_cost_only_about_a_fast_target_whose_followers_are_on_their_slots() -> None:
    """The shift-time cost (``shift_time_weight``) charges R_sf |delta| / (v_max - |w|) s per
    unit weight about a target at least as fast as its followers' minimum speed whose
    followers all sit within r_TH of their slots; nothing about a slower (orbited) target or
    while a follower is off its slot (the soft filter holds it), so the phase stays free."""
    stage = RingGuidance(shift_time_weight=40.0)
    sh = np.deg2rad(np.array([0.0, 20.0, -40.0]))
    fast = _ctx(30.0)
    on = 500.0 * np.stack([np.cos(fast.slot_ang), np.sin(fast.slot_ang)], -1)  # (1, K, 2)
    cost = stage._shift_time_cost(fast, sh, on, np.zeros(1))
    want = 40.0 * 500.0 * np.abs(sh) / (50.0 - 30.0)
    np.testing.assert_allclose(cost[0], want)
    assert not stage._shift_time_cost(_ctx(10.0), sh, on, np.zeros(1)).any()  # orbited
    off = on.copy()
    off[0, 1] += np.array([0.0, -400.0])  # one follower 400 m (> r_TH) off its slot
    assert not stage._shift_time_cost(fast, sh, off, np.zeros(1)).any()
    # the fitted phase is where the slots are: followers on the slots of phase 0.3 are on
    th = 0.3 + fast.slot_ang
    on3 = 500.0 * np.stack([np.cos(th), np.sin(th)], -1)
    assert stage._shift_time_cost(fast, sh, on3, np.array([0.3])).any()
    assert not stage._shift_time_cost(fast, sh, on3, np.array([0.3 + np.pi])).any()


def test_a_follower_held_on_a_soft_threat_contour_slows_to_turn_back() -> None:
    """paper-4uav, true target states, alpha 0.8, shift_time_weight 40: target 2 stops 1.7 km
    north of sam-5 (~700 s) and UAV 2 overshoots its slot towards the threat; the soft filter
    then holds it on G_TH less the buffer at 50 m/s, every turn back refused at that speed, and
    it rides the contour 3 km away for 150 s. With ``soft_turn_slow_deg`` it slows to the least
    reachable speed where it is held more than that far off its way and turns back inside the
    buffer (measured: at most 1068 m from the target over 600-820 s, against 3287 m)."""
    m = with_alpha(load_mission(PAPER, include_truth=True), 0.8)
    m = replace(m, params=replace(m.params, guidance="ring"))
    far = {}
    for slow in (60.0, 0.0):
        pipe = Pipeline(m, response=ResponseLearner.from_mission(m, True))
        assert isinstance(pipe.stage, RingGuidance)
        pipe.stage = replace(pipe.stage, shift_time_weight=40.0, soft_turn_slow_deg=slow)
        log, _ = run_closed_loop(
            m, 1, noise_sigma_rad=0.0, true_trajectories=True, steps=275, pipeline=pipe
        )
        k = (log.time_s >= 600.0) & (log.time_s <= 820.0)
        assert np.all(log.assignment[k, 1] == 1)
        d = np.hypot(*(log.uav_position_m[k, 1, :2] - log.target_true_m[k, 1, :2]).T)
        far[slow] = float(d.max())
        assert np.all(log.soft_threat[k] < log.g_th)
    assert far[60.0] < 1200.0, far
    assert far[0.0] > 2500.0, far
