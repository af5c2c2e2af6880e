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
"""

from __future__ import annotations

import hashlib
import os
import string
from typing import Any

from gcs.dialect import mavlink as dialect

_SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED in incompat_flags
_NEW_STREAM_SLACK = 6000 * 1000  # 60 s in 10 us units, as MAVLink's signing spec allows


def is_signed(msgbuf: bytes | bytearray) -> bool:
    """True for a MAVLink 2 frame whose incompat_flags say it carries a signature."""
    return len(msgbuf) > 2 and msgbuf[0] == dialect.PROTOCOL_MARKER_V2 and bool(msgbuf[2] & 1)


class SigningMAVLink(dialect.MAVLink):  # type: ignore[misc]
    """The standoff dialect codec with signature-before-timestamp verification."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        key = self.signing.secret_key
        if key is None:
            return False
        digest = hashlib.sha256(bytes(key) + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False  # forged or corrupted: touches no stream state
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream_key = (msgbuf[-13], srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(stream_key)
        if last is not None and timestamp <= last:
            return False  # replay
        if last is None and timestamp + _NEW_STREAM_SLACK < self.signing.timestamp:
            return False  # a new stream must not start more than a minute in the past
        self.signing.stream_timestamps[stream_key] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True

    def decode(self, msgbuf: bytearray) -> Any:
        if (
            self.signing.secret_key is not None
            and self.signing.allow_unsigned_callback is None
            and not is_signed(msgbuf)
        ):
            self.signing.reject_count += 1
            raise dialect.MAVError("unsigned frame rejected: signing is required")
        return super().decode(msgbuf)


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
