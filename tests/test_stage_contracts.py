"""Pipeline.step against its stage protocols: the defaults keep them, a duck-typed stage can
replace one, the step timer reports every stage, and a failing stage leaves the state as it was."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.mission_file import load_mission
from gcs.pipeline import stages
from gcs.pipeline.allocation import Allocation, KCoverageAllocator
from gcs.pipeline.guidance_stage import GuidanceInput, GuidanceOutput
from gcs.pipeline.pipeline import STAGES, Pipeline, PipelineState
from gcs.types import StepInput
from sim_vehicles.world import World

ROOT = Path(__file__).resolve().parent.parent
MISSION = load_mission(ROOT / "missions" / "paper-4uav.yaml", include_truth=True)


def _inputs(n: int) -> list[StepInput]:
    """The first ``n`` inputs of a paper-4uav closed loop (seed 0, 1 deg)."""
    world = World(MISSION, seed=0, noise_sigma_rad=math.radians(1.0))
    pipe = Pipeline(MISSION)
    out = []
    for _ in range(n):
        inp = world.observe()
        out.append(inp)
        world.advance(pipe.step(inp).commands)
    return out


def _same_state(a: PipelineState, b: PipelineState) -> bool:
    def eq(x: Any, y: Any) -> bool:
        if hasattr(x, "__dataclass_fields__"):
            return all(eq(getattr(x, f.name), getattr(y, f.name)) for f in fields(x))
        if isinstance(x, np.ndarray):
            return np.array_equal(x, y, equal_nan=x.dtype.kind == "f")
        return bool(x == y)

    return eq(a, b)


def test_defaults_keep_their_protocols() -> None:
    pipe = Pipeline(MISSION)
    pairs = [
        (pipe.associator, stages.AssociationStage),
        (pipe.estimator, stages.EstimationStage),
        (pipe.tracker, stages.TrackingStage),
        (pipe.gate, stages.GateStage),
        (pipe.reacquirer, stages.ReacquisitionStage),
        (pipe.allocator, stages.AllocationStage),
        (pipe.response, stages.ResponseStage),
        (pipe.wind, stages.WindStage),
    ]
    for component, protocol in pairs:
        assert isinstance(component, protocol), (component, protocol)
    assert not isinstance(object(), stages.AllocationStage)


@dataclass(frozen=True)
class NearestFirst:
    """An allocation stage that is no KCoverageAllocator (duck-typed): it wraps one and
    counts its calls."""

    inner: KCoverageAllocator
    calls: list[int]

    def __call__(
        self, uav_m: np.ndarray, target_m: np.ndarray, active: np.ndarray | None = None
    ) -> Allocation:
        self.calls.append(1)
        return self.inner(uav_m, target_m, active)


def test_a_duck_typed_stage_replaces_the_default() -> None:
    inputs = _inputs(4)
    calls: list[int] = []
    swapped = Pipeline(MISSION, allocator=NearestFirst(KCoverageAllocator(coverage_k=2), calls))
    plain = Pipeline(MISSION)
    for inp in inputs:
        a, b = swapped.step(inp), plain.step(inp)
        np.testing.assert_array_equal(a.commands.heading_rad, b.commands.heading_rad)
    assert calls == [1] * len(inputs)


def test_the_step_timer_reports_every_stage() -> None:
    import time

    pipe = Pipeline(MISSION)
    for inp in _inputs(3):
        t0 = time.perf_counter()
        out = pipe.step(inp)
        wall_ms = (time.perf_counter() - t0) * 1e3
        assert tuple(out.stage_ms) == tuple(s for s in STAGES if s in out.stage_ms)
        assert set(out.stage_ms) == set(STAGES)
        assert all(v >= 0.0 for v in out.stage_ms.values())
        assert out.stage_ms["association"] > 0.0 and out.stage_ms["guidance"] > 0.0
        # the laps tile the step: their sum is the step's wall time, less only the timer's
        # own start-up and the return
        assert 0.8 * wall_ms <= sum(out.stage_ms.values()) <= wall_ms


def test_step_timer_laps_add_up() -> None:
    timer = stages.StepTimer()
    timer.lap("a")
    timer.lap("b")
    timer.lap("a")
    timer.skip("c")
    timer.skip("a")
    assert list(timer.ms) == ["a", "b", "c"] and timer.ms["c"] == 0.0
    before = dict(timer.ms)
    timer.split("a", "d", 1e9)  # at most what was lapped moves
    assert timer.ms["a"] == 0.0 and timer.ms["d"] == before["a"]


class _Boom(RuntimeError):
    pass


@dataclass(frozen=True)
class FailingGuidance:
    """A guidance stage that fails on demand (after the fusion, allocation, response and wind
    stages of the step have all run)."""

    memory_width: int = 1

    def __call__(self, inp: GuidanceInput) -> GuidanceOutput:
        raise _Boom("guidance failed")


def test_a_failing_stage_leaves_the_state_as_it_was() -> None:
    inputs = _inputs(6)
    pipe = Pipeline(MISSION)
    ref = Pipeline(MISSION)
    for inp in inputs[:3]:
        pipe.step(inp)
        ref.step(inp)
    before = pipe.state
    good_stage = pipe.stage
    pipe.stage = FailingGuidance()
    with pytest.raises(_Boom, match="guidance failed"):
        pipe.step(inputs[3])
    assert pipe.state is before
    assert _same_state(pipe.state, ref.state)
    # the pipeline goes on as if the failed step had never been tried
    pipe.stage = good_stage
    for inp in inputs[3:]:
        a, b = pipe.step(inp), ref.step(inp)
        np.testing.assert_array_equal(a.commands.heading_rad, b.commands.heading_rad)
        np.testing.assert_array_equal(a.estimates.position_m, b.estimates.position_m)
    assert _same_state(pipe.state, ref.state)


def test_a_failing_fusion_stage_leaves_the_state_as_it_was() -> None:
    inputs = _inputs(4)
    pipe = Pipeline(MISSION)
    pipe.step(inputs[0])
    before = pipe.state
    snapshot = Pipeline(MISSION)
    snapshot.step(inputs[0])

    def broken(*args: Any, **kw: Any) -> Allocation:
        raise _Boom("allocation failed")

    good = pipe.allocator
    pipe.allocator = broken
    with pytest.raises(_Boom, match="allocation failed"):
        pipe.step(inputs[1])
    assert pipe.state is before and _same_state(pipe.state, snapshot.state)
    pipe.allocator = good
    pipe.step(inputs[1])
    assert pipe.state is not before
