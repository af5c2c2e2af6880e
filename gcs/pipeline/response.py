"""Step 0: each UAV's actual heading and speed response, learned from its telemetry in flight.

The guidance must not trust the mission's lag constants (``heading_tau_s``, ``speed_tau_s``,
``turn_rate``, ``accel``): a real autopilot (ArduPlane's proportional GUIDED heading loop, TECS)
responds quite differently. This stage fits, per UAV, the response model the guidance plans
with, from consecutive telemetry samples (heading, airspeed) and the commands the pipeline sent
in between.

Model (the paper's eq. 6-8 with its constants left free), for a command held from t = 0:

* heading: psi' = clip(wrap(psi_c - psi) / tau_h, -w, w) with w = a_lat / V: a first-order lag
  of time constant tau_h (s) limited to the turn rate of a lateral acceleration a_lat (m/s^2),
  so the rate limit falls with speed as a bank-limited aircraft's does;
* speed: V' = clip((V_c - V) / tau_v, -a_dn, a_up): time constant tau_v (s), acceleration
  limits a_up, a_dn > 0 (m/s^2).

Both have the closed form :func:`lag_change`. Each step gives one sample per UAV and loop: the
change over the step, predicted from the previous state and the command sent then, against the
change flown. The fit is recursive least squares with exponential forgetting (``forgetting``) solved
exactly on a bounded log-spaced grid of the parameters (``*_bounds``, ``grid``): per UAV the
forgetting-weighted sum of squared residuals of every grid point is carried from step to step (SSE
<- lambda SSE + (r / sd)^2, sd absolute plus relative to the command error) and the estimate is its
minimum plus a prior term pulling towards the mission's constants (log-space standard deviation
``prior_log_sd``). A linearised (Gauss-Newton) RLS stalls on this model: where the mission says
"converged within the step" (tau << dt) or "not saturated", its gradient in tau or in the rate limit
is zero, however wrong the constants are. The grid has no such flat spot, stays bounded by
construction, and a loop that is not excited (straight flight) keeps its estimate: its residuals are
the same at every grid point.

Frames and units: paper headings (rad, CCW from +x), airspeed m/s, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from gcs.mission import Mission
from gcs.pipeline import guidance_kernels, kernels, response_kernels
from gcs.pipeline.bearings import nan_to_num, wrap_pi

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# with the kernels on, update takes the new grids' model in the same compiled pass
# (response_kernels); False: the update and model kernels apart (what it is tested against)
FUSED_MODEL = True


_ModelCache = tuple[FloatArray, FloatArray, FloatArray, FloatArray]


def model_cache(state: ResponseState) -> _ModelCache | None:
    """The compiled update's model of ``state``'s grids: (sse_h, sse_v, zh, its (6, S) values),
    valid while the grids and the learner's penalty are these very arrays (checked by identity);
    None where there is none. Kept as a plain attribute, not a dataclass field, so that a
    checkpoint (which stores every field) and a restored state know nothing of it."""
    return getattr(state, "_model_cache", None)  # type: ignore[no-any-return]


def _keep_cache(state: ResponseState, cache: _ModelCache | None) -> ResponseState:
    if cache is not None:
        object.__setattr__(state, "_model_cache", cache)
    return state


def lag_change(
    error: FloatArray, t_s: FloatArray | float, tau_s: FloatArray, up: FloatArray, down: FloatArray
) -> FloatArray:
    """Change after ``t_s`` of x' = clip(e / tau, -down, up), e = error - change (broadcasting).

    ``error`` is the command minus the state at t = 0; ``up`` / ``down`` (> 0) bound the rate for
    a positive / negative error. Saturated while |e| > rate * tau, then exponential. Compiled
    (:mod:`gcs.pipeline.kernels`) where enabled, else :func:`lag_change_reference`.
    """
    if kernels.enabled():
        return kernels.lag_change(error, t_s, tau_s, up, down)
    return lag_change_reference(error, t_s, tau_s, up, down)


def lag_change_reference(
    error: FloatArray, t_s: FloatArray | float, tau_s: FloatArray, up: FloatArray, down: FloatArray
) -> FloatArray:
    """:func:`lag_change` in numpy (the reference the compiled kernel is tested against)."""
    e = np.asarray(error, float)
    a = np.abs(e)
    rate = np.where(e >= 0.0, up, down)
    knee = rate * tau_s
    e_s = np.minimum(a, knee)  # error where the rate limit lets go
    t_sat = (a - e_s) / rate
    t = np.asarray(t_s, float)
    sat = t <= t_sat
    d = np.where(sat, rate * t, a - e_s * np.exp(-np.maximum(t - t_sat, 0.0) / tau_s))
    return np.asarray(np.sign(e) * d, float)


def lag_error_for(
    change: FloatArray,
    t_s: float,
    tau_s: FloatArray,
    up: FloatArray,
    down: FloatArray,
    cap: FloatArray | float,
    table: int = 513,
) -> FloatArray:
    """Inverse of :func:`lag_change` in the error: the command error (|e| <= ``cap``) whose
    change after ``t_s`` is ``change``; beyond the reachable change, +-``cap``.

    ``change`` is (S,) or (S, C) with one row per UAV; ``tau_s``, ``up``, ``down`` and ``cap``
    are per row (S,) (or scalars). The change is monotone in the error, so each row's inverse is
    a linear interpolation in a table of ``table`` errors from 0 to the cap; where the change
    saturates for the whole of t, the least error that reaches it. Compiled
    (:mod:`gcs.pipeline.kernels`, the same look-up evaluating only the table entries a
    bisection reads) where enabled, else :func:`lag_error_for_reference`.
    """
    if kernels.enabled():
        c = np.asarray(change, float)
        n = c.shape[0]

        def per_row(x: FloatArray | float) -> FloatArray:
            a = np.asarray(x, float).reshape(-1)
            return a if a.size == n else np.full(n, a[0])

        return kernels.lag_error_rows(
            c, t_s, per_row(tau_s), per_row(up), per_row(down), per_row(cap), _fractions(table)
        )
    return lag_error_for_reference(change, t_s, tau_s, up, down, cap, table)


@lru_cache(maxsize=8)
def _fractions(table: int) -> FloatArray:
    """np.linspace(0, 1, table), read-only, per table size."""
    f = np.linspace(0.0, 1.0, table)
    f.flags.writeable = False
    return f


def lag_error_for_reference(
    change: FloatArray,
    t_s: float,
    tau_s: FloatArray,
    up: FloatArray,
    down: FloatArray,
    cap: FloatArray | float,
    table: int = 513,
) -> FloatArray:
    """:func:`lag_error_for` in numpy (the reference the compiled kernel is tested against)."""
    c = np.asarray(change, float)
    n = c.shape[0]
    col = (slice(None), None)

    def rows(x: FloatArray | float) -> FloatArray:
        return np.broadcast_to(np.asarray(x, float).reshape(-1), (n,))

    tau, u, d, cp = rows(tau_s), rows(up), rows(down), rows(cap)
    e = np.linspace(0.0, 1.0, table)[None, :] * cp[col]  # (S, K)
    # a change saturated over the whole of t is reached by many errors: the least is taken (a
    # 1e-9 slope makes the table strictly increasing, so interpolation lands on its start)
    d_up = lag_change(e, t_s, tau[col], u[col], d[col]) + 1e-9 * e  # positive errors
    d_dn = -lag_change(-e, t_s, tau[col], u[col], d[col]) + 1e-9 * e
    flat = c.reshape(n, -1)
    out = np.empty_like(flat)
    for s in range(n):
        pos = flat[s] >= 0.0
        out[s] = np.where(
            pos,
            np.interp(np.abs(flat[s]), d_up[s], e[s]),
            -np.interp(np.abs(flat[s]), d_dn[s], e[s]),
        )
    return out.reshape(c.shape)


@dataclass
class ResponseState:
    """Learned response of S UAVs: forgetting-weighted squared residuals over the parameter
    grids, and the last telemetry sample with the commands sent after it.

    sse_h (S, G, G): heading grid (tau_h, a_lat); sse_v (S, G, G, G): speed grid (tau_v, a_up,
    a_dn). The last telemetry (time, heading, speed; NaN: none) and the commands sent after it
    (NaN: none) pair with the next telemetry into a sample.
    """

    sse_h: FloatArray
    sse_v: FloatArray
    last_time_s: FloatArray  # (S,)
    last_heading_rad: FloatArray  # (S,)
    last_speed_mps: FloatArray  # (S,)
    cmd_heading_rad: FloatArray  # (S,)
    cmd_speed_mps: FloatArray  # (S,)
    samples_h: FloatArray  # (S,) heading samples learned from
    samples_v: FloatArray  # (S,) speed samples learned from


@dataclass(frozen=True)
class ResponseModel:
    """The response the guidance plans with, per UAV (S,), SI: see the module docstring."""

    heading_tau_s: FloatArray
    lateral_accel_mps2: FloatArray
    speed_tau_s: FloatArray
    accel_up_mps2: FloatArray
    accel_down_mps2: FloatArray  # > 0
    # the deceleration the speed plan counts on (m/s^2, > 0): the least one the telemetry does
    # not rule out (ResponseLearner.brake_chi2), at most accel_down_mps2
    brake_accel_mps2: FloatArray

    def take(self, rows: NDArray[np.intp]) -> ResponseModel:
        """The model of the UAVs ``rows`` only."""
        return ResponseModel(
            self.heading_tau_s[rows],
            self.lateral_accel_mps2[rows],
            self.speed_tau_s[rows],
            self.accel_up_mps2[rows],
            self.accel_down_mps2[rows],
            self.brake_accel_mps2[rows],
        )

    def turn_rate_radps(self, speed_mps: FloatArray) -> FloatArray:
        """Turn-rate limit w = a_lat / V (rad/s) at airspeed V (S,)."""
        return np.asarray(self.lateral_accel_mps2 / np.maximum(np.asarray(speed_mps, float), 1.0))

    def heading_change(
        self, error_rad: FloatArray, t_s: FloatArray | float, speed_mps: FloatArray
    ) -> FloatArray:
        """Heading change (rad) after t of a command ``error_rad`` (S, ...) ahead, at the
        turn-rate limit of ``speed_mps`` (S,); t broadcasts against the trailing axes."""
        w = self.turn_rate_radps(speed_mps)
        ex = (slice(None),) + (None,) * (np.ndim(error_rad) - 1)
        return lag_change(error_rad, t_s, self.heading_tau_s[ex], w[ex], w[ex])

    def speed_change(self, error_mps: FloatArray, t_s: FloatArray | float) -> FloatArray:
        """Airspeed change (m/s) after t of a command ``error_mps`` (S, ...) above the speed."""
        ex = (slice(None),) + (None,) * (np.ndim(error_mps) - 1)
        return lag_change(
            error_mps,
            t_s,
            self.speed_tau_s[ex],
            self.accel_up_mps2[ex],
            self.accel_down_mps2[ex],
        )


def _log_grid(bounds: tuple[float, float], n: int) -> FloatArray:
    return np.exp(np.linspace(math.log(bounds[0]), math.log(bounds[1]), n))


@dataclass(frozen=True)
class ResponseLearner:
    """The learning stage: :meth:`start`, then per step :meth:`update` (telemetry) and
    :meth:`sent` (the commands); :meth:`model` is what the guidance uses.

    ``learn=False`` keeps the prior (the mission's constants) for ever.
    """

    prior_heading_tau_s: FloatArray  # (S,)
    prior_lateral_accel_mps2: FloatArray  # (S,)
    prior_speed_tau_s: FloatArray  # (S,)
    prior_accel_up_mps2: FloatArray  # (S,)
    prior_accel_down_mps2: FloatArray  # (S,) > 0
    learn: bool = True
    forgetting: float = 0.97  # per sample: about 1 / (1 - 0.97) = 33 samples remembered
    prior_log_sd: float = 1.0
    # error of one sample's change (model + telemetry): absolute + relative to the command error,
    # so that the many small corrections of steady flight pin the lag down as well as the turns
    heading_sd_rad: float = math.radians(0.5)
    heading_sd_rel: float = 0.1
    speed_sd_mps: float = 0.1
    speed_sd_rel: float = 0.1
    min_heading_error_rad: float = math.radians(0.5)  # smaller commands teach nothing
    min_speed_error_mps: float = 0.2
    max_gap_s: float = 10.0  # samples farther apart are not used
    grid: int = 24  # grid points per heading parameter
    speed_grid: int = 20  # grid points per speed parameter
    heading_tau_bounds_s: tuple[float, float] = (0.05, 30.0)
    lateral_accel_bounds_mps2: tuple[float, float] = (0.5, 40.0)
    speed_tau_bounds_s: tuple[float, float] = (0.005, 60.0)
    accel_bounds_mps2: tuple[float, float] = (0.05, 10.0)
    # the speed plan's deceleration: the least a_dn whose fit (SSE + prior, minimised over the
    # other speed parameters) is within brake_chi2 of the best (0: the best fit itself)
    brake_chi2: float = 4.0
    # the grids (G,) and the prior's penalty on them, derived once
    _g_tau_h: FloatArray = field(init=False, repr=False, compare=False)
    _g_alat: FloatArray = field(init=False, repr=False, compare=False)
    _g_tau_v: FloatArray = field(init=False, repr=False, compare=False)
    _g_acc: FloatArray = field(init=False, repr=False, compare=False)
    _penalty: tuple[FloatArray, FloatArray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        g, gv = self.grid, self.speed_grid
        object.__setattr__(self, "_g_tau_h", _log_grid(self.heading_tau_bounds_s, g))
        object.__setattr__(self, "_g_alat", _log_grid(self.lateral_accel_bounds_mps2, g))
        object.__setattr__(self, "_g_tau_v", _log_grid(self.speed_tau_bounds_s, gv))
        object.__setattr__(self, "_g_acc", _log_grid(self.accel_bounds_mps2, gv))
        object.__setattr__(self, "_penalty", self._prior_penalty())

    @classmethod
    def from_mission(cls, mission: Mission, learn: bool = True) -> ResponseLearner:
        """Prior from the mission's UAV limits: tau_h = heading_tau_s, a_lat = turn_rate_max *
        the start speed, tau_v = speed_tau_s, a_up = accel_max, a_dn = -accel_min."""
        u = mission.uavs

        def col(f: str) -> FloatArray:
            return np.array([float(getattr(x, f)) for x in u], float)

        w = np.minimum(col("turn_rate_max_radps"), -col("turn_rate_min_radps"))
        return cls(
            col("heading_tau_s"),
            w * col("speed_mps"),
            col("speed_tau_s"),
            col("accel_max_mps2"),
            -col("accel_min_mps2"),
            learn=learn,
        )

    # ---- state ---------------------------------------------------------------------------------
    def start(self) -> ResponseState:
        """The prior state (no sample yet)."""
        n = self.prior_heading_tau_s.size
        g, gv = self.grid, self.speed_grid
        nan = np.full(n, np.nan)
        return ResponseState(
            np.zeros((n, g, g)),
            np.zeros((n, gv, gv, gv)),
            nan.copy(),
            nan.copy(),
            nan.copy(),
            nan.copy(),
            nan.copy(),
            np.zeros(n),
            np.zeros(n),
        )

    def _prior_penalty(self) -> tuple[FloatArray, FloatArray]:
        """Prior terms on the grids (squared standardised residuals): (S, G, G), (S, G, G, G)."""

        def z(grid: FloatArray, prior: FloatArray) -> FloatArray:
            lo, hi = grid[0], grid[-1]
            d = np.log(grid)[None, :] - np.log(np.clip(prior, lo, hi))[:, None]
            return np.asarray((d / self.prior_log_sd) ** 2)

        zh = (
            z(self._g_tau_h, self.prior_heading_tau_s)[:, :, None]
            + z(self._g_alat, self.prior_lateral_accel_mps2)[:, None, :]
        )
        zv = (
            z(self._g_tau_v, self.prior_speed_tau_s)[:, :, None, None]
            + z(self._g_acc, self.prior_accel_up_mps2)[:, None, :, None]
            + z(self._g_acc, self.prior_accel_down_mps2)[:, None, None, :]
        )
        return zh, zv

    def model(self, state: ResponseState) -> ResponseModel:
        """The response model of the current estimate (the grid's least-squares point)."""
        n = state.sse_h.shape[0]
        zh, zv = self._penalty
        mc = model_cache(state)
        if kernels.enabled() and mc is not None and self._cache_valid(state, mc):
            v = mc[3].copy()  # (taken by the compiled update; a copy: the cache stays as it is)
            return ResponseModel(v[0], v[1], v[2], v[3], v[4], v[5])
        if kernels.enabled():  # the same minima in one compiled pass (bit-identical)
            grids = (self._g_tau_h, self._g_alat, self._g_tau_v, self._g_acc)
            return ResponseModel(
                *guidance_kernels.response_model(
                    state.sse_h, zh, state.sse_v, zv, grids, self.brake_chi2
                )
            )
        ih = np.argmin((state.sse_h + zh).reshape(n, -1), axis=1)
        it, ia = np.unravel_index(ih, state.sse_h.shape[1:])
        cost_v = state.sse_v + zv
        iv = np.argmin(cost_v.reshape(n, -1), axis=1)
        jt, ju, jd = np.unravel_index(iv, state.sse_v.shape[1:])
        a_dn = self._g_acc[jd]
        brake = a_dn
        if self.brake_chi2 > 0.0:
            # per a_dn grid value, the best fit over (tau_v, a_up); the least a_dn within chi2
            prof = cost_v.min(axis=(1, 2))  # (S, G)
            ok = prof <= prof.min(axis=1, keepdims=True) + self.brake_chi2
            brake = np.minimum(self._g_acc[np.argmax(ok, axis=1)], a_dn)
        return ResponseModel(
            self._g_tau_h[it],
            self._g_alat[ia],
            self._g_tau_v[jt],
            self._g_acc[ju],
            a_dn,
            brake,
        )

    def sent(
        self, state: ResponseState, heading_rad: FloatArray, speed_mps: FloatArray
    ) -> ResponseState:
        """Record the commands sent this step (NaN: none sent; the next sample is then skipped)."""
        new = replace(
            state,
            cmd_heading_rad=np.asarray(heading_rad, float).copy(),
            cmd_speed_mps=np.asarray(speed_mps, float).copy(),
        )
        return _keep_cache(new, model_cache(state))  # (the grids are the same arrays)

    def _cache_valid(self, state: ResponseState, mc: _ModelCache) -> bool:
        return mc[0] is state.sse_h and mc[1] is state.sse_v and mc[2] is self._penalty[0]

    def _update_fused(
        self,
        state: ResponseState,
        time_s: float,
        heading_rad: FloatArray,
        speed_mps: FloatArray,
        valid: BoolArray,
    ) -> ResponseState:
        """:meth:`update` and the new grids' :meth:`model` in one compiled pass
        (:mod:`gcs.pipeline.response_kernels`, bit-identical): the model rides in the new
        state's :func:`model_cache`; UAVs that learned nothing keep the given state's model."""
        st = state
        mc = model_cache(st)
        prev = mc[3] if mc is not None and self._cache_valid(st, mc) else None
        sse_h, sse_v, n_h, n_v, t1, h1, s1, vals = response_kernels.response_step(
            (st.sse_h, st.sse_v, st.last_time_s, st.last_heading_rad, st.last_speed_mps,
             st.cmd_heading_rad, st.cmd_speed_mps, st.samples_h, st.samples_v),
            (time_s, heading_rad, speed_mps, valid),
            (self.learn, self.forgetting, self.max_gap_s,
             (self.heading_sd_rad, self.heading_sd_rel, self.min_heading_error_rad),
             (self.speed_sd_mps, self.speed_sd_rel, self.min_speed_error_mps)),
            (self._g_tau_h, self._g_alat, self._g_tau_v, self._g_acc),
            self._penalty, self.brake_chi2, prev,
        )  # fmt: skip
        nan = np.full(t1.shape, np.nan)
        # (every field new: built directly, dataclasses.replace's field walk is not needed)
        new = ResponseState(sse_h, sse_v, t1, h1, s1, nan, nan.copy(), n_h, n_v)
        return _keep_cache(new, (sse_h, sse_v, self._penalty[0], vals))

    # ---- learning ------------------------------------------------------------------------------
    def update(
        self,
        state: ResponseState,
        time_s: float,
        heading_rad: FloatArray,
        speed_mps: FloatArray,
        valid: BoolArray,
    ) -> ResponseState:
        """Learn from the telemetry at ``time_s`` (UAVs where ``valid``) against the last sample
        and the commands sent after it; the new telemetry becomes the last sample."""
        if kernels.enabled() and FUSED_MODEL:  # update and model in one compiled call
            return self._update_fused(state, time_s, heading_rad, speed_mps, valid)
        if kernels.enabled():  # the whole update in one compiled call
            st = state
            sse_h, sse_v, n_h, n_v, t1, h1, s1 = guidance_kernels.response_update(
                (st.sse_h, st.sse_v, st.last_time_s, st.last_heading_rad, st.last_speed_mps,
                 st.cmd_heading_rad, st.cmd_speed_mps, st.samples_h, st.samples_v),
                time_s, heading_rad, speed_mps, valid, self.learn, self.forgetting,
                self.max_gap_s,
                (self.heading_sd_rad, self.heading_sd_rel, self.min_heading_error_rad),
                (self.speed_sd_mps, self.speed_sd_rel, self.min_speed_error_mps),
                (self._g_tau_h, self._g_alat, self._g_tau_v, self._g_acc),
            )  # fmt: skip
            nan = np.full(t1.shape, np.nan)
            return replace(
                state, sse_h=sse_h, sse_v=sse_v, last_time_s=t1, last_heading_rad=h1,
                last_speed_mps=s1, cmd_heading_rad=nan, cmd_speed_mps=nan.copy(), samples_h=n_h,
                samples_v=n_v,
            )  # fmt: skip
        psi1 = np.asarray(heading_rad, float)
        v1 = np.asarray(speed_mps, float)
        ok = np.asarray(valid, bool) & np.isfinite(psi1) & np.isfinite(v1)
        dt = time_s - state.last_time_s
        have = ok & np.isfinite(dt) & (dt > 1e-3) & (dt <= self.max_gap_s)
        have &= np.isfinite(state.last_heading_rad) & np.isfinite(state.last_speed_mps)
        sse_h, sse_v = state.sse_h, state.sse_v
        n_h, n_v = state.samples_h, state.samples_v
        lam = self.forgetting
        if self.learn and have.any():
            dt_ = np.where(have, dt, 1.0)
            psi0 = np.where(have, state.last_heading_rad, 0.0)
            v0 = np.where(have, state.last_speed_mps, 1.0)
            v_mean = np.maximum(0.5 * (v0 + np.where(have, v1, v0)), 1.0)
            # heading: the change over the step against the grid's predictions (S, G, G)
            e_h = np.asarray(wrap_pi(nan_to_num(state.cmd_heading_rad) - psi0), float)
            use_h = have & np.isfinite(state.cmd_heading_rad)
            use_h &= np.abs(e_h) >= self.min_heading_error_rad
            if use_h.any():
                rows = np.flatnonzero(use_h)
                d_obs = np.asarray(wrap_pi(psi1[rows] - psi0[rows]), float)
                sd = self.heading_sd_rad + self.heading_sd_rel * np.abs(e_h[rows])
                if kernels.enabled():
                    sse_h = kernels.sse_heading(
                        sse_h, rows, e_h[rows], dt_[rows], v_mean[rows], d_obs, sd,
                        self._g_tau_h, self._g_alat, lam,
                    )  # fmt: skip
                else:
                    sse_h = sse_h.copy()
                    w = self._g_alat[None, None, :] / v_mean[rows, None, None]
                    pred = lag_change_reference(
                        e_h[rows, None, None],
                        dt_[rows, None, None],
                        self._g_tau_h[None, :, None],
                        w,
                        w,
                    )
                    sse_h[rows] = (
                        lam * sse_h[rows] + ((pred - d_obs[:, None, None]) / sd[:, None, None]) ** 2
                    )
                n_h = n_h + use_h
            # speed: (S, G, G, G)
            e_v = nan_to_num(state.cmd_speed_mps) - v0
            use_v = have & np.isfinite(state.cmd_speed_mps)
            use_v &= np.abs(e_v) >= self.min_speed_error_mps
            if use_v.any():
                rows = np.flatnonzero(use_v)
                dv_obs = v1[rows] - v0[rows]
                a = self._g_acc
                sd_r = self.speed_sd_mps + self.speed_sd_rel * np.abs(e_v[rows])
                if kernels.enabled():
                    sse_v = kernels.sse_speed(
                        sse_v, rows, e_v[rows], dt_[rows], dv_obs, sd_r, self._g_tau_v, a, lam
                    )
                else:
                    sse_v = sse_v.copy()
                    pred_v = lag_change_reference(
                        e_v[rows, None, None, None],
                        dt_[rows, None, None, None],
                        self._g_tau_v[None, :, None, None],
                        a[None, None, :, None],
                        a[None, None, None, :],
                    )
                    sd_v = sd_r[:, None, None, None]
                    sse_v[rows] = (
                        lam * sse_v[rows] + ((pred_v - dv_obs[:, None, None, None]) / sd_v) ** 2
                    )
                n_v = n_v + use_v
        return replace(
            state,
            sse_h=sse_h,
            sse_v=sse_v,
            last_time_s=np.where(ok, time_s, np.nan),
            last_heading_rad=np.where(ok, psi1, np.nan),
            last_speed_mps=np.where(ok, v1, np.nan),
            cmd_heading_rad=np.full_like(psi1, np.nan),
            cmd_speed_mps=np.full_like(psi1, np.nan),
            samples_h=n_h,
            samples_v=n_v,
        )
