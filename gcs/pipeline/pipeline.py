"""The one pipeline: the paper's six steps run once per step on what a ground station knows.

Fusion (steps 1-3) is recursive: association against each track's prediction
(:mod:`gcs.pipeline.association`, clutter-aware costs), ANLSE fixes only where a track needs one
(initiation, re-acquisition, the guard of a wide prior), a second association over the left-over
detections for lost tracks (:mod:`gcs.pipeline.reacquire`), the estimate gate
(:mod:`gcs.pipeline.estimate_gate`) and one iterated-EKF track per target
(:mod:`gcs.pipeline.tracker`).

The daemon, the offline evaluator and the benchmarks all drive this class; it does no I/O.
Each stage is a small frozen component with one call (Stone Soup style), typed by its protocol
(:mod:`gcs.pipeline.stages`), and can be swapped by passing any object that keeps the protocol to
the constructor. A step is timed stage by stage (:class:`~gcs.pipeline.stages.StepTimer`,
``StepOutput.stage_ms``) and its new state is committed only at its end.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from gcs.mission import Mission
from gcs.pipeline import fusion_kernels, guidance_kernels, kernels, response_kernels
from gcs.pipeline.allocation import KCoverageAllocator
from gcs.pipeline.anlse import Anlse
from gcs.pipeline.association import SequentialAssociator
from gcs.pipeline.bearings import nan_to_num
from gcs.pipeline.case_guidance import CaseGuidance, UavLimits
from gcs.pipeline.dummy_targets import DummyTargetPlanner
from gcs.pipeline.estimate_gate import EstimateGate
from gcs.pipeline.guidance_stage import GuidanceInput, GuidanceStage, PaperGuidance
from gcs.pipeline.reacquire import RayReacquirer
from gcs.pipeline.response import ResponseLearner, ResponseState
from gcs.pipeline.stages import (
    AllocationStage,
    AssociationStage,
    EstimationStage,
    GateStage,
    ReacquisitionStage,
    ResponseStage,
    StepTimer,
    TrackingStage,
    WindStage,
)
from gcs.pipeline.tracker import (
    LOST,
    TENTATIVE,
    BearingTracker,
    TrackPrediction,
    TrackState,
    surface_fix,
    take_rows,
)
from gcs.pipeline.wind import WindEstimator, WindState
from gcs.threats import ThreatMap
from gcs.types import GuidanceCommands, StepInput, StepOutput, TargetEstimates

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# the stages StepOutput.stage_ms reports, in step order (the guidance stage's own planning
# reported as dummy_targets)
STAGES = (
    "association",
    "anlse",
    "prediction",
    "allocation",
    "response",
    "wind",
    "dummy_targets",
    "guidance",
)


# a generous horizontal sigma of the best ANLSE fixes (m; they are ~10-30 m here): a prior wider
# than the tracker's guard ratio times this gets a fix computed as a guard
_BEST_FIX_SIGMA_M = 50.0


@dataclass
class PipelineState:
    """What the pipeline carries from one step to the next (all it needs to resume)."""

    track: TrackState
    guidance_memory: FloatArray  # (N, M) what the guidance stage keeps per target
    last_time_s: float | None = None  # time of the previous step
    response: ResponseState | None = None  # each UAV's learned heading/speed response
    wind: WindState | None = None  # each UAV's estimated wind (gcs.pipeline.wind)

    @property
    def formation_offset_rad(self) -> FloatArray:
        """(N,) first memory column: the paper's dummy formation turn per target (a view)."""
        return self.guidance_memory[:, 0]


class Pipeline:
    """Fusion, allocation, cooperation and guidance for one mission.

    ``step`` takes the step's :class:`~gcs.types.StepInput` (UAV telemetry, bearing scans) and
    returns the setpoints with the picture behind them. With ``StepInput.truth`` set, fusion is
    bypassed by the true target states (the paper's "true trajectories", noise level 0).
    """

    def __init__(
        self,
        mission: Mission,
        *,
        associator: AssociationStage | None = None,
        estimator: EstimationStage | None = None,
        tracker: TrackingStage | None = None,
        gate: GateStage | None = None,
        reacquirer: ReacquisitionStage | None = None,
        allocator: AllocationStage | None = None,
        planner: DummyTargetPlanner | None = None,
        guidance: CaseGuidance | None = None,
        response: ResponseStage | None = None,
        stage: GuidanceStage | None = None,
        wind: WindStage | None = None,
    ) -> None:
        """Stages default to the mission's parameters; any object keeping a stage's protocol
        (:mod:`gcs.pipeline.stages`) can replace it. ``response``: the stage that learns each
        UAV's heading and speed response (default :meth:`ResponseLearner.from_mission`; pass
        one with ``learn=False`` to plan with the mission's constants). ``planner`` and
        ``guidance`` are the parts of the default (paper) guidance stage; ``stage`` replaces
        the whole of it."""
        p = mission.params
        self.mission = mission
        self.threats = ThreatMap.from_mission(mission)
        self.associator = associator or SequentialAssociator(gate_sigma=p.association_gate_sigma)
        self.estimator = estimator or Anlse(
            eps_m=p.eps_m, max_iterations=p.max_iterations, rho_m=p.rho_m, max_pairs=p.max_pairs
        )
        self.tracker = tracker or BearingTracker(
            speed_max_mps=p.coast_speed_max_mps, stopped_speed_mps=p.stopped_speed_mps
        )
        self.gate = gate or EstimateGate(
            gate_m=p.gate_m, max_fix_sigma_m=p.max_estimate_uncertainty_m
        )
        self.reacquirer = reacquirer or RayReacquirer()
        self.allocator = allocator or KCoverageAllocator(coverage_k=p.coverage_k)
        self.planner = planner or DummyTargetPlanner(
            standoff_m=p.standoff_m,
            psi0_rad=p.psi0_rad,
            threat_margin_m=p.threat_margin_m,
            g_th=p.g_th,
        )
        self.guidance = guidance or CaseGuidance(
            dt_s=p.dt_s,
            alpha=p.alpha,
            g_th=p.g_th,
            r_th_m=p.r_th_m,
            k_v=p.k_v,
            k_r=p.k_r,
            margin_m=p.threat_margin_m,
        )
        self.response = response or ResponseLearner.from_mission(mission)
        self.wind = wind or WindEstimator(mission.n_uavs)
        u = mission.uavs
        self.limits = UavLimits(
            np.array([x.speed_min_mps for x in u]),
            np.array([x.speed_max_mps for x in u]),
            np.array([x.accel_min_mps2 for x in u]),
            np.array([x.accel_max_mps2 for x in u]),
            np.array([x.turn_rate_min_radps for x in u]),
            np.array([x.turn_rate_max_radps for x in u]),
        )
        self.r0_m = np.array([x.r0_m for x in u])
        # clutter density per sensor (rad^-2); a clean sensor is credited with 0.1 false alarm
        # per scan so that the gate, not a vanishing lambda, bounds what association accepts
        self.clutter_density = np.array(
            [max(x.false_alarms_per_scan, 0.1) / x.for_area_rad2 for x in u]
        )
        self.p_detect = np.array([np.nan if x.p_detect is None else x.p_detect for x in u])
        # (S, 3) each sensor's field of regard: [max range m, lowest, highest elevation rad];
        # None where every sensor sees the whole sphere at any range (nothing to scale)
        regard = np.array(
            [[x.max_range_m, x.for_el_min_rad, x.for_el_max_rad] for x in u], float
        ).reshape(-1, 3)
        whole = (
            ~np.isfinite(regard[:, 0]) & (regard[:, 1] <= -np.pi / 2) & (regard[:, 2] >= np.pi / 2)
        )
        self.field_of_regard: FloatArray | None = None if whole.all() else regard
        self.altitude_m = np.array([x.position_m[2] for x in u])
        initial = np.array([t.initial_position_m for t in mission.targets], float).reshape(-1, 3)
        self.stage = stage or make_guidance_stage(mission, self.planner, self.guidance)
        self.state = PipelineState(
            self.tracker.start(initial),
            _initial_memory(self.stage, len(initial)),
            response=self.response.start(),
            wind=self.wind.start(),
        )
        self.search_rate_radps = np.deg2rad(3.0)  # formation turn about a lost target's region
        kernels.warm_up()  # compiled kernels loaded before the first step, once per process
        fusion_kernels.warm_up()  # (the fusion side's, which chains some of the above)
        guidance_kernels.warm_up()  # (the guidance side's)
        response_kernels.warm_up()  # (the response learner's update and model)

    def prior(self, time_s: float) -> TrackPrediction:
        """p_hat(k|k-1) for the step at ``time_s``: what association matches reports against."""
        return self.tracker.predict(self.state.track, time_s)

    def step(self, inp: StepInput) -> StepOutput:
        """One step: setpoints for ``inp``'s fleet, with the picture behind them.

        The state is committed at the end: ``self.state`` is replaced by the step's new state
        only when every stage succeeded, so an exception in any stage leaves the pipeline as it
        was before the step (it can be stepped again). Per-stage wall times come from one
        :class:`~gcs.pipeline.stages.StepTimer` (``StepOutput.stage_ms``, :data:`STAGES`)."""
        timer = StepTimer()
        t = inp.time_s
        dt = self.mission.params.dt_s
        p = self.mission.params
        st = self.state
        dropped: dict[str, int] = {}
        fleet = inp.fleet
        pos = np.asarray(fleet.position_m, float)
        ok_uav = (
            np.isfinite(pos).all(axis=1)
            & np.isfinite(fleet.heading_rad)
            & np.isfinite(fleet.speed_mps)
        )
        dropped["malformed_telemetry"] = int(np.count_nonzero(~ok_uav & fleet.active))
        active = np.asarray(fleet.active, bool) & ok_uav
        n_tgt = self.mission.n_targets

        if inp.truth is not None:
            timer.lap("association")
            timer.skip("anlse")
            est = np.asarray(inp.truth.position_m, float)
            n_sensors = np.zeros(n_tgt, np.int64)
            unc = np.zeros(n_tgt)
            pred_pos = np.asarray(inp.truth.next_position_m, float)
            pred_vel = np.asarray(inp.truth.next_velocity_mps, float)
            speed = np.hypot(pred_vel[:, 0], pred_vel[:, 1])
            heading = np.where(
                speed >= p.stopped_speed_mps,
                np.arctan2(pred_vel[:, 1], pred_vel[:, 0]),
                st.track.heading_rad,
            )
            track = replace(st.track, heading_rad=heading)
            status = np.zeros(0, np.int64)
            sigma = np.zeros(0)
            guide_heading = heading
            timer.lap("prediction")
        else:
            track, est, unc, n_sensors, pred_pos, pred_vel, heading, guide_heading = self._fuse(
                inp, t, dt, timer, dropped
            )
            status, sigma = track.status.copy(), track.horizontal_sigma_m

        alloc = self.allocator(pos, pred_pos, active)
        timer.lap("allocation")
        if np.count_nonzero(ok_uav) == ok_uav.size:  # every value finite: nan_to_num would copy
            pos0 = pos.copy()
            hdg0 = np.array(fleet.heading_rad, float)
            spd0 = np.array(fleet.speed_mps, float)
        else:
            pos0 = nan_to_num(pos)
            hdg0 = nan_to_num(fleet.heading_rad)
            spd0 = nan_to_num(fleet.speed_mps)
        response = st.response if st.response is not None else self.response.start()
        response = self.response.update(response, t, fleet.heading_rad, fleet.speed_mps, active)
        model = self.response.model(response)
        timer.lap("response")
        wind_state = st.wind if st.wind is not None else self.wind.start()
        wind_state = self.wind.update(wind_state, fleet, active)
        wind = wind_state.estimate()
        timer.lap("wind")
        g = self.stage(
            GuidanceInput(
                pos0,
                hdg0,
                spd0,
                self.limits,
                active,
                alloc.target,
                pred_pos,
                pred_vel,
                guide_heading,  # the heading the formation is laid from (held / searching)
                self.threats,
                st.guidance_memory,
                model,
                wind if p.wind_aware else None,
            )
        )
        response = self.response.sent(response, g.heading_rad, g.speed_mps)
        dropped["uncovered_targets"] = int(np.count_nonzero(~alloc.covered))
        estimates = TargetEstimates(
            position_m=est,
            n_sensors=np.asarray(n_sensors, np.int64),
            uncertainty_m=np.where(np.isfinite(est).all(axis=1), unc, np.nan),
            predicted_position_m=pred_pos,
            predicted_velocity_mps=pred_vel,
            heading_rad=heading,
            track_status=status,
            track_sigma_m=sigma,
        )
        course = None
        if p.wind_aware:  # the course the commanded heading and airspeed make good in the wind
            gx = g.speed_mps * np.cos(g.heading_rad) + wind[:, 0]
            gy = g.speed_mps * np.sin(g.heading_rad) + wind[:, 1]
            course = np.arctan2(gy, gx)
        commands = GuidanceCommands(
            heading_rad=g.heading_rad,
            speed_mps=g.speed_mps,
            altitude_m=np.where(active, self.altitude_m, np.nan),
            case=g.case,
            course_rad=course,
        )
        timer.skip("dummy_targets")  # (reported in step order)
        timer.lap("guidance")
        timer.split("guidance", "dummy_targets", g.planning_ms)
        # the commit: only a step that got this far changes the state
        self.state = PipelineState(track, g.memory, t, response, wind_state)
        return StepOutput(
            t, estimates, alloc.target, g.dummy_m, commands, timer.ms, dropped, wind_mps=wind
        )

    def _fuse(
        self, inp: StepInput, t: float, dt: float, timer: StepTimer, dropped: dict[str, int]
    ) -> tuple[
        TrackState,
        FloatArray,
        FloatArray,
        IntArray,
        FloatArray,
        FloatArray,
        FloatArray,
        FloatArray,
    ]:
        """Steps 1-3 on the tracks: returns the new tracks (not yet committed), the estimate
        (N, 3) at t with its sigma (N,), the bearings fused per target (N,), the guidance
        position and velocity (N, 3) for t + dt, the target heading and the heading the dummy
        formation is laid from (N,)."""
        st = self.state
        trk = self.tracker
        prior = trk.predict(st.track, t)
        assoc = self.associator(
            inp.scans,
            prior.position_m,
            prior.uncertainty_m,
            self.r0_m,
            self.threats,
            predicted_cov_m2=trk.association_cov(prior),
            clutter_density=self.clutter_density,
            p_detect=self.p_detect,
            field_of_regard=self.field_of_regard,
        )
        for k, v in assoc.dropped.items():
            dropped[k] = dropped.get(k, 0) + v
        timer.lap("association")
        z = assoc.bearings
        count = z.count
        n = count.size
        wide = (st.track.status == TENTATIVE) | (prior.uncertainty_m > trk.lost_unc_m)
        # ANLSE fixes only where a track needs one: (re-)initiation, or the guard of a prior
        # much wider than a fix could be
        need = (count >= 2) & (wide | (prior.uncertainty_m > trk.guard_ratio * _BEST_FIX_SIGMA_M))
        fix = np.full((n, 3), np.nan)
        fix_cov = np.full((n, 3, 3), np.nan)
        rows = np.nonzero(need)[0]
        chi = np.full(n, np.nan)
        surface = st.track.surface_m
        s_sig = trk.surface_sigma_m
        if rows.size:
            zr = take_rows(z, rows)
            res = self.estimator(zr, prior.position_m[rows])
            # ANLSE's height is free: refine the fixes on the surface (surface targets)
            fix[rows], fix_cov[rows], chi[rows] = surface_fix(
                zr, res.position_m, surface[rows], s_sig
            )
        z_sig = np.sqrt(np.abs(prior.cov[:, 2, 2]))
        if rows.size:
            fix_sig = np.sqrt(np.abs(fix_cov[:, 0, 0]) + np.abs(fix_cov[:, 1, 1]))
            ok = self.gate.plausible(
                fix, fix_sig, prior.position_m, prior.uncertainty_m, chi, z_sig
            )
        else:  # no fix to gate (the gate passes no NaN fix): most steps
            fix_sig = np.full(n, np.nan)  # (the sigma of the NaN fixes)
            ok = np.zeros(n, bool)
        # re-acquisition: lost / tentative tracks without an accepted fix search the detections
        # no other track took for a consistent multi-sensor ray intersection in their gate
        again = np.nonzero(wide & ~ok)[0]
        if again.size and assoc.detections.shape[0] >= 2:
            taken = assoc.assigned_to
            mark = np.zeros(n, bool)
            mark[again] = True
            free = (taken < 0) | mark[taken]  # np.isin(taken, again), without its sort
            radius = self.gate.radius_m(prior.uncertainty_m)
            z2, _ = self.reacquirer(assoc.detections, free, again, prior.position_m, radius)
            has = z2.mask.sum(axis=1) >= 2
            if has.any():
                sub = np.nonzero(has)[0]
                tg = again[sub]
                z2s = take_rows(z2, sub)
                res2 = self.estimator(z2s, prior.position_m[tg])
                p2, c2, chi2 = surface_fix(z2s, res2.position_m, surface[tg], s_sig)
                s2 = np.sqrt(np.abs(c2[:, 0, 0]) + np.abs(c2[:, 1, 1]))
                ok2 = self.gate.plausible(
                    p2, s2, prior.position_m[tg], prior.uncertainty_m[tg], chi2, z_sig[tg]
                )
                tg = tg[ok2]
                fix[tg], fix_cov[tg], fix_sig[tg] = p2[ok2], c2[ok2], s2[ok2]
                ok[tg] = True
                count = count.copy()
                count[tg] = z2.mask[sub[ok2]].sum(axis=1)
        dropped["gated_estimate"] = (
            int((np.isfinite(fix_sig) & ~ok).sum()) if rows.size or again.size else 0
        )  # (no fix was made otherwise: every fix_sig NaN)
        timer.lap("anlse")
        track, _ = trk.step(st.track, prior, t, z, fix, fix_cov, ok, assoc.expected_detections)
        sigma = track.horizontal_sigma_m
        est = self.gate.estimate(track.x[:, :3], sigma, track.status != TENTATIVE)
        unc = np.where(np.isfinite(est).all(axis=1), sigma, np.nan)
        nxt = trk.predict(track, t + dt)
        pos = trk.guidance_point(track, nxt, t + dt)
        vel = nxt.velocity_mps.copy()
        held = (pos != nxt.position_m).any(axis=1)
        vel[held] = 0.0
        heading = nxt.heading_rad
        # a lost target: its followers sweep the formation round the reachable region's centre
        lost = track.status == LOST
        guide = heading.copy()
        if np.count_nonzero(lost):
            guide[lost] += self.search_rate_radps * (t - track.lost_since_s[lost])
        timer.lap("prediction")
        return track, est, unc, count.astype(np.int64), pos, vel, heading, guide


def make_guidance_stage(
    mission: Mission, planner: DummyTargetPlanner, guidance: CaseGuidance
) -> GuidanceStage:
    """The guidance stage the mission names (``algorithm.guidance``)."""
    p = mission.params
    if p.guidance == "ring":
        from gcs.pipeline.ring_guidance import RingGuidance

        return RingGuidance(
            dt_s=p.dt_s,
            standoff_m=p.standoff_m,
            g_th=p.g_th,
            r_th_m=p.r_th_m,
            margin_m=p.threat_margin_m,
            h_sep_m=p.horizontal_separation_m,
            v_sep_m=p.vertical_separation_m,
        )
    if p.guidance != "paper":
        raise ValueError(f"algorithm.guidance: {p.guidance!r}, expected 'paper' or 'ring'")
    return PaperGuidance(planner, guidance)


def _initial_memory(stage: GuidanceStage, n_targets: int) -> FloatArray:
    """The stage's memory before the first step: zeros for the paper (no formation turn), NaN
    (nothing known) for the others."""
    fill = 0.0 if isinstance(stage, PaperGuidance) else np.nan
    return np.full((n_targets, stage.memory_width), fill)
