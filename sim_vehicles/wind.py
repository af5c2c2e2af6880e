"""The emulated air mass: a steady wind plus optional first-order (Gauss-Markov) gusts per UAV.

Frame: local ENU metres; wind vectors are where the air moves TO, (east, north) in m/s.

Every airframe (:mod:`sim_vehicles.airframe`) integrates the UAV's motion through the air; the
world adds the air mass's displacement (:meth:`WindField.drift`), so ground velocity = air
velocity (airspeed along the heading) + wind.

Gusts: per UAV and axis g_k on a fixed grid of ``grid_s`` (0.05 s), the exact discretisation of
g' = -g / tau + sigma sqrt(2 / tau) w(t): g_{k+1} = a g_k + sigma sqrt(1 - a^2) n_k,
a = exp(-grid_s / tau), n_k standard normal, g_0 drawn from the stationary law. The wind is
piecewise constant on that grid (the value at each substep's midpoint), so the draws depend only
on the simulated time reached, never on how the caller slices it: the offline world and the
emulator see the same gusts for a seed. The gust generator has its own seed stream
(``SeedSequence([seed, 0x57196])``), so the sensor noise draws are the same as in still air.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gcs.mission import WindSpec

FloatArray = NDArray[np.float64]

_GUST_STREAM = 0x57196


class WindField:
    """The wind at S UAVs over time (see the module docstring)."""

    def __init__(self, spec: WindSpec, n_uavs: int, seed: int, grid_s: float = 0.05) -> None:
        self.spec = spec
        self.n = int(n_uavs)
        self.steady_mps: FloatArray = np.asarray(spec.velocity_mps, dtype=float).reshape(2)
        self.grid_s = float(grid_s)
        g = spec.gusts
        self._sigma = 0.0 if g is None else float(g.intensity_mps)
        self._a = 0.0 if g is None else math.exp(-self.grid_s / float(g.tau_s))
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), _GUST_STREAM]))
        self._index = 0  # grid cell of self._gust
        self._gust: FloatArray = (
            self._rng.standard_normal((self.n, 2)) * self._sigma
            if self.gusty
            else np.zeros((self.n, 2))
        )

    @property
    def gusty(self) -> bool:
        return self._sigma > 0.0

    def _gust_at(self, index: int) -> FloatArray:
        """(S, 2) gust of grid cell ``index`` (>= the current one: time only moves on)."""
        b = self._sigma * math.sqrt(max(0.0, 1.0 - self._a * self._a))
        while self._index < index:
            self._gust = self._a * self._gust + b * self._rng.standard_normal((self.n, 2))
            self._index += 1
        return self._gust

    def velocity(self, time_s: float) -> FloatArray:
        """(S, 2) ENU wind (m/s) at each UAV at ``time_s`` (not before the last call's time)."""
        if not self.gusty:
            out = np.empty((self.n, 2))
            out[:] = self.steady_mps
            return out
        idx = max(self._index, int(math.floor(time_s / self.grid_s + 1e-9)))
        return self.steady_mps + self._gust_at(idx)

    def drift(self, t0_s: float, h_s: float, n_sub: int) -> FloatArray:
        """(n_sub, S, 2) cumulative displacement of the air mass at the ends of ``n_sub``
        substeps of ``h_s`` seconds from ``t0_s`` (each at the wind of its midpoint)."""
        if not self.gusty:
            k = np.arange(1, n_sub + 1, dtype=float)[:, None, None] * h_s
            return k * self.steady_mps[None, None, :] * np.ones((1, self.n, 1))
        out = np.empty((n_sub, self.n, 2))
        for j in range(n_sub):
            mid = t0_s + (j + 0.5) * h_s
            out[j] = self.velocity(mid) * h_s
        return np.cumsum(out, axis=0)
