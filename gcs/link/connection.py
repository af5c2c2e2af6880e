"""MAVLink transport with the standoff dialect: :func:`open_link` and :class:`Link`.

The dialect pitfall, and how it is handled
------------------------------------------
pymavlink's ``mavutil`` decodes with a *global* stock dialect (``MAVLINK_DIALECT``, default
``all``). A connection starts with the MAVLink 1 build of it unless ``MAVLINK20`` is set when
mavutil is imported, and on the first MAVLink 2 frame ``mavfile.auto_mavlink_version`` sets
``MAVLINK20``, calls ``set_dialect()`` and *replaces* ``conn.mav`` with a fresh stock codec, so a
codec installed by the user is silently dropped and BEARING_REPORT arrives as ``UNKNOWN_1001000``.
``mavlink_connection(dialect=...)`` / ``set_dialect(name)`` cannot help either: they only import
``pymavlink.dialects.v20.<name>`` (or try to generate it into pymavlink's own package folder).

So this module

1. sets ``os.environ["MAVLINK20"] = "1"`` before it imports mavutil (the stock codec is then the
   v2 one, and no version switch is pending);
2. installs the generated :class:`gcs.dialect.MAVLink` on every connection it opens
   (:func:`install_dialect`) and marks the connection as already switched
   (``first_byte = False``, ``WIRE_PROTOCOL_VERSION = "2.0"``), so that even a caller who uses
   ``conn.recv_match()`` keeps our codec;
3. does not use ``mavfile.recv_msg`` at all: :meth:`Link.recv` reads the socket itself, feeds the
   bytes to our codec and counts bad frames instead of raising.

Fleet routing (udpin)
---------------------
A ground station listening on ``udpin:`` hears N vehicles on one socket. mavutil's ``write``
sends every frame to every address that ever spoke (or, in older versions, only to the last one).
:class:`Link` keeps ``component_peers``: (system, component) -> last source address of a frame
from that component. One system may speak from several sockets (an autopilot, component 1, and a
bearing sensor, component 191, each with its own link), so routing is by component: a message with
a non-zero ``target_system`` goes with ``sendto`` to its ``target_component``'s address; a target
component of 0 or one never heard goes to the system's autopilot (component 1) if known, else to
the system's last address (``peers``: system id -> that address). It is counted as ``no_route`` and
dropped if the system never spoke; broadcasts (``target_system == 0`` or messages without a
target) go to every known address once, or, with :attr:`Link.broadcast_filter` (the daemon: the
discovered vehicles), once to the default address (the autopilot) of each system it accepts.

Per-sender state is bounded and expires: a route is recorded only for a frame that passed CRC
and, on a signed link, the signature (the codec refuses everything else before it is returned),
only for a system :attr:`Link.allowed_systems` accepts (the daemon: the mission's), at most
:data:`MAX_COMPONENTS_PER_SYSTEM` components per system and :data:`MAX_ROUTES` in all (the least
recently heard goes first; a system's autopilot is not pushed out by its other components), and
a route not heard for :data:`ROUTE_TTL_S` is dropped. mavutil's
own per-address client table is not fed at all (nothing here sends through ``conn.write`` on a
listening socket).

Emulated vehicles
-----------------
Each emulated vehicle should open its own ``udpout:`` Link with its own ``source_system``: it
gets its own socket (so its own source port, which is what the GCS routes commands to), its own
sequence numbers, and it behaves like one ArduPilot instance. :meth:`Link.send_as` exists for the
rarer case of several systems/components sharing one socket (e.g. a camera component next to
the autopilot): it packs with the given ids and keeps a separate sequence counter per
(system, component). Note that the GCS then routes all those system ids to that one address.

tlog
----
:meth:`Link.write_tlog` appends every frame received that decoded (CRC checked and, on a
signed link, signature checked; frames of unknown ids are not logged: their CRC cannot be
checked) and every frame sent, each as an 8-byte big-endian microsecond UNIX timestamp (low 2
bits = 0: link 0, mavutil's convention) followed by the raw frame. With ``max_bytes`` the file
is rotated by size: ``flight.tlog`` becomes ``flight.1.tlog`` (the older ones move up to
``flight.N.tlog``, at most ``keep`` kept) and a new one is started. :func:`open_tlog` reads one
back through mavutil with the dialect installed.

Signing: see :mod:`gcs.link.signing` for the wall-clock timestamp, its state file
(``Signing.state_path``) and the restart handshake (``stale_stream`` and ``challenges`` count it).
"""

from __future__ import annotations

import errno
import logging
import math
import os
import select
import socket
import struct
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

os.environ["MAVLINK20"] = "1"  # must precede the mavutil import: see the module docstring

from pymavlink import mavutil  # noqa: E402

from gcs.dialect import mavlink as dialect  # noqa: E402
from gcs.link.fast_decode import decode_v2  # noqa: E402
from gcs.link.foreign import is_public, unknown_msg_id  # noqa: E402
from gcs.link.frame_pack import pack_frame  # noqa: E402
from gcs.link.ground_clock import GroundClock  # noqa: E402
from gcs.link.ports import claim_udp_port, keep_udp_port  # noqa: E402
from gcs.link.signing import ChallengeLimiter, SigningMAVLink, TimestampStore  # noqa: E402

log = logging.getLogger(__name__)

MAVLinkMessage = Any  # generated message classes are untyped for mypy (module excluded)
Address = tuple[str, int]

MAX_ROUTES = 1024  # (system, component) routes kept in all
MAX_COMPONENTS_PER_SYSTEM = 16  # routes kept per system
ROUTE_TTL_S = 600.0  # a route not heard for this long (monotonic s) is dropped

_AUTOPILOT_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
_UDP_MAX = 65535
UDP_RECEIVE_BUFFER_BYTES = 8 * 1024 * 1024  # requested SO_RCVBUF of a udpin socket
_TCP_CHUNK = 65536
_MAX_READS_PER_RECV = 4096  # bound one recv() call under a flood
# the kernel's receive time of each datagram (Linux SO_TIMESTAMPNS: a struct timespec of
# CLOCK_REALTIME in the ancillary data), see Link.enable_rx_stamps
SO_TIMESTAMPNS = int(getattr(socket, "SO_TIMESTAMPNS", 35))
_TIMESPEC = struct.Struct("@qq")
_ANC_BYTES = socket.CMSG_SPACE(_TIMESPEC.size) if hasattr(socket, "CMSG_SPACE") else 0

COUNTER_NAMES = (
    "rx_frames",  # decoded messages returned by recv()
    "tx_frames",  # frames written
    "bad_crc",  # CRC mismatch (includes frames of a known id with a different CRC extra)
    "bad_signature",  # signing enabled and the signature invalid (forged, replayed, stale)
    "unsigned",  # signing required and the frame carries no signature
    "malformed",  # bad prefix, bad length, bad flags, truncated frame, undecodable payload
    "unknown_id",  # well-formed frame of a message id in no public dialect
    "ignored",  # well-formed frame of another public dialect's message (gcs.link.foreign)
    "no_route",  # send to a system id that never spoke (udpin)
    "io_error",  # socket errors swallowed by recv()/send()
    "stale_stream",  # genuinely signed, but a new stream too old to take (also bad_signature)
    "challenges",  # signed TIMESYNC answers to stale streams (the restart handshake)
    "routes_evicted",  # routes dropped: expired, or over the bounds
    "tlog_rotations",  # flight.tlog files rotated by size
)


@dataclass(frozen=True)
class Signing:
    """MAVLink 2 signing configuration (applied to incoming and outgoing frames).

    ``secret_key`` is the 32-byte key; ``allow_unsigned`` accepts unsigned incoming frames
    (they are still counted by the codec's ``signing.unsigned_count``); ``state_path`` is a small
    file where the outgoing timestamp is reserved ahead of use, so that a restarted process never
    signs with a timestamp it already used (None: the wall clock is the only floor).
    """

    secret_key: bytes
    link_id: int = 0
    sign_outgoing: bool = True
    allow_unsigned: bool = False
    state_path: str | None = None


def install_dialect(
    conn: Any, source_system: int = 255, source_component: int = 0
) -> SigningMAVLink:
    """Put a standoff-dialect codec on a mavutil connection and stop mavutil replacing it."""
    mav = SigningMAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    mav.robust_parsing = True
    conn.mav = mav
    conn.robust_parsing = True
    conn.first_byte = False  # no auto_mavlink_version(): it would swap in the stock codec
    conn.WIRE_PROTOCOL_VERSION = dialect.WIRE_PROTOCOL_VERSION
    return mav


def _apply_signing(mav: Any, signing: Signing | None) -> None:
    if signing is None:
        return
    if len(signing.secret_key) != 32:
        raise ValueError("MAVLink signing key must be 32 bytes")
    mav.signing.secret_key = signing.secret_key
    mav.signing.link_id = signing.link_id
    mav.signing.sign_outgoing = signing.sign_outgoing
    # signing timestamp: 10 us units since 2015-01-01 00:00 UTC, following the wall clock
    store = None if signing.state_path is None else TimestampStore.shared(signing.state_path)
    mav.start_clock(store)
    if signing.allow_unsigned:
        mav.signing.allow_unsigned_callback = lambda _mav, _msgid: True


def _reset_parser(mav: Any) -> bytes:
    """Drop the codec's partial-frame buffer; return the bytes dropped."""
    left = bytes(mav.buf[mav.buf_index :])
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = dialect.HEADER_LEN_V1 + 2
    return left


def _classify_bad(reason: str) -> str:
    r = reason.lower()
    if "crc" in r:
        return "bad_crc"
    if "unsigned" in r:
        return "unsigned"
    if "signature" in r:
        return "bad_signature"
    return "malformed"


def _tlog_stamp(clock: GroundClock | None = None) -> bytes:
    us = int(time.time() * 1.0e6) if clock is None else clock.stamp_us()
    return struct.pack(">Q", us & ~3)


class Link:
    """One MAVLink endpoint (socket) speaking the standoff dialect; see :func:`open_link`."""

    def __init__(self, conn: Any, url: str, signing: Signing | None = None) -> None:
        self.url = url
        self.conn = conn
        self.mav = install_dialect(conn, conn.source_system, conn.source_component)
        self._signing = signing
        _apply_signing(self.mav, signing)
        self.is_udp = isinstance(conn, mavutil.mavudp)
        self.is_udp_server = self.is_udp and bool(conn.udp_server)
        self.peers: dict[int, Address] = {}
        self.component_peers: OrderedDict[tuple[int, int], Address] = OrderedDict()
        self._route_heard: dict[tuple[int, int], float] = {}  # monotonic s of the last frame
        self._components: dict[int, dict[int, Address]] = {}  # system -> component -> address
        self._next_expiry = 0.0
        # routes only for these systems (None: any); the daemon sets the mission's
        self.allowed_systems: frozenset[int] | None = None
        # broadcasts only to systems this accepts (None: every route); the daemon: discovered
        self.broadcast_filter: Callable[[int], bool] | None = None
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
        # datagrams: whole v2 frames decoded without parse_char (the same result, see feed)
        self.fast_datagrams = True
        self._packers: dict[tuple[int, int], Any] = {}
        self._tlog: IO[bytes] | None = None
        self._tlog_path: Path | None = None
        self._tlog_bytes = 0
        self.tlog_max_bytes: int | None = None
        self.tlog_keep = 10
        self._challenges = ChallengeLimiter()
        self._closed = False
        # the ground clock (gcs.link.ground_clock): ticked by recv() once the socket is ready,
        # its held time stamps the tlog (None: each frame stamped with the wall clock)
        self.clock: GroundClock | None = None
        self._rx_stamps = False
        self._realtime_offset = 0.0  # time.time() - perf_counter() at the last recv (s)
        # the kernel's receive time of the last datagram the last recv() read, on the ground
        # clock's base (perf_counter s; NaN: none read, or no stamps), see enable_rx_stamps
        self.last_rx_kernel = float("nan")

    # -- identity -------------------------------------------------------------------------
    @property
    def source_system(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def source_component(self) -> int:
        return int(self.mav.srcComponent)

    def fileno(self) -> int:
        """File descriptor to select()/poll() on (the UDP or TCP socket)."""
        port = getattr(self.conn, "port", None)
        if port is not None:
            return int(port.fileno())
        return int(self.conn.fd)

    # -- logging --------------------------------------------------------------------------
    def write_tlog(
        self, path: str | Path | None, max_bytes: int | None = None, keep: int = 10
    ) -> None:
        """Append every frame in and out to ``path`` (pymavlink tlog format); None stops.

        With ``max_bytes`` the file is rotated when it would grow past it (see module docs),
        keeping ``keep`` rotated files.
        """
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        self._tlog_path = None
        if path is not None:
            self._tlog_path = Path(path)
            self.tlog_max_bytes = max_bytes
            self.tlog_keep = max(1, int(keep))
            self._tlog = open(path, "ab")  # noqa: SIM115 - lives as long as the link
            self._tlog_bytes = self._tlog.tell()

    def _log(self, frame: bytes) -> None:
        if self._tlog is None:
            return
        rec = _tlog_stamp(self.clock) + frame
        if (
            self.tlog_max_bytes is not None
            and self._tlog_bytes > 0
            and self._tlog_bytes + len(rec) > self.tlog_max_bytes
        ):
            self._rotate_tlog()
            if self._tlog is None:
                return
        self._tlog.write(rec)
        self._tlog_bytes += len(rec)

    def _rotate_tlog(self) -> None:
        """flight.tlog -> flight.1.tlog (older ones up one, at most ``tlog_keep``), new file."""
        path = self._tlog_path
        assert path is not None and self._tlog is not None
        self._tlog.close()
        self._tlog = None

        def numbered(i: int) -> Path:
            return path.with_name(f"{path.stem}.{i}{path.suffix}")

        try:
            numbered(self.tlog_keep).unlink(missing_ok=True)
            for i in range(self.tlog_keep - 1, 0, -1):
                if numbered(i).exists():
                    os.replace(numbered(i), numbered(i + 1))
            os.replace(path, numbered(1))
        except OSError as exc:
            log.warning("tlog %s not rotated: %r", path, exc)
        self.counters["tlog_rotations"] += 1
        try:
            self._tlog = open(path, "ab")  # noqa: SIM115 - lives as long as the link
            self._tlog_bytes = self._tlog.tell()
        except OSError as exc:
            log.error("tlog %s not reopened: %r", path, exc)
            self._tlog_path = None

    # -- receive --------------------------------------------------------------------------
    def enable_rx_stamps(self) -> bool:
        """Have the kernel stamp each datagram's arrival (Linux ``SO_TIMESTAMPNS``) so that
        :attr:`last_rx_kernel` says when the last datagram a :meth:`recv` read had arrived (with
        one datagram a turn: that one; a fleet's burst ends with its scans). Returns whether it
        is on (a listening UDP socket on a system that has it)."""
        if not (self.is_udp and _ANC_BYTES and hasattr(self.conn.port, "recvmsg")):
            return False
        try:
            self.conn.port.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        except OSError:
            return False
        self._rx_stamps = True
        return True

    def _recv_stamped(self) -> tuple[bytes, Any]:
        """One datagram by ``recvmsg``; notes its kernel receive time (ground-clock base)."""
        data, anc, _flags, addr = self.conn.port.recvmsg(_UDP_MAX, _ANC_BYTES)
        for level, kind, raw in anc:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                sec, ns = _TIMESPEC.unpack_from(raw)
                # CLOCK_REALTIME -> the ground clock's perf_counter (offset read once a recv)
                self.last_rx_kernel = sec + ns * 1e-9 - self._realtime_offset
        return data, addr

    def feed(self, data: bytes, addr: tuple[str, int] | None = None) -> list[MAVLinkMessage]:
        """Parse ``data`` as one datagram (UDP) or stream chunk (TCP); never raises.

        Returns the decoded messages of the dialect; bad frames and unknown ids are counted in
        :attr:`counters` and not returned. For datagram links a frame cannot span datagrams, so
        a partial frame left at the end is counted as malformed and the parser resynchronises
        on the byte after its start marker (frames after a bogus marker are not lost).
        The whole MAVLink 2 frames at a datagram's start are decoded without ``parse_char``
        (:meth:`_whole_frames`; :attr:`fast_datagrams` False: all through it), the same
        messages and counters.
        """
        out: list[MAVLinkMessage] = []
        pending = data if type(data) is bytes else bytes(data)
        if self.is_udp and self.fast_datagrams and not self.mav.buf and self.mav.callback is None:
            pending = self._whole_frames(pending, addr, out)
            if not pending:
                return out
        while True:
            self._parse_into(pending, addr, out)
            if not self.is_udp:
                return out  # stream: a partial frame completes with the next chunk
            left = _reset_parser(self.mav)
            if not left:
                return out
            self.counters["malformed"] += 1
            pending = left[1:]
            if not pending:
                return out

    def _whole_frames(
        self, data: bytes, addr: tuple[str, int] | None, out: list[MAVLinkMessage]
    ) -> bytes:
        """Decode the whole MAVLink 2 frames at the start of datagram ``data`` straight through
        the codec's ``decode`` (CRC, signature and all, as ``parse_char`` would decode them,
        without its byte-buffer bookkeeping); returns the bytes from the first one that is not
        a whole v2 frame with known flags on (for ``parse_char``: v1 frames, junk, a truncated
        frame)."""
        mav = self.mav
        i, n = 0, len(data)
        while n - i >= 12 and data[i] == 0xFD:  # a v2 frame is at least 12 bytes
            incompat = data[i + 2]
            if incompat & ~dialect.MAVLINK_IFLAG_SIGNED:
                break  # parse_char reports the bad flags
            end = i + data[i + 1] + 12 + (13 if incompat & dialect.MAVLINK_IFLAG_SIGNED else 0)
            if end > n:
                break
            mbuf = bytearray(data) if i == 0 and end == n else bytearray(data[i:end])
            i = end
            mav.total_bytes_received += len(mbuf)
            try:
                msg = decode_v2(mav, mbuf)  # struct straight into the message (fast_decode)
                if msg is None:
                    msg = mav.decode(mbuf)  # the codec: unknown ids, refusals, the rare cases
                else:  # a good frame of a known id: _accept's last steps
                    mav.total_packets_received += 1
                    if self._tlog is not None:
                        self._log(bytes(mbuf))
                    if addr is not None:
                        hdr = msg._header
                        self._route(hdr.srcSystem, hdr.srcComponent, addr)
                    self.counters["rx_frames"] += 1
                    out.append(msg)
                    continue
            except dialect.MAVError as reason:
                msg = dialect.MAVLink_bad_data(mbuf, reason.message)
                mav.total_receive_errors += 1
            except Exception:  # as _parse_into: never let a frame kill us
                self.counters["malformed"] += 1
                return b""
            mav.total_packets_received += 1
            self._accept(msg, addr, out)
        return data[i:]

    def _parse_into(
        self, data: bytes, addr: tuple[str, int] | None, out: list[MAVLinkMessage]
    ) -> None:
        chunk: bytes = data
        while True:
            try:
                msg = self.mav.parse_char(chunk)
            except Exception:  # robust_parsing should prevent this; never let a frame kill us
                self.counters["malformed"] += 1
                _reset_parser(self.mav)
                return
            chunk = b""
            if msg is None:
                return
            self._accept(msg, addr, out)

    def _accept(
        self, msg: MAVLinkMessage, addr: tuple[str, int] | None, out: list[MAVLinkMessage]
    ) -> None:
        msg_id = msg.get_msgId()
        if msg_id == dialect.MAVLINK_MSG_ID_BAD_DATA:
            self.counters[_classify_bad(str(getattr(msg, "reason", "")))] += 1
            stale = getattr(self.mav, "last_stale", None)
            if stale is not None:
                self.mav.last_stale = None
                self.counters["stale_stream"] += 1
                self._challenge(addr)
            return
        if msg_id == dialect.MAVLINK_MSG_ID_UNKNOWN:
            # no CRC extra, so no CRC check: never logged, never routed (signed links have
            # checked its signature in the codec already); another public dialect's: not rejected
            real = unknown_msg_id(str(msg.get_type()))
            self.counters["ignored" if real is not None and is_public(real) else "unknown_id"] += 1
            return
        if self._tlog is not None:
            self._log(bytes(msg.get_msgbuf()))
        if addr is not None:
            self._route(int(msg.get_srcSystem()), int(msg.get_srcComponent()), addr)
        self.counters["rx_frames"] += 1
        out.append(msg)

    # -- routes ---------------------------------------------------------------------------
    def _route(self, sysid: int, compid: int, addr: Address) -> None:
        if self.allowed_systems is not None and sysid not in self.allowed_systems:
            return
        now = time.monotonic()
        key = (sysid, compid)
        if self.component_peers.get(key) == addr:  # a known route again: what changes of it
            self.component_peers.move_to_end(key)
            self._route_heard[key] = now
            if compid == _AUTOPILOT_COMPID or _AUTOPILOT_COMPID not in self._components[sysid]:
                self.peers[sysid] = addr
            if now >= self._next_expiry:
                self.expire_routes(now)
            return
        comps = self._components.setdefault(sysid, {})
        if key in self.component_peers:
            self.component_peers.move_to_end(key)
        elif len(comps) >= MAX_COMPONENTS_PER_SYSTEM:
            # the least recently heard goes, never the autopilot for another component
            others = [c for c in comps if c != _AUTOPILOT_COMPID] or list(comps)
            oldest = min(others, key=lambda c: self._route_heard.get((sysid, c), 0.0))
            self._drop_route((sysid, oldest))
            comps = self._components.setdefault(sysid, {})
        self.component_peers[key] = addr
        self._route_heard[key] = now
        comps[compid] = addr
        # a system's default route is its autopilot; other components only until it speaks
        if compid == _AUTOPILOT_COMPID or _AUTOPILOT_COMPID not in comps:
            self.peers[sysid] = addr
        while len(self.component_peers) > MAX_ROUTES:
            self._drop_route(next(iter(self.component_peers)))
        if now >= self._next_expiry:
            self.expire_routes(now)

    def expire_routes(self, now: float | None = None) -> int:
        """Drop the routes not heard for :data:`ROUTE_TTL_S`; returns how many went."""
        now = time.monotonic() if now is None else now
        self._next_expiry = now + 1.0
        old = [k for k in self.component_peers if now - self._route_heard.get(k, now) > ROUTE_TTL_S]
        for k in old:
            self._drop_route(k)
        return len(old)

    def _drop_route(self, key: tuple[int, int]) -> None:
        sysid, compid = key
        self.component_peers.pop(key, None)
        self._route_heard.pop(key, None)
        self.counters["routes_evicted"] += 1
        comps = self._components.get(sysid)
        if comps is None:
            return
        comps.pop(compid, None)
        if not comps:
            del self._components[sysid]
            self.peers.pop(sysid, None)
        elif _AUTOPILOT_COMPID in comps:
            self.peers[sysid] = comps[_AUTOPILOT_COMPID]
        else:
            newest = max(comps, key=lambda c: self._route_heard.get((sysid, c), 0.0))
            self.peers[sysid] = comps[newest]

    # -- restart handshake ----------------------------------------------------------------
    def _challenge(self, addr: Address | None) -> None:
        """Answer a genuine but stale stream with one signed TIMESYNC request (rate-limited):
        the peer moves its signing timestamp up to ours, and its next frames are fresh."""
        if self._closed or self.mav.signing.secret_key is None:
            return
        if self.is_udp_server and addr is None:
            return
        if not self._challenges.allow(addr, time.monotonic()):
            return
        ts1 = time.time_ns() if self.clock is None else int(round(self.clock.now() * 1e9))
        msg = dialect.MAVLink_timesync_message(0, ts1)
        self.mav.stamp_outgoing()
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        try:
            if self.is_udp_server:
                assert addr is not None
                self.conn.port.sendto(buf, addr)
            else:
                self.conn.write(buf)
        except OSError:
            self.counters["io_error"] += 1
            return
        self.counters["challenges"] += 1
        self.counters["tx_frames"] += 1
        self._log(buf)

    def recv(self, timeout_s: float = 0.0, max_reads: int | None = None) -> list[MAVLinkMessage]:
        """Wait up to ``timeout_s`` for data, then read everything available (at most
        ``max_reads`` datagrams or stream chunks; None: all, up to a flood bound) and decode it.

        Returns the decoded messages (possibly empty); never raises on bad input or socket
        errors (counted).
        """
        out: list[MAVLinkMessage] = []
        self.last_rx_kernel = math.nan
        if self._rx_stamps:  # CLOCK_REALTIME minus perf_counter, read together once a call
            self._realtime_offset = time.time() - time.perf_counter()
        if self._closed:
            return out
        ready: list[Any] = [True]
        if timeout_s > 0.0:
            try:
                ready, _, _ = select.select([self.fileno()], [], [], timeout_s)
            except (OSError, ValueError):
                self.counters["io_error"] += 1
                ready = []
        if self.clock is not None:
            self.clock.tick()  # one ground time for the whole batch and this turn's sends
        if not ready:
            return out
        reads = (
            _MAX_READS_PER_RECV
            if max_reads is None
            else max(1, min(max_reads, _MAX_READS_PER_RECV))
        )
        for _ in range(reads):
            got = self._read_once(out)
            if not got:
                break
        return out

    def _read_once(self, out: list[MAVLinkMessage]) -> bool:
        if self.is_udp:
            try:
                if self._rx_stamps:
                    data, addr = self._recv_stamped()
                else:
                    data, addr = self.conn.port.recvfrom(_UDP_MAX)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError as e:
                if e.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    self.counters["io_error"] += 1
                return False
            # (mavutil's per-address client table is not fed: unbounded, and unused here)
            out.extend(self.feed(data, addr))
            return True
        try:
            data = self.conn.recv(_TCP_CHUNK)
        except OSError:
            self.counters["io_error"] += 1
            return False
        if not data:
            return False
        out.extend(self.feed(bytes(data) if not isinstance(data, str) else data.encode()))
        return True

    def messages(self, timeout_s: float) -> Iterator[MAVLinkMessage]:
        """Yield messages until ``timeout_s`` has passed (convenience for tools and tests)."""
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            yield from self.recv(min(left, 0.05))

    # -- send -----------------------------------------------------------------------------
    def send(self, msg: MAVLinkMessage) -> bool:
        """Pack ``msg`` with this link's source ids and send it; False if it could not go out."""
        return self._send_with(self.mav, msg)

    def send_to(self, msg: MAVLinkMessage, target_system: int) -> bool:
        """Send ``msg`` (a message without target fields, e.g. a TIMESYNC answer) to system
        ``target_system`` only, as a message addressed to it would go."""
        return self._send_with(self.mav, msg, int(target_system))

    def send_batch(self, msgs: list[MAVLinkMessage]) -> list[bool]:
        """Send ``msgs`` (each addressed to a system, e.g. one vehicle's setpoint commands) as
        :meth:`send` would, each packed in turn (its own sequence number, signature and tlog
        record), but the frames for one address go out in one datagram, in order (MAVLink over
        UDP is a byte stream cut into datagrams: a receiver parses every frame of one). Returns
        whether each went out. On a link that is not a listening UDP socket: :meth:`send`."""
        if not self.is_udp_server:
            return [self.send(m) for m in msgs]
        ok = [False] * len(msgs)
        if self._closed:
            return ok
        by_addr: dict[Address, list[tuple[int, bytes]]] = {}
        mav = self.mav
        for i, msg in enumerate(msgs):
            buf = self._pack(mav, msg)
            target = int(getattr(msg, "target_system", 0) or 0)
            addr = self._address(target, int(getattr(msg, "target_component", 0) or 0))
            if addr is None:
                self.counters["no_route"] += 1
                continue
            frames_to = by_addr.get(addr)
            if frames_to is None:
                by_addr[addr] = [(i, buf)]
            else:
                frames_to.append((i, buf))
        sendto = self.conn.port.sendto
        logging_on = self._tlog is not None
        for addr, frames in by_addr.items():
            try:
                sendto(frames[0][1] if len(frames) == 1 else b"".join(b for _, b in frames), addr)
            except OSError:
                self.counters["io_error"] += 1
                continue
            for i, buf in frames:
                ok[i] = True
                if logging_on:
                    self._log(buf)
            self.counters["tx_frames"] += len(frames)
        return ok

    def _pack(self, packer: Any, msg: MAVLinkMessage) -> bytes:
        """``msg`` as a frame from ``packer``'s ids (signed on a signing link); the packer's
        sequence number moves on."""
        if self.mav.signing.sign_outgoing and self.mav.signing.secret_key is not None:
            self.mav.stamp_outgoing()  # follows the wall clock (shared by every packer)
        buf = pack_frame(msg, packer)  # the same bytes, without pymavlink's objects
        if buf is None:
            buf = bytes(msg.pack(packer))
        packer.seq = (packer.seq + 1) % 256
        packer.total_packets_sent += 1
        packer.total_bytes_sent += len(buf)
        return buf

    def _address(self, target_system: int, target_component: int) -> Address | None:
        """Where a frame for (``target_system``, ``target_component``) goes on a listening
        socket (see the module docs; None: the system never spoke)."""
        addr = self.component_peers.get((target_system, target_component))
        if addr is None or target_component == 0:
            addr = self.peers.get(target_system)
        return addr

    def send_as(self, msg: MAVLinkMessage, source_system: int, source_component: int) -> bool:
        """Send ``msg`` as if from (``source_system``, ``source_component``) on this socket.

        Each (system, component) keeps its own sequence counter; signing is shared.
        """
        key = (source_system, source_component)
        if key == (self.source_system, self.source_component):
            return self.send(msg)
        packer = self._packers.get(key)
        if packer is None:
            packer = dialect.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
            packer.signing = self.mav.signing  # share key, timestamp and link id
            self._packers[key] = packer
        return self._send_with(packer, msg)

    def _send_with(self, packer: Any, msg: MAVLinkMessage, target: int | None = None) -> bool:
        if self._closed:
            return False
        buf = self._pack(packer, msg)
        ok = self._write(
            buf,
            int(getattr(msg, "target_system", 0) or 0) if target is None else target,
            int(getattr(msg, "target_component", 0) or 0),
        )
        if ok:
            self.counters["tx_frames"] += 1
            self._log(buf)
        return ok

    def _write(self, buf: bytes, target_system: int, target_component: int = 0) -> bool:
        try:
            if self.is_udp_server:
                if target_system != 0:
                    addr = self._address(target_system, target_component)
                    if addr is None:
                        self.counters["no_route"] += 1
                        return False
                    self.conn.port.sendto(buf, addr)
                    return True
                flt = self.broadcast_filter
                if flt is None:
                    addrs = set(self.component_peers.values())
                else:  # one datagram per accepted system, to its default route (autopilot)
                    addrs = {a for s, a in self.peers.items() if flt(s)}
                if not addrs:
                    self.counters["no_route"] += 1
                    return False
                for a in addrs:
                    self.conn.port.sendto(buf, a)
                return True
            self.conn.write(buf)
            return True
        except OSError:
            self.counters["io_error"] += 1
            return False

    # -- lifetime -------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.write_tlog(None)
        try:
            self.conn.close()
        except OSError:
            pass

    def __enter__(self) -> Link:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"Link({self.url!r}, sys={self.source_system}, comp={self.source_component}, "
            f"peers={sorted(self.peers)})"
        )


_SCHEMES = ("udpin:", "udpout:", "tcp:", "tcpin:")


def open_link(
    url: str,
    source_system: int,
    source_component: int,
    signing: Signing | None = None,
    tlog: str | Path | None = None,
    tlog_max_bytes: int | None = None,
) -> Link:
    """Open ``udpin:HOST:PORT`` (listen; GCS side), ``udpout:HOST:PORT`` (send to; vehicle
    side), ``tcp:HOST:PORT`` (connect) or ``tcpin:HOST:PORT`` (accept one client).

    ``udpin:127.0.0.1:0`` binds a free port; read it back from :func:`bound_address`.
    """
    if not url.startswith(_SCHEMES):
        raise ValueError(f"unsupported MAVLink URL {url!r} (want one of {', '.join(_SCHEMES)})")
    if not (1 <= source_system <= 255 and 0 <= source_component <= 255):
        raise ValueError("source_system must be 1..255 and source_component 0..255")
    if url.startswith("udpin"):
        claim_udp_port(url)  # one daemon per port (gcs.link.ports)
    conn = mavutil.mavlink_connection(
        url, source_system=source_system, source_component=source_component
    )
    if url.startswith("udpin"):
        keep_udp_port(conn.port)
        _grow_receive_buffer(conn.port)
    link = Link(conn, url, signing)
    if tlog is not None:
        link.write_tlog(tlog, max_bytes=tlog_max_bytes)
    return link


def _grow_receive_buffer(sock: Any, size: int = UDP_RECEIVE_BUFFER_BYTES) -> None:
    """Ask for a large kernel receive buffer on a listening UDP socket.

    A ground station hears the whole fleet on one socket; while it runs a pipeline step the
    kernel must hold every datagram that arrives. The default (~200 KiB) overflows at 64 vehicles,
    and the lost BEARING_REPORTs leave scans incomplete. The kernel caps the request at
    net.core.rmem_max, which is fine: this only asks.
    """
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
    except OSError:
        pass


def bound_address(link: Link) -> tuple[str, int]:
    """Local (host, port) of the link's socket (e.g. after ``udpin:127.0.0.1:0``)."""
    host, port = link.conn.port.getsockname()[:2]
    return str(host), int(port)


def open_tlog(path: str | Path) -> Any:
    """Open a .tlog with mavutil for reading, decoding with the standoff dialect.

    mavutil indexes a tlog with its *global* dialect module when it opens it, so that module is
    swapped for ours during the open (otherwise ``recv_match(type="BEARING_REPORT")`` finds
    nothing), then our codec is installed on the connection.
    """
    saved = mavutil.mavlink
    mavutil.mavlink = dialect
    try:
        conn = mavutil.mavlink_connection(str(path))
    finally:
        mavutil.mavlink = saved
    install_dialect(conn)
    return conn


__all__ = [
    "COUNTER_NAMES",
    "Link",
    "Signing",
    "bound_address",
    "install_dialect",
    "open_link",
    "open_tlog",
]
