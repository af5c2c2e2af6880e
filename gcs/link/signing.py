"""MAVLink 2 signing that a forged frame cannot turn against a genuine vehicle.

pymavlink's ``MAVLink.check_signature`` stores a stream's timestamp *before* it checks the
signature. A stranger who knows only a vehicle's system and component id can then send one frame
with a garbage signature and a timestamp far in the future: the frame is rejected, but the stream
now remembers that future timestamp, and every genuine frame after it is refused as "old" until
the vehicle's clock catches up (years, for a timestamp near 2^48). :class:`SigningMAVLink`
verifies the HMAC first and records the timestamp only for frames that carry a valid signature.
It also tells unsigned frames apart from badly signed ones so they are counted separately.

The signature is the first 6 bytes of SHA-256(secret_key + header + payload + CRC + link id +
timestamp) (MAVLink 2 message signing).

Outgoing timestamp (:meth:`SigningMAVLink.stamp_outgoing`)
----------------------------------------------------------
MAVLink 2 signing counts in 10 us units since 2015-01-01 00:00 UTC and requires the timestamp of
one stream never to go back. pymavlink sets it once and then adds 1 (10 us) per frame sent, so a
long-running side falls behind the wall clock (about 0.86 s per wall second at a few hundred
frames a second) and a restarted peer, which starts at "now", refuses it as a stream that begins
more than a minute in the past. Here the timestamp is ``max(last + 1, wall clock, persisted
floor)`` before every frame sent: it follows the wall clock and never goes back, even when the
wall clock does. With a state file (:class:`TimestampStore`) the side reserves the timestamp on
disk ahead of use (:data:`RESERVE_TICKS`, written and fsynced before a frame beyond the reserve is
signed), so a process started again, even with a wall clock that went back, never reuses a
timestamp it already signed with.

Restart handshake (old-but-genuine streams)
-------------------------------------------
A side that starts again knows none of its peers' streams. MAVLink 2 takes a new stream whose
timestamp is at most a minute old, so a frame recorded in the minute before a restart could be
replayed to the restarted side once. Here a new stream must be newer than both this side's start
(:attr:`SigningMAVLink.start_timestamp`: nothing signed before this process existed is taken as
a new stream) and the last minute (:data:`NEW_STREAM_SLACK_TICKS`). A frame whose HMAC is valid
but that fails this is refused (it may be a replay), counted as ``bad_signature`` and also as
``stale_stream``; the codec notes the stream in :attr:`SigningMAVLink.stale_streams` (bounded)
and the link answers the source address with one signed TIMESYNC request (rate-limited:
:class:`ChallengeLimiter`). A genuine peer verifies that frame and, as MAVLink 2 signing
requires, moves its own timestamp up to it; its next frames are newer than our start and are
taken as a new stream, one round trip after it was first heard. A peer that lags by hours (an
autopilot without a real-time clock) is brought forward the same way. A replayer gains nothing:
its old frames stay refused, and it cannot sign new ones.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import string
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any

from gcs.dialect import mavlink as dialect

log = logging.getLogger(__name__)

SIGNING_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01 00:00:00 UTC
TICKS_PER_S = 100_000  # signing timestamps count 10 us
NEW_STREAM_SLACK_TICKS = 60 * TICKS_PER_S  # a new stream may start 60 s in the past (spec)
RESERVE_TICKS = 10 * TICKS_PER_S  # timestamps reserved on disk ahead of use
MAX_STALE_STREAMS = 256  # old-but-genuine streams remembered for the handshake
_TIMESTAMP_MAX = (1 << 48) - 1


def wall_timestamp(unix_s: float | None = None) -> int:
    """The wall clock (``time.time()`` unless given) as a signing timestamp (10 us since 2015)."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S))


class TimestampStore:
    """A small JSON file holding a floor for this side's next signing timestamp.

    :meth:`reserve` writes ``timestamp + RESERVE_TICKS`` (to a temporary file, fsynced, then
    renamed); a process started again begins at the stored value or later. An unreadable file is
    ignored (logged): the wall clock is then the only floor. Links of one process that name the
    same file share one store (:meth:`shared`; the emulator's vehicles): it keeps the highest.
    """

    _shared: dict[str, TimestampStore] = {}

    def __init__(self, path: str | os.PathLike[str], reserve_ticks: int = RESERVE_TICKS) -> None:
        self.path = Path(path)
        self.reserve_ticks = int(reserve_ticks)
        self.writes = 0
        self._floor = 0

    @classmethod
    def shared(cls, path: str | os.PathLike[str]) -> TimestampStore:
        """The one store of this process for ``path``."""
        key = os.path.abspath(os.fspath(path))
        store = cls._shared.get(key)
        if store is None:
            store = cls._shared[key] = cls(path)
        return store

    def load(self) -> int:
        try:
            with open(self.path, encoding="ascii") as fh:
                doc = json.loads(fh.read(4096))
            ts = int(doc["next_timestamp"])
        except FileNotFoundError:
            return 0
        except (OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("signing timestamp state %s not used: %r", self.path, exc)
            return 0
        return max(min(max(ts, 0), _TIMESTAMP_MAX), self._floor)

    def reserve(self, timestamp: int) -> int:
        """Store ``timestamp + reserve`` as the floor; returns it (the next timestamp to reserve
        at)."""
        floor = min(int(timestamp) + self.reserve_ticks, _TIMESTAMP_MAX)
        if floor <= self._floor:
            return self._floor
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            with open(tmp, "w", encoding="ascii") as fh:
                fh.write(json.dumps({"next_timestamp": floor, "unit": "10us since 2015-01-01"}))
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
        except OSError as exc:
            log.warning("signing timestamp state %s not written: %r", self.path, exc)
            return floor  # not durable; try again once this reserve is used up
        self.writes += 1
        self._floor = floor
        return floor


def is_signed(msgbuf: bytes | bytearray) -> bool:
    """True for a MAVLink 2 frame whose incompat_flags say it carries a signature."""
    return len(msgbuf) > 2 and msgbuf[0] == dialect.PROTOCOL_MARKER_V2 and bool(msgbuf[2] & 1)


class SigningMAVLink(dialect.MAVLink):  # type: ignore[misc]
    """The standoff dialect codec with signature-before-timestamp verification, a wall-clock
    signing timestamp and a note of old-but-genuine streams (see the module docs)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.timestamp_store: TimestampStore | None = None
        self._reserved = 0
        self.start_timestamp = 0  # a new stream must be newer than this (our start)
        # (link id, system, component) -> newest timestamp of a genuine stream refused as old
        self.stale_streams: OrderedDict[tuple[int, int, int], int] = OrderedDict()
        self.last_stale: tuple[int, int, int] | None = None  # set by the last refused frame

    # ---- outgoing ------------------------------------------------------------------------------
    def start_clock(self, store: TimestampStore | None) -> None:
        """Begin at ``max(wall clock, the stored floor)`` (called once the key is set)."""
        self.timestamp_store = store
        floor = 0 if store is None else store.load()
        self.signing.timestamp = max(int(self.signing.timestamp), wall_timestamp(), floor)
        self.start_timestamp = int(self.signing.timestamp)
        self._reserved = floor

    def stamp_outgoing(self) -> int:
        """Move the timestamp up to the wall clock (never back) before a frame is signed; with a
        store, reserve ahead on disk first. Returns the timestamp the next frame gets."""
        ts = max(int(self.signing.timestamp), wall_timestamp())
        if self.timestamp_store is not None and ts >= self._reserved:
            self._reserved = self.timestamp_store.reserve(ts)
        self.signing.timestamp = ts
        return ts

    # ---- incoming ------------------------------------------------------------------------------
    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        key = self.signing.secret_key
        if key is None:
            return False
        digest = hashlib.sha256(bytes(key) + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False  # forged or corrupted: touches no stream state
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream_key = (int(msgbuf[-13]), int(srcSystem), int(srcComponent))
        last = self.signing.stream_timestamps.get(stream_key)
        if last is not None and timestamp <= last:
            return False  # replay
        now = max(int(self.signing.timestamp), wall_timestamp())
        if last is None and (
            timestamp < self.start_timestamp or timestamp + NEW_STREAM_SLACK_TICKS < now
        ):
            # genuine key, but a new stream must start after we did and within the last minute:
            # it may be a replay, or a peer whose clock lags ours; see the handshake
            self.stale_streams[stream_key] = max(timestamp, self.stale_streams.get(stream_key, 0))
            self.stale_streams.move_to_end(stream_key)
            while len(self.stale_streams) > MAX_STALE_STREAMS:
                self.stale_streams.popitem(last=False)
            self.last_stale = stream_key
            return False
        self.signing.stream_timestamps[stream_key] = timestamp
        self.stale_streams.pop(stream_key, None)
        self.signing.timestamp = max(int(self.signing.timestamp), timestamp)
        return True

    def decode(self, msgbuf: bytearray) -> Any:
        signed = is_signed(msgbuf)
        if (
            self.signing.secret_key is not None
            and self.signing.allow_unsigned_callback is None
            and not signed
        ):
            self.signing.reject_count += 1
            raise dialect.MAVError("unsigned frame rejected: signing is required")
        msg = super().decode(msgbuf)
        unknown = msg.get_msgId() == dialect.MAVLINK_MSG_ID_UNKNOWN
        if unknown and self.signing.secret_key is not None:
            # pymavlink returns an unknown id before it checks CRC or signature: an unknown id
            # cannot have its CRC checked (no CRC extra), but on a signed link it must at least
            # carry a valid signature before anyone sees it
            sysid, compid = _src_ids(msgbuf)
            if not signed:
                if not (
                    self.signing.allow_unsigned_callback is not None
                    and self.signing.allow_unsigned_callback(self, -1)
                ):
                    self.signing.reject_count += 1
                    raise dialect.MAVError("unsigned frame rejected: signing is required")
            elif not self.check_signature(msgbuf, sysid, compid):
                self.signing.badsig_count += 1
                raise dialect.MAVError("Invalid signature")
        return msg


def _src_ids(msgbuf: bytearray) -> tuple[int, int]:
    if msgbuf[0] == dialect.PROTOCOL_MARKER_V2:
        return int(msgbuf[5]), int(msgbuf[6])
    return int(msgbuf[3]), int(msgbuf[4])


class ChallengeLimiter:
    """Rate limit of the restart handshake's TIMESYNC answers: one per source address per
    ``per_address_s``, at most ``per_second`` in all, a bounded table of addresses."""

    def __init__(self, per_address_s: float = 1.0, per_second: int = 20, max_addresses: int = 256):
        self.per_address_s = float(per_address_s)
        self.per_second = int(per_second)
        self.max_addresses = int(max_addresses)
        self._last: OrderedDict[Any, float] = OrderedDict()
        self._window_start = -math.inf
        self._window_count = 0

    def allow(self, addr: Any, now: float) -> bool:
        if now - self._window_start >= 1.0:
            self._window_start, self._window_count = now, 0
        if self._window_count >= self.per_second:
            return False
        last = self._last.get(addr)
        if last is not None and now - last < self.per_address_s:
            return False
        self._last[addr] = now
        self._last.move_to_end(addr)
        while len(self._last) > self.max_addresses:
            self._last.popitem(last=False)
        self._window_count += 1
        return True


# ---- --signing-key FILE ------------------------------------------------------------------------
# The 32-byte secret stored as 64 hex characters (upper or lower case, surrounding whitespace and
# a trailing newline allowed, nothing else). The command lines turn KeyFileError into exit 2.


class KeyFileError(ValueError):
    """The signing key file is missing, unreadable or not 64 hex characters."""


def parse_signing_key(text: str, where: str = "signing key") -> bytes:
    """The 32 bytes of a 64-hex-character key text."""
    t = text.strip()
    if len(t) != 64 or any(c not in string.hexdigits for c in t):
        raise KeyFileError(
            f"{where}: expected the 32-byte key as 64 hex characters, got {len(t)} characters"
            + ("" if all(c in string.hexdigits for c in t) else " (not all hex)")
        )
    return bytes.fromhex(t)


def read_signing_key(path: str | os.PathLike[str]) -> bytes:
    """Read and check the key file at ``path``."""
    try:
        with open(path, encoding="ascii", errors="strict") as fh:
            text = fh.read(4096)
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"{path}: cannot read the signing key: {exc}") from exc
    return parse_signing_key(text, str(path))
