"""Steps 5-6 as one swappable stage: from the allocation and the targets' prediction to setpoints.

Two implementations share the :class:`GuidanceStage` protocol (mission key
``algorithm.guidance``):

* ``paper`` (:class:`PaperGuidance`): the paper's dummy targets (eq. 32-34,
  :mod:`gcs.pipeline.dummy_targets`) followed by its case-based guidance (Table 1,
  :mod:`gcs.pipeline.case_guidance`); reproduces Table 3.
* ``ring`` (:class:`gcs.pipeline.ring_guidance.RingGuidance`): a free-phase standoff ring with
  orbits for slow targets, velocity feed-forward and separation between UAVs.

A stage is a frozen component; what it carries from one step to the next is the per-target array
``memory`` (N, ``memory_width``) that the pipeline keeps in its state (and checkpoints).

Frame: local ENU metres, headings psi counter-clockwise from +x (rad), speeds m/s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from gcs.pipeline.case_guidance import CaseGuidance, UavLimits
from gcs.pipeline.dummy_targets import DummyTargetPlanner
from gcs.pipeline.response import ResponseModel
from gcs.threats import ThreatMap

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class GuidanceInput:
    """What the guidance stage sees at step k (S UAVs, N targets)."""

    position_m: FloatArray  # (S, 3) UAV positions (finite; inactive rows are zeros)
    heading_rad: FloatArray  # (S,) psi
    speed_mps: FloatArray  # (S,) airspeed
    limits: UavLimits
    active: BoolArray  # (S,)
    assignment: IntArray  # (S,) allocated target, -1: none
    target_position_m: FloatArray  # (N, 2+) predicted position at t_k + dt
    target_velocity_mps: FloatArray  # (N, 3) predicted velocity at t_k + dt
    target_heading_rad: FloatArray  # (N,) predicted (or held) heading
    threats: ThreatMap
    memory: FloatArray  # (N, memory_width) what the stage kept from the previous step
    response: ResponseModel | None = None  # the UAVs' learned heading/speed response, if any
    # (S, 2) estimated ENU wind per UAV (gcs.pipeline.wind); None: plan in still air
    wind_mps: FloatArray | None = None


@dataclass(frozen=True)
class GuidanceOutput:
    """Setpoints of every UAV and the point each was sent towards."""

    dummy_m: FloatArray  # (S, 2) point (slot) the UAV is steered to at t_k + dt; NaN: none
    heading_rad: FloatArray  # (S,) commanded psi (NaN: inactive)
    speed_mps: FloatArray  # (S,) commanded airspeed (NaN: inactive)
    case: IntArray  # (S,) which rule gave the command (Table 1 case for the paper), 0 inactive
    memory: FloatArray  # (N, memory_width) to hand back next step
    planning_ms: float  # time spent placing the points (reported as the dummy_targets stage)


@runtime_checkable
class GuidanceStage(Protocol):
    """The contract both guidance laws keep (tests/test_guidance_stage.py checks it)."""

    @property
    def memory_width(self) -> int:
        """Columns of the per-target memory the stage keeps."""
        ...

    def __call__(self, inp: GuidanceInput) -> GuidanceOutput: ...


@dataclass(frozen=True)
class PaperGuidance:
    """The paper's steps 5 and 6: dummy targets then case-based guidance (memory: the formation
    turn of :class:`DummyTargetPlanner`, one column)."""

    planner: DummyTargetPlanner
    guidance: CaseGuidance
    memory_width: int = 1

    def __call__(self, inp: GuidanceInput) -> GuidanceOutput:
        t0 = time.perf_counter()
        dummies = self.planner(
            inp.position_m,
            inp.assignment,
            inp.target_position_m,
            inp.target_velocity_mps,
            inp.target_heading_rad,
            inp.threats,
            inp.memory[:, 0],
        )
        t1 = time.perf_counter()
        g = self.guidance(
            inp.position_m,
            inp.heading_rad,
            inp.speed_mps,
            inp.limits,
            dummies.position_m,
            dummies.velocity_mps,
            inp.threats,
            inp.active,
            inp.response,
            inp.wind_mps,
        )
        return GuidanceOutput(
            dummies.position_m,
            g.heading_rad,
            g.speed_mps,
            g.case,
            dummies.offset_rad[:, None].copy(),
            (t1 - t0) * 1e3,
        )
