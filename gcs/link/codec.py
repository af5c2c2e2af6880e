"""Pure functions between MAVLink messages and plain data (no sockets).

Everything here speaks MAVLink units and frames: compass angles (clockwise from north), NED,
degrees where the command protocol wants degrees. Conversion to the paper frame (azimuth/heading
counter-clockwise from east, ENU) is the daemon's job (:mod:`gcs.frames`).

ArduPlane GUIDED setpoints (verified against ArduPlane/GCS_Mavlink.cpp and mode_guided.cpp,
``handle_command_int_guided_slew_commands``; these commands are handled in COMMAND_INT only and
only while the vehicle is in GUIDED, else MAV_RESULT_FAILED):

* MAV_CMD_GUIDED_CHANGE_HEADING (43002): param1 HEADING_TYPE (0 course over ground,
  1 heading, 2 cancel), param2 heading in degrees, must be in [0, 360) (else DENIED), param3 is a
  lateral-acceleration limit in m/s^2 that becomes a bank limit atan(param3 / g) (clipped by
  ROLL_LIMIT_DEG). ArduPlane takes ``max(param3, 0.05)``: **0 does not mean "default"**, it
  means a ~0.3 degree bank limit, i.e. the aircraft hardly turns. The builder therefore
  defaults to g * tan(45 deg).
* MAV_CMD_GUIDED_CHANGE_SPEED (43000): param1 SPEED_TYPE_AIRSPEED (only type accepted),
  param2 m/s (outside AIRSPEED_MIN..AIRSPEED_MAX is refused), param3 acceleration m/s^2
  (0: immediately).
* MAV_CMD_GUIDED_CHANGE_ALTITUDE (43001): z = altitude in m in ``frame``; ArduPlane converts the
  frame with ``mavlink_coordinate_frame_to_location_alt_frame``, so MAV_FRAME_GLOBAL (AMSL),
  MAV_FRAME_GLOBAL_RELATIVE_ALT (above home) and MAV_FRAME_GLOBAL_TERRAIN_ALT (and their _INT
  twins) are accepted. We use GLOBAL_RELATIVE_ALT: the mission's ENU z is relative to a local
  origin at home height, and it needs no AMSL datum. z = 0 and z = -1 are DENIED. param3 is the
  climb rate; we send 0 (= maximum, TECS-limited) because since Plane 4.6 a non-zero rate is
  effectively ignored (ArduPilot issue #33846, fix in PR #33847).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.dialect import mavlink as mav_d
from gcs.frames import LocalFrame, paper_to_compass_deg

MAVLinkMessage = Any

FloatArray = NDArray[np.float64]

GRAVITY_MSS = 9.80665
PLANE_MODE_GUIDED = 15
"""ArduPlane custom mode number of GUIDED (PLANE_MODE_GUIDED in ardupilotmega.xml; not in
common.xml, hence defined here)."""

DEFAULT_HEADING_ACCEL_MSS = GRAVITY_MSS * math.tan(math.radians(45.0))
"""Default lateral-acceleration limit for CHANGE_HEADING: a 45 degree bank limit."""

_TWO_PI = 2.0 * math.pi
_TWO_PI_F32 = float(np.float32(_TWO_PI))
_UINT32 = 1 << 32


# --------------------------------------------------------------------------------------------
# validators
# --------------------------------------------------------------------------------------------
def nonfinite_fields(msg: MAVLinkMessage) -> tuple[str, ...]:
    """Names of the ``float``/``double`` fields of ``msg`` holding NaN or +-inf."""
    bad: list[str] = []
    names = getattr(msg, "fieldnames", ())
    types = getattr(msg, "fieldtypes", ())
    for name, ftype in zip(names, types, strict=False):
        if not ftype.startswith(("float", "double")):
            continue
        value = getattr(msg, name, None)
        values = value if isinstance(value, list | tuple) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            bad.append(name)
    return tuple(bad)


def finite(msg: MAVLinkMessage) -> bool:
    """True if no float field of ``msg`` is NaN or infinite."""
    return not nonfinite_fields(msg)


# --------------------------------------------------------------------------------------------
# bearing scans
# --------------------------------------------------------------------------------------------
def wrap_compass_rad(az: ArrayLike) -> FloatArray:
    """Wrap compass angles to [0, 2pi), also after rounding to float32 (the wire type)."""
    a = np.mod(np.asarray(az, dtype=np.float64), _TWO_PI)
    a = np.where(a.astype(np.float32).astype(np.float64) >= _TWO_PI_F32, 0.0, a)
    return np.asarray(a, dtype=np.float64)


def encode_bearing_scan(
    mav: Any,
    time_usec: int,
    scan_seq: int,
    az_compass_rad: ArrayLike,
    el_rad: ArrayLike,
    az_std_rad: ArrayLike,
    el_std_rad: ArrayLike,
) -> list[MAVLinkMessage]:
    """One BEARING_REPORT per detection (an empty scan gives one ``count = 0`` message).

    ``mav`` is the generated codec (``gcs.dialect.MAVLink``) or the module; azimuths are compass
    bearings (clockwise from north) and are wrapped to [0, 2pi). Raises ValueError on unequal
    lengths, more than 255 detections, non-finite values or non-positive sigmas.
    """
    az = wrap_compass_rad(np.atleast_1d(np.asarray(az_compass_rad, dtype=np.float64)))
    el = np.atleast_1d(np.asarray(el_rad, dtype=np.float64))
    saz = np.atleast_1d(np.asarray(az_std_rad, dtype=np.float64))
    sel = np.atleast_1d(np.asarray(el_std_rad, dtype=np.float64))
    n = az.shape[0]
    if not (el.shape[0] == saz.shape[0] == sel.shape[0] == n):
        raise ValueError("azimuth, elevation and sigma arrays must have the same length")
    if n > 255:
        raise ValueError(f"a scan carries at most 255 detections, got {n}")
    for name, arr in (("azimuth", az), ("elevation", el), ("azimuth_std", saz), ("el_std", sel)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"non-finite {name} in scan")
    if np.any(saz <= 0.0) or np.any(sel <= 0.0):
        raise ValueError("standard deviations must be > 0")
    t = int(time_usec)
    if t < 0:
        raise ValueError("time_usec must be >= 0")
    seq = int(scan_seq) % _UINT32
    make = getattr(mav, "bearing_report_encode", None) or mav_d.MAVLink_bearing_report_message
    if n == 0:
        return [make(t, seq, 0, 0, 0.0, 0.0, 0.0, 0.0)]
    return [
        make(t, seq, i, n, float(az[i]), float(el[i]), float(saz[i]), float(sel[i]))
        for i in range(n)
    ]


@dataclass(frozen=True)
class AssembledScan:
    """A BEARING_REPORT scan put back together (MAVLink units: compass azimuth)."""

    sysid: int
    compid: int
    scan_seq: int
    time_usec: int
    count: int  # detections announced by the sender
    azimuth_compass_rad: FloatArray  # (n,) in index order, n <= count
    elevation_rad: FloatArray
    azimuth_std_rad: FloatArray
    elevation_std_rad: FloatArray
    indices: tuple[int, ...]  # detection index of each row
    complete: bool  # every announced detection arrived

    @property
    def n(self) -> int:
        return int(self.azimuth_compass_rad.shape[0])


@dataclass
class _Pending:
    time_usec: int
    count: int
    first_rx_s: float
    rows: dict[int, tuple[float, float, float, float]]


ASSEMBLER_COUNTERS = (
    "complete",  # scans emitted with every detection
    "partial",  # scans emitted with detections missing (timeout, newer scans, flush)
    "empty",  # count = 0 scans (also counted in complete)
    "duplicate",  # a detection index received twice (the first one is kept)
    "late",  # a detection of a scan already emitted without it
    "inconsistent",  # count or time_usec differs from the scan's first message
    "bad_index",  # index >= count
    "non_finite",  # NaN/inf in a detection (dropped; the index counts as received)
    "missing_detections",  # detections never received, summed over partial scans
)


def _seq_age(ref: int, s: int) -> int:
    """How many scans uint32 sequence number ``s`` is behind ``ref`` (negative: ahead)."""
    half = _UINT32 >> 1
    return ((ref - s + half) % _UINT32) - half


@dataclass(frozen=True)
class Offered:
    """What one BEARING_REPORT did in the :class:`ScanAssembler`: the scans it completed or
    evicted, and why it was refused (None: taken): ``duplicate``, ``late`` (its scan already
    went out), ``inconsistent`` (count or time differ from the scan's first report) or
    ``bad_index``."""

    scans: list[AssembledScan]
    refused: str | None


class ScanAssembler:
    """Collect BEARING_REPORTs per source (system id, component id) and scan_seq.

    A scan is emitted as soon as all ``count`` detections arrived. A partial scan is emitted
    (and counted) when it has been open for ``timeout_s``, when more than ``max_open`` newer
    scans of the same source are open, or on :meth:`flush`. Duplicates and late detections are
    ignored and counted in :attr:`counters`. Detections of a scan are returned in index order.
    """

    def __init__(self, timeout_s: float = 1.0, max_open: int = 1, remember: int = 64) -> None:
        if timeout_s <= 0 or max_open < 1:
            raise ValueError("timeout_s must be > 0 and max_open >= 1")
        self.timeout_s = float(timeout_s)
        self.max_open = int(max_open)
        self.remember = int(remember)
        self.counters: dict[str, int] = dict.fromkeys(ASSEMBLER_COUNTERS, 0)
        self._open: dict[tuple[int, int], OrderedDict[int, _Pending]] = {}
        self._done: dict[tuple[int, int], OrderedDict[int, frozenset[int]]] = {}
        # some scan may be open (False: none is, poll has nothing to look at; a hint kept
        # conservative: True after a scan opens, recomputed by poll)
        self._any_open = False

    def forget(self, sysid: int) -> None:
        """Drop every open and remembered scan of system ``sysid`` (it rebooted: its scan_seq
        starts again)."""
        for table in (self._open, self._done):
            for key in [k for k in table if k[0] == sysid]:
                del table[key]

    def add(self, msg: MAVLinkMessage, now_s: float) -> list[AssembledScan]:
        """Feed one BEARING_REPORT received at ``now_s``; return the scans it completes/evicts.

        Messages of other types are ignored (returns []).
        """
        return self.offer(msg, now_s).scans

    def offer(self, msg: MAVLinkMessage, now_s: float) -> Offered:
        """:meth:`add`, also saying why the report was not taken (:class:`Offered`)."""
        if msg.get_msgId() != mav_d.MAVLINK_MSG_ID_BEARING_REPORT:
            return Offered([], None)
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        return self.offer_detection(
            src,
            int(msg.scan_seq),
            int(msg.time_usec),
            int(msg.index),
            int(msg.count),
            (
                float(msg.azimuth),
                float(msg.elevation),
                float(msg.azimuth_std),
                float(msg.elevation_std),
            ),
            now_s,
        )

    def add_detection(
        self,
        src: tuple[int, int],
        seq: int,
        time_usec: int,
        index: int,
        count: int,
        row: tuple[float, float, float, float],
        now_s: float,
    ) -> list[AssembledScan]:
        return self.offer_detection(src, seq, time_usec, index, count, row, now_s).scans

    def offer_detection(
        self,
        src: tuple[int, int],
        seq: int,
        time_usec: int,
        index: int,
        count: int,
        row: tuple[float, float, float, float],
        now_s: float,
    ) -> Offered:
        """:meth:`add_detection`, also returning why the detection was refused."""
        out = self.poll(now_s) if self._any_open else []

        def refused(reason: str) -> Offered:
            self.counters[reason] += 1
            return Offered(out, reason)

        done = self._done.get(src)  # (not setdefault: it would make a dict every report)
        if done is None:
            done = self._done[src] = OrderedDict()
        if seq in done:
            return refused("duplicate" if (count == 0 or index in done[seq]) else "late")
        opened = self._open.get(src)
        if opened is None:
            opened = self._open[src] = OrderedDict()
        pend = opened.get(seq)
        if pend is None:
            if count > 0 and index >= count:
                return refused("bad_index")
            # too many open scans of this source: the oldest ones go out partial; a scan
            # older than all the open ones that would itself be evicted is late
            while len(opened) >= self.max_open:
                oldest = max(opened, key=lambda s: _seq_age(seq, s))
                if _seq_age(seq, oldest) < 0:
                    return refused("late")
                out.append(self._emit(src, oldest))
            pend = _Pending(time_usec, count, now_s, {})
            opened[seq] = pend
            self._any_open = True
        else:
            if count != pend.count or time_usec != pend.time_usec:
                return refused("inconsistent")
            if index in pend.rows:
                return refused("duplicate")
        if count == 0:
            out.append(self._emit(src, seq))
            return Offered(out, None)
        if index >= count:
            return refused("bad_index")
        if not all(math.isfinite(v) for v in row):
            self.counters["non_finite"] += 1
            pend.rows[index] = (math.nan, math.nan, math.nan, math.nan)
        else:
            pend.rows[index] = row
        if len(pend.rows) == count:
            out.append(self._emit(src, seq))
        return Offered(out, None)

    def poll(self, now_s: float) -> list[AssembledScan]:
        """Emit (partial) every scan open for longer than ``timeout_s``."""
        out: list[AssembledScan] = []
        if not self._any_open:
            return out
        for src, opened in self._open.items():
            for seq in [s for s, p in opened.items() if now_s - p.first_rx_s >= self.timeout_s]:
                out.append(self._emit(src, seq))
        self._any_open = any(self._open.values())
        return out

    def flush(self) -> list[AssembledScan]:
        """Emit every open scan now (shutdown)."""
        out: list[AssembledScan] = []
        for src, opened in self._open.items():
            for seq in list(opened):
                out.append(self._emit(src, seq))
        return out

    def pending(self) -> int:
        """Number of scans currently open."""
        return sum(len(o) for o in self._open.values())

    def _emit(self, src: tuple[int, int], seq: int) -> AssembledScan:
        pend = self._open[src].pop(seq)
        rows_of = pend.rows
        idx = sorted(i for i, r in rows_of.items() if math.isfinite(r[0]))
        # the four columns, each its own array (what rows[:, j].copy() of the (n, 4) array gave)
        if idx:
            got = [rows_of[i] for i in idx]
            cols = [np.array(c, dtype=np.float64) for c in zip(*got, strict=True)]
        else:
            cols = [np.empty(0, dtype=np.float64) for _ in range(4)]
        complete = len(pend.rows) == pend.count
        if pend.count == 0:
            self.counters["empty"] += 1
        if complete:
            self.counters["complete"] += 1
        else:
            self.counters["partial"] += 1
            self.counters["missing_detections"] += pend.count - len(pend.rows)
        done = self._done.setdefault(src, OrderedDict())
        done[seq] = frozenset(pend.rows)
        while len(done) > self.remember:
            done.popitem(last=False)
        return AssembledScan(
            sysid=src[0],
            compid=src[1],
            scan_seq=seq,
            time_usec=pend.time_usec,
            count=pend.count,
            azimuth_compass_rad=cols[0],
            elevation_rad=cols[1],
            azimuth_std_rad=cols[2],
            elevation_std_rad=cols[3],
            indices=tuple(idx),
            complete=complete,
        )


# --------------------------------------------------------------------------------------------
# telemetry
# --------------------------------------------------------------------------------------------
class GlobalPosition(NamedTuple):
    """GLOBAL_POSITION_INT in SI units (NED velocities, compass heading)."""

    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    relative_alt_m: float  # above home
    vn_mps: float
    ve_mps: float
    vd_mps: float
    hdg_deg: float  # compass heading [0, 360), NaN if unknown (65535)


def _i16(x: float) -> int:
    return int(max(-32768, min(32767, round(x))))


def encode_global_position_int(
    time_boot_ms: int,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    relative_alt_m: float,
    vn_mps: float,
    ve_mps: float,
    vd_mps: float,
    hdg_deg: float,
) -> MAVLinkMessage:
    """GLOBAL_POSITION_INT in its wire units (the inverse of :func:`decode_global_position_int`):
    lat/lon 1e7 deg, altitudes mm, velocities cm/s (clipped to int16), heading cdeg [0, 36000)
    or 65535 when ``hdg_deg`` is NaN (unknown)."""
    hdg = 65535 if math.isnan(hdg_deg) else int(round(hdg_deg * 100.0)) % 36000
    return mav_d.MAVLink_global_position_int_message(
        int(time_boot_ms),
        int(round(lat_deg * 1e7)),
        int(round(lon_deg * 1e7)),
        int(round(alt_m * 1e3)),
        int(round(relative_alt_m * 1e3)),
        _i16(vn_mps * 100.0),
        _i16(ve_mps * 100.0),
        _i16(vd_mps * 100.0),
        hdg,
    )


def encode_enu_state(
    frame: LocalFrame,
    time_boot_ms: int,
    position_m: ArrayLike,
    heading_rad: float,
    speed_mps: float,
    climb_mps: float = 0.0,
    ground_velocity_mps: tuple[float, float] | None = None,
) -> MAVLinkMessage:
    """GLOBAL_POSITION_INT of a vehicle at local ENU ``position_m`` (m) of ``frame``, flying at
    paper heading ``heading_rad`` (CCW from east) and ``speed_mps`` over the ground, climbing at
    ``climb_mps``: geodetic position, NED velocity and compass heading, as an autopilot sends it.
    ``ground_velocity_mps`` (ENU east, north; in wind) replaces the velocity from heading and
    speed (``hdg`` stays the heading)."""
    x, y, z = (float(c) for c in np.asarray(position_m, float)[:3])
    lat, lon, h = frame.to_geodetic(x, y, z)
    if ground_velocity_mps is None:
        ve, vn = speed_mps * math.cos(heading_rad), speed_mps * math.sin(heading_rad)
    else:
        ve, vn = ground_velocity_mps
    return encode_global_position_int(
        time_boot_ms,
        lat,
        lon,
        h,
        h - frame.origin.alt_m,
        vn,  # north
        ve,  # east
        -climb_mps,  # down
        float(paper_to_compass_deg(heading_rad)),
    )


def decode_global_position_int(msg: MAVLinkMessage) -> GlobalPosition:
    hdg = int(msg.hdg)
    return GlobalPosition(
        time_boot_ms=int(msg.time_boot_ms),
        lat_deg=msg.lat * 1e-7,
        lon_deg=msg.lon * 1e-7,
        alt_m=msg.alt * 1e-3,
        relative_alt_m=msg.relative_alt * 1e-3,
        vn_mps=msg.vx * 1e-2,
        ve_mps=msg.vy * 1e-2,
        vd_mps=msg.vz * 1e-2,
        hdg_deg=math.nan if hdg == 65535 else hdg * 1e-2,
    )


# --------------------------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------------------------
def _check_finite(**values: float) -> None:
    for k, v in values.items():
        if not math.isfinite(v):
            raise ValueError(f"{k} must be finite, got {v}")


def command_int(
    target_system: int,
    target_component: int,
    command: int,
    frame: int = mav_d.MAV_FRAME_GLOBAL,
    params: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
    x: int = 0,
    y: int = 0,
    z: float = 0.0,
) -> MAVLinkMessage:
    """A COMMAND_INT (current = autocontinue = 0, as the command protocol requires)."""
    p = [float(v) for v in params] + [0.0] * (4 - len(params))
    return mav_d.MAVLink_command_int_message(
        target_system, target_component, frame, command, 0, 0, p[0], p[1], p[2], p[3], x, y, z
    )


def command_long(
    target_system: int,
    target_component: int,
    command: int,
    params: Sequence[float] = (),
    confirmation: int = 0,
) -> MAVLinkMessage:
    """A COMMAND_LONG with up to 7 params (missing ones are 0)."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    return mav_d.MAVLink_command_long_message(
        target_system, target_component, command, confirmation, *p[:7]
    )


def wrap_heading_deg(h: float) -> float:
    """Wrap to [0, 360), also after rounding to float32 (ArduPlane denies 360.0)."""
    w = math.fmod(h, 360.0)
    if w < 0.0:
        w += 360.0
    if float(np.float32(w)) >= 360.0:
        w = 0.0
    return w


def cmd_change_heading(
    target_system: int,
    target_component: int,
    heading_deg: float,
    accel_limit_mss: float = DEFAULT_HEADING_ACCEL_MSS,
    heading_type: int = mav_d.HEADING_TYPE_HEADING,
) -> MAVLinkMessage:
    """MAV_CMD_GUIDED_CHANGE_HEADING: compass heading in degrees (wrapped to [0, 360)).

    ``accel_limit_mss``: lateral acceleration limit (bank limit atan(a/g)); see module docs:
    ArduPlane treats values below 0.05 as 0.05, so never send 0 expecting a default.
    """
    _check_finite(heading_deg=heading_deg, accel_limit_mss=accel_limit_mss)
    if accel_limit_mss <= 0.0:
        raise ValueError("accel_limit_mss must be > 0 (0 would mean a ~0.3 deg bank limit)")
    return command_int(
        target_system,
        target_component,
        mav_d.MAV_CMD_GUIDED_CHANGE_HEADING,
        params=(heading_type, wrap_heading_deg(heading_deg), accel_limit_mss, 0.0),
    )


def cmd_change_speed(
    target_system: int,
    target_component: int,
    airspeed_mps: float,
    accel_mss: float = 0.0,
) -> MAVLinkMessage:
    """MAV_CMD_GUIDED_CHANGE_SPEED, SPEED_TYPE_AIRSPEED (accel 0: change immediately)."""
    _check_finite(airspeed_mps=airspeed_mps, accel_mss=accel_mss)
    if airspeed_mps <= 0.0 or accel_mss < 0.0:
        raise ValueError("airspeed must be > 0 and accel >= 0")
    return command_int(
        target_system,
        target_component,
        mav_d.MAV_CMD_GUIDED_CHANGE_SPEED,
        params=(mav_d.SPEED_TYPE_AIRSPEED, airspeed_mps, accel_mss, 0.0),
    )


def cmd_change_altitude(
    target_system: int,
    target_component: int,
    altitude_m: float,
    frame: int = mav_d.MAV_FRAME_GLOBAL_RELATIVE_ALT,
) -> MAVLinkMessage:
    """MAV_CMD_GUIDED_CHANGE_ALTITUDE to ``altitude_m`` in ``frame`` (default: above home).

    param3 (rate) is 0 = maximum rate: a non-zero rate is mishandled by Plane >= 4.6
    (ArduPilot issue #33846). ArduPlane denies z = 0 and z = -1.
    """
    _check_finite(altitude_m=altitude_m)
    accepted = (
        mav_d.MAV_FRAME_GLOBAL,
        mav_d.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mav_d.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mav_d.MAV_FRAME_GLOBAL_INT,
        mav_d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mav_d.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    )
    if frame not in accepted:
        raise ValueError(f"ArduPlane denies CHANGE_ALTITUDE in frame {frame}")
    if float(np.float32(altitude_m)) in (0.0, -1.0):
        raise ValueError("ArduPlane denies CHANGE_ALTITUDE to exactly 0 m or -1 m")
    return command_int(
        target_system,
        target_component,
        mav_d.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
        frame=frame,
        params=(0.0, 0.0, 0.0, 0.0),
        z=altitude_m,
    )


def cmd_set_mode(
    target_system: int, target_component: int, custom_mode: int = PLANE_MODE_GUIDED
) -> MAVLinkMessage:
    """MAV_CMD_DO_SET_MODE with a custom (ArduPilot) mode number; default ArduPlane GUIDED."""
    return command_long(
        target_system,
        target_component,
        mav_d.MAV_CMD_DO_SET_MODE,
        (mav_d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode),
    )


def cmd_request_message(
    target_system: int, target_component: int, message_id: int, *index_params: float
) -> MAVLinkMessage:
    """MAV_CMD_REQUEST_MESSAGE: ask for one instance of ``message_id`` (params 2.. optional)."""
    return command_long(
        target_system,
        target_component,
        mav_d.MAV_CMD_REQUEST_MESSAGE,
        (message_id, *index_params),
    )


def cmd_set_message_interval(
    target_system: int, target_component: int, message_id: int, interval_s: float
) -> MAVLinkMessage:
    """MAV_CMD_SET_MESSAGE_INTERVAL: stream ``message_id`` every ``interval_s`` (<0 stops)."""
    _check_finite(interval_s=interval_s)
    interval_us = -1.0 if interval_s < 0 else interval_s * 1e6
    return command_long(
        target_system,
        target_component,
        mav_d.MAV_CMD_SET_MESSAGE_INTERVAL,
        (message_id, interval_us),
    )


def gcs_heartbeat() -> MAVLinkMessage:
    """HEARTBEAT of a ground station (ArduPilot's GCS failsafe listens for it)."""
    return mav_d.MAVLink_heartbeat_message(
        mav_d.MAV_TYPE_GCS, mav_d.MAV_AUTOPILOT_INVALID, 0, 0, mav_d.MAV_STATE_ACTIVE, 3
    )


__all__ = [
    "ASSEMBLER_COUNTERS",
    "DEFAULT_HEADING_ACCEL_MSS",
    "PLANE_MODE_GUIDED",
    "AssembledScan",
    "GlobalPosition",
    "ScanAssembler",
    "cmd_change_altitude",
    "cmd_change_heading",
    "cmd_change_speed",
    "cmd_request_message",
    "cmd_set_message_interval",
    "cmd_set_mode",
    "command_int",
    "command_long",
    "decode_global_position_int",
    "encode_bearing_scan",
    "finite",
    "gcs_heartbeat",
    "nonfinite_fields",
    "wrap_compass_rad",
    "wrap_heading_deg",
]
