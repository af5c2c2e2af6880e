"""MAVLink 2 frames packed with ``struct`` directly: the bytes of the generated codec's
``msg.pack(mav)``, without its per-frame objects.

The generated ``pack`` builds a ``MAVLink_header`` object, a ``bytearray`` grown four times and an
``x25crc`` object for every frame (about 6.7 us a COMMAND_INT); the daemon sends three commands
to every vehicle every step. :func:`pack_frame` does the same work on bytes: the payload with the
message's own ``struct`` format, trailing zero bytes cut (at least one kept, as MAVLink 2 does),
the v2 header (``0xFD``, length, incompat flags, compat flags 0, sequence, system, component, the
24-bit message id), the CRC-16/MCRF4XX over header (without the magic byte), payload and the
message's CRC extra, and, on a signing codec (``mav.signing.sign_outgoing``), the 13-byte
signature: link id, the 48-bit timestamp (moved on by one, as the codec does) and the first 6
bytes of SHA-256 over the secret key and the frame so far.

Only messages whose fields are all scalars take this path (:func:`fast_spec`: no arrays, no
strings); for any other message, a MAVLink 1 codec or a codec whose packer was replaced, it
returns None and the caller packs with ``msg.pack``. ``tests/test_link_frame_pack.py`` checks
the bytes against ``msg.pack`` for every scalar message of the dialect, signed and unsigned, and
that the codec's state (sequence, signing timestamp) moves the same way.
"""

from __future__ import annotations

import hashlib
import struct
from operator import attrgetter
from typing import Any

from gcs.dialect import mavlink as dialect

_mcrf4xx: Any
try:  # pymavlink's own fast CRC (a pymavlink dependency)
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except Exception:  # pragma: no cover - the codec's pure-Python CRC then
    _mcrf4xx = None

MAVLinkMessage = Any

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIG_HEAD = struct.Struct("<BQ")
_MAGIC_V2 = 253
_SIGNED = int(dialect.MAVLINK_IFLAG_SIGNED)

# message class -> (payload struct, field getter, message id, CRC extra), or None: not scalar
_SPECS: dict[type, tuple[struct.Struct, Any, int, int] | None] = {}


def fast_spec(cls: type) -> tuple[struct.Struct, Any, int, int] | None:
    """How :func:`pack_frame` packs messages of class ``cls`` (None: through ``msg.pack``)."""
    if cls in _SPECS:
        return _SPECS[cls]
    spec = None
    own_pack = issubclass(cls, dialect.MAVLink_message) and "pack" in vars(cls)
    names = list(getattr(cls, "ordered_fieldnames", ()) or ())
    fmt = bytes(getattr(cls, "native_format", b"") or b"")
    lengths = list(getattr(cls, "array_lengths", ()) or ())
    unpacker = getattr(cls, "unpacker", None)
    if (
        own_pack
        and names
        and isinstance(unpacker, struct.Struct)
        and len(lengths) == len(names)
        and not any(lengths)
        and not any(c in fmt for c in b"cs")
        and len(fmt) == len(names) + 1  # '<' and one code per field
        and isinstance(getattr(cls, "id", None), int)
        and isinstance(getattr(cls, "crc_extra", None), int)
    ):
        msg_id, extra = int(getattr(cls, "id")), int(getattr(cls, "crc_extra"))  # noqa: B009
        get: Any = attrgetter(*names)
        if len(names) == 1:  # attrgetter of one name gives the value, not a tuple
            one = get
            get = lambda m: (one(m),)  # noqa: E731
        spec = (unpacker, get, msg_id, extra)
    _SPECS[cls] = spec
    return spec


def _crc(data: bytes) -> int:
    if _mcrf4xx is not None:
        return int(_mcrf4xx(data, 0xFFFF))
    return int(dialect.x25crc(data).crc)  # pragma: no cover


def pack_frame(msg: MAVLinkMessage, mav: Any) -> bytes | None:
    """``msg`` as the MAVLink 2 frame ``msg.pack(mav)`` gives (see module docs), signed when
    ``mav`` signs; moves ``mav.signing.timestamp`` on as the codec does (not ``mav.seq``: the
    caller does, as after ``msg.pack``). None: not a scalar message or not a v2 codec."""
    if dialect.WIRE_PROTOCOL_VERSION != "2.0":
        return None
    spec = _SPECS.get(type(msg), False)
    if spec is False:
        spec = fast_spec(type(msg))
    if spec is None:
        return None
    unpacker, fields, msg_id, crc_extra = spec  # type: ignore[misc]
    payload = unpacker.pack(*fields(msg))
    cut = payload.rstrip(b"\x00") or payload[:1]
    signing = mav.signing
    signed = bool(signing.sign_outgoing)
    head = _HEADER.pack(
        _MAGIC_V2,
        len(cut),
        _SIGNED if signed else 0,
        0,
        mav.seq,
        mav.srcSystem,
        mav.srcComponent,
        msg_id & 0xFFFF,
        msg_id >> 16,
    )
    body = head + cut
    frame = body + _CRC.pack(_crc(body[1:] + bytes((crc_extra,))))
    if not signed:
        return frame
    frame += _SIG_HEAD.pack(signing.link_id, signing.timestamp)[:7]
    h = hashlib.sha256()
    h.update(signing.secret_key)
    h.update(frame)
    signing.timestamp += 1
    return frame + h.digest()[:6]


__all__ = ["fast_spec", "pack_frame"]
