"""Generated missions of S UAVs x N targets for the benchmarks (``standoff-gcs bench``).

Each mission is a programmatic :class:`~gcs.mission.Mission` with its target truth, built to look
like ``missions/paper-4uav.yaml`` at a larger scale:

- the area grows with the number of targets: each target owns a square cell of ``cell_km`` a side
  (the paper's 30 km x 25 km for two targets is ~19 km a side per target); cells tile a square;
- each target drives a closed polyline loop of ``n_waypoints`` random points inside its cell at a
  piecewise-linear speed between 20 and 40 m/s (the paper's 72..144 km/h);
- S // N UAVs start 3-6 km from their target (the remainder go to the first targets), at
  500..1250 m altitude, with the paper fleet's motion limits and sensors (sigma 1 deg, r0 70 km);
- threats scale with the area: the paper's density of 7 hard (hills, which block line of sight)
  and 7 soft (air defences) threats per 750 km^2, placed at random but kept 2.5 km clear of every
  UAV start and 1 km clear of every target waypoint so a mission never starts inside a hill.

Everything derives from ``seed``; the same (S, N, seed) gives the same mission. Frame: local ENU
metres about the paper mission's origin.

:func:`write_mission_yaml` writes any :class:`~gcs.mission.Mission` (with its truth) as a mission
file in the schema of :mod:`gcs.mission_file` (docs/mission-file.md), so that a generated mission
can be flown by the daemon and the emulator (``standoff-gcs demo``) like a hand-written one.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gcs.mission import (
    AlgorithmParams,
    GeodeticOrigin,
    HardThreat,
    Mission,
    SoftThreat,
    TargetSpec,
    TargetTruth,
    UavSpec,
)

PAPER_AREA_KM2 = 750.0  # 30 km x 25 km of the paper scenario (7 hard, 7 soft threats)
PAPER_THREATS = 7
_ORIGIN = GeodeticOrigin(47.397742, 8.545594, 488.0)


def uav_spec(
    name: str, sysid: int, pos: tuple[float, float, float], heading: float, **overrides: Any
) -> UavSpec:
    """A UAV of the generated missions: the paper's fixed-wing limits and sensor (SI units),
    at ``pos`` (ENU m) heading ``heading`` (rad, CCW from east); ``overrides`` replace fields."""
    deg = math.pi / 180.0
    spec = UavSpec(
        name=name,
        sysid=sysid,
        position_m=pos,
        heading_rad=heading,
        speed_mps=30.0,
        speed_min_mps=20.0,
        speed_max_mps=50.0,
        accel_min_mps2=-3.0,
        accel_max_mps2=3.0,
        turn_rate_min_radps=-20.0 * deg,
        turn_rate_max_radps=20.0 * deg,
        climb_rate_max_mps=5.0,
        altitude_gain_per_s=0.5,
        heading_tau_s=0.5,
        speed_tau_s=0.01,
        sigma_az_rad=1.0 * deg,
        sigma_el_rad=1.0 * deg,
        r0_m=70_000.0,
    )
    return replace(spec, **overrides) if overrides else spec


def generated_mission(
    n_uavs: int,
    n_targets: int,
    seed: int = 0,
    *,
    cell_km: float = 19.0,
    n_waypoints: int = 6,
    duration_s: float = 1300.0,
    params: AlgorithmParams | None = None,
) -> Mission:
    """A mission of ``n_uavs`` UAVs following ``n_targets`` targets (see the module docstring).

    ``params`` defaults to the paper mission's (alpha 0.8, gate 2 km, all ANLSE pairs).
    """
    if n_targets < 1 or n_uavs < 1:
        raise ValueError("need at least one UAV and one target")
    rng = np.random.default_rng(np.random.SeedSequence([seed, n_uavs, n_targets]))
    cell = cell_km * 1000.0
    cols = math.ceil(math.sqrt(n_targets))
    rows = math.ceil(n_targets / cols)
    width, height = cols * cell, rows * cell

    # ---- targets: a loop inside each cell ----
    truths: list[TargetTruth] = []
    specs: list[TargetSpec] = []
    starts = np.zeros((n_targets, 2))
    all_wp: list[np.ndarray] = []
    for n in range(n_targets):
        cx, cy = (n % cols + 0.5) * cell, (n // cols + 0.5) * cell
        ang = np.sort(rng.uniform(0.0, 2 * np.pi, n_waypoints))
        rad = rng.uniform(0.2, 0.42, n_waypoints) * cell
        wp = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], -1)
        all_wp.append(wp)
        starts[n] = wp[0]
        knots = np.array([0.0, 300.0, 600.0, 900.0, 1200.0])
        speeds = rng.uniform(20.0, 40.0, knots.size)
        truths.append(TargetTruth(f"target{n + 1}", wp, knots, speeds, 0.0, True))
        # the ground station's rough start position: the truth within ~300 m
        rough = wp[0] + rng.normal(0.0, 300.0, 2)
        specs.append(TargetSpec(f"target{n + 1}", (float(rough[0]), float(rough[1]), 0.0)))

    # ---- UAVs: S // N per target (the remainder to the first targets), 3-6 km away ----
    uavs: list[UavSpec] = []
    for s in range(n_uavs):
        n = s % n_targets
        a = rng.uniform(0.0, 2 * np.pi)
        r = rng.uniform(3000.0, 6000.0)
        xy = starts[n] + r * np.array([math.cos(a), math.sin(a)])
        alt = 500.0 + 250.0 * (s % 4)
        heading = math.atan2(starts[n, 1] - xy[1], starts[n, 0] - xy[0])
        uavs.append(uav_spec(f"uav{s + 1}", s + 1, (float(xy[0]), float(xy[1]), alt), heading))
    uav_xy = np.array([u.position_m[:2] for u in uavs])
    wp_xy = np.concatenate(all_wp)

    # ---- threats at the paper's density ----
    area_km2 = width * height / 1e6
    n_threats = max(1, round(PAPER_THREATS * area_km2 / PAPER_AREA_KM2))
    hard: list[HardThreat] = []
    tries = 0
    while len(hard) < n_threats and tries < 50 * n_threats:
        tries += 1
        c = rng.uniform([0.0, 0.0], [width, height])
        a_m, b_m = rng.uniform(700.0, 1800.0), rng.uniform(600.0, 1400.0)
        reach = max(a_m, b_m)
        if np.min(np.hypot(*(uav_xy - c).T)) < reach + 2500.0:
            continue
        if np.min(np.hypot(*(wp_xy - c).T)) < reach + 1000.0:
            continue
        yaw = rng.uniform(-math.pi / 2, math.pi / 2)
        height_m = rng.uniform(800.0, 2000.0)
        hard.append(
            HardThreat(
                f"hill-{len(hard) + 1}",
                (float(c[0]), float(c[1]), 0.0),
                (a_m, b_m, height_m),
                float(yaw),
            )
        )
    soft: list[SoftThreat] = []
    for m in range(n_threats):
        c = rng.uniform([0.0, 0.0], [width, height])
        sx, sy = rng.uniform(1200.0, 1800.0, 2)
        rot = rng.uniform(0.0, math.pi)
        rr = np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
        cov = rr @ np.diag([sx * sx, sy * sy]) @ rr.T
        soft.append(
            SoftThreat(f"sam-{m + 1}", (float(c[0]), float(c[1])), cov, rng.uniform(1.2, 1.5))
        )

    base = params or AlgorithmParams(alpha=0.8, gate_m=2000.0)
    return Mission(
        name=f"generated-{n_uavs}x{n_targets}",
        origin=_ORIGIN,
        uavs=tuple(uavs),
        targets=tuple(specs),
        hard_threats=tuple(hard),
        soft_threats=tuple(soft),
        params=replace(base, duration_s=duration_s),
        truth=tuple(truths),
    )


# ---- mission files -------------------------------------------------------------------------------
_KM = 1000.0
_KMH = 1000.0 / 3600.0
_DEG = math.pi / 180.0


def _f(x: float, scale: float = 1.0) -> float:
    """SI value -> file unit, as a plain float (repr round-trips it)."""
    return float(x) / scale


def _algorithm_section(mission: Mission) -> dict[str, Any]:
    """Every AlgorithmParams field under its file key and unit (the loader's table, inverted)."""
    from gcs.mission_file import _ALGO  # file key -> (field, scale to SI, validator, bound)

    params = mission.params
    out: dict[str, Any] = {}
    by_field = {
        field_name: (key, scale, kind) for key, (field_name, scale, kind, _) in _ALGO.items()
    }
    for fld in fields(params):
        if fld.name in ("dt_s", "duration_s"):
            continue  # the timing section
        key, scale, kind = by_field[fld.name]  # a new parameter must be given a file key
        value = getattr(params, fld.name)
        if kind in ("int", "int_or_null"):
            out[key] = None if value is None else int(value)
        elif kind == "bool":
            out[key] = bool(value)
        elif kind == "choice":
            out[key] = str(value)
        else:
            out[key] = _f(value, scale)
    return out


def mission_to_dict(mission: Mission) -> dict[str, Any]:
    """The mission file's mapping (YAML-ready) for ``mission``; needs ``mission.truth``."""
    if mission.truth is None:
        raise ValueError(f"{mission.name}: a mission file for the emulator needs the truth")
    p = mission.params
    uavs = []
    for u in mission.uavs:
        uavs.append(
            {
                "name": u.name,
                "sysid": int(u.sysid),
                "position_km": [_f(x, _KM) for x in u.position_m],
                "heading_deg": _f(u.heading_rad, _DEG),
                "speed_kmh": _f(u.speed_mps, _KMH),
                "speed": {
                    "min_kmh": _f(u.speed_min_mps, _KMH),
                    "max_kmh": _f(u.speed_max_mps, _KMH),
                },
                "accel": {"min_mps2": _f(u.accel_min_mps2), "max_mps2": _f(u.accel_max_mps2)},
                "turn_rate": {
                    "min_degps": _f(u.turn_rate_min_radps, _DEG),
                    "max_degps": _f(u.turn_rate_max_radps, _DEG),
                },
                "climb_rate_max_mps": _f(u.climb_rate_max_mps),
                "altitude_gain_per_s": _f(u.altitude_gain_per_s),
                "heading_tau_s": _f(u.heading_tau_s),
                "speed_tau_s": _f(u.speed_tau_s),
                "sensor": {
                    "sigma_az_deg": _f(u.sigma_az_rad, _DEG),
                    "sigma_el_deg": _f(u.sigma_el_rad, _DEG),
                    "r0_km": _f(u.r0_m, _KM),
                },
            }
        )
    return {
        "name": mission.name,
        "origin": {
            "lat_deg": _f(mission.origin.lat_deg),
            "lon_deg": _f(mission.origin.lon_deg),
            "alt_m": _f(mission.origin.alt_m),
        },
        "timing": {"dt_s": _f(p.dt_s), "duration_s": _f(p.duration_s)},
        "algorithm": _algorithm_section(mission),
        "wind": {"speed_mps": _f(mission.wind.speed_mps), "from_deg": _f(mission.wind.from_deg)},
        "fleet": {"uavs": uavs},
        "targets": [
            {"name": t.name, "initial_position_km": [_f(x, _KM) for x in t.initial_position_m]}
            for t in mission.targets
        ],
        "truth": [
            {
                "name": t.name,
                "waypoints_km": [[_f(x, _KM), _f(y, _KM)] for x, y in np.asarray(t.waypoints_m)],
                "speed_profile": [
                    [_f(ts), _f(v, _KMH)]
                    for ts, v in zip(t.speed_times_s, t.speeds_mps, strict=True)
                ],
                "altitude_m": _f(t.altitude_m),
                "loop": bool(t.loop),
            }
            for t in mission.truth
        ],
        "hard_threats": [
            {
                "name": h.name,
                "center_km": [_f(x, _KM) for x in h.center_m],
                "semi_axes_km": [_f(x, _KM) for x in h.semi_axes_m],
                "yaw_deg": _f(h.yaw_rad, _DEG),
            }
            for h in mission.hard_threats
        ],
        "soft_threats": [
            {
                "name": s.name,
                "center_km": [_f(x, _KM) for x in s.center_m],
                "covariance_km2": [
                    [_f(q, _KM * _KM) for q in row] for row in np.asarray(s.covariance_m2)
                ],
                "intensity": _f(s.intensity),
            }
            for s in mission.soft_threats
        ],
    }


def write_mission_yaml(mission: Mission, path: str | Path) -> Path:
    """Write ``mission`` (with its truth) as a mission YAML file that ``load_mission`` reads back.

    Every value is written explicitly (no fleet defaults), in the file's units; floats are
    written with Python's shortest round-tripping repr, so the loaded mission equals ``mission``
    to within the unit conversions' rounding (a few ulp).
    """
    out = Path(path)
    head = (
        f"# {mission.name}: written by gcs.tools.scenarios.write_mission_yaml "
        f"({mission.n_uavs} UAVs, {mission.n_targets} targets)\n"
    )
    body = yaml.safe_dump(
        mission_to_dict(mission), sort_keys=False, default_flow_style=None, width=100
    )
    out.write_text(head + body)
    return out
