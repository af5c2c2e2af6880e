"""Steps 5-6, ring guidance: a free-phase standoff ring (mission key ``algorithm.guidance: ring``).

The paper ties its dummy points to the target's heading (eq. 32, psi_0), so at each waypoint turn
they jump hundreds of metres, and a slot beside a target slower than the UAVs' minimum speed can
only be held by looping. Here the formation is a ring of radius R_sf about the target whose phase
is free and whose rotation is chosen, every step, per target n with K followers:

1. Geometry at mid-step (the command is held for dt): the target at t + dt/2 (the prediction
   less half a step of its velocity), each UAV flown straight half a step.
2. Followers ordered around the target by bearing; the spacing is eq. 34's (pi/2 for K = 2, else
   2 pi / K); the formation's phase Phi is the circular mean of (bearing_i - slot_i dpsi), so it
   sits where the UAVs already are rather than where the target's heading says.
3. Candidates: phase shifts delta (every ``shift_step_deg``) x common ring rotation rates omega.
   Each is flown forward along the target's predicted path (constant velocity) at the look-ahead
   times; its slots are scored against hard threats (grown by the margin, at each follower's own
   height), soft threats at G >= G_TH (the orbit actually flown), lines of sight blocked by
   hills, and the ring speed |w + omega R t_hat| leaving the followers' speed limits. Looking
   60 s ahead along the route lets followers move to the free side of a hill before the target
   reaches it (the detour a hill forces, anticipated). Small shifts, continuity with the last
   step's phase, slow rotation and keeping the rotation's sense are preferred. About a target
   at least as fast as its followers' minimum speed a shift also costs the time its followers
   need to fly it (``shift_time_weight``, 20 per s of arc R_sf |delta| at the speed they have
   beside the target's), so a fast target's formation does not swing round it whenever a far
   sample touches a hill; about a slower (orbited) target the phase stays free (charged there
   too, a follower held off its orbiting slot by the soft filter flew away for 150 s: paper-4uav
   noise 0, 10 m/s wind from 180 deg, PTTR 0.858 against 0.896). 20, not 40: at sigma 1 deg in
   10 m/s wind from 90 deg (8 runs) 40 gave PTTR 0.874 (-5.1% against still air), 20 0.882
   (-4.1%), 0 0.885; a swing a hill near the formation needs comes later the higher the weight.
   A target slower than the UAVs' minimum speed gets an orbit (omega != 0); a fast one, none.
   A follower whose slot runs into a hill heads for the slot's exit point, round the first hill
   in the way (:meth:`RingGuidance._around`). Options measured and dropped, none a win (a
   detour along the hill's grown contour, the ring centred ahead of or stretched along a
   fast target's route, bunched or rear-centred followers through a crossing, a squeezed
   spacing beside an air defence, a per-follower grid route planner, a far follower aimed
   at the ring's point on its own bearing): README.md's ring section, with their figures.
4. Velocity command = slot velocity (target velocity + omega R t_hat: the target's velocity is
   matched first) + the position error / ``time_constant_s``, the error scaled down to keep the
   total under the maximum speed. The rotation term is fed forward in full within r_TH of the
   slot, fading to none at ``approach_far_m``: a far follower flies to its slot, not round it.
5. Safety, by the paper guidance's own filter (:class:`CaseGuidance`'s flown-path check): every
   reachable heading is flown forward; those entering a grown hill are removed, then those whose
   path reaches G >= G_TH, then those that bring two UAVs within ``h_sep_m`` horizontally unless
   they are at least ``v_sep_m`` apart vertically; of what is left, the heading nearest the
   desired one. Each filter gives way when it would leave nothing. A follower of a slow target
   that the soft filter holds more than ``soft_turn_slow_deg`` (60) off the heading it wants
   slows to the least reachable speed, so its turn back fits below G_TH instead of riding the
   threat's contour away at full speed; and any UAV held that far off its way (60 deg) by the
   soft filter takes the admissible heading nearest the way round the threat's nearer side
   (``soft_escape_side``), not the one nearest the blocked heading, which may be the far side.
   The learned response these checks fly is the pipeline's with its turn rate a_lat / V capped
   at the mission's turn-rate limit (``turn_rate_cap``, :func:`capped_turn_rate`): slowed near
   a hill, a UAV otherwise passed a turn it could not fly that tight. The other end of the
   same one-parameter model (``fast_turn_check``, :func:`fast_turn_rate`): at high speed the
   learned a_lat / V may be well below the rate the autopilot turns at, so a command the check
   flew as a wide turn is flown tighter; each command near a hill is also flown at the limit's
   rate, and a heading is clear only if both paths are (where that leaves one clear).

Wind (``GuidanceInput.wind_mps``, the pipeline's estimate; None: still air): the desired
velocity of step 4 is a ground velocity, flown as the air velocity v_des - w (heading and
airspeed of the wind triangle); the UAVs' mid-step positions and every flown-forward path of the
safety filters drift with w.

Memory per target: (Phi, omega, label cycle) of the last step. Cases reported: 1 no safe heading
(least penetration, full deceleration), 2 the soft-threat or separation filter moved the heading,
3 approaching (farther than r_TH from the slot), 4 on station.

Frame: local ENU metres; headings psi counter-clockwise from +x (rad); speeds m/s.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numpy.typing import NDArray

from gcs.pipeline import ring_kernels
from gcs.pipeline.bearings import nan_to_num, wrap_pi
from gcs.pipeline.case_guidance import (
    CaseGuidance,
    UavLimits,
    _model_arrays,
    closest_admissible,
    keep_safe,
)  # fmt: skip
from gcs.pipeline.guidance_stage import GuidanceInput, GuidanceOutput
from gcs.pipeline.response import ResponseModel, _fractions
from gcs.threats import ThreatMap

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


def capped_turn_rate(response: ResponseModel, lim: UavLimits, v: FloatArray) -> ResponseModel:
    """``response`` with each UAV's lateral acceleration a_lat (m/s^2) cut to w_lim V at its
    airspeed now ``v`` (S,) m/s, w_lim the smaller magnitude of the mission's turn-rate limits
    (rad/s): the learned model turns at a_lat / V, which at low speed exceeds the rate the
    autopilot keeps to (large-12uav: a_lat 12.8 m/s^2 learned at ~37 m/s is 32 deg/s at
    23 m/s against the 20 deg/s limit, so a path the hard-threat check passed turned wider
    and came 24 m inside the 100 m margin, sigma 1 deg alpha 0.8 seed 100009). Cut at the
    speed now, a path that accelerates through its turn is predicted to turn no faster than
    it can."""
    w_lim = np.minimum(-lim.turn_rate_min_radps, lim.turn_rate_max_radps)
    a_lat = np.minimum(response.lateral_accel_mps2, w_lim * np.maximum(v, 1.0))
    r = response
    return ResponseModel(
        r.heading_tau_s, a_lat, r.speed_tau_s, r.accel_up_mps2, r.accel_down_mps2,
        r.brake_accel_mps2,
    )  # fmt: skip


def fast_turn_rate(response: ResponseModel, lim: UavLimits, v: FloatArray) -> ResponseModel:
    """``response`` with each UAV's lateral acceleration set to w_lim V at its airspeed now
    ``v`` (S,) m/s (w_lim as :func:`capped_turn_rate`'s): the fastest turn the autopilot may
    fly, whatever a_lat the learner holds. The learned one-parameter a_lat / V cannot fit both
    ends of the speed range of an airframe that turns at a fixed rate: large-12uav, sigma 1
    deg, alpha 1, seed 100020, UAV 3 at 48 m/s held a_lat 8.7 m/s^2 (learned in slow turns,
    10.5 deg/s at that speed); commanded 36.5 deg right beside hill-03, flown at the
    airframe's 20 deg/s the turn was tighter than the check's and cut 13 m inside the 100 m
    margin. ``RingGuidance.fast_turn_check`` flies each checked command at this rate too."""
    w_lim = np.minimum(-lim.turn_rate_min_radps, lim.turn_rate_max_radps)
    r = response
    return ResponseModel(
        r.heading_tau_s, w_lim * np.maximum(v, 1.0), r.speed_tau_s, r.accel_up_mps2,
        r.accel_down_mps2, r.brake_accel_mps2,
    )  # fmt: skip


def ring_spacing(k: int) -> float:
    """dpsi of eq. 34 for K followers (rad)."""
    return np.pi / 2.0 if k == 2 else 2.0 * np.pi / max(k, 1)


@dataclass(frozen=True)
class _Ctx:
    """The per-group constants the candidate scoring needs (G targets, K followers each)."""

    tgt_m: FloatArray  # (G, 2) targets at mid-step
    tgt_w: FloatArray  # (G, 2) their velocities
    z_f: FloatArray  # (G, K) followers' heights
    v_min: FloatArray  # (G, K) followers' speed limits
    v_max: FloatArray
    slot_ang: FloatArray  # (G, K) slot angle offsets (slot * dpsi)
    threats: ThreatMap
    hill_gap_m: FloatArray | None = None  # (G, M1) target to grown hill edge (centre - reach)


@dataclass(frozen=True)
class RingGuidance:
    """The ring guidance stage (see the module docstring). SI units."""

    dt_s: float = 3.0
    standoff_m: float = 500.0  # R_sf
    g_th: float = 1.1  # G_TH(alpha)
    r_th_m: float = 300.0  # approach / on-station threshold (case 3 / 4 label only)
    margin_m: float = 100.0  # clearance from hard threats
    h_sep_m: float = 150.0  # horizontal separation kept between UAVs ...
    v_sep_m: float = 100.0  # ... unless at least this far apart vertically
    time_constant_s: float = 8.0  # position error (m) -> velocity correction (m/s)
    approach_far_m: float = 2000.0  # the ring's rotation is fed forward within this of the slot
    lookahead_s: tuple[float, ...] = (0.0, 12.0, 24.0, 40.0, 60.0)
    lookahead_weight: tuple[float, ...] = (1.0, 0.8, 0.6, 0.45, 0.3)
    shift_step_deg: float = 20.0  # grid of phase shifts
    n_rates: int = 13  # grid of ring rotation rates over [-rate_max, rate_max]
    speed_margin_mps: float = 2.0  # ring speed kept this far inside the speed limits
    max_neighbours: int = 4  # separation is checked against this many nearest UAVs
    soft_buffer: float = 0.05  # headings whose path stays this far below G_TH are preferred
    soft_margin: float = 0.01  # ... and this far below it is "below G_TH" (the model's error)
    route_lookahead_s: float = 120.0  # how far along the route a hill's exit is looked for
    route_block_s: float = 45.0  # a slot blocked this soon starts the detour (0: off)
    shift_time_weight: float = 20.0  # cost per second a phase shift takes to fly (0: off)
    soft_turn_slow_deg: float = 60.0  # held this far off its way by the soft filter: slow (0: off)
    soft_escape_side: bool = True  # held off its way by the soft filter: round the nearer side
    turn_rate_cap: bool = True  # the learned turn rate a_lat / V capped by the mission's limit
    fast_turn_check: bool = True  # the hard check also flies each command at the limit's rate
    phase_weight_m: float = 0.0  # the phase fit weighs far followers less, on this scale (0: off)
    phase_lead_m: float = 0.0  # the phase fit weighs far followers MORE, 1 + (d - from)+ / this:
    # an incoming follower sets the phase, the arrived one moves round (0: off)
    phase_lead_from_m: float = 800.0  # ... beyond this distance from the target
    phase_lead_once: bool = False  # ... only until the target's followers first were all within
    # R_sf + r_TH of it at once (the first approach; kept in a fourth memory column)
    memory_width: int = 3
    path_sample_s: float = 1.0  # sampling of the flown paths the soft and separation filters check
    _filter: CaseGuidance = field(init=False, repr=False, compare=False)
    _shifts: FloatArray = field(init=False, repr=False, compare=False)
    _frac: FloatArray = field(init=False, repr=False, compare=False)
    _rates: dict[float, FloatArray] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )
    _plan_args: tuple[FloatArray, ...] = field(init=False, repr=False, compare=False)
    _command_prm: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.phase_lead_once and self.memory_width < 4:  # the "formed once" column
            object.__setattr__(self, "memory_width", 4)
        filt = CaseGuidance(dt_s=self.dt_s, g_th=self.g_th, margin_m=self.margin_m)
        object.__setattr__(self, "_filter", filt)
        half = np.arange(self.shift_step_deg, 180.0 + 1e-9, self.shift_step_deg)
        shifts = np.deg2rad(np.concatenate([[0.0], half, -half[half < 180.0 - 1e-9]]))
        object.__setattr__(self, "_shifts", shifts)
        object.__setattr__(self, "_frac", np.linspace(0.0, 1.0, filt.n_candidates))
        # the fused kernels' fixed arguments (ring_kernels.plan: look-ahead grids and the scalar
        # options, in its order; ring_kernels.LazyPlan.filters: its options)
        prm = (
            self.standoff_m, self.dt_s, self.g_th, self.margin_m, self.speed_margin_mps,
            self.shift_time_weight, self.route_block_s, self.approach_far_m, self.r_th_m,
            self.time_constant_s, self.g_th - self.soft_buffer, float(self.route_lookahead_s > 0),
            self.phase_weight_m, self.phase_lead_m, self.phase_lead_from_m,
            float(self.phase_lead_once),
        )  # fmt: skip
        filters = (  # ring_kernels.LazyPlan.filters' options
            self.g_th, self.g_th - self.soft_buffer, self.g_th - self.soft_margin, self.h_sep_m,
            self.v_sep_m, max(filt.horizon_s, filt.max_horizon_s), self.max_neighbours,
        )  # fmt: skip
        plan_args = (
            np.asarray(self.lookahead_s, float), np.asarray(self.lookahead_weight, float),
            np.arange(0.0, self.route_lookahead_s + 1e-9, 6.0), np.asarray(prm, float),
            np.asarray(filters, float),
        )  # fmt: skip
        object.__setattr__(self, "_plan_args", plan_args)
        command_prm = (  # ring_kernels.command's options
            self.dt_s, filt.max_command_rad, self.r_th_m, self.margin_m, filt.horizon_s,
            filt.max_horizon_s, filt.sample_s, self.path_sample_s,
            float(np.deg2rad(self.soft_turn_slow_deg)), float(self.soft_escape_side),
        )  # fmt: skip
        object.__setattr__(self, "_command_prm", np.asarray(command_prm, float))
        ring_kernels.warm_up()  # compiled (or loaded) now, once per process: no step compiles

    # ---- the stage ------------------------------------------------------------------------
    def __call__(self, inp: GuidanceInput) -> GuidanceOutput:
        t0 = time.perf_counter()
        p = np.asarray(inp.position_m, float)
        psi = np.asarray(inp.heading_rad, float)
        v = np.asarray(inp.speed_mps, float)
        n_uav = p.shape[0]
        n_tgt = inp.target_position_m.shape[0]
        act = np.asarray(inp.active, bool)
        lim = inp.limits
        dt = self.dt_s
        memory = np.array(inp.memory, float, copy=True)
        if memory.shape[0] == n_tgt and memory.ndim == 2 and memory.shape[1] < self.memory_width:
            # (a pipeline built for the narrower stage: the extra columns start unknown)
            pad = np.full((n_tgt, self.memory_width - memory.shape[1]), np.nan)
            memory = np.hstack([memory, pad])
        if memory.shape != (n_tgt, self.memory_width):
            memory = np.full((n_tgt, self.memory_width), np.nan)
        tgt_p = np.asarray(inp.target_position_m, float)[:, :2]
        a = np.asarray(inp.assignment)
        wind = _wind_of(inp, n_uav)
        if ring_kernels.enabled():
            # the set-up below and every group's _plan_group in one compiled call (mid_plan)
            tau, wt, route_tau, prm, _ = self._plan_args
            th = inp.threats
            s_centre, _, s_quad, s_lam = th.guidance_soft
            task, v_des, slot_end, err_m, slot_speed, slow = ring_kernels.mid_plan(
                p, psi, v, act, a, tgt_p, np.asarray(inp.target_velocity_mps, float)[:, :2],
                wind, memory, (lim.speed_min_mps, lim.speed_max_mps),
                (self._shifts, self._rate_grid(lim), tau, wt, route_tau), prm,
                th.guidance_hills, (th.hard_shape_inv, *th._segment_box),
                (s_centre, s_quad, s_lam, th.soft_sigma_max_m),
            )  # fmt: skip
            t1 = time.perf_counter()
            slow_tgt = slow if self.soft_turn_slow_deg > 0.0 and n_tgt else None
            heading, speed, case = self._command(
                p, psi, v, v_des, err_m, task, act, inp, slot_speed, slow_tgt, wind
            )
            return GuidanceOutput(slot_end, heading, speed, case, memory, (t1 - t0) * 1e3)
        # numpy's reference path (STANDOFF_KERNELS=numpy)
        tgt_w = nan_to_num(np.asarray(inp.target_velocity_mps, float)[:, :2])
        tgt_ok = np.isfinite(tgt_p).all(axis=1)
        task = act & (a >= 0) & (a < n_tgt)
        task[task] &= tgt_ok[a[task]]
        pm = p[:, :2] + (0.5 * dt * v)[:, None] * np.column_stack([np.cos(psi), np.sin(psi)])
        if wind is not None:
            pm = pm + 0.5 * dt * wind
        tgt_m = tgt_p - 0.5 * dt * tgt_w  # targets at mid-step
        fol = np.nonzero(task)[0]
        if fol.size:
            fol = fol[np.argsort(a[fol], kind="stable")]
            s_n = np.bincount(a[fol], minlength=n_tgt)
            start = np.cumsum(s_n) - s_n

        v_des = np.full((n_uav, 2), np.nan)  # desired velocity of each follower
        slot_end = np.full((n_uav, 2), np.nan)  # its slot at t + dt (reported as the dummy)
        err_m = np.zeros(n_uav)  # distance to its slot at mid-step
        slot_speed = np.zeros(n_uav)  # its slot's speed (m/s)
        if fol.size:
            tgts = np.nonzero(s_n)[0]
            for k in sorted(set(s_n[tgts].tolist())):
                group = tgts[s_n[tgts] == k]
                uav = fol[start[group][:, None] + np.arange(k)]  # (G, K)
                self._plan_group(
                    group, uav, k, p, v, pm, tgt_p, tgt_m, tgt_w, inp.threats, lim, memory,
                    v_des, slot_end, err_m, slot_speed,
                )  # fmt: skip
        t1 = time.perf_counter()
        slow_tgt = self._slow_targets(task, a, tgt_w, lim, n_tgt)
        heading, speed, case = self._command(
            p, psi, v, v_des, err_m, task, act, inp, slot_speed, slow_tgt, wind
        )
        return GuidanceOutput(slot_end, heading, speed, case, memory, (t1 - t0) * 1e3)

    @staticmethod
    def _either_turn(
        pen: FloatArray,
        filt: CaseGuidance,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        delta: FloatArray,
        lim: UavLimits,
        threats: ThreatMap,
        fast_plan: tuple[ResponseModel, FloatArray, FloatArray],
        wind: FloatArray | None,
        near: tuple[BoolArray, float],
        response: ResponseModel,
    ) -> FloatArray:
        """``fast_turn_check``: the hard check's penetrations (S, C) ``pen`` under the learned
        turn rate combined with those of the same commands (``fast_plan`` = (the fast model,
        heading, speed command errors)) flown at the fast rate, on the same UAVs near a hill
        (``near``, the learned model's) where that rate is the faster: per UAV the larger of
        the two where that leaves a clear candidate, else ``pen`` (the check gives way)."""
        quicker = fast_plan[0].lateral_accel_mps2 > response.lateral_accel_mps2
        near_f = (near[0] & quicker[:, None], near[1])
        pen_f = filt._path_penetration(p, psi, v, delta, lim, threats, fast_plan, wind, near_f)
        if pen_f is None:
            pen_f = np.full(pen.shape, -1.0)
        if ring_kernels.enabled():
            return ring_kernels.either_turn(pen, pen_f)
        both = np.maximum(pen, pen_f)
        clear = np.any(both < 0.0, axis=1)
        out: FloatArray = np.where(clear[:, None], both, pen)
        return out

    def _slow_targets(
        self, task: BoolArray, a: IntArray, tgt_w: FloatArray, lim: UavLimits, n_tgt: int
    ) -> BoolArray | None:
        """(S,) the followers of targets (velocities ``tgt_w`` (N, 2)) slower than their
        minimum speed (orbited), the ones ``soft_turn_slow_deg`` may slow; None when off."""
        if not (self.soft_turn_slow_deg > 0.0 and n_tgt):
            return None
        w_f = np.where(task[:, None], tgt_w[np.where(task, a, 0)], np.inf)
        out: BoolArray = np.hypot(w_f[:, 0], w_f[:, 1]) < lim.speed_min_mps
        return out

    # ---- formation: phase, rotation, slots ------------------------------------------------
    def _plan_group(
        self,
        group: IntArray,
        uav: IntArray,
        k: int,
        p: FloatArray,
        v: FloatArray,
        pm: FloatArray,
        tgt_p: FloatArray,
        tgt_m: FloatArray,
        tgt_w: FloatArray,
        threats: ThreatMap,
        lim: UavLimits,
        memory: FloatArray,
        v_des: FloatArray,
        slot_end: FloatArray,
        err_m: FloatArray,
        slot_speed: FloatArray,
    ) -> None:
        """Plan the G targets ``group`` that have ``k`` followers each (``uav`` (G, K)); writes
        the followers' rows of ``v_des``, ``slot_end``, ``err_m`` and the targets' memory."""
        r = self.standoff_m
        dt = self.dt_s
        n_g = group.size
        dpsi = ring_spacing(k)
        prev_phi, prev_w = memory[group, 0], memory[group, 1]
        phi_pred = prev_phi + nan_to_num(prev_w) * dt
        has_prev = np.isfinite(phi_pred)
        lead = None
        if self.phase_lead_m > 0.0 and self.phase_lead_once and memory.shape[1] > 3:
            # formed once (every follower within R_sf + r_TH at once): no more lead weighting
            lead = ~(memory[group, 3] > 0.0)
            rel0 = pm[uav] - tgt_m[group][:, None, :]
            near = np.hypot(rel0[..., 0], rel0[..., 1]) <= r + self.r_th_m
            memory[group, 3] = np.where(~lead | near.all(axis=1), 1.0, np.nan)
        uav, phase0, c_best, slot = self._phase_fit(
            pm[uav], tgt_m[group], uav, prev_phi, prev_w, k, lead
        )
        slot_ang = cast(FloatArray, slot * dpsi)  # (G, K)

        # candidates, in two passes: phase shifts at the last rate, then rates at the best shift
        v_min = lim.speed_min_mps[uav]  # (G, K)
        v_max = lim.speed_max_mps[uav]
        rates = self._rate_grid(lim)
        sh = self._shifts
        w0 = nan_to_num(prev_w)  # (G,)
        gap = self._hill_gap(tgt_m[group], threats) if threats.n_hard else None
        ctx = _Ctx(tgt_m[group], tgt_w[group], p[uav, 2], v_min, v_max, slot_ang, threats, gap)
        hazard = self._hazard(ctx)
        if not hazard:  # nothing to avoid near any of these targets: no shift to look for
            sh = sh[:1]
        shift_c = np.broadcast_to(sh[None, :], (n_g, sh.size))
        # the shifts' own costs: size, flying time, continuity with the last step's phase
        extra = np.broadcast_to(3.0 * np.abs(sh)[None, :], shift_c.shape).copy()
        if self.shift_time_weight > 0.0:
            extra += self._shift_time_cost(ctx, sh)
        cont = np.abs(wrap_pi(phase0[:, None] + sh[None, :] - phi_pred[:, None]))
        extra += np.where(has_prev[:, None], 2.0 * nan_to_num(cont), 0.0)
        score = self._score(
            ctx, phase0[:, None] + shift_c, np.broadcast_to(w0[:, None], shift_c.shape)
        )
        score += extra
        phi = wrap_pi(phase0 + sh[np.argmin(score, axis=1)])
        w_speed = np.hypot(tgt_w[group, 0], tgt_w[group, 1])[:, None]
        fast = (w_speed >= v_min + self.speed_margin_mps + 1.0) & (w_speed <= v_max - 5.0)
        if not hazard and fast.all() and not w0.any():
            omega = np.zeros(n_g)  # fast targets in the open: no rotation
        else:
            rate_c = np.broadcast_to(rates[None, :], (n_g, rates.size))
            score = self._score(ctx, np.broadcast_to(phi[:, None], rate_c.shape), rate_c, los=False)
            score += (np.abs(rates) * r / 10.0)[None, :]
            flip = (np.sign(rates)[None, :] * np.sign(w0)[:, None]) < 0  # (G, W)
            score += 3.0 * flip
            omega = rates[np.argmin(score, axis=1)]
        memory[group, 0], memory[group, 1], memory[group, 2] = phi, omega, c_best

        # slots at mid-step, their velocity (feed-forward) and the correction
        pm_f = pm[uav]
        c_m, c_p = tgt_m[group], tgt_p[group]
        vd, ff, end, err, spd = self._slots(
            phi, omega, slot_ang, c_m, c_p, tgt_w[group], pm_f, v_max
        )
        if hazard and threats.n_hard and self.route_lookahead_s > 0.0:
            vd = self._route_lead(ctx, phi, omega, pm_f, ff, vd)
        v_des[uav] = vd
        slot_end[uav] = end
        err_m[uav] = err
        slot_speed[uav] = spd
        _ = v

    def _rate_grid(self, lim: UavLimits) -> FloatArray:
        """The ring rotation rates (W,) rad/s: ``n_rates`` over [-rate_max, rate_max], rate_max
        the fleet's top speed over R_sf (fixed per mission: made once)."""
        rate_max = float(np.max(lim.speed_max_mps)) / self.standoff_m
        rates = self._rates.get(rate_max)
        if rates is None:
            rates = self._rates.setdefault(rate_max, np.linspace(-rate_max, rate_max, self.n_rates))
        return rates

    def _phase_fit(
        self,
        pm_f: FloatArray,
        tgt_g: FloatArray,
        uav: IntArray,
        prev_phi: FloatArray,
        prev_w: FloatArray,
        k: int,
        lead: BoolArray | None = None,
    ) -> tuple[IntArray, FloatArray, IntArray, IntArray]:
        """Followers ``uav`` (G, K) at mid-step ``pm_f`` (G, K, 2) ordered around their
        targets ``tgt_g`` (G, 2) by bearing; the label cycle c (follower of rank i takes slot
        (i - c) mod K) of the best circular fit, continuity with the last phase ``prev_phi``
        turned at ``prev_w`` (G,) breaking ties (K > 2 fits equally for every c), and the
        formation's phase. Returns (ordered uav (G, K), phase0 (G,), c (G,), slot (G, K)).
        The sort and the circular means compiled (:func:`gcs.pipeline.ring_kernels.phase_sums`)
        where enabled."""
        dt = self.dt_s
        dpsi = ring_spacing(k)
        n_g = uav.shape[0]
        rel = pm_f - tgt_g[:, None, :]
        beta = np.arctan2(rel[..., 1], rel[..., 0])  # (G, K)
        cyc = (np.arange(k)[None, :] - np.arange(k)[:, None]) % k  # (c, K)
        if ring_kernels.enabled():  # the sort and the means compiled (ring_kernels.phase_sums)
            uav, beta, z = ring_kernels.phase_sums(beta, uav, dpsi)
        else:
            order = np.argsort(beta, axis=1)
            uav = np.take_along_axis(uav, order, axis=1)
            beta = np.take_along_axis(beta, order, axis=1)
            z = np.exp(1j * (beta[:, None, :] - cyc[None] * dpsi)).mean(axis=2)  # (G, c)
        if self.phase_weight_m > 0.0 or self.phase_lead_m > 0.0:
            d = np.hypot(rel[..., 0], rel[..., 1])
            w = np.ones_like(d)
            if self.phase_lead_m > 0.0:
                # an incoming follower weighs more (1 + (d - phase_lead_from_m)+ / phase_lead_m):
                # it cannot move its bearing cheaply from kilometres out, an arrived one can at
                # R_sf, so the formation's phase is the incoming one's and the arrived ones take
                # the slots spaced from it (the spacing the metric counts holds during the
                # approach too); with phase_lead_once only for targets in their first approach
                lead_w = 1.0 + np.maximum(d - self.phase_lead_from_m, 0.0) / self.phase_lead_m
                w = lead_w if lead is None else np.where(lead[:, None], lead_w, 1.0)
            if self.phase_weight_m > 0.0:
                # far followers weigh less (1 / (1 + (d - R_sf - r_TH)+ / phase_weight_m)): the
                # ring is fitted to those already near it, and a late one's slot is where the
                # formation wants it, which it has the time to reach on its way in
                w = w / (1.0 + np.maximum(d - self.standoff_m - self.r_th_m, 0.0)
                         / self.phase_weight_m)  # fmt: skip
            w_o = np.take_along_axis(w, np.argsort(np.arctan2(rel[..., 1], rel[..., 0]), 1), 1)
            if ring_kernels.enabled():
                z = ring_kernels.weighted_sums(beta, w_o, dpsi)
            else:
                e = np.exp(1j * (beta[:, None, :] - cyc[None] * dpsi)) * w_o[:, None, :]
                z = e.sum(axis=2) / w_o.sum(axis=1)[:, None]
        phi_pred = prev_phi + nan_to_num(prev_w) * dt
        has_prev = np.isfinite(phi_pred)
        fit = np.abs(z) + np.where(
            has_prev[:, None], 0.05 * np.cos(np.angle(z) - phi_pred[:, None]), 0.0
        )
        c_best = np.argmax(fit, axis=1)
        phase0 = np.angle(z[np.arange(n_g), c_best])  # (G,)
        return uav, phase0, c_best, cyc[c_best]

    def _slots(
        self,
        phi: FloatArray,
        omega: FloatArray,
        slot_ang: FloatArray,
        tgt_g: FloatArray,
        tgt_p_g: FloatArray,
        tgt_w_g: FloatArray,
        pm_f: FloatArray,
        v_max: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """The slots of the formation (phase ``phi``, rotation ``omega`` (G,), offsets
        ``slot_ang`` (G, K)) about the targets at mid-step ``tgt_g`` (G, 2) (at t: ``tgt_p_g``)
        moving at ``tgt_w_g``, for followers at mid-step ``pm_f`` (G, K, 2) with top speeds
        ``v_max`` (G, K): (desired velocities (G, K, 2): slot velocity plus the correction;
        slot velocities (G, K, 2); slots at t + dt (G, K, 2); distances to the slots at
        mid-step (G, K); the slots' speeds (G, K)). Compiled
        (:func:`gcs.pipeline.ring_kernels.slots`) where enabled."""
        r = self.standoff_m
        if ring_kernels.enabled():
            return ring_kernels.slots(
                phi, omega, slot_ang, tgt_g, tgt_p_g, tgt_w_g, pm_f, v_max, r, self.dt_s,
                self.approach_far_m, self.r_th_m, self.time_constant_s,
            )  # fmt: skip
        th = phi[:, None] + slot_ang  # (G, K)
        ct, st = np.cos(th), np.sin(th)
        slot_mid = tgt_g[:, None, :] + r * np.stack([ct, st], -1)
        om = omega[:, None]
        e = slot_mid - pm_f
        # the ring's rotation is fed forward only near the slot (in full within r_TH, fading to
        # none at approach_far_m): far away, a slot turning at omega R (up to 33 m/s about a slow
        # target) took most of the speed and flew the follower round the target, not to it.
        # 2 km, not 1: measured on paper-4uav / large-12uav noise 0, 1 km gave PTTR .921 / .904,
        # AASD .213 / .173 and a step above G_TH in test_ring_keeps_its_orbit_out_of_a_soft_
        # threat; 2 km .918 / .903, AASD .197 / .165, none
        e_n = np.hypot(e[..., 0], e[..., 1])
        fade = np.clip((self.approach_far_m - e_n) / (self.approach_far_m - self.r_th_m), 0, 1)
        om_ff = om * fade
        ff = tgt_w_g[:, None, :] + np.stack([-om_ff * r * st, om_ff * r * ct], -1)
        corr = e / self.time_constant_s
        v_cap = v_max
        ff_n = np.hypot(ff[..., 0], ff[..., 1])
        ff = ff * np.minimum(1.0, v_cap / np.maximum(ff_n, 1e-9))[..., None]
        b = (ff * corr).sum(-1)
        cc = (corr * corr).sum(-1)
        ffn2 = (ff * ff).sum(-1)
        disc = np.maximum(b * b - cc * (ffn2 - v_cap**2), 0.0)
        s_max = np.where(cc > 1e-12, (-b + np.sqrt(disc)) / np.maximum(cc, 1e-12), 1.0)
        s = np.clip(s_max, 0.0, 1.0)
        vd = ff + s[..., None] * corr
        th_end = th + om * 0.5 * self.dt_s
        end = tgt_p_g[:, None, :] + r * np.stack([np.cos(th_end), np.sin(th_end)], -1)
        return vd, ff, end, e_n, np.hypot(ff[..., 0], ff[..., 1])

    def _shift_time_cost(self, ctx: _Ctx, sh: FloatArray) -> FloatArray:
        """(G, C) cost of moving the formation by the phase shifts ``sh`` (C,) rad: the time
        (s) its followers need to fly the arc R_sf |sh| at the speed they have to spare beside
        the target's (v_max - |w|, at least 5 m/s), times ``shift_time_weight``. Around a fast
        target a large shift takes a minute or more, during which the followers are off their
        slots, so it must avoid more than a far look-ahead hit to be worth it."""
        w_n = np.hypot(ctx.tgt_w[:, 0], ctx.tgt_w[:, 1])
        spare = np.min(ctx.v_max, axis=1) - w_n
        t = self.standoff_m * np.abs(sh)[None, :] / np.maximum(spare, 5.0)[:, None]
        # only about a target at least as fast as every follower's minimum speed: about a
        # slower one the ring orbits and its phase must stay free to follow a follower the soft
        # filter holds off its slot (measured, paper-4uav noise 0, 10 m/s wind from 180 deg:
        # PTTR 0.858 charged there too, 0.896 not; still air 0.925 and 0.924)
        fast = w_n >= np.max(ctx.v_min, axis=1)
        out: FloatArray = self.shift_time_weight * t * fast[:, None]
        return out

    def _route_lead(
        self,
        ctx: _Ctx,
        phi: FloatArray,
        omega: FloatArray,
        pm: FloatArray,
        ff: FloatArray,
        vd: FloatArray,
    ) -> FloatArray:
        """Route-level look-ahead: a follower whose slot the chosen formation will carry into a
        hill (grown, at its height) within ``route_block_s`` heads, at the speed that gets it
        there in time (detour allowance 1.25, at least the slot's own), for the slot's position
        where the target's predicted path brings it out of the hill again (within
        ``route_lookahead_s``): it starts the detour the hill forces before the target reaches
        the hill instead of falling behind it. ``pm`` (G, K, 2) the followers at mid-step,
        ``ff`` / ``vd`` (G, K, 2) slot and desired velocities; returns the new ``vd``."""
        r = self.standoff_m
        tau = np.arange(0.0, self.route_lookahead_s + 1e-9, 6.0)  # (T,)
        reach = r + float(np.max(np.hypot(ctx.tgt_w[:, 0], ctx.tgt_w[:, 1]))) * tau[-1] + 1.0
        near = self._near_hills(ctx, reach)
        if not near.any():
            return vd
        if ring_kernels.enabled():  # the same tests compiled (ring_kernels.route_exits)
            lead, goal_gk, t_gk = ring_kernels.route_exits(
                phi, omega, ctx.slot_ang, ctx.tgt_m, ctx.tgt_w, ctx.z_f, near, tau,
                self.route_block_s, r, ctx.threats.guidance_hills[:4], self.margin_m,
            )  # fmt: skip
            if not lead.any():
                return vd
            gi, ki = np.nonzero(lead)
            goal, t_e = goal_gk[gi, ki], np.maximum(t_gk[gi, ki], self.dt_s)
        else:
            threats = ctx.threats
            theta = (phi[:, None] + omega[:, None] * tau[None, :])[:, :, None] + ctx.slot_ang[
                :, None
            ]
            centre = ctx.tgt_m[:, None, :] + tau[None, :, None] * ctx.tgt_w[:, None, :]
            pts = centre[:, :, None, :] + r * np.stack([np.cos(theta), np.sin(theta)], -1)
            inside = self._hard_hits(pts, ctx.z_f, near, threats)  # (G, T, K)
            soon = inside[:, tau <= self.route_block_s].any(axis=1)  # (G, K)
            first_in = np.argmax(inside, axis=1)  # (G, K)
            after = (np.arange(tau.size)[None, :, None] > first_in[:, None, :]) & ~inside
            has_exit = after.any(axis=1)
            lead = soon & has_exit
            if not lead.any():
                return vd
            j_e = np.argmax(after, axis=1)  # (G, K) first free sample after the block
            gi, ki = np.nonzero(lead)
            goal = pts[gi, j_e[gi, ki], ki]  # (L, 2)
            t_e = np.maximum(tau[j_e[gi, ki]], self.dt_s)
        d = goal - pm[gi, ki]
        dist = np.hypot(d[:, 0], d[:, 1])
        d = self._around(ctx, pm[gi, ki], goal, ctx.z_f[gi, ki], d)
        need = np.maximum(1.25 * dist / t_e, np.hypot(ff[gi, ki, 0], ff[gi, ki, 1]))
        need = np.minimum(need, ctx.v_max[gi, ki])
        out = vd.copy()
        dn = np.hypot(d[:, 0], d[:, 1])
        out[gi, ki] = d / np.maximum(dn, 1e-9)[:, None] * need[:, None]
        return out

    def _around(
        self, ctx: _Ctx, start: FloatArray, goal: FloatArray, z: FloatArray, d: FloatArray
    ) -> FloatArray:
        """The direction (L, 2) to fly from ``start`` to ``goal`` (L, 2) at heights ``z`` (L,):
        straight (``d``) where no hill's section is in the way, else towards the better of the
        two points beside the first hill in the way (its section's support in the direction
        across the line, grown by the margin and 200 m): the shorter way round whose point is
        clear of hills and below G_TH less the buffer (so the side is chosen for the route,
        not left to the step's heading filter)."""
        threats = ctx.threats
        if ring_kernels.enabled():  # the same tests compiled (ring_kernels.around)
            s_centre, _, s_quad, s_lam = threats.guidance_soft
            return ring_kernels.around(
                start, goal, z, d, threats.guidance_hills,
                (threats.hard_shape_inv, *threats._segment_box), self.margin_m,
                (s_centre, s_quad, s_lam), self.g_th - self.soft_buffer,
            )  # fmt: skip
        a3 = np.column_stack([start, z])
        b3 = np.column_stack([goal, z])
        blocked = threats.segment_blocked(a3, b3)
        if not blocked.any():
            return d
        out = d.copy()
        for i in np.flatnonzero(blocked):  # few followers detour at once
            seg = goal[i] - start[i]
            shape, valid = threats.section_shape(np.asarray(z[i]))  # (M1, 2, 2), (M1,)
            c = threats.hard_center_m[:, :2]
            # hills in the way: their section meets the segment (closest point inside)
            t = np.clip(((c - start[i]) @ seg) / max(float(seg @ seg), 1e-9), 0.0, 1.0)
            closest = start[i] + t[:, None] * seg
            f = threats.grown_f_xy(closest, np.full(len(c), z[i]), self.margin_m)
            hit = np.flatnonzero(valid & (np.diagonal(f) >= 0.0))
            if hit.size == 0:
                continue
            m = hit[np.argmin(t[hit])]
            n = np.array([-seg[1], seg[0]]) / max(float(np.hypot(*seg)), 1e-9)
            reach = np.sqrt(max(float(n @ shape[m] @ n), 0.0)) + self.margin_m + 200.0
            best, best_cost = None, np.inf
            for side in (1.0, -1.0):
                via = c[m] + side * reach * n
                cost = float(np.hypot(*(via - start[i])) + np.hypot(*(goal[i] - via)))
                if threats.n_hard and threats.inside_hard(np.r_[via, z[i]], self.margin_m):
                    cost += 1e5
                if (
                    threats.soft_intensity.size
                    and threats.soft_g(via) >= self.g_th - self.soft_buffer
                ):
                    cost += 1e4
                if cost < best_cost:
                    best, best_cost = via, cost
            assert best is not None
            out[i] = best - start[i]
        return out

    def _near_hills(self, ctx: _Ctx, reach: float) -> BoolArray:
        """(G, M1) the hills whose grown ellipse comes within ``reach`` of each target."""
        gap = ctx.hill_gap_m
        if gap is None:
            gap = self._hill_gap(ctx.tgt_m, ctx.threats)
        out: BoolArray = gap <= reach
        return out

    def _hill_gap(self, tgt_m: FloatArray, threats: ThreatMap) -> FloatArray:
        """(G, M1) horizontal distance from each target to each hill's centre less the hill's
        grown reach (a lower bound of the distance to its grown ellipse)."""
        grown = threats.hard_reach_m + self.margin_m
        dc = threats.hard_center_m[None, :, :2] - tgt_m[:, None, :]
        out: FloatArray = np.hypot(dc[..., 0], dc[..., 1]) - grown[None, :]
        return out

    def _hard_hits(
        self, pts: FloatArray, z_f: FloatArray, near: BoolArray, threats: ThreatMap
    ) -> BoolArray:
        """Inside a hill grown by the margin, (G, ..., K), for points ``pts`` (G, ..., K, 2) of
        each target's followers at their heights ``z_f`` (G, K); only the (target, hill) pairs
        of ``near`` (G, M1) are evaluated (exact: the others are too far to be entered)."""
        if ring_kernels.enabled():  # the same tests compiled (ring_kernels.hard_hits)
            return ring_kernels.hard_hits(pts, z_f, near, threats.guidance_hills[:4], self.margin_m)
        gi, mi = np.nonzero(near)  # pairs, grouped by target
        sub = np.moveaxis(pts[gi], 0, -2)  # (..., K, P, 2)
        z = z_f[gi].T  # (K, P)
        shape = sub.shape[:-2]
        flat = sub.reshape(shape[:-1] + (shape[-1] * gi.size, 2))  # (..., K P, 2)
        zz = np.broadcast_to(z.reshape(-1), flat.shape[:-1])
        which = np.tile(mi, shape[-1])
        f = threats.grown_f_xy(flat, zz, self.margin_m, which, paired=True)
        inside = (f >= 0.0).reshape(shape + (gi.size,))  # (..., K, P)
        starts = np.flatnonzero(np.r_[True, gi[1:] != gi[:-1]])
        per = np.logical_or.reduceat(inside, starts, axis=-1)  # (..., K, G')
        out = np.zeros(pts.shape[:-1], bool)
        out[gi[starts]] = np.moveaxis(per, -1, 0)
        return out

    def _hazard(self, ctx: _Ctx) -> bool:
        """Whether any hill (grown) or soft threat (G_TH, by a bound) could touch the ring of
        any of these targets within the look-ahead."""
        threats = ctx.threats
        speed_w = float(np.max(np.hypot(ctx.tgt_w[:, 0], ctx.tgt_w[:, 1])))
        reach = self.standoff_m + speed_w * self.lookahead_s[-1] + 1.0
        if threats.n_hard and np.any(self._near_hills(ctx, reach)):
            return True
        if threats.soft_intensity.size:
            dc = threats.soft_center_m[None, :, :] - ctx.tgt_m[:, None, :]
            gap = np.maximum(np.hypot(dc[..., 0], dc[..., 1]) - reach, 0.0)
            top = threats.soft_intensity * np.exp(-0.5 * (gap / threats.soft_sigma_max_m) ** 2)
            if np.any(top.sum(axis=1) >= self.g_th):
                return True
        return False

    def _score(
        self, ctx: _Ctx, phase: FloatArray, rate: FloatArray, los: bool = True
    ) -> FloatArray:
        """Cost (G, C) of formations with phase ``phase`` (G, C) turning at ``rate`` (G, C)
        rad/s, flown along the targets' predicted paths over the look-ahead times: hard-threat
        hits, soft-threat hits (G >= G_TH), blocked lines of sight now, ring speed outside the
        followers' limits; each weighted, nearer times more."""
        r = self.standoff_m
        tau = np.asarray(self.lookahead_s, float)
        wt = np.asarray(self.lookahead_weight, float)
        if ring_kernels.enabled():  # the same scores compiled (ring_kernels.score)
            return self._score_compiled(ctx, phase, rate, los, tau, wt)
        n_g, n_c = phase.shape
        k = ctx.slot_ang.shape[1]
        # theta (G, C, T, K)
        theta = (phase[:, :, None] + rate[:, :, None] * tau[None, None, :])[
            ..., None
        ] + ctx.slot_ang[:, None, None, :]
        cos_t, sin_t = np.cos(theta), np.sin(theta)
        centre = ctx.tgt_m[:, None, :] + tau[None, :, None] * ctx.tgt_w[:, None, :]  # (G, T, 2)
        pts = np.empty(theta.shape + (2,))
        pts[..., 0] = centre[:, None, :, None, 0] + r * cos_t
        pts[..., 1] = centre[:, None, :, None, 1] + r * sin_t
        threats = ctx.threats
        score = np.zeros((n_g, n_c))
        speed_w = float(np.max(np.hypot(ctx.tgt_w[:, 0], ctx.tgt_w[:, 1])))
        reach = r + speed_w * tau[-1] + 1.0
        if threats.n_hard:
            near = self._near_hills(ctx, reach)
            if near.any():
                hard = self._hard_hits(pts, ctx.z_f, near, threats)  # (G, C, T, K)
                score += 1000.0 * (hard.sum(axis=3) @ wt)
            if near.any() and los:  # lines of sight now (tau = 0)
                a3 = np.empty((n_g, n_c, k, 3))
                a3[..., :2] = pts[:, :, 0]
                a3[..., 2] = ctx.z_f[:, None, :]
                b3 = np.zeros_like(a3)
                b3[..., :2] = ctx.tgt_m[:, None, None, :]
                score += 40.0 * threats.segment_blocked(a3, b3).sum(axis=-1)
        if threats.soft_intensity.size:
            # columns (G K) for soft_at_least's pruning, points (C T) per column
            flat = np.moveaxis(pts, 0, 2).reshape(n_c * tau.size, n_g * k, 2)
            cen = np.repeat(ctx.tgt_m, k, axis=0)
            soft = threats.soft_at_least(flat, self.g_th, cen, reach + 1.0)
            soft = np.moveaxis(soft.reshape(n_c, tau.size, n_g, k), 2, 0)
            score += 300.0 * (soft.sum(axis=3) @ wt)
        # ring speed inside the limits: |w + omega R t_hat|
        om = rate[:, :, None, None] * r
        spd = np.hypot(ctx.tgt_w[:, 0, None, None, None] - om * sin_t,
                       ctx.tgt_w[:, 1, None, None, None] + om * cos_t)  # fmt: skip
        lo = (ctx.v_min + self.speed_margin_mps)[:, None, None, :]
        hi = (ctx.v_max - self.speed_margin_mps)[:, None, None, :]
        viol = np.maximum(lo - spd, 0.0) + np.maximum(spd - hi, 0.0)
        score += 10.0 * (viol.sum(axis=3) @ wt)
        return score

    def _score_compiled(
        self,
        ctx: _Ctx,
        phase: FloatArray,
        rate: FloatArray,
        los: bool,
        tau: FloatArray,
        wt: FloatArray,
    ) -> FloatArray:
        """:meth:`_score` by :func:`gcs.pipeline.ring_kernels.score` (the same costs)."""
        threats = ctx.threats
        near = None
        if threats.n_hard:
            speed_w = float(np.max(np.hypot(ctx.tgt_w[:, 0], ctx.tgt_w[:, 1])))
            near = self._near_hills(ctx, self.standoff_m + speed_w * float(tau[-1]) + 1.0)
            if not near.any():
                near = None
        s_centre, _, s_quad, s_lam = threats.guidance_soft
        soft = (s_centre, s_quad, s_lam, threats.soft_sigma_max_m)
        return ring_kernels.score(
            ctx.tgt_m, ctx.tgt_w, ctx.z_f, ctx.v_min, ctx.v_max, ctx.slot_ang, phase, rate, tau,
            wt, self.standoff_m, near, los, threats.guidance_hills[:4], self.margin_m,
            (threats.hard_shape_inv, *threats._segment_box), soft,
            self.g_th, self.speed_margin_mps,
        )  # fmt: skip

    # ---- heading and speed, through the safety filters -------------------------------------
    def _command(
        self,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        v_des: FloatArray,
        err_m: FloatArray,
        task: BoolArray,
        act: BoolArray,
        inp: GuidanceInput,
        slot_speed: FloatArray | None = None,
        slow_target: BoolArray | None = None,
        wind: FloatArray | None | bool = False,
    ) -> tuple[FloatArray, FloatArray, IntArray]:
        """Heading and speed commands through the safety filters (module docstring, step 5).
        The reachable headings and speeds, the hard-threat check, the flown paths the soft and
        separation filters look at, and the commands are the paper guidance's own
        (:class:`CaseGuidance`: under the learned response where the pipeline has one);
        ``slot_speed`` (S,) the slots' speeds the learned braking plans for (None: no braking);
        ``slow_target`` (S,) the followers of targets slower than their minimum speed, the ones
        ``soft_turn_slow_deg`` may slow (None: none); ``wind`` the input's wind as
        :func:`_wind_of` gives it, if already known (False: not)."""
        lim = inp.limits
        threats = inp.threats
        response = inp.response
        if response is not None and self.turn_rate_cap:
            response = capped_turn_rate(response, lim, v)
        fast = None  # the fast-turn model of fast_turn_check
        if response is not None and self.fast_turn_check:
            fast = fast_turn_rate(response, lim, v)
        n = p.shape[0]
        if wind is False:
            wind = _wind_of(inp, n)
        assert wind is not True
        if wind is not None:  # the ground velocity wanted, flown as an air velocity
            v_des = v_des - wind
        filt = self._filter
        if response is not None and ring_kernels.enabled() and ring_kernels.FUSED_COMMAND:
            # everything below in one compiled call (ring_kernels.command)
            return ring_kernels.command(
                p, psi, v, act, task, v_des, err_m,
                slot_speed, _model_arrays(response),
                (lim.speed_min_mps, lim.speed_max_mps), (filt._frac, _fractions(513)), wind,
                (*threats.guidance_hills[:4], threats.hard_reach_m),
                (*threats.guidance_soft, threats.soft_sigma_max_m), self._plan_args[4],
                slow_target if self.soft_turn_slow_deg > 0.0 else None, self._command_prm,
                None if fast is None else fast.lateral_accel_mps2,
            )  # fmt: skip
        grid, v_lo, v_hi = filt.reachable(v, lim, response)
        delta = grid.delta_rad
        if ring_kernels.enabled():  # the set-up below compiled (ring_kernels.wants)
            braking = None
            if response is not None and slot_speed is not None:
                braking = (slot_speed, response.accel_down_mps2)
            desired, speed, case, cand, change = ring_kernels.wants(
                task, np.arctan2(v_des[:, 1], v_des[:, 0]), v_des, psi, v, v_lo, v_hi, braking,
                err_m, self.r_th_m, delta,
            )  # fmt: skip
        else:
            desired = np.where(task, np.arctan2(v_des[:, 1], v_des[:, 0]), psi)
            desired = np.where(np.isfinite(desired), desired, psi)
            want = np.where(task, np.hypot(v_des[:, 0], v_des[:, 1]), v)
            want = np.where(np.isfinite(want), want, v)
            if response is not None and slot_speed is not None:
                # speed planning with the learned deceleration: never faster than what can
                # still be shed before the slot (v^2 <= |slot velocity|^2 + 2 a_dn r_s). The
                # best fit a_dn, not the least one the telemetry does not rule out
                # (brake_accel_mps2, which the paper guidance's hill braking uses): the slot is
                # no hazard (the safety filters below are), and the pessimistic value, e^-2 of
                # the prior until the UAV has braked, held every approach at 30-45 m/s
                # (paper-4uav noise 0 PTTR 0.921 -> 0.906; arduplane sigma 1 deg, runs 0-1,
                # 0.902 -> 0.869)
                brake = np.sqrt(slot_speed**2 + 2.0 * response.accel_down_mps2 * err_m)
                want = np.where(task & np.isfinite(brake), np.minimum(want, brake), want)
            speed = np.minimum(np.maximum(want, v_lo), v_hi)
            case = np.where(err_m > self.r_th_m, 3, 4)
            cand = wrap_pi(psi[:, None] + delta)
            # the heading changes planned: the candidates' and (last column) the desired one's
            change = np.hstack([delta, wrap_pi(desired - psi)[:, None]])

        admissible: BoolArray = np.ones(cand.shape, bool)
        # the commands that reach each candidate (and, last column, the desired heading), once
        # for every check below and the command itself
        plan = None
        lazy: ring_kernels.LazyPlan | None = None  # compiled: per UAV, as the checks need them
        if response is not None:
            if ring_kernels.enabled():
                model = (
                    response.heading_tau_s, response.lateral_accel_mps2, response.speed_tau_s,
                    response.accel_up_mps2, response.accel_down_mps2,
                )  # fmt: skip
                lazy = ring_kernels.LazyPlan(
                    v, speed, change, model, (lim.speed_min_mps, lim.speed_max_mps), filt.dt_s,
                    filt.max_command_rad, _fractions(513),
                )  # fmt: skip
            else:
                err_x, err_v = filt.commands(v, speed, change, lim, response)
                plan = (err_x[:, :-1], err_v)
        pen = None
        if threats.n_hard:
            if lazy is None:
                pen = filt.hard_penetration(
                    p, psi, v, speed, delta, lim, threats, response, wind, plan
                )
                if pen is not None and fast is not None and plan is not None:
                    near = filt._near_hills(p, v, threats, response, wind)
                    pen = self._either_turn(
                        pen, filt, p, psi, v, delta, lim, threats, (fast, *plan), wind, near,
                        cast(ResponseModel, response),
                    )  # fmt: skip
            else:  # hard_penetration's learned branch, planning only the UAVs near a hill
                near = filt._near_hills(p, v, threats, response, wind)
                close = np.flatnonzero(near[0].any(axis=1))
                if close.size:  # (else: None, every path clear)
                    lazy.rows(close)  # (the other rows' commands are not read)
                    plan_c = (cast(ResponseModel, response), lazy.err_x[:, :-1], lazy.err_v)
                    pen = filt._path_penetration(p, psi, v, delta, lim, threats, plan_c, wind, near)
                    if pen is not None and fast is not None:
                        pen = self._either_turn(
                            pen, filt, p, psi, v, delta, lim, threats, (fast, *plan_c[1:]),
                            wind, near, plan_c[0],
                        )  # fmt: skip
        flown: tuple[FloatArray, FloatArray] | None = None

        def paths(rows: IntArray | None = None) -> tuple[FloatArray, FloatArray]:
            """The candidates' flown paths (S, C, T, 2) and times (T,); compiled, only the
            rows ``rows`` (None: all) are sure to be set."""
            nonlocal flown
            if response is not None and lazy is not None:
                # candidate_paths' learned-response paths, compiled, the rows needed only
                # (planned first where not yet: ring_kernels.LazyPlan.paths)
                if flown is None:
                    times = filt._learned_times(response, v, self.path_sample_s)
                else:
                    times = flown[1]
                need = np.arange(n) if rows is None else np.asarray(rows, np.int64)
                flown = (lazy.paths(need, p, psi, times, wind), times)
                return flown
            if flown is None:
                flown = filt.candidate_paths(
                    p, psi, v, speed, delta, lim, response, wind, plan, self.path_sample_s
                )
            return flown

        moved = np.zeros(n, bool)

        def narrow(mask: BoolArray) -> None:
            nonlocal admissible
            if ring_kernels.enabled():  # the same compiled (ring_kernels.narrow)
                admissible = ring_kernels.narrow(admissible, mask, cand, desired, moved)
                return
            new: BoolArray = admissible & mask
            keep: BoolArray = np.any(new, axis=1)
            before = np.argmin(np.where(admissible, np.abs(wrap_pi(cand - desired[:, None])), 9), 1)
            lost = ~mask[np.arange(n), before] & keep
            moved[lost] = True
            admissible = np.where(keep[:, None], new, admissible)

        unsafe: BoolArray = np.zeros(n, bool)
        if pen is not None:
            admissible, unsafe = keep_safe(admissible, pen)
        if lazy is not None:  # the soft-threat and separation filters below, compiled
            soft_moved = np.zeros(n, bool)  # (set to moved after the soft filter)
            admissible = lazy.filters(
                p, psi, act, filt._learned_times(cast(ResponseModel, response), v,
                self.path_sample_s), wind, admissible, cand, desired, (moved, soft_moved),
                (*threats.guidance_soft, threats.soft_sigma_max_m), self._plan_args[4],
            )  # fmt: skip
        elif threats.soft_intensity.size:
            g_now = threats.soft_g(p[:, :2])
            # only UAVs that could reach G_TH within the horizon (G is smooth; cheap bound)
            look = np.nonzero(act & (g_now >= 0.3 * self.g_th))[0]
            if look.size:
                xy, times = paths(look)
                reach = float(np.maximum(v, speed).max()) * (float(times[-1]) + 0.5) + 1.0
                if wind is not None:
                    reach += float(np.hypot(wind[:, 0], wind[:, 1]).max()) * float(times[-1])
                g_peak = _soft_peak(threats, xy[look], p[look, :2], reach)
                narrow(self._soft_ok(admissible, look, g_peak))
        if lazy is None:
            soft_moved = moved.copy()  # the soft filter moved these UAVs' headings
            sep_ok = self._separation_mask(p, psi, v, np.maximum(v, speed), act, paths)
            if sep_ok is not None:
                narrow(sep_ok)
        case = np.where(moved, 2, case)
        case = np.where(unsafe, 1, case)
        speed = np.where(unsafe, v_lo, speed)

        heading, change, idx, exact = closest_admissible(
            psi, cand, delta, admissible, desired, grid
        )
        # a follower of a slow (orbited) target that the soft filter holds more than
        # soft_turn_slow_deg off the heading it wants (flying along a threat's contour, its way
        # back a turn the filter refuses at this speed) slows to the least reachable speed, so
        # the turn back fits below G_TH: at 50 m/s one rode G_TH less the buffer for 150 s, 3 km
        # from its stopped target. Not about a faster target: slowed there, a follower riding
        # the contour round a threat to its slot fell behind (large-12uav alpha 0.8, 3.5 km)
        slow = np.zeros(n, bool)
        if self.soft_turn_slow_deg > 0.0 and slow_target is not None and soft_moved.any():
            off = np.abs(wrap_pi(heading - desired))
            slow = slow_target & soft_moved & ~unsafe & (off > np.deg2rad(self.soft_turn_slow_deg))
        if self.soft_escape_side and threats.soft_intensity.size and soft_moved.any():
            esc = soft_moved & ~unsafe & (np.abs(wrap_pi(heading - desired)) > np.pi / 3.0)
            if esc.any():
                rows = np.flatnonzero(esc)
                new_des = desired.copy()
                new_des[rows] = self._escape_heading(threats, p[rows, :2], desired[rows])
                _, _, i2, _ = closest_admissible(psi, cand, delta, admissible, new_des, grid)
                # the admissible candidate itself (the plan's last column is the blocked
                # heading's, so never "exact" here)
                heading = np.where(esc, cand[np.arange(n), i2], heading)
                change = np.where(esc, delta[np.arange(n), i2], change)
                idx = np.where(esc, i2, idx)
                exact = exact & ~esc
        if response is not None:  # command what reaches the chosen heading in dt
            if unsafe.any():
                heading, speed = filt.learned_command(psi, v, change, speed, lim, response)
            elif lazy is not None:  # the same, planned for the chosen headings where not yet
                heading, speed = lazy.chosen(idx, exact, change, psi)
            else:  # the commands of the plan: the chosen candidate's, or the desired heading's
                rows = np.arange(n)
                e_cmd = np.where(exact, err_x[:, -1], err_x[rows, idx])
                heading = np.asarray(wrap_pi(psi + e_cmd), float)
                speed = v + err_v
        if slow.any():
            speed = np.where(slow, np.minimum(speed, v_lo), speed)
        heading = np.where(act, heading, np.nan)
        speed = np.where(act, speed, np.nan)
        case = np.where(act, case, 0)
        return heading, speed, case.astype(np.int64)

    @staticmethod
    def _escape_heading(threats: ThreatMap, p: FloatArray, desired: FloatArray) -> FloatArray:
        """(L,) the way round the soft threat that weighs most at ``p`` (L, 2) for UAVs whose
        ``desired`` headings (L,) it blocks: the desired direction turned 90 deg away from the
        threat's centre, to the side of the line the centre is not on (the nearer way round),
        instead of the admissible heading nearest the blocked one, which may lie on the far
        side and ride the contour the long way round."""
        d = p[:, None, :] - threats.soft_center_m[None, :, :]  # (L, M2, 2)
        c_xx, c_xy, c_yy = threats._soft_quadratic
        q = c_xx * d[..., 0] ** 2 + c_xy * d[..., 0] * d[..., 1] + c_yy * d[..., 1] ** 2
        m = np.argmax(threats.soft_intensity * np.exp(q), axis=1)
        to_c = threats.soft_center_m[m] - p  # (L, 2)
        ux, uy = np.cos(desired), np.sin(desired)
        left = ux * to_c[:, 1] - uy * to_c[:, 0] > 0.0  # the centre left of the line
        out: FloatArray = wrap_pi(desired + np.where(left, -0.5, 0.5) * np.pi)
        return out

    def _soft_ok(self, admissible: BoolArray, look: IntArray, g_peak: FloatArray) -> BoolArray:
        """(S, C) the headings the soft-threat filter keeps, for the UAVs ``look`` (L,) whose
        flown paths peak at ``g_peak`` (L, C) (True for the others): below G_TH, or (none is)
        the least peak among the hard-safe ``admissible`` (S, C) headings, in tiers: clear of
        G_TH by the buffer, then below G_TH (by the margin the flown path may differ from the
        model's), then the least peak. Compiled (:func:`gcs.pipeline.ring_kernels.soft_tiers`)
        where enabled."""
        g_buf = self.g_th - self.soft_buffer
        g_top = self.g_th - self.soft_margin
        if ring_kernels.enabled():
            return ring_kernels.soft_tiers(admissible, look, g_peak, g_buf, g_top)
        g_adm = np.where(admissible[look], g_peak, np.inf)
        least = g_adm <= g_adm.min(axis=1, keepdims=True) + 1e-3
        ok = np.ones(admissible.shape, bool)
        clear: BoolArray = np.any(g_adm < g_buf, axis=1)
        below: BoolArray = np.any(g_adm < g_top, axis=1)
        tier = np.where(below[:, None], g_peak < g_top, least)
        ok[look] = np.where(clear[:, None], g_peak < g_buf, tier)
        return ok

    def _separation_mask(
        self,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        v_fly: FloatArray,
        act: BoolArray,
        paths: Callable[..., tuple[FloatArray, FloatArray]],
    ) -> BoolArray | None:
        """(S, C) headings that keep every UAV at least ``h_sep_m`` from the others that are not
        ``v_sep_m`` apart vertically (each other UAV flown straight on), or do not close in on one
        already nearer; None when no pair can meet within the horizon (the longest the flown
        paths may have, ``max_horizon_s``)."""
        n = p.shape[0]
        if n < 2 or self.h_sep_m <= 0.0:
            return None
        filt = self._filter
        if ring_kernels.enabled():  # the same tests compiled (ring_kernels.separation)
            t_max = max(filt.horizon_s, filt.max_horizon_s)
            args = (self.h_sep_m, self.v_sep_m, t_max, self.max_neighbours)
            rows = ring_kernels.separation_rows(p, v_fly, act, self.h_sep_m, self.v_sep_m, t_max)
            if rows.any():
                xy, t = paths(np.flatnonzero(rows))
                mask, stage = ring_kernels.separation(p, psi, v, v_fly, act, xy, t, *args)
                if stage == 2:
                    return mask
            return None
        i, j = np.triu_indices(n, 1)
        both = act[i] & act[j] & (np.abs(p[i, 2] - p[j, 2]) < self.v_sep_m)
        d0 = np.hypot(p[i, 0] - p[j, 0], p[i, 1] - p[j, 1])
        t_max = max(filt.horizon_s, filt.max_horizon_s)
        both &= d0 <= self.h_sep_m + (v_fly[i] + v_fly[j]) * t_max + 1.0
        if not both.any():
            return None
        xy, t = paths()
        both &= d0 <= self.h_sep_m + (v_fly[i] + v_fly[j]) * float(t[-1]) + 1.0
        if not both.any():
            return None
        i, j, d0 = i[both], j[both], d0[both]
        ii = np.concatenate([i, j])  # each UAV of a pair against the other flown straight
        jj = np.concatenate([j, i])
        dd = np.concatenate([d0, d0])
        # each UAV against its nearest few only (a dense fleet stays linear in S)
        order = np.lexsort((dd, ii))
        ii, jj, dd = ii[order], jj[order], dd[order]
        first = np.searchsorted(ii, ii, side="left")
        keep = np.arange(ii.size) - first < self.max_neighbours
        ii, jj, dd = ii[keep], jj[keep], dd[keep]
        straight = (
            p[jj, None, :2]
            + (v[jj, None] * t[None, :])[..., None]
            * np.stack([np.cos(psi[jj]), np.sin(psi[jj])], -1)[:, None, :]
        )  # (P, T, 2)
        dx = xy[ii] - straight[:, None, :, :]  # (P, C, T, 2)
        dmin = np.hypot(dx[..., 0], dx[..., 1]).min(axis=2)  # (P, C)
        bad = (dmin < self.h_sep_m) & (dmin < dd[:, None])
        out = np.ones((n, xy.shape[1]), bool)
        np.logical_and.at(out, ii, ~bad)
        return out


def _wind_of(inp: GuidanceInput, n: int) -> FloatArray | None:
    """(S, 2) the input's wind (NaN as 0), or None in still air."""
    if inp.wind_mps is None:
        return None
    w = nan_to_num(np.asarray(inp.wind_mps, float).reshape(n, 2))
    return w if w.any() else None


def _soft_peak(
    threats: ThreatMap, pts: FloatArray, centre: FloatArray, radius: float
) -> FloatArray:
    """Peak total soft threat G (eq. 4) along each path, (S, C), for paths ``pts`` (S, C, T, 2)
    that stay within ``radius`` of ``centre`` (S, 2). Threats that cannot add more than 1e-8
    anywhere within the radius (by the bound of :meth:`ThreatMap.soft_at_least`) are left out
    of each UAV's sum."""
    if ring_kernels.enabled():  # the same sums compiled (ring_kernels.soft_peak)
        soft = (threats.guidance_soft[0], threats.guidance_soft[1], threats.guidance_soft[3])
        return ring_kernels.soft_peak(pts, centre, radius, (*soft, threats.soft_sigma_max_m))
    dc = threats.soft_center_m[None, :, :] - centre[:, None, :]
    gap = np.maximum(np.hypot(dc[..., 0], dc[..., 1]) - radius, 0.0)  # (S, M2)
    top = threats.soft_intensity * np.exp(-0.5 * (gap / threats.soft_sigma_max_m) ** 2)
    si, mi = np.nonzero(top > 1e-8)
    out = np.zeros(pts.shape[:2])
    if si.size == 0:
        return out
    d = pts[si] - threats.soft_center_m[mi][:, None, None, :]  # (P, C, T, 2)
    qi = threats.soft_cov_inv[mi]
    dx, dy = d[..., 0], d[..., 1]
    q = (
        qi[:, 0, 0, None, None] * dx * dx
        + (qi[:, 0, 1] + qi[:, 1, 0])[:, None, None] * dx * dy
        + qi[:, 1, 1, None, None] * dy * dy
    )
    terms = threats.soft_intensity[mi][:, None, None] * np.exp(-0.5 * q)
    starts = np.flatnonzero(np.r_[True, si[1:] != si[:-1]])
    out[si[starts]] = np.add.reduceat(terms, starts, axis=0).max(axis=-1)
    return out
