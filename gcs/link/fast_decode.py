"""Whole MAVLink 2 frames decoded with ``struct`` straight into the dialect's message objects.

:func:`decode_v2` is the read path's face: one whole MAVLink 2 frame (``mbuf``, a bytearray cut
from a datagram at its start marker, length from its header) decoded exactly as the codec's
``decode`` (pymavlink's generated ``MAVLink.decode`` and :class:`gcs.link.signing.SigningMAVLink`)
would decode it, but without its per-frame Python work: the header is one ``struct`` unpack, the
CRC one ``fastcrc`` call over the frame with the message's CRC extra, the payload one ``unpack``
of the message's own struct, and the message object is filled by a function generated once per
class from the dialect's field names (one attribute store each, in the generated ``__init__``'s
order, instead of the codec's reordering lists and two ``__init__`` calls). The object is the
same class with the same attributes in the same order (fields, ``_header``, ``_msgbuf``,
``_payload``, ``_crc``, ``_signed``, ``_link_id``; a message with arrays or strings is still made
by its ``__init__``, which decodes the text): ``tests/test_link_fast_decode.py`` checks every
message of the dialect, with random field values, signed and unsigned, against the codec's
``decode``.

It returns None, touching nothing, wherever the codec must speak: a message id the dialect does
not know (``MAVLink_unknown``), a bad CRC (the codec words the refusal), an unsigned frame on a
signing link or a signed frame on a link without a key, a CRC check switched off
(``MAVLINK_IGNORE_CRC``) or no ``fastcrc``. A signed frame with a good CRC on a signing link is
checked here by the codec's own :meth:`~gcs.link.signing.SigningMAVLink.check_signature` (its
stream state, replay and stale-stream notes) with the codec's counters (``sig_count``,
``goodsig_count``, ``badsig_count``, the ``allow_unsigned_callback`` ones); a refused signature
raises ``MAVError("Invalid signature")`` as the codec does.
"""

from __future__ import annotations

import struct
from typing import Any

from gcs.dialect import mavlink as dialect

MAVLinkMessage = Any

_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id lo, hi
_SIGNED = dialect.MAVLINK_IFLAG_SIGNED
_SIG_LEN = dialect.MAVLINK_SIGNATURE_BLOCK_LEN
_new = object.__new__
_Header = dialect.MAVLink_header


_FRAME_ATTRS = {  # what the codec's decode sets on every message, as source text
    "_header": "h",
    "_payload": "mbuf[6 : end - 2]",
    "_msgbuf": "mbuf",
    "_crc": "crc",
    "_signed": "sig_ok",
    "_link_id": "mbuf[-13] if sig_ok else None",
}


class _Spec:
    """How one message class is decoded: its CRC extra (as a byte), payload struct and
    :attr:`build`, the function that makes the message of the struct's values ``t``.

    For a message without arrays or strings :attr:`build` is generated from the class: one
    attribute store per attribute, in the order the generated ``__init__`` stores them (the
    fields from ``t`` by their wire position, the rest from an instance made once with a zero
    payload, the frame's own from the frame), which is what makes it fast (an instance's
    attributes laid out as the class's others are). A message with arrays or strings is made
    by its ``__init__`` (it decodes the text) from the values the codec would pass it."""

    __slots__ = ("build", "cls", "crc_extra", "plan", "size", "unpacker")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.crc_extra = bytes((int(cls.crc_extra),))
        self.unpacker: struct.Struct = cls.unpacker
        self.size = int(cls.unpacker.size)
        fmt = cls.unpacker.format
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        lengths = list(cls.lengths)
        plain = sum(lengths) == len(lengths) and "s" not in fmt and "c" not in fmt
        # the codec's array branch: field i (in declaration order) is wire field orders[i],
        # at value index tip = sum of the lengths before it, L values long
        self.plan = tuple(
            (sum(lengths[:order]), lengths[order])
            for order in cls.orders  # (zip with cls.fieldnames: declaration order)
        )
        zero = cls.unpacker.unpack(bytes(self.size))
        proto = vars(cls(*self._values(zero)))
        wire = {name: i for i, name in enumerate(cls.ordered_fieldnames)}
        ns: dict[str, Any] = {"new": _new, "cls": cls, "values": self._values}
        if plain:
            lines = ["    m = new(cls)"]
            for i, (k, v) in enumerate(proto.items()):
                if k in _FRAME_ATTRS:
                    lines.append(f"    m.{k} = {_FRAME_ATTRS[k]}")
                elif k in wire:
                    lines.append(f"    m.{k} = t[{wire[k]}]")
                else:  # the class's constants (_fieldnames, _type, ...)
                    ns[f"c{i}"] = v
                    lines.append(f"    m.{k} = c{i}")
        else:
            lines = ["    m = cls(*values(t))"]
            lines += [f"    m.{k} = {src}" for k, src in _FRAME_ATTRS.items()]
        code = "def build(t, mbuf, end, crc, h, sig_ok):\n" + "\n".join(lines) + "\n    return m\n"
        exec(code, ns)  # noqa: S102 - source made above from the dialect's own field names
        self.build = ns["build"]

    def _values(self, t: tuple[Any, ...]) -> list[Any]:
        """The field values in declaration order, as the codec builds them from ``t``."""
        out: list[Any] = []
        for tip, n in self.plan:
            v = t[tip]
            if n != 1 and not isinstance(v, bytes):
                v = list(t[tip : tip + n])
            elif isinstance(v, bytes):
                v = v.rstrip(b"\x00")
            out.append(v)
        return out


_SPECS: dict[int, _Spec | None] = {}


def spec(msg_id: int) -> _Spec | None:
    """The decoding plan of message ``msg_id`` (None: an id the dialect does not know)."""
    s = _SPECS.get(msg_id, _SPECS)
    if s is not _SPECS:
        return s  # type: ignore[return-value]
    cls = dialect.mavlink_map.get(msg_id)
    out = None if cls is None else _Spec(cls)
    _SPECS[msg_id] = out
    return out


def decode_v2(mav: Any, mbuf: bytearray) -> MAVLinkMessage | None:
    """The message of whole MAVLink 2 frame ``mbuf`` as ``mav.decode(mbuf)`` returns it, or None
    (nothing touched) where the codec must decide; see the module docs. Raises
    ``dialect.MAVError`` only for a signature the codec would refuse (after its counters)."""
    magic, mlen, incompat, compat, seq, sysid, compid, lo, hi = _HEADER.unpack_from(mbuf)
    msg_id = lo | hi << 16
    s = _SPECS.get(msg_id) or spec(msg_id)
    mcrf = dialect.mcrf4xx
    if s is None or mcrf is None or dialect.MAVLINK_IGNORE_CRC:
        return None
    signing = mav.signing
    signed = incompat & _SIGNED
    if signed:
        if signing.secret_key is None:
            return None
        end = len(mbuf) - _SIG_LEN
    else:
        if signing.secret_key is not None:
            return None
        end = len(mbuf)
    if end - 12 != mlen:
        return None
    crc = mbuf[end - 2] | mbuf[end - 1] << 8
    if crc != mcrf(s.crc_extra, mcrf(mbuf[1 : end - 2], 0xFFFF)):
        return None  # the codec words the refusal
    sig_ok = False
    if signed:  # pymavlink's decode, after its CRC check
        signing.sig_count += 1
        sig_ok = mav.check_signature(mbuf, sysid, compid)
        if sig_ok:
            signing.goodsig_count += 1
        else:
            signing.badsig_count += 1
            cb = signing.allow_unsigned_callback
            accept = False
            if cb is not None:
                accept = cb(mav, msg_id)
                if accept:
                    signing.unsigned_count += 1
                else:
                    signing.reject_count += 1
            if not accept:
                raise dialect.MAVError("Invalid signature")
    if mlen >= s.size:
        t = s.unpacker.unpack_from(mbuf, 10)
    else:  # trailing zeros are trimmed on the wire
        t = s.unpacker.unpack(bytes(mbuf[10 : 10 + mlen]) + bytes(s.size - mlen))
    h = _new(_Header)
    h.mlen = mlen
    h.seq = seq
    h.srcSystem = sysid
    h.srcComponent = compid
    h.msgId = msg_id
    h.incompat_flags = incompat
    h.compat_flags = compat
    return s.build(t, mbuf, end, crc, h, sig_ok)


__all__ = ["decode_v2", "spec"]
