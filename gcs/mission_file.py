"""Mission files: YAML with human units in the key names, validated and converted to SI.

Every mistake in a file becomes a :class:`MissionError` whose text is
``FILE: path.to.key: what is wrong, what was expected`` -- never a traceback.

Schema (``?`` = optional, with the default shown; units are in the key names and converted at
load: km -> m, km/h -> m/s, deg -> rad, deg/s -> rad/s)::

    name?: str                               # default: the file name without .yaml
    description?: str                        # free text, ignored
    origin:   {lat_deg, lon_deg, alt_m}      # WGS-84 point that is (0, 0, 0) of local ENU
    timing?:  {dt_s?: 3, duration_s?: 1300}
    algorithm?:                              # every field of AlgorithmParams; paper defaults
      eps_m, max_iterations, rho_km, window, k_v, k_r, g_th_offset, alpha, standoff_km,
      r_th_km, psi0_deg, coverage_k, gate_km, max_estimate_uncertainty_m, coast_speed_max_kmh,
      stopped_speed_kmh, threat_margin_m, max_pairs (int or null), association_gate_sigma,
      lost_after_s, guidance (paper | ring), horizontal_separation_m, vertical_separation_m,
      wind_aware (bool)
    fleet:
      defaults?: {<any UAV key except name, sysid, position_km>}
      uavs:                                  # per-UAV keys override fleet.defaults (deep merge)
        - name: str
          sysid: int 1..255                  # MAVLink system id, unique
          position_km: [x, y, z]             # ENU; z is the altitude it holds
          heading_deg?: 0                    # paper psi: counter-clockwise from EAST (not compass)
          speed_kmh: float                   # start airspeed, within speed limits
          speed:     {min_kmh, max_kmh}      # eq. 6
          accel:     {min_mps2, max_mps2}    # eq. 7, min < 0 < max
          turn_rate: {min_degps, max_degps}  # eq. 8, min < 0 < max (negative = right turn)
          climb_rate_max_mps?: 5             # eq. 9
          altitude_gain_per_s?: 0.5          # K_z of u3 = -K_z (z - z_des)
          heading_tau_s?: 0.5                # autopilot heading lag
          speed_tau_s?: 0.01                 # autopilot speed lag
          autopilot?: ardupilot              # ardupilot | px4: what the emulator mimics
          sensor:    {sigma_az_deg, sigma_el_deg, r0_km}   # eq. 11-12
                     # optional: false_alarms_per_scan?: 0, p_detect?: null (exp(-r/r0)),
                     # for_el_min_deg?: -90, for_el_max_deg?: 90, max_range_km?: null
    targets:                                 # what the ground station knows at start
      - {name, initial_position_km: [x, y] or [x, y, z]}
    truth?:                                  # emulator only: how the targets really move
      - name: str                            # one entry per target, same names
        waypoints_km: [[x, y], ...]          # >= 2; the first is the true start
        speed_profile: [[t_s, speed_kmh], ...]   # t from 0, strictly increasing
        altitude_m?: 0
        loop?: false
    hard_threats?:                           # terrain ellipsoids (eq. 1)
      - {name?, center_km: [x, y] or [x, y, z], semi_axes_km: [a, b, c], yaw_deg?: 0}
    soft_threats?:                           # air defences (eq. 3)
      - {name?, center_km: [x, y], sigma_km: [sx, sy], rotation_deg?: 0, intensity?: 1}
      - {name?, center_km: [x, y], covariance_km2: [[qxx, qxy], [qxy, qyy]], intensity?: 1}
    wind?:                                   # what the emulator flies through (default still)
      speed_kmh? or speed_mps?: 0            # steady wind speed (one of the two)
      from_deg?: 0                           # compass direction it blows FROM (0 = north)
      gusts?: {intensity_mps, tau_s?: 10}    # first-order Gauss-Markov gust per UAV and axis

The ``truth`` section is always validated when present (a typo there is still an error), but it
is attached to :attr:`Mission.truth` only with ``include_truth=True``; that call requires it.

Limits (so that ``check`` and ``run`` agree: what loads can be flown): the file must be a regular
file (not a device, FIFO or folder) of at most :data:`MAX_FILE_BYTES`, with at most
:data:`MAX_YAML_NODES` YAML values (aliases counted expanded) and no unknown top-level key (both
checked on the event stream before anything is built); every number has a range that a unit or
an order-of-magnitude typo leaves (docs/mission-file.md lists them); system ids are 1..254 (255
is the ground station's); names are 1..64 characters of ``A-Z a-z 0-9 _ . -`` and space, not
starting or ending with a space, and unique once cleaned for the feed's keys (space -> ``_``,
as :func:`gcs.feed.schema.key_chunk` does).
"""

from __future__ import annotations

import difflib
import math
import os
import re
import stat
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gcs.mission import (
    ARDUPILOT,
    AUTOPILOTS,
    AlgorithmParams,
    GeodeticOrigin,
    GustSpec,
    HardThreat,
    Mission,
    SoftThreat,
    TargetSpec,
    TargetTruth,
    UavSpec,
    WindSpec,
)
from gcs.threats import ThreatMap

KM = 1000.0
KMH = 1000.0 / 3600.0
DEG = math.pi / 180.0

MAX_FILE_BYTES = 10 * 1024 * 1024
MAX_YAML_NODES = 200_000
MAX_NAME_CHARS = 64
MAX_STEPS = 1_000_000  # duration_s / dt_s
MAX_UAVS = 254  # one MAVLink system id each, 255 being the ground station's
GCS_SYSID = 255
MAX_TARGETS = 1000
MAX_THREATS = 10_000
MAX_WAYPOINTS = 100_000
MAX_RANGE_KM = 2000.0  # positions from the origin (the daemon refuses telemetry farther out)
MAX_ALT_KM = 50.0
_NAME_OK = re.compile(r"[A-Za-z0-9_.\- ]+")
_KEY_BAD = re.compile(r"[^A-Za-z0-9_.\-]")  # what gcs.feed.schema.key_chunk replaces by "_"


class MissionError(Exception):
    """A mission file mistake: ``str(err)`` is ``FILE: key.path: problem, expectation``."""

    def __init__(self, file: str, key: str, problem: str) -> None:
        self.file = file
        self.key = key
        self.problem = problem
        super().__init__(f"{file}: {key}: {problem}")

    def __str__(self) -> str:
        return f"{self.file}: {self.key}: {self.problem}"


# ---- YAML reading --------------------------------------------------------------------------------


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys inside one mapping."""


def _construct_mapping(loader: _StrictLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    out: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, "found an unhashable key", key_node.start_mark
            ) from None
        if key in out:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        out[key] = loader.construct_object(value_node, deep=True)
    return out


_StrictLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
    _construct_mapping,  # type: ignore[arg-type]
)


def _read_text(path: Path, file: str) -> str:
    """The file's text: a regular file of at most MAX_FILE_BYTES, UTF-8. Opened non-blocking
    and checked with fstat, so a FIFO or a device is refused without being read."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise MissionError(file, "(file)", "no such file, expected a mission YAML file") from None
    except IsADirectoryError:
        raise MissionError(file, "(file)", "is a directory, expected a mission YAML file") from None
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise MissionError(
            file, "(file)", f"cannot read ({why}), expected a readable file"
        ) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise MissionError(file, "(file)", "is a directory, expected a mission YAML file")
        if not stat.S_ISREG(st.st_mode):
            kind = (
                "a FIFO"
                if stat.S_ISFIFO(st.st_mode)
                else "a device"
                if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                else "a socket"
                if stat.S_ISSOCK(st.st_mode)
                else "not a regular file"
            )
            raise MissionError(file, "(file)", f"is {kind}, expected a regular mission YAML file")
        if st.st_size > MAX_FILE_BYTES:
            raise MissionError(
                file,
                "(file)",
                f"is {st.st_size} bytes, expected a mission file of at most {MAX_FILE_BYTES} bytes",
            )
        with os.fdopen(fd, "rb", closefd=True) as fh:
            fd = -1
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise MissionError(
            file, "(file)", f"cannot read ({why}), expected a readable file"
        ) from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > MAX_FILE_BYTES:
        raise MissionError(
            file, "(file)", f"grew past {MAX_FILE_BYTES} bytes, expected a smaller mission file"
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MissionError(
            file, "(file)", f"not UTF-8 text ({exc.reason}), expected YAML"
        ) from None


def _prescan(text: str, file: str) -> None:
    """Walk the YAML event stream (nothing is built): at most MAX_YAML_NODES values (an alias
    counts as the values of its anchor), and the top-level keys known. A YAML error is left for
    the loader to report with its position."""
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    nodes = 0
    sizes: dict[str, int] = {}  # anchor -> values it stands for
    open_: list[tuple[str | None, int]] = []  # collections being read: (anchor, nodes at start)
    top_is_map = False
    top_key_next = False  # in the top-level mapping, the next node at depth 1 is a key
    try:
        for ev in yaml.parse(text, Loader=loader):
            if isinstance(ev, yaml.CollectionEndEvent):
                if open_:
                    anchor, start = open_.pop()
                    if anchor is not None:
                        sizes[str(anchor)] = nodes - start + 1
                continue
            if not isinstance(ev, yaml.NodeEvent):
                continue
            if len(open_) == 1 and top_is_map:
                if top_key_next and isinstance(ev, yaml.ScalarEvent) and ev.value not in _TOP_KEYS:
                    _Ctx(file).mapping({ev.value: None}, "", optional=_TOP_KEYS)  # raises
                top_key_next = not top_key_next
            if isinstance(ev, yaml.AliasEvent):
                nodes += sizes.get(str(ev.anchor), 1)
            else:
                nodes += 1
                if isinstance(ev, yaml.CollectionStartEvent):
                    if not open_ and isinstance(ev, yaml.MappingStartEvent):
                        top_is_map = top_key_next = True
                    open_.append((ev.anchor, nodes))
                elif ev.anchor is not None:
                    sizes[str(ev.anchor)] = 1
            if nodes > MAX_YAML_NODES:
                raise MissionError(
                    file,
                    "(yaml)",
                    f"more than {MAX_YAML_NODES} values, expected a mission of at most "
                    f"{MAX_YAML_NODES} YAML values",
                )
    except yaml.YAMLError:
        return  # the loader reports it, with line and column


def _read_yaml(path: Path, file: str) -> Any:
    text = _read_text(path, file)
    _prescan(text, file)
    try:
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1} column {mark.column + 1}" if mark else "(yaml)"
        what = exc.problem or exc.context or "syntax error"
        raise MissionError(file, where, f"YAML syntax error: {what}, expected valid YAML") from None
    except (yaml.YAMLError, RecursionError, ValueError, OverflowError) as exc:
        raise MissionError(file, "(yaml)", f"YAML error: {exc}, expected valid YAML") from None


# ---- typed access with key paths ----------------------------------------------------------------


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        text = value if len(value) <= 30 else value[:27] + "..."
        return f"string {text!r}"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, int | float):
        return _fmt(value)
    return f"a {type(value).__name__}"


def _fmt(x: float) -> str:
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, int):
        return str(x) if abs(x) < 10**15 else f"{float(x):g}"
    return f"{x:g}"


class _Ctx:
    """File name + helpers that raise MissionError with the key path."""

    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, key: str, problem: str) -> MissionError:
        return MissionError(self.file, key or "(top level)", problem)

    # -- containers --
    def mapping(
        self,
        value: Any,
        key: str,
        required: tuple[str, ...] = (),
        optional: tuple[str, ...] = (),
    ) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(key, f"is {_describe(value)}, expected a mapping")
        allowed = required + optional
        for k in value:
            if not isinstance(k, str) or k not in allowed:
                name = str(k)
                close = difflib.get_close_matches(name, allowed, n=1, cutoff=0.6)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise self.fail(
                    _join(key, name), f"unknown key{hint}, expected one of: " + ", ".join(allowed)
                )
        for k in required:
            if k not in value:
                raise self.fail(_join(key, k), "missing, expected it to be given")
        return dict(value)

    def seq(
        self,
        value: Any,
        key: str,
        min_len: int = 0,
        what: str = "items",
        max_len: int | None = None,
    ) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(key, f"is {_describe(value)}, expected a list of {what}")
        if len(value) < min_len:
            raise self.fail(key, f"has {len(value)} {what}, expected at least {min_len}")
        if max_len is not None and len(value) > max_len:
            raise self.fail(key, f"has {len(value)} {what}, expected at most {max_len}")
        return value

    # -- scalars --
    def number(
        self,
        value: Any,
        key: str,
        *,
        scale: float = 1.0,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
        unit: str = "",
    ) -> float:
        """A finite real (not a bool) checked in file units, returned times ``scale``."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"is {_describe(value)}, expected a number{unit}")
        try:
            x = float(value)
        except OverflowError:
            raise self.fail(
                key, f"{_describe(value)} is too large, expected a finite number"
            ) from None
        if not math.isfinite(x):
            raise self.fail(key, f"is {_fmt(x)}, expected a finite number{unit}")
        if gt is not None and not x > gt:
            raise self.fail(
                key, f"{_fmt(x)} is not above {_fmt(gt)}, expected a number > {_fmt(gt)}"
            )
        if ge is not None and not x >= ge:
            raise self.fail(key, f"{_fmt(x)} is below {_fmt(ge)}, expected a number >= {_fmt(ge)}")
        if le is not None and not x <= le:
            raise self.fail(key, f"{_fmt(x)} is above {_fmt(le)}, expected a number <= {_fmt(le)}")
        si = x * scale
        if not math.isfinite(si):
            raise self.fail(key, f"{_fmt(x)} is too large, expected a finite number")
        return si

    def integer(self, value: Any, key: str, *, ge: int | None = None, le: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"is {_describe(value)}, expected an integer")
        if ge is not None and value < ge:
            raise self.fail(key, f"{_fmt(value)} is below {ge}, expected an integer >= {ge}")
        if le is not None and value > le:
            raise self.fail(key, f"{_fmt(value)} is above {le}, expected an integer <= {le}")
        return int(value)

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise self.fail(key, f"is {_describe(value)}, expected a string")
        if not value.strip():
            raise self.fail(key, "is empty, expected a non-empty string")
        return value

    def name(self, value: Any, key: str) -> str:
        """A name that is safe in logs and feed keys (see the module docs)."""
        if isinstance(value, str) and len(value) > MAX_NAME_CHARS:
            raise self.fail(
                key, f"has {len(value)} characters, expected a name of at most {MAX_NAME_CHARS}"
            )
        text = self.string(value, key)
        if not _NAME_OK.fullmatch(text) or text != text.strip():
            raise self.fail(
                key,
                f"{text!r} has characters other than letters, digits, '_', '.', '-' and inner "
                "spaces, expected a plain name",
            )
        return text

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(key, f"is {_describe(value)}, expected true or false")
        return value

    def vector(
        self,
        value: Any,
        key: str,
        lengths: tuple[int, ...],
        *,
        scale: float = 1.0,
        limits: tuple[tuple[float, float], ...] | None = None,
    ) -> list[float]:
        """A list of numbers; ``limits`` (lo, hi) per element in file units (the last one
        repeats)."""
        want = " or ".join(str(n) for n in lengths)
        if not isinstance(value, list):
            raise self.fail(key, f"is {_describe(value)}, expected a list of {want} numbers")
        if len(value) not in lengths:
            raise self.fail(key, f"has {len(value)} numbers, expected {want}")
        out = []
        for i, v in enumerate(value):
            lo, hi = (None, None) if limits is None else limits[min(i, len(limits) - 1)]
            out.append(self.number(v, f"{key}[{i}]", scale=scale, ge=lo, le=hi))
        return out


def _join(key: str, sub: str) -> str:
    return sub if not key else f"{key}.{sub}"


def _unique(ctx: _Ctx, items: list[tuple[Any, str]], what: str) -> None:
    seen: dict[Any, str] = {}
    for value, key in items:
        if value in seen:
            raise ctx.fail(
                key, f"duplicate {what} {value!r} (also at {seen[value]}), expected unique"
            )
        seen[value] = key
    cleaned: dict[str, tuple[Any, str]] = {}
    for value, key in items:
        if not isinstance(value, str):
            continue
        k = _KEY_BAD.sub("_", value)
        if k in cleaned:
            other, where = cleaned[k]
            raise ctx.fail(
                key,
                f"{what} {value!r} and {other!r} (at {where}) are the same feed key {k!r}, "
                "expected names that differ in more than spaces",
            )
        cleaned[k] = (value, key)


_XY_KM = ((-MAX_RANGE_KM, MAX_RANGE_KM),)
_XYZ_KM = ((-MAX_RANGE_KM, MAX_RANGE_KM), (-MAX_RANGE_KM, MAX_RANGE_KM), (-MAX_ALT_KM, MAX_ALT_KM))


# ---- sections -----------------------------------------------------------------------------------

_TOP_KEYS = (
    "name",
    "description",
    "origin",
    "timing",
    "algorithm",
    "fleet",
    "targets",
    "truth",
    "hard_threats",
    "soft_threats",
    "wind",
)


def _origin(ctx: _Ctx, raw: Any) -> GeodeticOrigin:
    d = ctx.mapping(raw, "origin", required=("lat_deg", "lon_deg", "alt_m"))
    return GeodeticOrigin(
        lat_deg=ctx.number(d["lat_deg"], "origin.lat_deg", ge=-90.0, le=90.0),
        lon_deg=ctx.number(d["lon_deg"], "origin.lon_deg", ge=-180.0, le=180.0),
        alt_m=ctx.number(d["alt_m"], "origin.alt_m", ge=-1000.0, le=10000.0),
    )


# file key -> (AlgorithmParams field, scale to SI, validator kind, bound)
_ALGO: dict[str, tuple[str, float, str, float | None]] = {
    "eps_m": ("eps_m", 1.0, "gt", 0.0),
    "max_iterations": ("max_iterations", 1.0, "int", 1),
    "rho_km": ("rho_m", KM, "gt", 0.0),
    "window": ("window", 1.0, "int", 3),
    "k_v": ("k_v", 1.0, "ge", 0.0),
    "k_r": ("k_r", 1.0, "ge", 0.0),
    "g_th_offset": ("g_th_offset", 1.0, "any", None),
    "alpha": ("alpha", 1.0, "alpha", None),
    "standoff_km": ("standoff_m", KM, "gt", 0.0),
    "r_th_km": ("r_th_m", KM, "gt", 0.0),
    "psi0_deg": ("psi0_rad", DEG, "any", None),
    "coverage_k": ("coverage_k", 1.0, "int", 1),
    "gate_km": ("gate_m", KM, "gt", 0.0),
    "max_estimate_uncertainty_m": ("max_estimate_uncertainty_m", 1.0, "gt", 0.0),
    "coast_speed_max_kmh": ("coast_speed_max_mps", KMH, "gt", 0.0),
    "stopped_speed_kmh": ("stopped_speed_mps", KMH, "ge", 0.0),
    "threat_margin_m": ("threat_margin_m", 1.0, "ge", 0.0),
    "max_pairs": ("max_pairs", 1.0, "int_or_null", 1),
    "association_gate_sigma": ("association_gate_sigma", 1.0, "gt", 0.0),
    "lost_after_s": ("lost_after_s", 1.0, "gt", 0.0),
    "wind_aware": ("wind_aware", 1.0, "bool", None),
    "guidance": ("guidance", 1.0, "choice", None),
    "horizontal_separation_m": ("horizontal_separation_m", 1.0, "ge", 0.0),
    "vertical_separation_m": ("vertical_separation_m", 1.0, "ge", 0.0),
}
GUIDANCE_CHOICES = ("paper", "ring")  # algorithm.guidance


# file key -> (lowest, highest) in file units: the typo guard on top of _ALGO's own bound
_ALGO_RANGE: dict[str, tuple[float | None, float]] = {
    "eps_m": (None, 1e4),
    "max_iterations": (None, 10_000),
    "rho_km": (None, 1000.0),
    "window": (None, 1000),
    "k_v": (None, 1000.0),
    "k_r": (None, 1000.0),
    "g_th_offset": (-1e6, 1e6),
    "standoff_km": (None, 1000.0),
    "r_th_km": (None, 1000.0),
    "psi0_deg": (-360.0, 360.0),
    "coverage_k": (None, 64),
    "gate_km": (None, 10_000.0),
    "max_estimate_uncertainty_m": (None, 1e7),
    "coast_speed_max_kmh": (None, 2000.0),
    "stopped_speed_kmh": (None, 1000.0),
    "threat_margin_m": (None, 1e5),
    "max_pairs": (None, 10_000_000),
    "association_gate_sigma": (None, 1000.0),
    "lost_after_s": (None, 86_400.0),
    "horizontal_separation_m": (None, 10_000.0),
    "vertical_separation_m": (None, 10_000.0),
}


def _params(ctx: _Ctx, timing_raw: Any, algo_raw: Any) -> AlgorithmParams:
    kw: dict[str, Any] = {}
    t = ctx.mapping(
        {} if timing_raw is None else timing_raw, "timing", optional=("dt_s", "duration_s")
    )
    if "dt_s" in t:
        kw["dt_s"] = ctx.number(t["dt_s"], "timing.dt_s", gt=0.0, ge=0.01, le=3600.0)
    if "duration_s" in t:
        kw["duration_s"] = ctx.number(t["duration_s"], "timing.duration_s", gt=0.0, le=2_592_000.0)
    dt = kw.get("dt_s", AlgorithmParams.dt_s)
    dur = kw.get("duration_s", AlgorithmParams.duration_s)
    if dur < dt:
        raise ctx.fail(
            "timing.duration_s", f"{_fmt(dur)} is shorter than dt_s {_fmt(dt)}, expected >= dt_s"
        )
    if dur / dt > MAX_STEPS:
        raise ctx.fail(
            "timing.duration_s",
            f"{_fmt(dur)} is {_fmt(round(dur / dt))} steps of dt_s {_fmt(dt)}, expected at most "
            f"{MAX_STEPS} steps",
        )
    a = ctx.mapping({} if algo_raw is None else algo_raw, "algorithm", optional=tuple(_ALGO))
    for key, value in a.items():
        field_name, scale, kind, bound = _ALGO[key]
        path = f"algorithm.{key}"
        lo, hi = _ALGO_RANGE.get(key, (None, math.inf))
        if kind == "int":
            kw[field_name] = ctx.integer(value, path, ge=int(bound or 0), le=int(hi))
        elif kind == "int_or_null":
            kw[field_name] = (
                None if value is None else ctx.integer(value, path, ge=int(bound or 0), le=int(hi))
            )
        elif kind == "gt":
            kw[field_name] = ctx.number(value, path, scale=scale, gt=bound, le=hi)
        elif kind == "ge":
            kw[field_name] = ctx.number(value, path, scale=scale, ge=bound, le=hi)
        elif kind == "bool":
            kw[field_name] = ctx.boolean(value, path)
        elif kind == "choice":
            name = ctx.string(value, path)
            if name not in GUIDANCE_CHOICES:
                raise ctx.fail(
                    path,
                    f"{name!r} is not a guidance, expected one of {', '.join(GUIDANCE_CHOICES)}",
                )
            kw[field_name] = name
        elif kind == "alpha":
            x = ctx.number(value, path)
            if not 0.0 < x <= 1.0:
                raise ctx.fail(path, f"{_fmt(x)} is outside (0, 1], expected 0 < alpha <= 1")
            kw[field_name] = x
        else:
            kw[field_name] = ctx.number(value, path, scale=scale, ge=lo, le=hi)
    return AlgorithmParams(**kw)


# UAV keys: name -> is it a nested mapping (with its sub-keys)?
_UAV_NESTED: dict[str, tuple[str, ...]] = {
    "speed": ("min_kmh", "max_kmh"),
    "accel": ("min_mps2", "max_mps2"),
    "turn_rate": ("min_degps", "max_degps"),
    "sensor": (
        "sigma_az_deg",
        "sigma_el_deg",
        "r0_km",
        "false_alarms_per_scan",
        "p_detect",
        "for_el_min_deg",
        "for_el_max_deg",
        "max_range_km",
    ),
}
_UAV_FLAT_DEFAULTS: dict[str, float | None] = {
    "heading_deg": 0.0,
    "speed_kmh": None,
    "climb_rate_max_mps": 5.0,
    "altitude_gain_per_s": 0.5,
    "heading_tau_s": 0.5,
    "speed_tau_s": 0.01,
}
# optional sensor keys and their defaults (None: the key's "off" value)
_SENSOR_OPTIONAL: dict[str, float | None] = {
    "false_alarms_per_scan": 0.0,
    "p_detect": None,
    "for_el_min_deg": -90.0,
    "for_el_max_deg": 90.0,
    "max_range_km": None,
}
_UAV_AUTOPILOT_DEFAULT = ARDUPILOT
_UAV_SHARED = (*_UAV_FLAT_DEFAULTS, "autopilot", *_UAV_NESTED)
_UAV_OWN = ("name", "sysid", "position_km")


class _Merged:
    """A UAV's keys looked up in the UAV first, then in fleet.defaults, with the source path."""

    def __init__(self, ctx: _Ctx, own: dict[str, Any], own_key: str, dflt: dict[str, Any]) -> None:
        self.ctx, self.own, self.own_key, self.dflt = ctx, own, own_key, dflt

    def get(self, key: str, sub: str | None = None) -> tuple[Any, str]:
        for src, base in ((self.own, self.own_key), (self.dflt, "fleet.defaults")):
            if key not in src:
                continue
            if sub is None:
                return src[key], f"{base}.{key}"
            block = src[key]
            if sub in block:
                return block[sub], f"{base}.{key}.{sub}"
        name = key if sub is None else f"{key}.{sub}"
        if sub is not None and sub in _SENSOR_OPTIONAL:
            return _SENSOR_OPTIONAL[sub], f"{self.own_key}.{name}"
        if sub is None and _UAV_FLAT_DEFAULTS.get(key) is not None:
            return _UAV_FLAT_DEFAULTS[key], f"{self.own_key}.{name}"
        raise self.ctx.fail(
            f"{self.own_key}.{name}", "missing, expected it in the UAV or in fleet.defaults"
        )


def _check_nested(ctx: _Ctx, d: dict[str, Any], base: str) -> None:
    for key, subs in _UAV_NESTED.items():
        if key in d:
            ctx.mapping(d[key], f"{base}.{key}", optional=subs)


def _uavs(ctx: _Ctx, raw: Any, hard: tuple[HardThreat, ...]) -> tuple[UavSpec, ...]:
    fleet = ctx.mapping(raw, "fleet", required=("uavs",), optional=("defaults",))
    dflt = ctx.mapping(
        {} if fleet.get("defaults") is None else fleet["defaults"],
        "fleet.defaults",
        optional=_UAV_SHARED,
    )
    _check_nested(ctx, dflt, "fleet.defaults")
    items = ctx.seq(fleet["uavs"], "fleet.uavs", min_len=1, what="UAVs", max_len=MAX_UAVS)
    tmap = _threat_map(ctx, hard)
    out: list[UavSpec] = []
    names: list[tuple[Any, str]] = []
    sysids: list[tuple[Any, str]] = []
    for i, item in enumerate(items):
        base = f"fleet.uavs[{i}]"
        own = ctx.mapping(item, base, required=_UAV_OWN, optional=_UAV_SHARED)
        _check_nested(ctx, own, base)
        m = _Merged(ctx, own, base, dflt)
        name = ctx.name(own["name"], f"{base}.name")
        sysid = ctx.integer(own["sysid"], f"{base}.sysid", ge=1, le=GCS_SYSID - 1)
        names.append((name, f"{base}.name"))
        sysids.append((sysid, f"{base}.sysid"))
        pos = ctx.vector(own["position_km"], f"{base}.position_km", (3,), scale=KM, limits=_XYZ_KM)
        if pos[2] <= 0.0:
            raise ctx.fail(
                f"{base}.position_km[2]",
                f"altitude {_fmt(pos[2] / KM)} km is not above ground, expected z > 0",
            )

        def num(key: str, sub: str | None = None, m: _Merged = m, **kw: Any) -> tuple[float, str]:
            value, path = m.get(key, sub)
            return ctx.number(value, path, **kw), path

        vmin, p_vmin = num("speed", "min_kmh", scale=KMH, gt=0.0, le=2000.0)
        vmax, p_vmax = num("speed", "max_kmh", scale=KMH, gt=0.0, le=2000.0)
        if vmin > vmax:
            raise ctx.fail(
                p_vmin,
                f"{_fmt(vmin / KMH)} is above max_kmh {_fmt(vmax / KMH)}, expected min <= max",
            )
        v0, p_v0 = num("speed_kmh", scale=KMH)
        if not vmin - 1e-9 <= v0 <= vmax + 1e-9:
            raise ctx.fail(
                p_v0,
                f"{_fmt(v0 / KMH)} is outside the speed limits "
                f"{_fmt(vmin / KMH)}..{_fmt(vmax / KMH)}, expected min_kmh <= speed_kmh <= max_kmh",
            )
        amin, p_amin = num("accel", "min_mps2", ge=-100.0)
        amax, p_amax = num("accel", "max_mps2", le=100.0)
        if amin >= 0.0:
            raise ctx.fail(p_amin, f"{_fmt(amin)} is not negative, expected min_mps2 < 0")
        if amax <= 0.0:
            raise ctx.fail(p_amax, f"{_fmt(amax)} is not positive, expected max_mps2 > 0")
        wmin, p_wmin = num("turn_rate", "min_degps", scale=DEG, ge=-360.0)
        wmax, p_wmax = num("turn_rate", "max_degps", scale=DEG, le=360.0)
        if wmin >= 0.0:
            raise ctx.fail(p_wmin, f"{_fmt(wmin / DEG)} is not negative, expected min_degps < 0")
        if wmax <= 0.0:
            raise ctx.fail(p_wmax, f"{_fmt(wmax / DEG)} is not positive, expected max_degps > 0")
        heading, _ = num("heading_deg", scale=DEG, ge=-360.0, le=360.0)
        climb, _ = num("climb_rate_max_mps", gt=0.0, le=200.0)
        kz, _ = num("altitude_gain_per_s", gt=0.0, le=100.0)
        htau, _ = num("heading_tau_s", gt=0.0, le=600.0)
        vtau, _ = num("speed_tau_s", gt=0.0, le=600.0)
        saz, _ = num("sensor", "sigma_az_deg", scale=DEG, ge=0.0, le=90.0)
        sel, _ = num("sensor", "sigma_el_deg", scale=DEG, ge=0.0, le=90.0)
        r0, _ = num("sensor", "r0_km", scale=KM, gt=0.0, le=10_000.0)
        fa, _ = num("sensor", "false_alarms_per_scan", ge=0.0, le=1000.0)
        pd_raw, p_pd = m.get("sensor", "p_detect")
        pd = None
        if pd_raw is not None:
            pd = ctx.number(pd_raw, p_pd)
            if not 0.0 <= pd <= 1.0:
                raise ctx.fail(p_pd, f"{_fmt(pd)} is outside [0, 1], expected a probability")
        el_lo, p_lo = num("sensor", "for_el_min_deg", scale=DEG, ge=-90.0)
        el_hi, _ = num("sensor", "for_el_max_deg", scale=DEG, le=90.0)
        if el_lo >= el_hi:
            raise ctx.fail(
                p_lo,
                f"{_fmt(el_lo / DEG)} is not below for_el_max_deg {_fmt(el_hi / DEG)}, "
                "expected for_el_min_deg < for_el_max_deg",
            )
        rng_raw, p_rng = m.get("sensor", "max_range_km")
        max_rng = (
            math.inf
            if rng_raw is None
            else ctx.number(rng_raw, p_rng, scale=KM, gt=0.0, le=10_000.0)
        )
        autopilot = _autopilot(ctx, own, base, dflt)
        with np.errstate(all="ignore"):
            inside = bool(tmap.inside_hard(np.array(pos, dtype=float)))
            f_val = tmap.hard_f(np.array(pos, dtype=float)) if inside else np.zeros(0)
        if inside:
            which = hard[int(np.argmax(f_val))].name
            shown = "[" + ", ".join(_fmt(p / KM) for p in pos) + "]"
            raise ctx.fail(
                f"{base}.position_km",
                f"{shown} km is inside hard threat {which!r}, expected a start "
                "outside every hard-threat ellipsoid",
            )
        out.append(
            UavSpec(
                name=name,
                sysid=sysid,
                position_m=(pos[0], pos[1], pos[2]),
                heading_rad=heading,
                speed_mps=v0,
                speed_min_mps=vmin,
                speed_max_mps=vmax,
                accel_min_mps2=amin,
                accel_max_mps2=amax,
                turn_rate_min_radps=wmin,
                turn_rate_max_radps=wmax,
                climb_rate_max_mps=climb,
                altitude_gain_per_s=kz,
                heading_tau_s=htau,
                speed_tau_s=vtau,
                sigma_az_rad=saz,
                sigma_el_rad=sel,
                r0_m=r0,
                false_alarms_per_scan=fa,
                p_detect=pd,
                for_el_min_rad=el_lo,
                for_el_max_rad=el_hi,
                max_range_m=max_rng,
                autopilot=autopilot,
            )
        )
    _unique(ctx, names, "UAV name")
    _unique(ctx, sysids, "sysid")
    return tuple(out)


def _autopilot(ctx: _Ctx, own: dict[str, Any], base: str, dflt: dict[str, Any]) -> str:
    if "autopilot" in own:
        value, path = own["autopilot"], f"{base}.autopilot"
    elif "autopilot" in dflt:
        value, path = dflt["autopilot"], "fleet.defaults.autopilot"
    else:
        return _UAV_AUTOPILOT_DEFAULT
    name = ctx.string(value, path)
    if name not in AUTOPILOTS:
        choices = ", ".join(AUTOPILOTS)
        raise ctx.fail(path, f"{name!r} is not an autopilot, expected one of: {choices}")
    return name


def _threat_map(ctx: _Ctx, hard: tuple[HardThreat, ...]) -> ThreatMap:
    try:
        with np.errstate(all="ignore"):
            return ThreatMap.build(hard, ())
    except (np.linalg.LinAlgError, ValueError, FloatingPointError):
        raise ctx.fail(
            "hard_threats", "a shape matrix is singular, expected usable semi-axes"
        ) from None


def _xyz(xy: list[float]) -> tuple[float, float, float]:
    return (xy[0], xy[1], xy[2] if len(xy) == 3 else 0.0)


def _targets(ctx: _Ctx, raw: Any) -> tuple[TargetSpec, ...]:
    items = ctx.seq(raw, "targets", min_len=1, what="targets", max_len=MAX_TARGETS)
    out: list[TargetSpec] = []
    names: list[tuple[Any, str]] = []
    for i, item in enumerate(items):
        base = f"targets[{i}]"
        d = ctx.mapping(item, base, required=("name", "initial_position_km"))
        name = ctx.name(d["name"], f"{base}.name")
        names.append((name, f"{base}.name"))
        pos = ctx.vector(
            d["initial_position_km"],
            f"{base}.initial_position_km",
            (2, 3),
            scale=KM,
            limits=_XYZ_KM,
        )
        out.append(TargetSpec(name=name, initial_position_m=_xyz(pos)))
    _unique(ctx, names, "target name")
    return tuple(out)


def _truth(ctx: _Ctx, raw: Any, targets: tuple[TargetSpec, ...]) -> tuple[TargetTruth, ...]:
    items = ctx.seq(raw, "truth", what="target trajectories", max_len=MAX_TARGETS)
    by_name: dict[str, TargetTruth] = {}
    target_names = [t.name for t in targets]
    for i, item in enumerate(items):
        base = f"truth[{i}]"
        d = ctx.mapping(
            item,
            base,
            required=("name", "waypoints_km", "speed_profile"),
            optional=("altitude_m", "loop"),
        )
        name = ctx.string(d["name"], f"{base}.name")
        if name not in target_names:
            raise ctx.fail(
                f"{base}.name",
                f"{name!r} is not a target, expected one of " + ", ".join(target_names),
            )
        if name in by_name:
            raise ctx.fail(f"{base}.name", f"duplicate truth for {name!r}, expected one per target")
        wkey = f"{base}.waypoints_km"
        wps = ctx.seq(d["waypoints_km"], wkey, min_len=2, what="waypoints", max_len=MAX_WAYPOINTS)
        pts = [
            ctx.vector(w, f"{wkey}[{j}]", (2,), scale=KM, limits=_XY_KM) for j, w in enumerate(wps)
        ]
        for j in range(1, len(pts)):
            if pts[j] == pts[j - 1]:
                raise ctx.fail(
                    f"{wkey}[{j}]", "repeats the previous waypoint, expected distinct waypoints"
                )
        skey = f"{base}.speed_profile"
        prof = ctx.seq(
            d["speed_profile"],
            skey,
            min_len=1,
            what="[t_s, speed_kmh] pairs",
            max_len=MAX_WAYPOINTS,
        )
        times: list[float] = []
        speeds: list[float] = []
        for j, pair in enumerate(prof):
            pkey = f"{skey}[{j}]"
            if not isinstance(pair, list) or len(pair) != 2:
                raise ctx.fail(pkey, f"is {_describe(pair)}, expected a pair [t_s, speed_kmh]")
            t = ctx.number(pair[0], f"{pkey}[0]", ge=0.0, le=1e7)
            v = ctx.number(pair[1], f"{pkey}[1]", scale=KMH, ge=0.0, le=2000.0)
            if j == 0 and t != 0.0:
                raise ctx.fail(f"{pkey}[0]", f"first time is {_fmt(t)}, expected 0")
            if j > 0 and t <= times[-1]:
                raise ctx.fail(
                    f"{pkey}[0]",
                    f"time {_fmt(t)} is not after {_fmt(times[-1])}, expected increasing times",
                )
            times.append(t)
            speeds.append(v)
        alt = ctx.number(d.get("altitude_m", 0.0), f"{base}.altitude_m", ge=-1000.0, le=50_000.0)
        loop = ctx.boolean(d.get("loop", False), f"{base}.loop")
        by_name[name] = TargetTruth(
            name=name,
            waypoints_m=np.array(pts, dtype=float),
            speed_times_s=np.array(times, dtype=float),
            speeds_mps=np.array(speeds, dtype=float),
            altitude_m=alt,
            loop=loop,
        )
    for name in target_names:
        if name not in by_name:
            raise ctx.fail("truth", f"no entry for target {name!r}, expected one per target")
    return tuple(by_name[n] for n in target_names)


def _hard(ctx: _Ctx, raw: Any) -> tuple[HardThreat, ...]:
    items = ctx.seq(
        [] if raw is None else raw, "hard_threats", what="hard threats", max_len=MAX_THREATS
    )
    out: list[HardThreat] = []
    names: list[tuple[Any, str]] = []
    for i, item in enumerate(items):
        base = f"hard_threats[{i}]"
        d = ctx.mapping(
            item, base, required=("center_km", "semi_axes_km"), optional=("name", "yaw_deg")
        )
        name = ctx.name(d.get("name", f"hard{i + 1}"), f"{base}.name")
        names.append((name, f"{base}.name"))
        center = ctx.vector(d["center_km"], f"{base}.center_km", (2, 3), scale=KM, limits=_XYZ_KM)
        axes = ctx.vector(
            d["semi_axes_km"], f"{base}.semi_axes_km", (3,), limits=((-math.inf, 1000.0),)
        )
        for j, a in enumerate(axes):
            if not a > 0.0:
                raise ctx.fail(
                    f"{base}.semi_axes_km[{j}]", f"{_fmt(a)} is not positive, expected > 0"
                )
            if a * KM < 1e-3:
                raise ctx.fail(
                    f"{base}.semi_axes_km[{j}]", f"{_fmt(a)} is below 1 mm, expected larger"
                )
        yaw = ctx.number(d.get("yaw_deg", 0.0), f"{base}.yaw_deg", scale=DEG, ge=-360.0, le=360.0)
        threat = HardThreat(
            name=name,
            center_m=_xyz(center),
            semi_axes_m=(axes[0] * KM, axes[1] * KM, axes[2] * KM),
            yaw_rad=yaw,
        )
        with np.errstate(all="ignore"):
            shape = threat.shape_matrix
            ok = bool(np.all(np.isfinite(shape))) and np.linalg.cond(shape) < 1e15
        if not ok:
            raise ctx.fail(
                f"{base}.semi_axes_km", "gives a singular ellipsoid, expected comparable semi-axes"
            )
        out.append(threat)
    _unique(ctx, names, "hard threat name")
    return tuple(out)


def _soft(ctx: _Ctx, raw: Any) -> tuple[SoftThreat, ...]:
    items = ctx.seq(
        [] if raw is None else raw, "soft_threats", what="soft threats", max_len=MAX_THREATS
    )
    out: list[SoftThreat] = []
    names: list[tuple[Any, str]] = []
    for i, item in enumerate(items):
        base = f"soft_threats[{i}]"
        d = ctx.mapping(
            item,
            base,
            required=("center_km",),
            optional=("name", "sigma_km", "rotation_deg", "covariance_km2", "intensity"),
        )
        name = ctx.name(d.get("name", f"soft{i + 1}"), f"{base}.name")
        names.append((name, f"{base}.name"))
        center = ctx.vector(d["center_km"], f"{base}.center_km", (2,), scale=KM, limits=_XY_KM)
        intensity = ctx.number(d.get("intensity", 1.0), f"{base}.intensity", gt=0.0, le=1e6)
        has_sigma, has_cov = "sigma_km" in d, "covariance_km2" in d
        if has_sigma == has_cov:
            raise ctx.fail(
                f"{base}.sigma_km",
                ("both sigma_km and covariance_km2 given" if has_sigma else "missing")
                + ", expected exactly one of sigma_km or covariance_km2",
            )
        if has_sigma:
            sig = ctx.vector(d["sigma_km"], f"{base}.sigma_km", (2,), limits=((-math.inf, 1000.0),))
            for j, s in enumerate(sig):
                if not s > 0.0:
                    raise ctx.fail(
                        f"{base}.sigma_km[{j}]", f"{_fmt(s)} is not positive, expected sigma > 0"
                    )
            rot = ctx.number(
                d.get("rotation_deg", 0.0), f"{base}.rotation_deg", scale=DEG, ge=-360.0, le=360.0
            )
            c, s_ = math.cos(rot), math.sin(rot)
            r = np.array([[c, -s_], [s_, c]])
            with np.errstate(all="ignore"):
                cov = r @ np.diag(np.square(np.array(sig, dtype=float) * KM)) @ r.T
                cov = 0.5 * (cov + cov.T)
            ckey = f"{base}.sigma_km"
        else:
            if "rotation_deg" in d:
                raise ctx.fail(
                    f"{base}.rotation_deg",
                    "given with covariance_km2, expected rotation_deg only with sigma_km",
                )
            ckey = f"{base}.covariance_km2"
            rows = ctx.seq(d["covariance_km2"], ckey, what="rows")
            if len(rows) != 2:
                raise ctx.fail(ckey, f"has {len(rows)} rows, expected a 2x2 matrix")
            m = [
                ctx.vector(row, f"{ckey}[{j}]", (2,), limits=((-1e6, 1e6),))
                for j, row in enumerate(rows)
            ]
            if abs(m[0][1] - m[1][0]) > 1e-9 * max(1.0, abs(m[0][1]), abs(m[1][0])):
                raise ctx.fail(
                    f"{ckey}[0][1]",
                    f"{_fmt(m[0][1])} differs from [1][0] {_fmt(m[1][0])}, expected symmetric",
                )
            with np.errstate(all="ignore"):
                cov = np.array(m, dtype=float) * KM * KM
                cov = 0.5 * (cov + cov.T)
            with np.errstate(all="ignore"):
                det = float(np.linalg.det(cov)) if np.all(np.isfinite(cov)) else math.nan
            if not (cov[0, 0] > 0.0 and det > 0.0):
                raise ctx.fail(ckey, "is not positive definite, expected a covariance matrix")
        with np.errstate(all="ignore"):
            good = bool(np.all(np.isfinite(cov))) and np.linalg.cond(cov) < 1e15
            good = good and float(np.linalg.det(cov)) > 0.0
        if not good:
            raise ctx.fail(ckey, "gives a singular covariance, expected comparable sizes")
        out.append(
            SoftThreat(
                name=name,
                center_m=(center[0], center[1]),
                covariance_m2=cov,
                intensity=intensity,
            )
        )
    _unique(ctx, names, "soft threat name")
    return tuple(out)


WIND_SPEED_MAX_MPS = 60.0  # no fixed-wing UAV of this product flies in more


def _wind(ctx: _Ctx, raw: Any) -> WindSpec:
    d = ctx.mapping(
        {} if raw is None else raw, "wind", optional=("speed_kmh", "speed_mps", "from_deg", "gusts")
    )
    if "speed_kmh" in d and "speed_mps" in d:
        raise ctx.fail("wind.speed_mps", "given with speed_kmh, expected one of the two")
    cap = f"expected a number <= {_fmt(WIND_SPEED_MAX_MPS)} m/s"
    if "speed_kmh" in d:
        speed = ctx.number(d["speed_kmh"], "wind.speed_kmh", scale=KMH, ge=0.0)
        key = "wind.speed_kmh"
    else:
        speed = ctx.number(d.get("speed_mps", 0.0), "wind.speed_mps", ge=0.0)
        key = "wind.speed_mps"
    if speed > WIND_SPEED_MAX_MPS:
        raise ctx.fail(key, f"is {_fmt(speed)} m/s, {cap}")
    from_deg = ctx.number(d.get("from_deg", 0.0), "wind.from_deg")
    gusts = None
    if d.get("gusts") is not None:
        g = ctx.mapping(d["gusts"], "wind.gusts", required=("intensity_mps",), optional=("tau_s",))
        gusts = GustSpec(
            intensity_mps=ctx.number(g["intensity_mps"], "wind.gusts.intensity_mps", ge=0.0),
            tau_s=ctx.number(g.get("tau_s", 10.0), "wind.gusts.tau_s", gt=0.0),
        )
        if gusts.intensity_mps > WIND_SPEED_MAX_MPS:
            raise ctx.fail("wind.gusts.intensity_mps", f"is {_fmt(gusts.intensity_mps)}, {cap}")
    return WindSpec.from_speed(speed, from_deg, gusts)


# ---- entry points -------------------------------------------------------------------------------


def parse_mission(
    data: Any,
    *,
    file: str = "<mission>",
    default_name: str = "mission",
    include_truth: bool = False,
) -> Mission:
    """Validate an already-parsed YAML document (``dict``) and build the :class:`Mission`."""
    ctx = _Ctx(file)
    if data is None:
        raise ctx.fail("(top level)", "the file is empty, expected a mission mapping")
    top = ctx.mapping(
        data,
        "",
        required=("origin", "fleet", "targets"),
        optional=tuple(k for k in _TOP_KEYS if k not in ("origin", "fleet", "targets")),
    )
    name = ctx.name(top["name"], "name") if "name" in top else default_name
    if "description" in top and not isinstance(top["description"], str):
        raise ctx.fail("description", f"is {_describe(top['description'])}, expected a string")
    origin = _origin(ctx, top["origin"])
    params = _params(ctx, top.get("timing"), top.get("algorithm"))
    hard = _hard(ctx, top.get("hard_threats"))
    soft = _soft(ctx, top.get("soft_threats"))
    wind = _wind(ctx, top.get("wind"))
    uavs = _uavs(ctx, top["fleet"], hard)
    targets = _targets(ctx, top["targets"])
    need = len(targets) * params.coverage_k
    if len(uavs) < need:
        raise ctx.fail(
            "fleet.uavs",
            f"{len(uavs)} UAVs cannot cover {len(targets)} targets with coverage_k "
            f"{params.coverage_k}, expected at least {need} UAVs",
        )
    truth: tuple[TargetTruth, ...] | None = None
    if top.get("truth") is not None:
        truth = _truth(ctx, top["truth"], targets)
    elif include_truth:
        raise ctx.fail("truth", "missing, expected target trajectories (needed by the emulator)")
    return Mission(
        name=name,
        origin=origin,
        uavs=uavs,
        targets=targets,
        hard_threats=hard,
        soft_threats=soft,
        params=params,
        truth=truth if include_truth else None,
        wind=wind,
    )


def load_mission(path: str | Path, include_truth: bool = False) -> Mission:
    """Read, validate and convert a mission YAML file; raise :class:`MissionError` on any mistake.

    With ``include_truth=False`` (the ground station) :attr:`Mission.truth` is ``None``.
    """
    p = Path(path)
    file = str(path)
    data = _read_yaml(p, file)
    return parse_mission(data, file=file, default_name=p.stem, include_truth=include_truth)
