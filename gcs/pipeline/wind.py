"""Wind estimation: each UAV's wind from its telemetry, for the wind-aware guidance.

Frame: local ENU metres; a wind vector is where the air moves TO, (east, north) in m/s.

A fixed-wing UAV's ground velocity is its air velocity plus the wind (the wind triangle), so one
telemetry sample gives a raw wind w_raw = v_ground - V_air (cos psi, sin psi), from
GLOBAL_POSITION_INT ``vx``/``vy`` (ground), VFR_HUD airspeed and the heading ``hdg``. In a climb
or descent the airspeed is not all horizontal: where the climb rate is known
(``FleetState.climb_rate_mps``, GLOBAL_POSITION_INT ``vz``; no vertical wind assumed) the
horizontal airspeed sqrt(V^2 - vz^2) is used. Where the autopilot sends its own estimate
(ArduPilot's WIND message, ``FleetState.reported_wind_mps``) that is taken as the raw sample
instead. The raw samples are smoothed per UAV by a first-order filter of time constant ``tau_s``
(exact for irregular steps: gain 1 - exp(-dt / tau)); a UAV without any sample yet gets the mean
of the fleet's estimates (the wind varies slowly in space), or still air when no UAV has one.

Turns: in a banked turn the nose is not on the air track (a coordinated turn at bank phi and
angle of attack a points the body a sin(phi) inside it: about 4 deg, 3 m/s at 40 m/s, for the
c172p at 45 deg), and the GCS sees neither. A triangle sample is therefore weighted by
1 / (1 + (omega / ``turn_ref_radps``)^2), omega the heading rate since the last sample: full
weight in straight flight, about a fiftieth at a 45-degree-bank turn rate (the estimate holds
through the turn). The autopilot's own WIND report is always taken at full weight.

Used by :class:`gcs.pipeline.pipeline.Pipeline` (``algorithm.wind_aware``) and read by the health
feed; the estimate's error against the emulator's truth is a metric of ``evaluate``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.pipeline import fusion_kernels, kernels
from gcs.pipeline.bearings import nan_to_num
from gcs.types import FleetState

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class WindState:
    """Each UAV's filtered wind and when it was last updated."""

    time_s: FloatArray  # (S,) time of the last sample (NaN: none yet)
    wind_mps: FloatArray  # (S, 2) filtered ENU wind (NaN rows: none yet)
    heading_rad: FloatArray  # (S,) heading at the last telemetry (NaN: none yet), for turns

    def estimate(self) -> FloatArray:
        """(S, 2) the wind to fly with: the UAV's own, else the fleet's mean, else zero."""
        w = self.wind_mps
        have: BoolArray = np.asarray(np.isfinite(w).all(axis=1), bool)
        if (
            np.count_nonzero(have) == have.size
        ):  # every UAV its own (most steps): the rows np.where would copy
            return w.copy()
        if not have.any():
            return np.zeros_like(w)
        mean = w[have].mean(axis=0)
        return np.where(have[:, None], w, mean[None, :])

    def fleet_mps(self) -> FloatArray:
        """(2,) mean of the UAVs' estimates (NaN: none)."""
        w = self.wind_mps
        have: BoolArray = np.asarray(np.isfinite(w).all(axis=1), bool)
        return w[have].mean(axis=0) if have.any() else np.full(2, np.nan)


@dataclass(frozen=True)
class WindEstimator:
    """The wind stage: ``start`` then ``update`` once per pipeline step (pure)."""

    n_uavs: int
    tau_s: float = 3.0  # smoothing time constant (s): one step, gusts of ~10 s still followed
    max_wind_mps: float = 60.0  # raw samples beyond this are refused (broken telemetry)
    turn_ref_radps: float = 0.035  # heading rate (2 deg/s) at which a triangle sample weighs 1/2

    def start(self) -> WindState:
        n = self.n_uavs
        return WindState(np.full(n, np.nan), np.full((n, 2), np.nan), np.full(n, np.nan))

    @staticmethod
    def raw(fleet: FleetState) -> FloatArray:
        """(S, 2) one step's raw wind per UAV (NaN where the telemetry does not give one)."""
        s = fleet.heading_rad.shape[0]
        out = np.full((s, 2), np.nan)
        if fleet.ground_velocity_mps is not None:
            psi = np.asarray(fleet.heading_rad, float)
            va = np.asarray(fleet.speed_mps, float)
            if fleet.climb_rate_mps is not None:  # the horizontal part of the airspeed
                vz = np.nan_to_num(np.asarray(fleet.climb_rate_mps, float))
                va = np.sqrt(np.maximum(va * va - vz * vz, 0.0))
            air = np.stack([va * np.cos(psi), va * np.sin(psi)], axis=-1)
            out = np.asarray(fleet.ground_velocity_mps, float) - air
        if fleet.reported_wind_mps is not None:
            rep = np.asarray(fleet.reported_wind_mps, float)
            out = np.where(np.isfinite(rep).all(axis=1)[:, None], rep, out)
        return out

    def update(self, state: WindState, fleet: FleetState, active: BoolArray) -> WindState:
        """Fold one step's telemetry into the filter (inactive UAVs keep their estimate).
        Compiled (:func:`gcs.pipeline.fusion_kernels.wind_update`) where enabled, else
        :meth:`update_reference`."""
        if kernels.enabled():
            times, wind, heading = fusion_kernels.wind_update(
                fleet.time_s, fleet.heading_rad, fleet.speed_mps, fleet.ground_velocity_mps,
                fleet.climb_rate_mps, fleet.reported_wind_mps, active,
                (state.time_s, state.wind_mps, getattr(state, "heading_rad", None)),
                (self.tau_s, self.max_wind_mps, self.turn_ref_radps),
            )  # fmt: skip
            return WindState(times, wind, heading)
        return self.update_reference(state, fleet, active)

    def update_reference(self, state: WindState, fleet: FleetState, active: BoolArray) -> WindState:
        """:meth:`update` in numpy (the reference the kernel is tested against)."""
        t = float(fleet.time_s)
        raw = self.raw(fleet)
        ok = np.asarray(active, bool) & np.isfinite(raw).all(axis=1)
        ok &= np.hypot(raw[:, 0], raw[:, 1]) <= self.max_wind_mps
        first = ok & ~np.isfinite(state.time_s)
        dt = np.where(np.isfinite(state.time_s), t - state.time_s, 0.0)
        gain = np.where(first, 1.0, -np.expm1(-np.maximum(dt, 0.0) / self.tau_s))
        psi = np.asarray(fleet.heading_rad, float)
        prev = getattr(state, "heading_rad", None)  # (a state from before turn weighting)
        if prev is not None and not first.all():
            d_psi = np.abs(np.angle(np.exp(1j * (psi - prev))))
            rate = np.where(np.isfinite(d_psi) & (dt > 0.0), d_psi / np.maximum(dt, 1e-9), 0.0)
            straight = 1.0 / (1.0 + (rate / self.turn_ref_radps) ** 2)
            if fleet.reported_wind_mps is not None:  # the autopilot's own estimate: no weight
                rep = np.isfinite(np.asarray(fleet.reported_wind_mps, float)).all(axis=1)
                straight = np.where(rep, 1.0, straight)
            gain = np.where(first, 1.0, gain * straight)
        old = np.where(np.isfinite(state.wind_mps), state.wind_mps, 0.0)
        new = np.where(ok[:, None], old + gain[:, None] * (nan_to_num(raw) - old), 0.0)
        wind = np.where(ok[:, None], new, state.wind_mps)
        times = np.where(ok, t, state.time_s)
        heading = np.where(np.asarray(active, bool) & np.isfinite(psi), psi, state.heading_rad)
        return WindState(times, wind, heading)
