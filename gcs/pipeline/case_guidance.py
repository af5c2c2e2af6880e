"""Step 6: case-based guidance (Sec. III-F, eq. 38-50, Table 1, Appendix eq. 54-57).

For each UAV s the reachable heading range V_psi (eq. 39) is sampled as a grid of candidate
headings, so that every heading range of the paper (V_a, V_min, CAHR, TAHR; eq. 46-50) is a
boolean mask over the same grid: intersections of arcs on the circle become logical ANDs, and the
command "closest admissible value to the desired one" is an argmin over the mask. Everything is
vectorised over UAVs x candidates.

Table 1:
  Case 1  CAHR empty               head psi_a,   admissible V_psi, speed V + a_min dt
  Case 2  TAHR empty               head psi_min, admissible CAHR,  speed V + a_min dt
  Case 3  r_s > r_TH               head psi_c,   admissible TAHR,  speed V + a_max dt
  Case 4  otherwise                blend (eq. in Table 1), TAHR,  speed V + K_V dV + K_r r_s / dt
Speeds are then clipped to V_V (eq. 40).

Product change (docs/method.md, "Departures"): the 90-degree-turn look-ahead (eq. 44-45) reaches
less than one step's travel, so on its own it lets UAVs into hills. Every candidate heading is
therefore also flown forward (turn at full rate onto it, then straight) over ``horizon_s``;
candidates whose path enters a hard threat grown by ``margin_m`` are removed from the admissible
set. If none is left the paper's set gives way to any safe heading, and if no heading at all is
safe, the one that penetrates least is taken at full deceleration (Case 1).

Learned response (``response``, :mod:`gcs.pipeline.response`): a real autopilot does not turn
at full rate onto a heading nor reach a speed within one step (ArduPlane's proportional GUIDED
heading loop trails a steady turn by tens of degrees). Given the UAV's learned response, the
candidate grid spans the heading changes it really reaches in dt under the largest command
(``max_command_rad`` ahead), the 90-degree look-ahead turns at its learned rate limit, V_V is
the speed it really reaches in dt, each candidate (a heading to have at t + dt) is commanded as
the heading error that gets there in dt under the learned lag (turn planning), the speed is kept
below what the learned deceleration can still shed before the UAV closes on the dummy point
(:func:`_braking_speed`: the closing speed against a dummy receding at w_los, with the least
deceleration the telemetry does not rule out, ``ResponseModel.brake_accel_mps2``; Cases 3 and
4), and the safety check flies the command under the learned model
(:func:`response_paths`) over a horizon long enough for the learned response to turn 90 degrees
away (tau_h + (pi/2) / w, at least ``horizon_s``, at most ``max_horizon_s``). Without it the
mission's limits are trusted as written above.

Wind (``wind_mps``, the pipeline's estimate, :mod:`gcs.pipeline.wind`; None: still air as in
the paper): the UAV flies through an air mass moving at w, so its ground velocity is
V (cos psi, sin psi) + w. Every desired direction of Table 1 (psi_c to the dummy, psi_min,
psi_a, the blend) is then a course over ground chi and is commanded as the heading that makes
good that course, psi = chi - asin(w_perp / V) with w_perp the crosswind (the drift correction);
Case 4's speed law runs on ground speeds (the UAV's |V u_psi + w| against the dummy's) and its
result is turned back into the airspeed that flies it, |V_g u_chi - w|, as is the braking bound
(:func:`_braking_speed`: closing speeds over the ground, the dummy's ground velocity);
the 90-degree look-ahead points and the safety check's paths drift by w t.

Frame: local ENU metres; headings psi counter-clockwise from +x (rad); speeds m/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs.pipeline import guidance_kernels, kernels
from gcs.pipeline.bearings import nan_to_num, wrap_pi
from gcs.pipeline.response import ResponseModel, _fractions, lag_error_for
from gcs.threats import ThreatMap

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
# CaseGuidance.__call__ under a learned response in one compiled call
# (guidance_kernels.learned_guidance); False: the piecewise kernels (the tests compare the two)
FUSED = True


@dataclass(frozen=True)
class UavLimits:
    """Motion limits of S UAVs (eq. 6-9), SI units."""

    speed_min_mps: FloatArray  # (S,)
    speed_max_mps: FloatArray  # (S,)
    accel_min_mps2: FloatArray  # (S,) negative
    accel_max_mps2: FloatArray  # (S,)
    turn_rate_min_radps: FloatArray  # (S,) negative
    turn_rate_max_radps: FloatArray  # (S,)
    # what the guidance derives from the turn limits, per (dt, grid), computed once
    _grids: dict[tuple[float, int], _TurnGrid] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    def turn_grid(self, dt_s: float, frac: FloatArray) -> _TurnGrid:
        """The heading grid over V_psi (eq. 39) for steps of ``dt_s`` and grid fractions
        ``frac`` (C,) in [0, 1], with the constants guidance derives from it; cached."""
        key = (dt_s, frac.size)
        grid = self._grids.get(key)
        if grid is None:
            w_min, w_max = self.turn_rate_min_radps, self.turn_rate_max_radps
            grid = _TurnGrid(
                (w_min * dt_s)[:, None] + frac[None, :] * ((w_max - w_min) * dt_s)[:, None],
                w_min * dt_s,
                w_max * dt_s,
                (w_max - w_min) * dt_s / (frac.size - 1),
                np.stack([w_max, w_min], 1),
                np.pi / (2 * w_max),
            )
            self._grids[key] = grid
        return grid


@dataclass(frozen=True)
class _TurnGrid:
    """Per-UAV constants of the heading grid (radians, seconds)."""

    delta_rad: FloatArray  # (S, C) candidate heading changes over one step, w_min dt..w_max dt
    lo_rad: FloatArray  # (S,) w_min dt
    hi_rad: FloatArray  # (S,) w_max dt
    spacing_rad: FloatArray  # (S,) between neighbouring candidates
    look_rates_radps: FloatArray  # (S, 2) (w_max, w_min): the 90-degree look-ahead turns
    look_time_s: FloatArray  # (S,) time of a 90-degree turn at w_max (eq. 44-45)


@dataclass(frozen=True)
class GuidanceResult:
    heading_rad: FloatArray  # (S,) commanded psi (NaN: inactive)
    speed_mps: FloatArray  # (S,) commanded airspeed (NaN: inactive)
    case: IntArray  # (S,) Table 1 case, 0 for inactive
    unsafe: BoolArray  # (S,) no safe heading existed (least-penetration fallback)


@dataclass(frozen=True)
class CaseGuidance:
    """The guidance stage. Parameters as in docs/method.md (SI)."""

    dt_s: float = 3.0
    alpha: float = 1.0  # weight of the dummy target against the soft threat (beta = 1 - alpha)
    g_th: float = 1.1  # G_TH(alpha)
    r_th_m: float = 300.0  # r_TH
    k_v: float = 0.5  # K_V
    k_r: float = 0.05  # K_r
    margin_m: float = 100.0  # clearance kept from hard threats (product change)
    n_candidates: int = 61  # grid over V_psi
    horizon_s: float = 6.0  # how far each candidate is flown forward for the safety check
    sample_s: float = 0.5  # path sampling interval of the safety check
    safety_filter: bool = True  # the product change; False is the paper as written
    max_command_rad: float = 2.0  # largest heading error commanded with a learned response
    brake_fraction: float = 1.0  # share of the learned deceleration the speed plan counts on
    max_horizon_s: float = 20.0  # the look-ahead's longest horizon with a learned response
    # per-configuration constants, derived once from the (frozen) fields above
    _frac: FloatArray = field(init=False, repr=False, compare=False)  # (C,) grid over [0, 1]
    _times_s: FloatArray = field(init=False, repr=False, compare=False)  # (T,) path samples
    _prm: FloatArray = field(init=False, repr=False, compare=False)  # learned_guidance's prm

    def __post_init__(self) -> None:
        object.__setattr__(self, "_frac", np.linspace(0.0, 1.0, self.n_candidates))
        t = np.arange(self.sample_s, self.horizon_s + 1e-9, self.sample_s)
        object.__setattr__(self, "_times_s", t)
        prm = (self.dt_s, self.max_command_rad, self.margin_m, self.g_th, self.alpha,
               self.r_th_m, self.k_v, self.k_r, self.horizon_s, self.max_horizon_s,
               self.sample_s, 1.0 if self.safety_filter else 0.0, self.brake_fraction)  # fmt: skip
        object.__setattr__(self, "_prm", np.array(prm, np.float64))

    def __call__(
        self,
        position_m: FloatArray,
        heading_rad: FloatArray,
        speed_mps: FloatArray,
        limits: UavLimits,
        dummy_m: FloatArray,
        dummy_vel_mps: FloatArray,
        threats: ThreatMap,
        active: BoolArray | None = None,
        response: ResponseModel | None = None,
        wind_mps: FloatArray | None = None,
    ) -> GuidanceResult:
        """Commands of S UAVs; ``response`` (learned, per UAV) replaces the mission's limits
        where given; ``wind_mps`` (S, 2) flies the guidance through that wind (see the module
        docstring)."""
        p = np.asarray(position_m, float)
        psi = np.asarray(heading_rad, float)
        v = np.asarray(speed_mps, float)
        n = p.shape[0]
        act = np.ones(n, bool) if active is None else np.asarray(active, bool)
        if response is not None and FUSED and kernels.enabled():  # all of the below in one call
            # (the wind cleaned as below, inside)
            heading, speed, case, unsafe = guidance_kernels.learned_guidance(
                v, (*_model_arrays(response), response.brake_accel_mps2),
                (limits.speed_min_mps, limits.speed_max_mps), (self._frac, _fractions(513)), p,
                psi, wind_mps, (*threats.guidance_hills, threats.hard_reach_m),
                threats.guidance_soft, dummy_m, dummy_vel_mps, act, self._prm,
            )  # fmt: skip
            return GuidanceResult(heading, speed, case, unsafe)
        wind = None
        if wind_mps is not None:
            wind = nan_to_num(np.asarray(wind_mps, float).reshape(n, 2))
            if not np.count_nonzero(wind):  # (ndarray.any's wrapper costs ~1 us)
                wind = None
        dt = self.dt_s

        if response is not None and kernels.enabled():  # the three steps below in one call
            grid, v_lo, cand, case, desired, admissible, speed = self._learned_front(
                p, psi, v, limits, response, dummy_m, dummy_vel_mps, threats, wind
            )
        else:
            # eq. 39: candidate headings spanning V_psi; eq. 40: V_V
            grid, v_lo, v_hi = self.reachable(v, limits, response)
            if response is None:
                dv_min, dv_max = limits.accel_min_mps2 * dt, limits.accel_max_mps2 * dt
            else:
                dv_min, dv_max = v_lo - v, v_hi - v
            # eq. 44-48: the candidates, V_a, psi_a, psi_min and whether a soft threat triggers
            cand, in_va, psi_a, psi_min, soft_trig = self._look_ahead(
                p, psi, v, grid, threats, wind
            )
            # eq. 41-43, 49-50 and Table 1: the case, desired heading, admissible set and speed
            case, desired, admissible, speed = self._table1(
                p, psi, v, (v_lo, v_hi, dv_min, dv_max), cand, in_va, psi_a, psi_min, soft_trig,
                dummy_m, dummy_vel_mps, wind, response,
            )  # fmt: skip
        delta = grid.delta_rad  # (S, C)

        unsafe = np.zeros(n, bool)
        pen = None
        if self.safety_filter and threats.n_hard:
            pen = self.hard_penetration(p, psi, v, speed, delta, limits, threats, response, wind)
        if pen is not None:  # some UAV is near a hill (otherwise every path is clear)
            admissible, unsafe = keep_safe(admissible, pen)
            case = np.where(unsafe, 1, case)
            speed = np.where(unsafe, v_lo, speed)

        if response is not None and kernels.enabled():  # the two steps below in one call
            heading, speed = guidance_kernels.learned_back(
                psi, cand, delta, admissible, desired,
                (grid.lo_rad, grid.hi_rad, grid.spacing_rad), v, speed, _model_arrays(response),
                (limits.speed_min_mps, limits.speed_max_mps), self.dt_s, self.max_command_rad,
                _fractions(513),
            )  # fmt: skip
        else:
            heading, change, _, _ = closest_admissible(psi, cand, delta, admissible, desired, grid)
            if response is not None:  # command what reaches the chosen heading in dt
                heading, speed = self.learned_command(psi, v, change, speed, limits, response)

        if np.count_nonzero(act) != act.size:
            heading = np.where(act, heading, np.nan)
            speed = np.where(act, speed, np.nan)
            case = np.where(act, case, 0)
            unsafe = unsafe & act
        return GuidanceResult(heading, speed, case.astype(np.int64, copy=False), unsafe)

    def _learned_front(
        self,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        limits: UavLimits,
        response: ResponseModel,
        dummy_m: FloatArray,
        dummy_vel_mps: FloatArray,
        threats: ThreatMap,
        wind: FloatArray | None,
    ) -> tuple[_TurnGrid, FloatArray, FloatArray, IntArray, FloatArray, BoolArray, FloatArray]:
        """:meth:`reachable`, :meth:`_look_ahead` and :meth:`_table1` under the learned
        ``response`` as one compiled call (:func:`gcs.pipeline.guidance_kernels.learned_front`,
        the same kernels chained): the grid, v_lo, the candidates and Table 1's case, desired
        heading, admissible set and speed."""
        delta, lo, hi, spacing, rates, look_t, v_lo, cand, case, desired, admissible, speed = (
            guidance_kernels.learned_front(
                v, _model_arrays(response), self.brake_fraction * response.brake_accel_mps2,
                (limits.speed_min_mps, limits.speed_max_mps),
                (self.dt_s, self.max_command_rad, self._frac), p, psi, wind,
                threats.guidance_hills, self.margin_m, threats.guidance_soft, self.g_th, dummy_m,
                dummy_vel_mps, (self.alpha, self.r_th_m, self.k_v, self.k_r),
            )
        )  # fmt: skip
        grid = _TurnGrid(delta, lo, hi, spacing, rates, look_t)
        return grid, v_lo, cand, case, desired, admissible, speed

    def _look_ahead(
        self,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        grid: _TurnGrid,
        threats: ThreatMap,
        wind: FloatArray | None,
    ) -> tuple[FloatArray, BoolArray, FloatArray, FloatArray, BoolArray]:
        """eq. 44-48 of S UAVs: the candidate headings (S, C), V_a (eq. 46) as a mask over them
        (S, C), psi_a (S,) (the escape from the threat entered deepest; only Case 1 reads it),
        psi_min (S,) (eq. 47) and whether a look-ahead point is in a soft threat at G >= G_TH
        (S,). Compiled (:func:`gcs.pipeline.guidance_kernels.look_ahead`) where enabled."""
        n = p.shape[0]
        delta = grid.delta_rad  # (S, C)
        if kernels.enabled():
            return guidance_kernels.look_ahead(
                p, psi, v, delta, grid.look_rates_radps, grid.look_time_s, wind,
                threats.guidance_hills, self.margin_m, threats.guidance_soft, self.g_th,
            )  # fmt: skip
        cand = wrap_pi(psi[:, None] + delta)

        # eq. 44-45: the end points of a 90-degree turn at full rate, left and right
        look = _turn_points(p, psi, v, grid.look_rates_radps, grid.look_time_s)
        if wind is not None:  # the air mass carries the turn along
            t_look = np.broadcast_to(grid.look_time_s, (n,))
            look[..., :2] += wind[:, None, :] * t_look[:, None, None]

        # Hard threats: V_a,ms (eq. 46) for each threat reached by a look-ahead point
        in_va = np.ones_like(cand, bool)
        psi_a = psi.copy()
        if threats.n_hard:
            f_look = threats.grown_f(look, self.margin_m)  # (S, 2, M1)
            hard_trig = np.any(f_look >= 0.0, axis=1)  # (S, M1)
            # only threats some look-ahead point enters shape V_a; the others are not looked at
            hit = np.nonzero(np.any(hard_trig, axis=0))[0]
            if hit.size:
                trig_h = hard_trig[:, hit]
                psi_h = self._escape_heading(p, threats, hit)  # (S, M1')
                ang = np.abs(wrap_pi(cand[:, :, None] - psi_h[:, None, :]))  # (S, C, M1')
                in_va = np.all((ang <= np.pi / 2) | ~trig_h[:, None, :], axis=2)
                worst = np.argmax(np.where(trig_h, f_look[:, :, hit].max(axis=1), -np.inf), axis=1)
                psi_a = psi_h[np.arange(n), worst]  # only used by Case 1, where a threat triggers

        # Soft threats: psi_min (eq. 47), V_min (eq. 48)
        grad = threats.soft_grad(p[:, :2])
        psi_min = np.arctan2(-grad[:, 1], -grad[:, 0])
        soft_trig = (
            np.any(threats.soft_g(look[..., :2]) >= self.g_th, axis=1)
            if threats.soft_intensity.size
            else np.zeros(n, bool)
        )
        return cand, in_va, psi_a, psi_min, soft_trig

    def _table1(
        self,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
        cand: FloatArray,
        in_va: BoolArray,
        psi_a: FloatArray,
        psi_min: FloatArray,
        soft_trig: BoolArray,
        dummy_m: FloatArray,
        dummy_vel_mps: FloatArray,
        wind: FloatArray | None,
        response: ResponseModel | None,
    ) -> tuple[IntArray, FloatArray, BoolArray, FloatArray]:
        """eq. 41-43, 49-50 and Table 1 of S UAVs: the case (S,), the desired heading (S,), the
        admissible candidates (S, C) and the speed within V_V (S,); ``bounds`` = (v_lo, v_hi,
        dv_min, dv_max) (S,) each. Compiled (:func:`gcs.pipeline.guidance_kernels.table1`)
        where enabled."""
        v_lo, v_hi, dv_min, dv_max = bounds
        dt = self.dt_s
        if kernels.enabled():
            brake = None if response is None else self.brake_fraction * response.brake_accel_mps2
            return guidance_kernels.table1(
                p, psi, v, bounds, cand, in_va, psi_a, psi_min, soft_trig, dummy_m,
                dummy_vel_mps, wind, brake, (self.alpha, self.r_th_m, self.k_v, self.k_r, dt),
            )  # fmt: skip
        cahr = in_va  # eq. 49 (the grid already spans V_psi)
        tahr = cahr  # eq. 50: V_min restricts only where a soft threat triggers
        if soft_trig.any():
            in_vmin = (np.abs(wrap_pi(cand - psi_min[:, None])) <= np.pi / 2) | ~soft_trig[:, None]
            tahr = cahr & in_vmin

        # eq. 41-43: distance and line-of-sight angle to the predicted dummy point
        has_dummy = np.all(np.isfinite(dummy_m), axis=1)
        dq = np.where(has_dummy[:, None], dummy_m - p[:, :2], 0.0)
        r_s = np.hypot(dq[:, 0], dq[:, 1])
        psi_c = np.where(has_dummy, np.arctan2(dq[:, 1], dq[:, 0]), psi)
        # (a UAV without a dummy point has a NaN velocity there too: where() drops it)
        w_speed = np.where(has_dummy, np.hypot(dummy_vel_mps[:, 0], dummy_vel_mps[:, 1]), v)
        if wind is not None:  # eq. 42 in ground speeds: the UAV's against the dummy's
            v_g = np.hypot(v * np.cos(psi) + wind[:, 0], v * np.sin(psi) + wind[:, 1])
        else:
            v_g = v
        d_v = w_speed - v_g  # eq. 42

        beta = 1.0 - self.alpha
        blend = np.arctan2(
            self.alpha * np.sin(psi_c) + beta * np.sin(psi_min),
            self.alpha * np.cos(psi_c) + beta * np.cos(psi_min),
        )
        # Table 1 as nested where (np.select's list building costs more at a few UAVs): each
        # inner choice applies only where the outer cases do not
        case1 = ~np.any(cahr, axis=1)
        case2 = ~np.any(tahr, axis=1)  # (Case 2 where not Case 1)
        far = r_s > self.r_th_m  # (Case 3 where neither)
        case = np.where(case1, 1, np.where(case2, 2, np.where(far, 3, 4)))
        desired = np.where(case1, psi_a, np.where(case2, psi_min, np.where(far, psi_c, blend)))
        admissible = np.where(case1[:, None], True, np.where(case2[:, None], cahr, tahr))
        slow = case1 | case2
        v_des = np.where(
            slow,
            v + dv_min,
            np.where(far, v + dv_max, v_g + self.k_v * d_v + self.k_r * r_s / dt),
        )
        if wind is not None:
            # the desired directions are courses: head so that the wind triangle makes them good
            desired = _crab(desired, v, wind)
            # Case 4's ground speed along the course to the dummy, flown as an airspeed
            u_c = np.stack([np.cos(psi_c), np.sin(psi_c)], axis=-1)
            v4 = np.hypot(v_des * u_c[:, 0] - wind[:, 0], v_des * u_c[:, 1] - wind[:, 1])
            v_des = np.where(~slow & ~far, v4, v_des)
        if response is not None:
            # speed planning with the learned deceleration: never close on the dummy faster than
            # the learned slow-down can still shed before reaching it (_braking_speed)
            w_los = np.where(
                has_dummy & (r_s > 0.0),
                (dummy_vel_mps[:, 0] * dq[:, 0] + dummy_vel_mps[:, 1] * dq[:, 1])
                / np.maximum(r_s, 1e-9),
                0.0,
            )
            brake = _braking_speed(
                w_speed, w_los, self.brake_fraction * response.brake_accel_mps2, r_s
            )
            if wind is not None:  # the bound is on ground speed toward the dummy: as airspeed
                brake = np.hypot(brake * u_c[:, 0] - wind[:, 0], brake * u_c[:, 1] - wind[:, 1])
            v_des = np.where(has_dummy & ~slow, np.minimum(v_des, brake), v_des)
        v_des = np.where(has_dummy | slow, v_des, v)  # no task: hold speed
        speed = np.minimum(np.maximum(v_des, v_lo), v_hi)  # np.clip without its wrapper
        return case, desired, admissible, speed

    # ---- the safe-heading filter's pieces, shared with the ring guidance ------------------
    def reachable(
        self, v: FloatArray, limits: UavLimits, response: ResponseModel | None
    ) -> tuple[_TurnGrid, FloatArray, FloatArray]:
        """The candidate grid over the headings reachable in dt (eq. 39) and the speeds reachable
        in dt, V_V = [v_lo, v_hi] (eq. 40), from the mission's limits or (``response``) the
        learned response."""
        dt = self.dt_s
        if response is None:
            grid = limits.turn_grid(dt, self._frac)
            v_lo = np.maximum(v + limits.accel_min_mps2 * dt, limits.speed_min_mps)
            v_hi = np.minimum(v + limits.accel_max_mps2 * dt, limits.speed_max_mps)
        elif kernels.enabled():  # the same in one compiled loop (guidance_kernels.learned_reach)
            delta, lo, hi, spacing, rates, look_t, v_lo, v_hi = guidance_kernels.learned_reach(
                v, _model_arrays(response), limits.speed_min_mps, limits.speed_max_mps, dt,
                self.max_command_rad, self._frac,
            )  # fmt: skip
            grid = _TurnGrid(delta, lo, hi, spacing, rates, look_t)
        else:
            grid = _learned_grid(response, v, dt, self._frac, self.max_command_rad)
            v_lo = v + response.speed_change(limits.speed_min_mps - v, dt)
            v_hi = v + response.speed_change(limits.speed_max_mps - v, dt)
        return grid, v_lo, v_hi

    def hard_penetration(
        self,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        speed: FloatArray,
        delta: FloatArray,
        limits: UavLimits,
        threats: ThreatMap,
        response: ResponseModel | None,
        wind: FloatArray | None,
        plan: tuple[FloatArray, FloatArray] | None = None,
    ) -> FloatArray | None:
        """The safety check (the product change): max margin-grown F over each candidate's
        flown-forward path (S, C) when heading changes ``delta`` (S, C) are flown at the wanted
        ``speed`` (S,); under the learned ``response``, the commands that reach them are flown
        (turn planning, :func:`response_paths`; ``plan``: those commands, :meth:`commands`, if
        already known). None when no UAV is near a hill."""
        if response is None:
            return self._path_penetration(
                p, psi, np.maximum(v, speed), delta, limits, threats, wind=wind
            )
        near = self._near_hills(p, v, threats, response, wind)
        close = near[0].any(axis=1)
        if not np.count_nonzero(close):
            return None  # no UAV near a hill: every path is clear (no command to plan)
        if plan is not None:
            err_h, err_v = plan
        elif np.count_nonzero(close) == close.size:
            err_h, err_v = self.commands(v, speed, delta, limits, response)
        else:  # plan only the UAVs near a hill (each UAV's commands are its own)
            rows = np.nonzero(close)[0]
            err_h, err_v = np.zeros(delta.shape), np.zeros(v.shape)
            lim = UavLimits(
                *(x[rows] for x in (limits.speed_min_mps, limits.speed_max_mps,
                  limits.accel_min_mps2, limits.accel_max_mps2, limits.turn_rate_min_radps,
                  limits.turn_rate_max_radps))
            )  # fmt: skip
            err_h[rows], err_v[rows] = self.commands(
                v[rows], speed[rows], delta[rows], lim, response.take(rows)
            )
        return self._path_penetration(
            p, psi, v, delta, limits, threats, (response, err_h, err_v), wind, near
        )

    def commands(
        self,
        v: FloatArray,
        speed: FloatArray,
        delta: FloatArray,
        limits: UavLimits,
        response: ResponseModel,
    ) -> tuple[FloatArray, FloatArray]:
        """Turn planning under the learned response: the heading command errors (S, C) that
        change the heading by ``delta`` (S, C) in dt, and the speed command errors (S,) that
        reach ``speed`` (S,) in dt."""
        if kernels.enabled():  # both look-ups in one compiled call
            err_h, d_v = self._compiled_commands(v, speed, delta, limits, response)
            return err_h, (v + d_v) - v
        err_h = _heading_commands(response, v, delta, self.dt_s, self.max_command_rad)
        cmd_v = v + _speed_commands(response, v, speed, self.dt_s, limits)
        return err_h, cmd_v - v

    def candidate_paths(
        self,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        speed: FloatArray,
        delta: FloatArray,
        limits: UavLimits,
        response: ResponseModel | None,
        wind: FloatArray | None,
        plan: tuple[FloatArray, FloatArray] | None = None,
        sample_s: float | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Every candidate's flown-forward path (S, C, T, 2) and its times (T,), as the safety
        check flies it (:meth:`hard_penetration`): full-rate turn then straight at
        max(v, ``speed``) over ``horizon_s``, or under the learned ``response`` over the horizon
        it needs to turn away (``plan``: the commands, :meth:`commands`, if already known);
        drifting with ``wind`` (S, 2); sampled every ``sample_s`` (default ``self.sample_s``)."""
        if response is None:
            times = self._times_s
            if sample_s is not None:
                times = np.arange(sample_s, self.horizon_s + 1e-9, sample_s)
            xy = flown_paths(
                p, psi, np.maximum(v, speed), delta, limits.turn_rate_min_radps,
                limits.turn_rate_max_radps, times,
            )  # fmt: skip
        else:
            times = self._learned_times(response, v, sample_s)
            err_h, err_v = plan or self.commands(v, speed, delta, limits, response)
            xy = response_paths(p, psi, v, err_h, err_v, response, times)
        if wind is not None:
            xy = xy + wind[:, None, None, :] * times[None, None, :, None]
        return xy, times

    def _learned_times(
        self, model: ResponseModel, v: FloatArray, sample_s: float | None = None
    ) -> FloatArray:
        """Path samples (every ``sample_s``, default ``self.sample_s``) over the horizon the
        learned response needs to turn 90 degrees away (tau_h + (pi/2) / w, within
        [``horizon_s``, ``max_horizon_s``])."""
        need = model.heading_tau_s + 0.5 * np.pi / model.turn_rate_radps(v)
        horizon = float(np.clip(need.max(), self.horizon_s, self.max_horizon_s))
        step = self.sample_s if sample_s is None else sample_s
        return np.arange(step, horizon + 1e-9, step)

    def learned_command(
        self,
        psi: FloatArray,
        v: FloatArray,
        change: FloatArray,
        speed: FloatArray,
        limits: UavLimits,
        response: ResponseModel,
    ) -> tuple[FloatArray, FloatArray]:
        """Turn planning: the heading and speed commands (S,) that, under the learned response,
        change the heading by ``change`` (S,) and reach airspeed ``speed`` (S,) in dt."""
        dt = self.dt_s
        if kernels.enabled():  # both look-ups in one compiled call
            e_cmd, d_v = self._compiled_commands(v, speed, change[:, None], limits, response)
            return np.asarray(wrap_pi(psi + e_cmd[:, 0]), float), v + d_v
        e_cmd = _heading_commands(response, v, change[:, None], dt, self.max_command_rad)
        heading = np.asarray(wrap_pi(psi + e_cmd[:, 0]), float)
        return heading, v + _speed_commands(response, v, speed, dt, limits)

    def _compiled_commands(
        self,
        v: FloatArray,
        speed: FloatArray,
        change: FloatArray,
        limits: UavLimits,
        response: ResponseModel,
    ) -> tuple[FloatArray, FloatArray]:
        """_heading_commands (S, C) and _speed_commands (S,) compiled
        (:func:`gcs.pipeline.guidance_kernels.commands`)."""
        return guidance_kernels.commands(
            v, speed, change, _model_arrays(response), limits.speed_min_mps,
            limits.speed_max_mps, self.dt_s, self.max_command_rad, _fractions(513),
        )  # fmt: skip

    @staticmethod
    def _escape_heading(p: FloatArray, threats: ThreatMap, which: NDArray[np.intp]) -> FloatArray:
        """psi_a (eq. 54-57) of UAVs at p (S, 3) away from the hard threats ``which``, (S, M1')."""
        shape, valid = threats.section_shape(p[:, 2])  # (S, M1, 2, 2), (S, M1)
        shape, valid = shape[:, which], valid[:, which]
        d = p[:, None, :2] - threats.hard_center_m[which, :2]  # A_m(z) -> p_s, (S, M1', 2)
        # Appendix: the line from the centre through the UAV meets the ellipse at p_i, a point
        # along d; the outward normal there is P(z)^-1 (p_i - A), parallel to P(z)^-1 d
        # (eq. 57 writes it with the adjugate of P(z), which has the same direction).
        adj_x = shape[..., 1, 1] * d[..., 0] - shape[..., 0, 1] * d[..., 1]
        adj_y = shape[..., 0, 0] * d[..., 1] - shape[..., 0, 1] * d[..., 0]
        psi_a = np.arctan2(adj_y, adj_x)
        return np.where(valid, psi_a, np.arctan2(d[..., 1], d[..., 0]))

    def _near_hills(
        self,
        p: FloatArray,
        v: FloatArray,
        threats: ThreatMap,
        model: ResponseModel | None,
        wind: FloatArray | None,
    ) -> tuple[BoolArray, float]:
        """Which hills (S, M1) each UAV's flown-forward paths can reach (horizontally, grown by
        the margin) and the paths' horizon (s): ``horizon_s``, or under the learned ``model``
        as long as it needs to turn away."""
        if kernels.enabled():  # the same tests compiled (guidance_kernels.near_hills)
            return guidance_kernels.near_hills(
                p, v, None if model is None else (model.heading_tau_s, model.lateral_accel_mps2),
                wind, (threats.hard_center_m, threats.hard_reach_m), self.margin_m,
                (self.horizon_s, self.max_horizon_s),
            )  # fmt: skip
        horizon = self.horizon_s
        if model is not None:  # look as far as the learned response needs to turn away
            need = model.heading_tau_s + 0.5 * np.pi / model.turn_rate_radps(v)
            horizon = float(np.clip(need.max(), self.horizon_s, self.max_horizon_s))
        reach = v * horizon + 1.0  # (S,) no sample lies farther than this from p
        if wind is not None:  # ... drifting with the wind ((S, 2), m/s) for the horizon
            reach = reach + np.hypot(wind[:, 0], wind[:, 1]) * horizon
        grown = threats.hard_reach_m + self.margin_m  # (M1,)
        dxy = p[:, None, :2] - threats.hard_center_m[None, :, :2]
        near = np.hypot(dxy[..., 0], dxy[..., 1]) <= reach[:, None] + grown[None, :]  # (S, M1)
        return near, horizon

    def _path_penetration(
        self,
        p: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        delta: FloatArray,
        limits: UavLimits,
        threats: ThreatMap,
        learned: tuple[ResponseModel, FloatArray, FloatArray] | None = None,
        wind: FloatArray | None = None,
        near_known: tuple[BoolArray, float] | None = None,
    ) -> FloatArray | None:
        """Max over the flown-forward path of the margin-grown F, per candidate (S, C).

        ``learned`` = (response, heading command errors (S, C), speed command errors (S,)): the
        paths are then flown under the learned response (:func:`response_paths`). ``near_known``:
        :meth:`_near_hills` of the same UAVs and model, if already known.

        None when no UAV is near any hill: every path is then clear.

        The path turns at full rate onto the candidate heading, then flies straight, sampled
        every ``sample_s`` over ``horizon_s``; a value below 0 means the path stays clear.

        Only the sign of the result and, where no candidate is clear, its exact value matter.
        A threat whose grown ellipse lies farther (horizontally) from the UAV than the path can
        reach, ``v * horizon_s``, has F < 0 on the whole path, so it is pruned before the
        (S, C, T, M1) evaluation: UAVs near no threat get -1 (clear) without any path at all,
        and the rest are evaluated against the union of the threats near any of them. Values
        >= 0 are unchanged by the pruning; values < 0 stay < 0.
        """
        near, horizon = near_known or self._near_hills(
            p, v, threats, None if learned is None else learned[0], wind
        )
        rows = np.nonzero(np.any(near, axis=1))[0]
        if rows.size == 0:
            return None
        out = np.full(delta.shape, -1.0)
        cols = np.nonzero(np.any(near[rows], axis=0))[0]
        times = self._times_s
        if horizon > self.horizon_s:
            times = np.arange(self.sample_s, horizon + 1e-9, self.sample_s)
        w_min, w_max = limits.turn_rate_min_radps[rows], limits.turn_rate_max_radps[rows]
        if learned is None:
            times = self._times_s
            xy = flown_paths(p[rows], psi[rows], v[rows], delta[rows], w_min, w_max, times)
        elif kernels.enabled():  # the paths and their F in one compiled loop
            model, err_h, err_v = learned
            m = model.take(rows)
            (c, s), axes = threats._hard_cos_sin_yaw, threats.hard_semi_axes_m
            out[rows] = kernels.learned_penetration(
                p[rows], psi[rows], v[rows], err_h[rows], err_v[rows],
                (m.heading_tau_s, m.turn_rate_radps(v[rows]), m.speed_tau_s, m.accel_up_mps2,
                 m.accel_down_mps2),
                times, 2, None if wind is None else wind[rows],
                (c[cols], s[cols], threats.hard_center_m[cols], axes[cols]), self.margin_m,
            )  # fmt: skip
            return out
        else:
            model, err_h, err_v = learned
            xy = response_paths(
                p[rows],
                psi[rows],
                v[rows],
                err_h[rows],
                err_v[rows],
                model.take(rows),
                times,
            )
        if wind is not None:  # the air mass carries the path: + w t
            xy = xy + wind[rows][:, None, None, :] * times[None, None, :, None]
        # the path keeps its UAV's height
        f = threats.grown_f_xy(xy, p[rows, 2, None, None], self.margin_m, cols)  # (S', C, T, M1')
        out[rows] = f.max(axis=(2, 3))
        return out


def _model_arrays(
    r: ResponseModel,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The learned response as the guidance kernels take it: heading lag (s), lateral
    acceleration (m/s^2), speed lag (s), acceleration and deceleration limits (m/s^2), (S,) each."""
    return (r.heading_tau_s, r.lateral_accel_mps2, r.speed_tau_s, r.accel_up_mps2,
            r.accel_down_mps2)  # fmt: skip


def keep_safe(admissible: BoolArray, pen: FloatArray) -> tuple[BoolArray, BoolArray]:
    """The safety filter on an admissible set (S, C): the admissible headings whose flown path
    stays clear (``pen`` < 0, :meth:`CaseGuidance.hard_penetration`), else any clear heading
    (it beats the set), else (``unsafe``, (S,)) those that penetrate least."""
    if kernels.enabled():
        return guidance_kernels.keep_safe(admissible, pen)
    safe = pen < 0.0
    choice = admissible & safe
    none_adm = ~np.any(choice, axis=1)
    choice = np.where(none_adm[:, None], safe, choice)  # any safe heading beats the set
    unsafe = ~np.any(safe, axis=1)
    least = pen == pen.min(axis=1, keepdims=True)
    choice = np.where(unsafe[:, None], least, choice)
    return choice, unsafe


def closest_admissible(
    psi: FloatArray,
    cand: FloatArray,
    delta: FloatArray,
    admissible: BoolArray,
    desired: FloatArray,
    grid: _TurnGrid,
) -> tuple[FloatArray, FloatArray, IntArray, BoolArray]:
    """The admissible candidate (S, C) closest to the desired heading (S,), or the desired
    heading itself where it is reachable and its neighbourhood admissible; returns the heading
    (S,), the heading change it means (S,), the candidate's index (S,) and where the desired
    heading itself was taken (S,)."""
    if kernels.enabled():
        return guidance_kernels.closest_admissible(
            psi, cand, delta, admissible, desired, grid.lo_rad, grid.hi_rad, grid.spacing_rad
        )
    n = psi.shape[0]
    err = np.abs(wrap_pi(cand - desired[:, None]))
    idx = np.argmin(np.where(admissible, err, np.inf), axis=1)
    heading = cand[np.arange(n), idx]
    d_des = wrap_pi(desired - psi)
    exact = (d_des >= grid.lo_rad) & (d_des <= grid.hi_rad)
    exact &= err[np.arange(n), idx] <= grid.spacing_rad
    heading = np.where(exact, wrap_pi(desired), heading)
    change = np.where(exact, d_des, delta[np.arange(n), idx])
    return heading, change, idx, exact


def flown_paths(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    delta: FloatArray,
    w_min: FloatArray,
    w_max: FloatArray,
    t: FloatArray,
) -> FloatArray:
    """Horizontal positions (S, C, T, 2) at times t (T,) of UAVs at p (S, 2+) heading psi (S,)
    at speed v (S,) that turn at full rate (w_max for a change delta (S, C) >= 0, w_min below)
    until the heading has changed by delta, then fly straight (eq. 5 with the rate saturated).

    During the turn a UAV is on one of its two full-rate circles whatever the candidate, so the
    arc points are computed per UAV and rate, (S, 2, T), and gathered; each candidate adds its
    turn's end point and straight direction, (S, C).
    """
    left = delta >= 0.0
    rate = np.where(left, w_max[:, None], w_min[:, None])  # (S, C)
    ok = np.abs(rate) > 1e-9
    t_turn = np.where(ok, delta / np.where(ok, rate, 1.0), 0.0)  # (S, C) time spent turning
    vx = v[:, None]
    # the two full-rate circles: x + v/w (sin(psi + w t) - sin psi), y + v/w (cos psi - cos(..))
    w2 = np.empty((v.size, 2))  # (S, 2): index 1 = left
    w2[:, 0], w2[:, 1] = w_min, w_max
    ang = psi[:, None, None] + w2[..., None] * t  # (S, 2, T)
    r = (v[:, None] / np.where(np.abs(w2) > 1e-9, w2, 1.0))[..., None]  # (S, 2, 1) v / w
    sin0, cos0 = np.sin(psi)[:, None, None], np.cos(psi)[:, None, None]
    arc = np.empty(ang.shape + (2,))
    np.multiply(r, np.sin(ang) - sin0, out=arc[..., 0])
    np.multiply(r, cos0 - np.cos(ang), out=arc[..., 1])
    arc += p[:, None, None, :2]
    # each candidate's end of turn and its straight leg after it
    heading = psi[:, None] + delta  # (S, C)
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    # (a change delta = w t_turn: for small delta the differences below are ~ delta, so the
    # end point stays accurate to ~1e-16 of the speed; where the rate is 0, delta is 0 too)
    r_c = vx / np.where(ok, rate, 1.0)
    end_x = r_c * (sin_h - sin0[:, 0])
    end_y = r_c * (cos0[:, 0] - cos_h)
    after = np.maximum(t[None, None, :] - t_turn[..., None], 0.0) * vx[..., None]  # (S, C, T)
    out = np.empty(after.shape + (2,))
    np.add((p[:, 0, None] + end_x)[..., None], after * cos_h[..., None], out=out[..., 0])
    np.add((p[:, 1, None] + end_y)[..., None], after * sin_h[..., None], out=out[..., 1])
    turning = t[None, None, :] < t_turn[..., None]  # (S, C, T)
    if turning.any():
        on_arc = arc[np.arange(p.shape[0])[:, None], left.astype(np.intp)]  # (S, C, T, 2)
        out = np.where(turning[..., None], on_arc, out)
    return out


def _learned_grid(
    response: ResponseModel, v: FloatArray, dt: float, frac: FloatArray, cap: float
) -> _TurnGrid:
    """The heading grid of the changes reachable in dt under the learned response (commands up
    to ``cap`` either way), with the look-ahead turn at the learned rate limit."""
    hi = response.heading_change(np.full(v.shape, cap), dt, v)  # (S,)
    lo = -hi
    w = response.turn_rate_radps(v)
    return _TurnGrid(
        lo[:, None] + frac[None, :] * (hi - lo)[:, None],
        lo,
        hi,
        (hi - lo) / (frac.size - 1),
        np.stack([w, -w], 1),
        np.pi / (2 * w),
    )


def _heading_commands(
    response: ResponseModel, v: FloatArray, change: FloatArray, dt: float, cap: float
) -> FloatArray:
    """Heading errors (S, C) to command so that the heading changes by ``change`` (S, C) in dt."""
    w = response.turn_rate_radps(v)
    return lag_error_for(change, dt, response.heading_tau_s, w, w, cap)


def _speed_commands(
    response: ResponseModel, v: FloatArray, speed: FloatArray, dt: float, limits: UavLimits
) -> FloatArray:
    """Speed errors (S,) to command so that the airspeed is ``speed`` after dt (within the
    speed limits)."""
    change = speed - v
    cap = np.where(change >= 0.0, limits.speed_max_mps - v, v - limits.speed_min_mps)
    e = lag_error_for(
        change,
        dt,
        response.speed_tau_s,
        response.accel_up_mps2,
        response.accel_down_mps2,
        np.maximum(cap, 0.0),
    )
    return np.asarray(np.clip(v + e, limits.speed_min_mps, limits.speed_max_mps) - v)


def _braking_speed(
    w_speed: FloatArray, w_los: FloatArray, a_dn: FloatArray, r_s: FloatArray
) -> FloatArray:
    """The fastest airspeed (S,) from which a UAV decelerating at ``a_dn`` (m/s^2, > 0) still
    slows to the dummy's speed ``w_speed`` (m/s) before it has closed the distance ``r_s`` (m)
    to a dummy moving at ``w_los`` (m/s) along the line of sight, away from the UAV.

    Slowing from w + x to w takes T = x / a; the UAV, heading at the dummy, closes meanwhile
    T ((w + x / 2) - w_los) = x (x + 2 b) / (2 a) with b = w - w_los >= 0; that stays within r_s
    for x <= -b + sqrt(b^2 + 2 a r_s). A dummy running straight away (b = 0) allows
    x = sqrt(2 a r_s), one crossing the line of sight (b = w) v^2 <= w^2 + 2 a r_s.
    """
    b = np.maximum(w_speed - w_los, 0.0)
    x = np.sqrt(b * b + 2.0 * a_dn * np.maximum(r_s, 0.0)) - b
    return np.asarray(w_speed + x, float)


def response_paths(
    p: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    err_h: FloatArray,
    err_v: FloatArray,
    model: ResponseModel,
    t: FloatArray,
    substeps: int = 2,
) -> FloatArray:
    """Horizontal positions (S, C, T, 2) at times t (T,) (equally spaced from t[0] = spacing) of
    UAVs at p (S, 2+) heading psi (S,) at speed v (S,) that hold, from t = 0, the heading command
    psi + err_h (S, C) and the speed command v + err_v (S,), responding as ``model`` says
    (:mod:`gcs.pipeline.response`; turn-rate limit at the current speed). Midpoint rule on
    ``substeps`` sub-intervals per sample interval.
    """
    n_t = t.size
    h = float(t[0]) / substeps
    mid: FloatArray = np.asarray((np.arange(n_t * substeps) + 0.5) * h, float)  # (J,)
    turn = model.heading_change(err_h[..., None], mid[None, None, :], v)  # (S, C, J)
    heading = np.add(psi[:, None, None], turn)
    speed = np.add(v[:, None], model.speed_change(err_v[:, None], mid[None, :]))  # (S, J)
    step = (speed * h)[:, None, :]
    out = np.empty(heading.shape[:2] + (n_t, 2))
    out[..., 0] = np.cumsum(step * np.cos(heading), axis=-1)[..., substeps - 1 :: substeps]
    out[..., 1] = np.cumsum(step * np.sin(heading), axis=-1)[..., substeps - 1 :: substeps]
    out += p[:, None, None, :2]
    return out


def _turn_points(
    p: FloatArray, psi: FloatArray, v: FloatArray, w: FloatArray, t: FloatArray
) -> FloatArray:
    """Positions (S, K, 3) after turning at each rate w (S, K) for time t (S,) from (p, psi) at
    speed v (eq. 44-45)."""
    psi_k, v_w, t_k = psi[:, None], v[:, None] / w, w * t[:, None]
    out = np.empty(w.shape + (3,))
    np.add(p[:, 0, None], v_w * (np.sin(psi_k + t_k) - np.sin(psi_k)), out=out[..., 0])
    np.add(p[:, 1, None], v_w * (np.cos(psi_k) - np.cos(psi_k + t_k)), out=out[..., 1])
    out[..., 2] = p[:, 2, None]
    return out


def _crab(course_rad: FloatArray, v: FloatArray, wind: FloatArray) -> FloatArray:
    """Headings (S,) at airspeed v (S,) whose ground track in wind (S, 2) is ``course_rad``:
    psi = chi - asin(w_perp / V), w_perp the crosswind (to the left of the course); a crosswind
    above V is met with the largest correction (90 degrees)."""
    chi = np.asarray(course_rad, float)
    w_perp = -wind[:, 0] * np.sin(chi) + wind[:, 1] * np.cos(chi)
    ratio = np.clip(w_perp / np.maximum(v, 1.0), -1.0, 1.0)
    return np.asarray(wrap_pi(chi - np.arcsin(ratio)), float)
