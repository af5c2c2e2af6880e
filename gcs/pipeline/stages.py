"""The stages' contracts: one ``typing.Protocol`` per pipeline stage, and the step timer.

In the Stone Soup manner the types a stage exchanges (``AssociationResult``,
``AnlseResult``, ``TrackState``, ...) live apart from the algorithms: :class:`~gcs.pipeline.
pipeline.Pipeline` is written against these protocols, so any object with the same calls can be
passed in place of a default component (a subclass is not needed). The defaults are
:class:`~gcs.pipeline.association.SequentialAssociator`, :class:`~gcs.pipeline.anlse.Anlse`,
:class:`~gcs.pipeline.tracker.BearingTracker`, :class:`~gcs.pipeline.estimate_gate.
EstimateGate`, :class:`~gcs.pipeline.reacquire.RayReacquirer`, :class:`~gcs.pipeline.
allocation.KCoverageAllocator`, :class:`~gcs.pipeline.response.ResponseLearner`,
:class:`~gcs.pipeline.wind.WindEstimator` and, for guidance, the stages of
:mod:`gcs.pipeline.guidance_stage` (which has its own protocol, ``GuidanceStage``).
tests/test_stage_contracts.py checks that each default keeps its contract.

Frames and units: as the stages' modules (local ENU metres, seconds, radians).
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from gcs.pipeline.allocation import Allocation
from gcs.pipeline.anlse import AnlseResult, AssociatedBearings
from gcs.pipeline.association import AssociationResult
from gcs.pipeline.response import ResponseModel, ResponseState
from gcs.pipeline.tracker import TrackPrediction, TrackState
from gcs.pipeline.wind import WindState
from gcs.threats import ThreatMap
from gcs.types import BearingScan, FleetState

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@runtime_checkable
class AssociationStage(Protocol):
    """Step 1: each scan's detections to the N predicted targets (eq. 13)."""

    def __call__(
        self,
        scans: tuple[BearingScan, ...],
        predicted_m: FloatArray,
        predicted_unc_m: FloatArray,
        r0_m: FloatArray,
        threats: ThreatMap,
        *,
        predicted_cov_m2: FloatArray | None = None,
        clutter_density: FloatArray | None = None,
        p_detect: FloatArray | None = None,
        field_of_regard: FloatArray | None = None,
    ) -> AssociationResult: ...


@runtime_checkable
class EstimationStage(Protocol):
    """Step 2: a fix (N, 3) with its covariance from each target's J-tuple (ANLSE)."""

    def __call__(self, z: AssociatedBearings, prior_m: FloatArray | None = None) -> AnlseResult: ...


@runtime_checkable
class TrackingStage(Protocol):
    """Steps 2-3, recursive: the tracks' prediction and their update by the step's bearings."""

    lost_unc_m: float  # horizontal sigma past which a track is lost
    guard_ratio: float  # prior sigma / fix sigma above which a fix is computed as a guard
    surface_sigma_m: float  # sd of a surface target's height about the surface

    def start(self, initial_m: FloatArray) -> TrackState: ...

    def predict(self, st: TrackState, time_s: float) -> TrackPrediction: ...

    def association_cov(self, pred: TrackPrediction) -> FloatArray: ...

    def step(
        self,
        st: TrackState,
        pred: TrackPrediction,
        time_s: float,
        z: AssociatedBearings,
        fix_m: FloatArray,
        fix_cov_m2: FloatArray,
        fix_ok: BoolArray,
        expected: FloatArray | None = None,
    ) -> tuple[TrackState, BoolArray]: ...

    def guidance_point(
        self, st: TrackState, pred: TrackPrediction, time_s: float
    ) -> FloatArray: ...


@runtime_checkable
class GateStage(Protocol):
    """The estimate gate: which fixes are plausible, and which tracks give estimates."""

    def plausible(
        self,
        fix_m: FloatArray,
        fix_sigma_m: FloatArray,
        predicted_m: FloatArray,
        predicted_sigma_m: FloatArray,
        chi2: FloatArray | None = None,
        predicted_height_sigma_m: FloatArray | None = None,
    ) -> BoolArray: ...

    def radius_m(self, predicted_sigma_m: FloatArray) -> FloatArray: ...

    def estimate(
        self, position_m: FloatArray, sigma_m: FloatArray, initiated: BoolArray
    ) -> FloatArray: ...


@runtime_checkable
class ReacquisitionStage(Protocol):
    """A second association for lost targets over the left-over detections."""

    def __call__(
        self,
        detections: FloatArray,
        free: BoolArray,
        targets: IntArray,
        predicted_m: FloatArray,
        radius_m: FloatArray,
    ) -> tuple[AssociatedBearings, IntArray]: ...


@runtime_checkable
class AllocationStage(Protocol):
    """Step 4: UAVs (S, 2+) to predicted targets (N, 2+) (eq. 28-31)."""

    def __call__(
        self, uav_m: FloatArray, target_m: FloatArray, active: BoolArray | None = None
    ) -> Allocation: ...


@runtime_checkable
class ResponseStage(Protocol):
    """Each UAV's learned heading and speed response, from telemetry and the commands sent."""

    def start(self) -> ResponseState: ...

    def update(
        self,
        state: ResponseState,
        time_s: float,
        heading_rad: FloatArray,
        speed_mps: FloatArray,
        valid: BoolArray,
    ) -> ResponseState: ...

    def sent(
        self, state: ResponseState, heading_rad: FloatArray, speed_mps: FloatArray
    ) -> ResponseState: ...

    def model(self, state: ResponseState) -> ResponseModel: ...


@runtime_checkable
class WindStage(Protocol):
    """Each UAV's wind estimate from its telemetry."""

    def start(self) -> WindState: ...

    def update(self, state: WindState, fleet: FleetState, active: BoolArray) -> WindState: ...


class StepTimer:
    """Wall time per stage of one step (ms): :meth:`lap` closes the running stage's interval.

    ``StepTimer()`` starts the first interval; ``lap("association")`` ends it and names it,
    and the next begins at once, so the laps add up to the step. A name lapped twice adds up.
    ``ms`` is what :class:`~gcs.types.StepOutput` reports as ``stage_ms``, the figure the bench
    and the evaluator read.
    """

    __slots__ = ("_t", "ms")

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.ms[name] = self.ms.get(name, 0.0) + (now - self._t) * 1e3
        self._t = now

    def skip(self, name: str) -> None:
        """Report ``name`` as 0 ms this step (a stage that did not run), if not timed yet."""
        self.ms.setdefault(name, 0.0)

    def split(self, name: str, into: str, ms: float) -> None:
        """Move ``ms`` of the time lapped as ``name`` to ``into`` (a stage that reports its
        own part, e.g. the guidance stage's dummy-target planning)."""
        part = min(max(ms, 0.0), self.ms.get(name, 0.0))
        self.ms[name] = self.ms.get(name, 0.0) - part
        self.ms[into] = self.ms.get(into, 0.0) + part
