"""Payloads of the operator status feed: pure functions from what the daemon knows to JSON dicts.

Nothing here does I/O; :mod:`gcs.feed.publisher` serialises these dicts (``json.dumps``) and puts
them on Zenoh. Every payload carries ``schema`` (:data:`SCHEMA_VERSION`), ``kind``, ``mission``
and ``time_s`` (mission time of the step, seconds). A value that does not exist is ``null``
(never NaN: the payloads are strict JSON).

Units and conventions (the public contract, also in README "Operator status feed"):

* positions: WGS-84 ``lat``/``lon`` in degrees, ``alt_m`` metres on the mission origin's datum
  (the ENU frame converted by :class:`gcs.frames.LocalFrame`); ``x_m``/``y_m`` the local ENU
  metres (east, north) about the mission origin;
* headings: ``*_deg`` compass degrees, clockwise from north, [0, 360);
* velocities: ``vn_mps``/``ve_mps`` north/east metres per second;
* durations ``*_ms`` milliseconds, times ``*_s`` seconds.

Key expressions (``<mission>`` is :attr:`Mission.name`, ``<id>`` a UAV or target name, both
passed through :func:`key_chunk`):

* ``standoff/<mission>/uav/<id>/state``: :func:`uav_state_payload`
* ``standoff/<mission>/target/<id>/estimate``: :func:`target_estimate_payload`
* ``standoff/<mission>/allocation``: :func:`allocation_payload`
* ``standoff/<mission>/health``: :func:`health_payload`
* ``standoff/<mission>/snapshot`` (queryable): :func:`snapshot_payload`
* ``standoff/<mission>/alive/gcs`` (liveliness token)
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.frames import LocalFrame, paper_to_compass_deg
from gcs.mission import Mission
from gcs.types import FleetState, StepOutput

SCHEMA_VERSION = 1
KEY_PREFIX = "standoff"

# rejection reasons an operator always sees (0 when none), in this order; others are appended
REJECT_REASONS = (
    "malformed",
    "bad_crc",
    "unknown_id",
    "unknown_system",
    "invalid_value",
    "unsigned",
    "bad_signature",
)
# link counters (gcs.link.connection.COUNTER_NAMES) that are rejections of received frames
_LINK_REJECTS = ("bad_crc", "bad_signature", "unsigned", "malformed", "unknown_id")

_KEY_BAD = re.compile(r"[^A-Za-z0-9_.\-]")


def key_chunk(name: str) -> str:
    """``name`` as one key-expression chunk: anything but ``[A-Za-z0-9_.-]`` becomes ``_``
    (no ``/``, ``*``, ``$``, ``?``, ``#``); an empty name becomes ``_``."""
    out = _KEY_BAD.sub("_", str(name))
    return out or "_"


@dataclass(frozen=True)
class Topics:
    """The key expressions of one mission's feed."""

    mission: str  # the mission name as a key chunk

    @classmethod
    def for_mission(cls, name: str) -> Topics:
        return cls(key_chunk(name))

    @property
    def root(self) -> str:
        return f"{KEY_PREFIX}/{self.mission}"

    @property
    def all(self) -> str:
        return f"{self.root}/**"

    def uav_state(self, uav_name: str) -> str:
        return f"{self.root}/uav/{key_chunk(uav_name)}/state"

    def target_estimate(self, target_name: str) -> str:
        return f"{self.root}/target/{key_chunk(target_name)}/estimate"

    @property
    def allocation(self) -> str:
        return f"{self.root}/allocation"

    @property
    def health(self) -> str:
        return f"{self.root}/health"

    @property
    def snapshot(self) -> str:
        return f"{self.root}/snapshot"

    @property
    def alive(self) -> str:
        return f"{self.root}/alive/gcs"


@dataclass(frozen=True)
class VehicleInfo:
    """What the daemon knows of one vehicle's link, for the feed (one per mission UAV).

    ``link`` is ``"ok"`` (heard within ``lost_after_s``), ``"lost"`` (heard before, silent since)
    or ``"unseen"`` (never discovered). ``last_seen_s`` is the age of the last frame from the
    vehicle in seconds (wall clock; ``None``: never heard). ``lat_deg``/``lon_deg``/``alt_m`` is
    its last reported position (``GLOBAL_POSITION_INT``), used when the step's fleet row has
    none (a lost vehicle keeps showing where it was last seen).
    """

    sysid: int
    name: str
    link: str = "unseen"  # "ok" | "lost" | "unseen"
    mode: str = "unknown"  # flight mode name, e.g. "GUIDED"
    last_seen_s: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None


@dataclass(frozen=True)
class StepSnapshot:
    """One step's inputs to the feed, as handed over by the daemon (references, not copies).

    The feed only reads these; the caller must not mutate them after :meth:`publish` (the
    pipeline's outputs are fresh arrays each step, and ``Daemon.counters()`` fresh dicts).
    """

    time_s: float
    output: StepOutput
    fleet: FleetState
    vehicles: tuple[VehicleInfo, ...] = ()
    health: Mapping[str, Any] = field(default_factory=dict)


def vehicle_infos(
    mission: Mission,
    registry: Any,
    now_wall: float,
    mode_name: Any = None,
) -> list[VehicleInfo]:
    """One :class:`VehicleInfo` per mission UAV from the daemon's vehicle registry.

    Duck-typed on ``gcs.daemon.vehicles.VehicleRegistry``: ``registry.by_sysid`` maps a system
    id to a state with ``last_heard_wall`` (the daemon's wall clock, same as ``now_wall``) and
    ``custom_mode``; ``registry.lost_after_s`` is the silence after which a vehicle is lost.
    ``mode_name(custom_mode) -> str`` names the mode (default: ``str``). Positions are left to
    the step's fleet state (``lat_deg`` etc. stay None).
    """
    lost_after = float(getattr(registry, "lost_after_s", mission.params.lost_after_s))
    by_sysid = getattr(registry, "by_sysid", {})
    name_of = mode_name if mode_name is not None else (lambda m: "unknown" if m is None else str(m))
    out = []
    for u in mission.uavs:
        v = by_sysid.get(int(u.sysid))
        if v is None:
            out.append(VehicleInfo(int(u.sysid), u.name))
            continue
        age = float(now_wall) - float(v.last_heard_wall)
        link = "ok" if age <= lost_after else "lost"
        seen = age if math.isfinite(age) else None
        out.append(VehicleInfo(int(u.sysid), u.name, link, str(name_of(v.custom_mode)), seen))
    return out


# ---- helpers -------------------------------------------------------------------------------------
def _num(x: Any, ndigits: int | None = None) -> float | None:
    """A finite float (rounded) or None."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(v):
        return None
    return round(v, ndigits) if ndigits is not None else v


def _int(x: Any) -> int:
    try:
        return int(x)
    except (TypeError, ValueError):
        return 0


def jsonable(x: Any) -> Any:
    """``x`` as strict JSON data: numpy scalars/arrays to Python, NaN/inf to None, keys to str."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return _num(x)
    if x is None or isinstance(x, str):
        return x
    return str(x)


_NO_GEO: dict[str, float | None] = {
    "lat": None,
    "lon": None,
    "alt_m": None,
    "x_m": None,
    "y_m": None,
}


def _geo_rows(frame: LocalFrame, pts: Any) -> list[dict[str, float | None]]:
    """lat/lon/alt_m (and x_m/y_m) of each ENU row of ``pts`` ((K, 2) or (K, 3)), converted in
    one vectorised call; a row with a non-finite x or y is all None (``alt_m`` None without a
    finite z)."""
    a = np.asarray(pts, dtype=float)
    a = a.reshape(-1, a.shape[-1]) if a.ndim else a.reshape(1, 1)
    k = a.shape[0]
    if k == 0:
        return []
    has_z = a.shape[1] > 2
    enu = np.zeros((k, 3))
    enu[:, : min(3, a.shape[1])] = a[:, :3]
    z_ok = np.isfinite(enu[:, 2]) if has_z else np.zeros(k, bool)
    enu[~z_ok, 2] = 0.0
    ok = np.isfinite(enu[:, 0]) & np.isfinite(enu[:, 1]) if a.shape[1] >= 2 else np.zeros(k, bool)
    lla = np.full((k, 3), np.nan)
    if ok.any():
        lla[ok] = frame.to_geodetic_array(enu[ok])
    out: list[dict[str, float | None]] = []
    for i in range(k):
        if not ok[i]:
            out.append(dict(_NO_GEO))
            continue
        out.append(
            {
                "lat": _num(lla[i, 0], 7),
                "lon": _num(lla[i, 1], 7),
                "alt_m": _num(lla[i, 2], 2) if z_ok[i] else None,
                "x_m": _num(enu[i, 0], 2),
                "y_m": _num(enu[i, 1], 2),
            }
        )
    return out


def _geo(frame: LocalFrame, p: Any) -> dict[str, float | None]:
    """:func:`_geo_rows` of one point."""
    return _geo_rows(frame, np.asarray(p, dtype=float).reshape(1, -1))[0]


def _compass(psi_rad: Any) -> float | None:
    v = _num(psi_rad)
    return None if v is None else _num(paper_to_compass_deg(v), 2)


def _header(kind: str, mission: Mission, time_s: float) -> dict[str, Any]:
    return {"schema": SCHEMA_VERSION, "kind": kind, "mission": mission.name, "time_s": _num(time_s)}


def _target_name(mission: Mission, idx: Any) -> str | None:
    i = _int(idx)
    return mission.targets[i].name if 0 <= i < mission.n_targets else None


def _vehicle_map(mission: Mission, vehicles: Sequence[VehicleInfo]) -> list[VehicleInfo | None]:
    """The vehicles in mission UAV order (by sysid, else by name); None where not given."""
    by_sysid = {int(v.sysid): v for v in vehicles}
    by_name = {v.name: v for v in vehicles}
    return [by_sysid.get(int(u.sysid)) or by_name.get(u.name) for u in mission.uavs]


# ---- the per-step payloads -----------------------------------------------------------------------
def uav_state_payload(
    mission: Mission,
    frame: LocalFrame,
    output: StepOutput,
    fleet: FleetState,
    index: int,
    vehicle: VehicleInfo | None = None,
    *,
    geo: Mapping[str, float | None] | None = None,
) -> dict[str, Any]:
    """``standoff/<mission>/uav/<id>/state`` of UAV ``index`` (``geo``: its position already
    converted by :func:`step_payloads`).

    Position, heading and speed are the telemetry the pipeline used this step (``fleet``);
    ``cmd_*`` the setpoint it commanded (null when none: inactive UAV); ``target`` the allocated
    target's name (null: none); ``case`` Table 1's case 1..4 (0: inactive); ``link`` ok/lost/
    unseen from ``vehicle`` (without it: ok when the UAV is active).
    """
    u = mission.uavs[index]
    geo = dict(geo) if geo is not None else _geo(frame, fleet.position_m[index])
    if geo["lat"] is None and vehicle is not None and vehicle.lat_deg is not None:
        geo = {
            "lat": _num(vehicle.lat_deg, 7),
            "lon": _num(vehicle.lon_deg, 7),
            "alt_m": _num(vehicle.alt_m, 2),
            "x_m": None,
            "y_m": None,
        }
    cmd = output.commands
    active = bool(fleet.active[index])
    if vehicle is not None:
        link, mode, seen = vehicle.link, vehicle.mode, _num(vehicle.last_seen_s, 3)
    else:
        link, mode, seen = ("ok" if active else "lost"), "unknown", None
    ti = _int(output.assignment[index])
    return {
        **_header("uav_state", mission, output.time_s),
        "uav": u.name,
        "sysid": int(u.sysid),
        **geo,
        "heading_deg": _compass(fleet.heading_rad[index]),
        "speed_mps": _num(fleet.speed_mps[index], 3),
        "target": _target_name(mission, ti),
        "target_index": ti if _target_name(mission, ti) is not None else None,
        "case": _int(cmd.case[index]),
        "active": active,
        "link": link,
        "mode": mode,
        "last_seen_s": seen,
        "cmd_heading_deg": _compass(cmd.heading_rad[index]),
        "cmd_speed_mps": _num(cmd.speed_mps[index], 3),
        # ENU z above the origin: the geodetic height there is exactly origin alt + z
        "cmd_alt_m": _num(mission.origin.alt_m + float(cmd.altitude_m[index]), 2),
    }


def target_estimate_payload(
    mission: Mission,
    frame: LocalFrame,
    output: StepOutput,
    index: int,
    *,
    geo: tuple[Mapping[str, float | None], Mapping[str, float | None]] | None = None,
) -> dict[str, Any]:
    """``standoff/<mission>/target/<id>/estimate`` of target ``index``.

    ``lat``/``lon``/``alt_m`` is this step's fused estimate (null when none this step: then only
    ``predicted`` exists); ``vn_mps``/``ve_mps`` the predicted velocity v(k+1|k); ``n_sensors``
    the detections associated with the target this step; ``uncertainty_m`` the 1-sigma
    horizontal uncertainty of the estimate; ``predicted`` p(k+1|k) at ``predicted.time_s``.
    """
    est = output.estimates
    t = mission.targets[index]
    v = np.asarray(est.predicted_velocity_mps[index], dtype=float)
    if geo is None:
        rows = _geo_rows(frame, [est.position_m[index], est.predicted_position_m[index]])
        geo = (rows[0], rows[1])
    pred: dict[str, Any] = dict(geo[1])
    pred["time_s"] = _num(output.time_s + mission.params.dt_s)
    vn, ve = _num(v[1], 3), _num(v[0], 3)
    return {
        **_header("target_estimate", mission, output.time_s),
        "target": t.name,
        **geo[0],
        "vn_mps": vn,
        "ve_mps": ve,
        "ground_speed_mps": _num(math.hypot(vn, ve), 3)
        if vn is not None and ve is not None
        else None,
        "heading_deg": _compass(est.heading_rad[index]),
        "n_sensors": _int(est.n_sensors[index]),
        "uncertainty_m": _num(est.uncertainty_m[index], 2),
        "predicted": pred,
    }


def allocation_payload(mission: Mission, frame: LocalFrame, output: StepOutput) -> dict[str, Any]:
    """``standoff/<mission>/allocation``: UAV -> target (null: none), each UAV's dummy point
    (eq. 32, predicted to the next step) and, per target, the UAVs covering it."""
    assignments: dict[str, str | None] = {}
    dummies: dict[str, dict[str, float | None]] = {}
    coverage: dict[str, list[str]] = {t.name: [] for t in mission.targets}
    d = np.asarray(output.dummy_position_m, dtype=float).reshape(mission.n_uavs, -1)[:, :2]
    rows = _geo_rows(frame, d)  # horizontal points: no altitude
    for i, u in enumerate(mission.uavs):
        tname = _target_name(mission, output.assignment[i])
        assignments[u.name] = tname
        if tname is not None:
            coverage[tname].append(u.name)
        g = rows[i]
        dummies[u.name] = {"lat": g["lat"], "lon": g["lon"], "x_m": g["x_m"], "y_m": g["y_m"]}
    return {
        **_header("allocation", mission, output.time_s),
        "assignments": assignments,
        "dummy_points": dummies,
        "coverage": coverage,
        "coverage_k": int(mission.params.coverage_k),
    }


def health_from_counters(counters: Mapping[str, Any]) -> dict[str, Any]:
    """The ``health`` argument of :meth:`StatusFeed.publish_step` from ``Daemon.counters()``
    (``link``, ``rejected``, ``scans``, ``assembler``, ``setpoints``, ``steps``, ``wall_s``,
    ``clocks``: each UAV's clock as :meth:`gcs.daemon.clock.FleetClock.status` gives it).

    Frames in/out are the link's ``rx_frames``/``tx_frames``; ``rejected`` merges the link's
    frame rejections (bad_crc, bad_signature, malformed, unknown_id) with the registry's
    (unknown_system, undiscovered, non_finite, ...); the rest is kept for operators.
    """
    link = dict(counters.get("link") or {})
    rejected: dict[str, int] = {k: _int(link.get(k, 0)) for k in _LINK_REJECTS if k in link}
    for k, v in dict(counters.get("rejected") or {}).items():
        rejected[str(k)] = rejected.get(str(k), 0) + _int(v)
    out: dict[str, Any] = {
        "frames_in": _int(link.get("rx_frames", 0)),
        "frames_out": _int(link.get("tx_frames", 0)),
        "rejected": rejected,
    }
    io = {k: _int(link[k]) for k in ("io_error", "no_route") if k in link}
    if io:
        out["link_errors"] = io
    for k in ("scans", "assembler", "setpoints"):
        if counters.get(k):
            out[k] = dict(counters[k])
    if counters.get("clocks"):
        # per UAV: offset_s (ground minus vehicle clock), drift_ppm, sync, source, anchor
        out["clocks"] = {str(k): dict(v) for k, v in dict(counters["clocks"]).items()}
    if "steps" in counters:
        out["steps"] = _int(counters["steps"])
    if "wall_s" in counters:
        out["uptime_s"] = _num(counters["wall_s"], 3)
    return out


def _wind_entry(w: Any) -> dict[str, float | None]:
    """{speed_mps, from_deg}: a wind vector (ENU, where the air moves to) in the feed's units
    (``from_deg`` compass, the direction it blows FROM)."""
    x, y = float(w[0]), float(w[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        return {"speed_mps": None, "from_deg": None}
    return {
        "speed_mps": _num(math.hypot(x, y), 2),
        "from_deg": _num(math.degrees(math.atan2(-x, -y)) % 360.0, 1),
    }


def wind_payload(mission: Mission, wind_mps: Any) -> dict[str, Any]:
    """The pipeline's estimated wind (gcs.pipeline.wind): the fleet's mean and each UAV's."""
    w = np.asarray(wind_mps, float).reshape(-1, 2)
    return {
        **_wind_entry(w.mean(axis=0)),
        "uavs": {u.name: _wind_entry(w[i]) for i, u in enumerate(mission.uavs) if i < len(w)},
    }


def health_payload(
    mission: Mission,
    output: StepOutput,
    fleet: FleetState,
    vehicles: Sequence[VehicleInfo] = (),
    health: Mapping[str, Any] | None = None,
    feed: Mapping[str, int] | None = None,
) -> dict[str, Any]:
    """``standoff/<mission>/health``.

    ``health`` (from the daemon; see :func:`health_from_counters`) may hold ``step_ms`` (wall
    time of the whole step; default: the sum of ``output.stage_ms``), ``frames_in``,
    ``frames_out``, ``rejected`` (counts by reason) and any other JSON-able counters, which are
    passed through. ``vehicles_online`` counts UAVs whose link is ok (without ``vehicles``:
    the active ones). ``feed`` is the publisher's own counters (published, dropped).
    ``wind`` (when the pipeline estimated one) is :func:`wind_payload`: ``speed_mps`` and
    ``from_deg`` (compass, where it blows from) of the fleet's mean and of each UAV.

    ``problems`` (always present, ``[]`` when none) lists what is wrong now, each
    ``{"code": str, "severity": "warning" | "error", "subject": str | null, "message": str,
    "since_s": float}`` (``since_s`` mission time, s; codes in :mod:`gcs.daemon.problems`), from
    ``health["problems"]``.
    """
    h = dict(health or {})
    stage = {str(k): _num(v, 3) for k, v in output.stage_ms.items()}
    step_ms = _num(h.pop("step_ms", None), 3)
    if step_ms is None:
        step_ms = _num(sum(float(v) for v in output.stage_ms.values()), 3)
    rejected_in = {str(k): _int(v) for k, v in dict(h.pop("rejected", None) or {}).items()}
    rejected = {r: rejected_in.pop(r, 0) for r in REJECT_REASONS}
    rejected.update(rejected_in)
    problems = problems_payload(h.pop("problems", None))
    vmap = _vehicle_map(mission, vehicles)
    active = [bool(a) for a in np.asarray(fleet.active).reshape(-1)]
    if vehicles:
        online = [v is not None and v.link == "ok" for v in vmap]
    else:
        online = active
    lost = [
        u.name
        for u, v, ok in zip(mission.uavs, vmap, online, strict=False)
        if not ok and (v is None or v.link != "unseen")
    ]
    unseen = [
        u.name
        for u, v in zip(mission.uavs, vmap, strict=False)
        if v is not None and v.link == "unseen"
    ]
    n_est = int(np.sum(np.all(np.isfinite(output.estimates.position_m), axis=-1)))
    out: dict[str, Any] = {
        **_header("health", mission, output.time_s),
        "step_ms": step_ms,
        "stage_ms": stage,
        "vehicles_online": int(sum(online)),
        "vehicles_active": int(sum(active)),
        "vehicles_expected": mission.n_uavs,
        "vehicles_lost": lost,
        "vehicles_unseen": unseen,
        "targets_estimated": n_est,
        "targets_expected": mission.n_targets,
        "frames_in": _int(h.pop("frames_in", 0)),
        "frames_out": _int(h.pop("frames_out", 0)),
        "rejected": rejected,
        "dropped": {str(k): _int(v) for k, v in output.dropped.items()},
        "problems": problems,
    }
    wind = getattr(output, "wind_mps", None)  # (a StepOutput from before wind estimation)
    if wind is not None:
        out["wind"] = wind_payload(mission, wind)
    if feed is not None:
        out["feed"] = {str(k): _int(v) for k, v in feed.items()}
    for k, v in h.items():
        out.setdefault(str(k), jsonable(v))
    return out


def problems_payload(problems: Any) -> list[dict[str, Any]]:
    """The health payload's ``problems``: each entry reduced to the contract's five fields
    (``severity`` "warning" unless "error", ``since_s`` a float, 0.0 when missing)."""
    out: list[dict[str, Any]] = []
    for p in problems or ():
        if not isinstance(p, Mapping):
            continue
        subject = p.get("subject")
        out.append(
            {
                "code": str(p.get("code") or "unknown"),
                "severity": "error" if p.get("severity") == "error" else "warning",
                "subject": None if subject is None else str(subject),
                "message": str(p.get("message") or ""),
                "since_s": _num(p.get("since_s")) or 0.0,
            }
        )
    return out


def step_payloads(
    mission: Mission,
    frame: LocalFrame,
    snap: StepSnapshot,
    topics: Topics,
    feed: Mapping[str, int] | None = None,
) -> list[tuple[str, dict[str, Any]]]:
    """Every (key expression, payload) of one step: UAV states, target estimates, allocation,
    health, in that order; ``time_s`` is ``snap.time_s``."""
    vmap = _vehicle_map(mission, snap.vehicles)
    est = snap.output.estimates
    uav_geo = _geo_rows(frame, snap.fleet.position_m)  # one vectorised conversion per array
    tgt_geo = _geo_rows(frame, np.concatenate([est.position_m, est.predicted_position_m]))
    n = mission.n_targets
    out: list[tuple[str, dict[str, Any]]] = []
    for i, u in enumerate(mission.uavs):
        p = uav_state_payload(mission, frame, snap.output, snap.fleet, i, vmap[i], geo=uav_geo[i])
        out.append((topics.uav_state(u.name), p))
    for j, t in enumerate(mission.targets):
        p = target_estimate_payload(
            mission, frame, snap.output, j, geo=(tgt_geo[j], tgt_geo[n + j])
        )
        out.append((topics.target_estimate(t.name), p))
    out.append((topics.allocation, allocation_payload(mission, frame, snap.output)))
    out.append(
        (
            topics.health,
            health_payload(mission, snap.output, snap.fleet, snap.vehicles, snap.health, feed),
        )
    )
    time_s = _num(snap.time_s)  # the daemon's mission time of the step (= output.time_s)
    for _, payload in out:
        payload["time_s"] = time_s
    return out


# ---- the static picture and the snapshot ---------------------------------------------------------
def mission_payload(mission: Mission) -> dict[str, Any]:
    """The mission as an operator needs it: origin, fleet, targets, key parameters."""
    p = mission.params
    return {
        "name": mission.name,
        "key": key_chunk(mission.name),
        "origin": {
            "lat": mission.origin.lat_deg,
            "lon": mission.origin.lon_deg,
            "alt_m": mission.origin.alt_m,
        },
        "uavs": [{"name": u.name, "sysid": int(u.sysid)} for u in mission.uavs],
        "targets": [{"name": t.name} for t in mission.targets],
        "dt_s": p.dt_s,
        "duration_s": p.duration_s,
        "standoff_m": p.standoff_m,
        "coverage_k": int(p.coverage_k),
        "alpha": p.alpha,
        "g_th": p.g_th,
    }


def threats_payload(mission: Mission, frame: LocalFrame) -> dict[str, Any]:
    """Hard threats (ellipsoids: centre, semi-axes a/b/c in metres, yaw as a compass bearing of
    the a-axis) and soft threats (centre, covariance m^2 in ENU, intensity)."""
    hard = []
    for h in mission.hard_threats:
        g = _geo(frame, h.center_m)
        hard.append(
            {
                "name": h.name,
                "lat": g["lat"],
                "lon": g["lon"],
                "x_m": g["x_m"],
                "y_m": g["y_m"],
                "semi_axes_m": [float(a) for a in h.semi_axes_m],
                "yaw_deg": _compass(h.yaw_rad),
            }
        )
    soft = []
    for s in mission.soft_threats:
        g = _geo(frame, [s.center_m[0], s.center_m[1], 0.0])
        soft.append(
            {
                "name": s.name,
                "lat": g["lat"],
                "lon": g["lon"],
                "x_m": g["x_m"],
                "y_m": g["y_m"],
                "covariance_m2": jsonable(np.asarray(s.covariance_m2, dtype=float)),
                "intensity": float(s.intensity),
            }
        )
    return {"hard": hard, "soft": soft}


def snapshot_payload(
    mission: Mission,
    frame: LocalFrame,
    latest: Mapping[str, Mapping[str, Any]] | None = None,
    *,
    static: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """``standoff/<mission>/snapshot``: the whole current picture for a late joiner.

    ``latest`` maps each key expression published so far to its last payload; ``static`` is
    ``{"mission": mission_payload(...), "threats": threats_payload(...)}`` (computed when
    omitted). ``time_s`` is the newest step's (null before the first step).
    """
    latest = latest or {}
    st = static or {"mission": mission_payload(mission), "threats": threats_payload(mission, frame)}
    uavs: dict[str, Any] = {}
    targets: dict[str, Any] = {}
    allocation: Any = None
    health: Any = None
    for p in latest.values():
        kind = p.get("kind")
        if kind == "uav_state":
            uavs[str(p["uav"])] = p
        elif kind == "target_estimate":
            targets[str(p["target"])] = p
        elif kind == "allocation":
            allocation = p
        elif kind == "health":
            health = p
    times = [float(t) for p in latest.values() if (t := p.get("time_s")) is not None]
    return {
        "schema": SCHEMA_VERSION,
        "kind": "snapshot",
        "mission": st["mission"],
        "threats": st["threats"],
        "time_s": max(times) if times else None,
        "uavs": {u.name: uavs.get(u.name) for u in mission.uavs},
        "targets": {t.name: targets.get(t.name) for t in mission.targets},
        "allocation": allocation,
        "health": health,
    }


__all__ = [
    "KEY_PREFIX",
    "REJECT_REASONS",
    "SCHEMA_VERSION",
    "StepSnapshot",
    "Topics",
    "VehicleInfo",
    "allocation_payload",
    "health_from_counters",
    "health_payload",
    "jsonable",
    "key_chunk",
    "mission_payload",
    "problems_payload",
    "snapshot_payload",
    "step_payloads",
    "target_estimate_payload",
    "threats_payload",
    "uav_state_payload",
    "vehicle_infos",
]
