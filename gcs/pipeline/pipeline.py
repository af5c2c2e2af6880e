"""The one pipeline: the paper's six steps run once per step on what a ground station knows.

The daemon, the offline evaluator and the benchmarks all drive this class; it does no I/O.
Each stage is a small frozen component with one call (Stone Soup style) and can be swapped by
passing another to the constructor.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from gcs.mission import Mission
from gcs.pipeline.allocation import KCoverageAllocator
from gcs.pipeline.anlse import Anlse
from gcs.pipeline.association import SequentialAssociator
from gcs.pipeline.bearings import nan_to_num, row_norm
from gcs.pipeline.case_guidance import CaseGuidance, UavLimits
from gcs.pipeline.dummy_targets import DummyTargetPlanner
from gcs.pipeline.prediction import Prediction, QuadraticPredictor, TrackHistory
from gcs.pipeline.response import ResponseLearner, ResponseState
from gcs.threats import ThreatMap
from gcs.types import GuidanceCommands, StepInput, StepOutput, TargetEstimates

FloatArray = NDArray[np.float64]

STAGES = ("association", "anlse", "prediction", "allocation", "dummy_targets", "guidance")


@dataclass
class PipelineState:
    """What the pipeline carries from one step to the next (all it needs to resume)."""

    history: TrackHistory
    formation_offset_rad: FloatArray  # (N,) dummy formation turn per target
    gate_rejects: FloatArray  # (N,) consecutive estimates refused by the gate
    last_time_s: float | None = None  # time of the previous step
    response: ResponseState | None = None  # each UAV's learned heading/speed response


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
        associator: SequentialAssociator | None = None,
        estimator: Anlse | None = None,
        predictor: QuadraticPredictor | None = None,
        allocator: KCoverageAllocator | None = None,
        planner: DummyTargetPlanner | None = None,
        guidance: CaseGuidance | None = None,
        response: ResponseLearner | None = None,
    ) -> None:
        """Stages default to the mission's parameters. ``response``: the stage that learns each
        UAV's heading and speed response (default :meth:`ResponseLearner.from_mission`; pass
        one with ``learn=False`` to plan with the mission's constants)."""
        p = mission.params
        self.mission = mission
        self.threats = ThreatMap.from_mission(mission)
        self.associator = associator or SequentialAssociator(gate_sigma=p.association_gate_sigma)
        self.estimator = estimator or Anlse(
            eps_m=p.eps_m, max_iterations=p.max_iterations, rho_m=p.rho_m, max_pairs=p.max_pairs
        )
        self.predictor = predictor or QuadraticPredictor(
            window=p.window,
            speed_max_mps=p.coast_speed_max_mps,
            stopped_speed_mps=p.stopped_speed_mps,
        )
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
        self.altitude_m = np.array([x.position_m[2] for x in u])
        initial = np.array([t.initial_position_m for t in mission.targets], float).reshape(-1, 3)
        self.state = PipelineState(
            TrackHistory.start(initial, self.predictor.window),
            np.zeros(len(initial)),
            np.zeros(len(initial)),
            response=self.response.start(),
        )
        # (history, time, next time, prediction) of the last step's prediction, for prior()
        self._next_prior: tuple[TrackHistory, float, float, Prediction] | None = None

    def prior(self, time_s: float) -> Prediction:
        """p_hat(k|k-1) for the step at ``time_s``: what association matches reports against.

        When the previous step predicted exactly this time from exactly this history (the
        steady case: steps dt apart, state not replaced), that prediction is returned instead of
        fitting again: ``predict`` is a pure function of (history, last time, time), and the only
        field the step changed since, the held heading, was set to that prediction's own heading,
        which ``predict`` returns unchanged (it keeps ``hist.heading_rad`` exactly where it keeps
        the old heading).
        """
        last = self.state.last_time_s
        ref = time_s if last is None else last
        cached = self._next_prior
        if (
            cached is not None
            and cached[0] is self.state.history
            and cached[1] == ref
            and cached[2] == time_s
        ):
            return cached[3]
        return self.predictor.predict(self.state.history, ref, time_s)

    def step(self, inp: StepInput) -> StepOutput:
        t = inp.time_s
        dt = self.mission.params.dt_s
        p = self.mission.params
        st = self.state
        ms: dict[str, float] = {}
        dropped: dict[str, int] = {}
        fleet = inp.fleet
        pos = np.asarray(fleet.position_m, float)
        ok_uav = (
            np.isfinite(pos).all(axis=1)
            & np.isfinite(fleet.heading_rad)
            & np.isfinite(fleet.speed_mps)
        )
        dropped["malformed_telemetry"] = int((~ok_uav & fleet.active).sum())
        active = np.asarray(fleet.active, bool) & ok_uav
        n_tgt = self.mission.n_targets

        if inp.truth is not None:
            t0 = time.perf_counter()
            est = np.asarray(inp.truth.position_m, float)
            n_sensors = np.zeros(n_tgt, np.int64)
            unc = np.zeros(n_tgt)
            pred_pos = np.asarray(inp.truth.next_position_m, float)
            pred_vel = np.asarray(inp.truth.next_velocity_mps, float)
            speed = np.hypot(pred_vel[:, 0], pred_vel[:, 1])
            heading = np.where(
                speed >= p.stopped_speed_mps,
                np.arctan2(pred_vel[:, 1], pred_vel[:, 0]),
                st.history.heading_rad,
            )
            st.history = replace(st.history, heading_rad=heading)
            pred_unc = np.zeros(n_tgt)
            for name in STAGES[:3]:
                ms[name] = 0.0
            ms["prediction"] = (time.perf_counter() - t0) * 1e3
        else:
            prior = self.prior(t)
            t0 = time.perf_counter()
            assoc = self.associator(
                inp.scans, prior.position_m, prior.uncertainty_m, self.r0_m, self.threats
            )
            t1 = time.perf_counter()
            result = self.estimator(assoc.bearings, prior.position_m)
            t2 = time.perf_counter()
            for k, v in assoc.dropped.items():
                dropped[k] = dropped.get(k, 0) + v
            est = result.position_m.copy()
            cov = result.covariance_m2
            unc = np.sqrt(np.abs(cov[:, 0, 0]) + np.abs(cov[:, 1, 1]))
            n_sensors = assoc.bearings.count
            # gate the estimates against the prior (docs/method.md, "Departures")
            dist = row_norm(est[:, :2] - prior.position_m[:, :2])
            has = np.isfinite(est).all(axis=1)
            gate = p.gate_m + 3.0 * prior.uncertainty_m
            # an estimate whose own covariance is wide (two far sensors nearly in line) says little
            # and is often a ghost: refuse it too
            refused = has & ~((dist <= gate) & (unc <= p.max_estimate_uncertainty_m))
            rejects = np.where(refused, st.gate_rejects + 1, 0.0)
            restart = refused & (rejects >= 3)  # three refusals in a row: the track is wrong
            if restart.any():
                hist = st.history
                tt = hist.time_s.copy()
                tt[restart] = np.nan
                st.history = replace(hist, time_s=tt)
                rejects[restart] = 0
            refused &= ~restart
            st.gate_rejects = rejects
            dropped["gated_estimate"] = int(refused.sum())
            est[refused] = np.nan
            st.history = self.predictor.update(st.history, t, est, unc)
            pred = self.predictor.predict(st.history, t, t + dt)
            st.history = replace(st.history, heading_rad=pred.heading_rad)
            self._next_prior = (st.history, t, t + dt, pred)  # the next step's prior (see prior)
            pred_pos, pred_vel, pred_unc, heading = (
                pred.position_m,
                pred.velocity_mps,
                pred.uncertainty_m,
                pred.heading_rad,
            )
            t3 = time.perf_counter()
            ms["association"] = (t1 - t0) * 1e3
            ms["anlse"] = (t2 - t1) * 1e3
            ms["prediction"] = (t3 - t2) * 1e3

        t3 = time.perf_counter()
        alloc = self.allocator(pos, pred_pos, active)
        t4 = time.perf_counter()
        pos0 = nan_to_num(pos)
        dummies = self.planner(
            pos0,
            alloc.target,
            pred_pos,
            pred_vel,
            heading,
            self.threats,
            st.formation_offset_rad,
        )
        st.formation_offset_rad = dummies.offset_rad
        t5 = time.perf_counter()
        if st.response is None:  # a state from before response learning
            st.response = self.response.start()
        st.response = self.response.update(
            st.response, t, fleet.heading_rad, fleet.speed_mps, active
        )
        g = self.guidance(
            pos0,
            nan_to_num(fleet.heading_rad),
            nan_to_num(fleet.speed_mps),
            self.limits,
            dummies.position_m,
            dummies.velocity_mps,
            self.threats,
            active,
            self.response.model(st.response),
        )
        st.response = self.response.sent(st.response, g.heading_rad, g.speed_mps)
        t6 = time.perf_counter()
        ms["allocation"] = (t4 - t3) * 1e3
        ms["dummy_targets"] = (t5 - t4) * 1e3
        ms["guidance"] = (t6 - t5) * 1e3
        st.last_time_s = t
        dropped["uncovered_targets"] = int((~alloc.covered).sum())
        estimates = TargetEstimates(
            position_m=est,
            n_sensors=np.asarray(n_sensors, np.int64),
            uncertainty_m=np.where(np.isfinite(est).all(axis=1), unc, np.nan),
            predicted_position_m=pred_pos,
            predicted_velocity_mps=pred_vel,
            heading_rad=heading,
        )
        commands = GuidanceCommands(
            heading_rad=g.heading_rad,
            speed_mps=g.speed_mps,
            altitude_m=np.where(active, self.altitude_m, np.nan),
            case=g.case,
        )
        _ = pred_unc
        return StepOutput(t, estimates, alloc.target, dummies.position_m, commands, ms, dropped)
