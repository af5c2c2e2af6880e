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
target) go to every known address once.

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
:meth:`Link.write_tlog` appends every frame received (decoded, unknown ids included, bad data
excluded, like mavutil's ``logfile``) and every frame sent, each as an 8-byte big-endian
microsecond UNIX timestamp (low 2 bits = 0: link 0, mavutil's convention) followed by the raw
frame. :func:`open_tlog` reads one back through mavutil with the dialect installed.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

os.environ["MAVLINK20"] = "1"  # must precede the mavutil import: see the module docstring

from pymavlink import mavutil  # noqa: E402

from gcs.dialect import mavlink as dialect  # noqa: E402
from gcs.link.foreign import is_public, unknown_msg_id  # noqa: E402
from gcs.link.ports import claim_udp_port, keep_udp_port  # noqa: E402
from gcs.link.signing import SigningMAVLink  # noqa: E402

MAVLinkMessage = Any  # generated message classes are untyped for mypy (module excluded)

_AUTOPILOT_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
_UDP_MAX = 65535
UDP_RECEIVE_BUFFER_BYTES = 8 * 1024 * 1024  # requested SO_RCVBUF of a udpin socket
_TCP_CHUNK = 65536
_MAX_READS_PER_RECV = 4096  # bound one recv() call under a flood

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
)


@dataclass(frozen=True)
class Signing:
    """MAVLink 2 signing configuration (applied to incoming and outgoing frames).

    ``secret_key`` is the 32-byte key; ``allow_unsigned`` accepts unsigned incoming frames
    (they are still counted by the codec's ``signing.unsigned_count``).
    """

    secret_key: bytes
    link_id: int = 0
    sign_outgoing: bool = True
    allow_unsigned: bool = False


def install_dialect(
    conn: Any, source_system: int = 255, source_component: int = 0
) -> dialect.MAVLink:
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
    # signing timestamp: 10 us units since 2015-01-01 00:00 UTC
    mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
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


def _tlog_stamp() -> bytes:
    return struct.pack(">Q", int(time.time() * 1.0e6) & ~3)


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
        self.peers: dict[int, tuple[str, int]] = {}
        self.component_peers: dict[tuple[int, int], tuple[str, int]] = {}
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
        self._packers: dict[tuple[int, int], Any] = {}
        self._tlog: IO[bytes] | None = None
        self._closed = False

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
    def write_tlog(self, path: str | Path | None) -> None:
        """Append every frame in and out to ``path`` (pymavlink tlog format); None stops."""
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        if path is not None:
            self._tlog = open(path, "ab")  # noqa: SIM115 - lives as long as the link

    def _log(self, frame: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(_tlog_stamp() + frame)

    # -- receive --------------------------------------------------------------------------
    def feed(self, data: bytes, addr: tuple[str, int] | None = None) -> list[MAVLinkMessage]:
        """Parse ``data`` as one datagram (UDP) or stream chunk (TCP); never raises.

        Returns the decoded messages of the dialect; bad frames and unknown ids are counted in
        :attr:`counters` and not returned. For datagram links a frame cannot span datagrams, so
        a partial frame left at the end is counted as malformed and the parser resynchronises
        on the byte after its start marker (frames after a bogus marker are not lost).
        """
        out: list[MAVLinkMessage] = []
        pending = bytes(data)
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
            return
        self._log(bytes(msg.get_msgbuf()))
        if msg_id == dialect.MAVLINK_MSG_ID_UNKNOWN:
            real = unknown_msg_id(str(msg.get_type()))  # another public dialect's: not rejected
            self.counters["ignored" if real is not None and is_public(real) else "unknown_id"] += 1
            return
        if addr is not None:
            sysid, compid = int(msg.get_srcSystem()), int(msg.get_srcComponent())
            self.component_peers[(sysid, compid)] = addr
            # a system's default route is its autopilot; other components only until it speaks
            if (
                compid == _AUTOPILOT_COMPID
                or (sysid, _AUTOPILOT_COMPID) not in self.component_peers
            ):
                self.peers[sysid] = addr
        self.counters["rx_frames"] += 1
        out.append(msg)

    def recv(self, timeout_s: float = 0.0) -> list[MAVLinkMessage]:
        """Wait up to ``timeout_s`` for data, then read everything available and decode it.

        Returns the decoded messages (possibly empty); never raises on bad input or socket
        errors (counted).
        """
        out: list[MAVLinkMessage] = []
        if self._closed:
            return out
        if timeout_s > 0.0:
            try:
                ready, _, _ = select.select([self.fileno()], [], [], timeout_s)
            except (OSError, ValueError):
                self.counters["io_error"] += 1
                return out
            if not ready:
                return out
        for _ in range(_MAX_READS_PER_RECV):
            got = self._read_once(out)
            if not got:
                break
        return out

    def _read_once(self, out: list[MAVLinkMessage]) -> bool:
        if self.is_udp:
            try:
                data, addr = self.conn.port.recvfrom(_UDP_MAX)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError as e:
                if e.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    self.counters["io_error"] += 1
                return False
            if self.is_udp_server:
                # keep mavutil's own client bookkeeping coherent for anyone using conn.write
                self.conn.clients.add(addr)
                self.conn.clients_last_alive[addr] = time.time()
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

    def _send_with(self, packer: Any, msg: MAVLinkMessage) -> bool:
        if self._closed:
            return False
        buf = bytes(msg.pack(packer))
        packer.seq = (packer.seq + 1) % 256
        packer.total_packets_sent += 1
        packer.total_bytes_sent += len(buf)
        ok = self._write(
            buf,
            int(getattr(msg, "target_system", 0) or 0),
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
                    addr = self.component_peers.get((target_system, target_component))
                    if addr is None or target_component == 0:
                        addr = self.peers.get(target_system)
                    if addr is None:
                        self.counters["no_route"] += 1
                        return False
                    self.conn.port.sendto(buf, addr)
                    return True
                addrs = set(self.component_peers.values())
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
        link.write_tlog(tlog)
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
