"""gcs.link.fast_decode against the codec's own decode: every message of the dialect, random
payloads (every field value the wire can carry, NaNs and trimmed payloads included), unsigned and
signed, corrupted CRCs, forged, replayed and stale signatures."""

from __future__ import annotations

import hashlib
import math
import struct
from typing import Any

import numpy as np
import pytest

from gcs.dialect import mavlink as dialect
from gcs.link.fast_decode import decode_v2
from gcs.link.signing import SigningMAVLink, wall_timestamp

KEY = bytes(range(32))
IDS = sorted(dialect.mavlink_map)


def _frame(
    msg_id: int, payload: bytes, seq: int, sysid: int, compid: int, crc_delta: int = 0
) -> bytearray:
    """An unsigned MAVLink 2 frame of ``payload`` (its CRC with the message's CRC extra)."""
    cls = dialect.mavlink_map[msg_id]
    hdr = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, sysid, compid, msg_id & 0xFFFF, msg_id >> 16
    )
    crc = dialect.x25crc(hdr[1:] + payload)
    crc.accumulate(bytes((cls.crc_extra,)))
    return bytearray(hdr + payload + struct.pack("<H", (crc.crc + crc_delta) & 0xFFFF))


def _signed(frame: bytearray, link_id: int, timestamp: int, key: bytes = KEY) -> bytearray:
    """``frame`` signed (incompat flag, CRC again, link id, 48-bit timestamp, signature)."""
    f = bytearray(frame[:-2])
    f[2] |= dialect.MAVLINK_IFLAG_SIGNED
    msg_id = f[7] | f[8] << 8 | f[9] << 16
    crc = dialect.x25crc(bytes(f[1:]))
    crc.accumulate(bytes((dialect.mavlink_map[msg_id].crc_extra,)))
    f += struct.pack("<H", crc.crc)
    f += struct.pack("<BQ", link_id, timestamp)[:7]
    f += hashlib.sha256(key + bytes(f)).digest()[:6]
    return f


def _payload(rng: np.random.Generator, cls: Any) -> bytes:
    """Random payload bytes (every bit pattern: NaNs, infinities, any char), trimmed of its
    trailing zeros as MAVLink 2 sends it, sometimes cut shorter or longer than the struct."""
    size = cls.unpacker.size
    raw = bytearray(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
    if rng.random() < 0.3:  # a run of zeros at the end: the wire trims it
        cut = int(rng.integers(0, size + 1))
        raw[cut:] = bytes(size - cut)
    while len(raw) > 1 and raw[-1] == 0:
        raw.pop()
    r = rng.random()
    if r < 0.1:
        raw = raw[: max(1, int(rng.integers(1, len(raw) + 1)))]
    elif r < 0.15:
        raw += rng.integers(1, 256, 3, dtype=np.uint8).tobytes()  # longer than this build's
    return bytes(raw[:255])


def _same_value(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b) or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _assert_same(fast: Any, ref: Any) -> None:
    assert type(fast) is type(ref)
    vf, vr = dict(vars(fast)), dict(vars(ref))
    hf, hr = vf.pop("_header"), vr.pop("_header")
    assert type(hf) is type(hr) and vars(hf) == vars(hr)
    assert list(vf) == list(vr)  # the same attributes, in the same order
    for k in vr:
        assert _same_value(vf[k], vr[k]), (ref.get_type(), k, vf[k], vr[k])
    assert fast.get_msgbuf() == ref.get_msgbuf() and type(fast.get_msgbuf()) is bytearray
    assert str(fast) == str(ref) or "nan" in str(ref)  # (NaN != NaN inside __eq__/str compare)


def _codec(signing: bool, start: int = 0) -> SigningMAVLink:
    """A codec as the link makes it; signing: started at ``start`` (10 us ticks since 2015)."""
    mav = SigningMAVLink(None, srcSystem=255, srcComponent=190)
    if signing:
        mav.signing.secret_key = KEY
        mav.signing.link_id = 0
        mav.signing.timestamp = start
        mav.start_timestamp = start
    return mav


def _decode_both(fast: Any, ref: Any, frame: bytearray) -> tuple[Any, Any]:
    """(fast path then codec, codec alone) on twin codecs; a refusal is its MAVError text."""
    out = []
    for mav, use_fast in ((fast, True), (ref, False)):
        try:
            m = decode_v2(mav, bytearray(frame)) if use_fast else None
            if m is None:
                m = mav.decode(bytearray(frame))
            out.append(m)
        except dialect.MAVError as e:
            out.append(f"MAVError: {e.message}")
    return out[0], out[1]


def _signing_state(mav: SigningMAVLink) -> tuple[Any, ...]:
    s = mav.signing
    return (
        dict(s.stream_timestamps),
        s.sig_count,
        s.goodsig_count,
        s.badsig_count,
        s.unsigned_count,
        s.reject_count,
        s.timestamp,
        dict(mav.stale_streams),
        mav.last_stale,
    )


def test_every_message_unsigned_field_for_field() -> None:
    rng = np.random.default_rng(16)
    fast, ref = _codec(False), _codec(False)
    n = 0
    for msg_id in IDS:
        cls = dialect.mavlink_map[msg_id]
        for k in range(6):
            frame = _frame(msg_id, _payload(rng, cls), k, int(rng.integers(1, 256)), 1 + k)
            m = decode_v2(fast, bytearray(frame))
            assert m is not None, cls.msgname
            _assert_same(m, ref.decode(bytearray(frame)))
            n += 1
    assert n == 6 * len(IDS) and len(IDS) > 300


def test_bad_crc_and_unknown_ids_are_left_to_the_codec() -> None:
    rng = np.random.default_rng(17)
    mav = _codec(False)
    for msg_id in IDS[::7]:
        cls = dialect.mavlink_map[msg_id]
        frame = _frame(msg_id, _payload(rng, cls), 1, 3, 1, crc_delta=int(rng.integers(1, 65535)))
        before = (mav.total_receive_errors, mav.signing.sig_count)
        assert decode_v2(mav, bytearray(frame)) is None  # touches nothing
        assert (mav.total_receive_errors, mav.signing.sig_count) == before
        with pytest.raises(dialect.MAVError, match="CRC"):
            mav.decode(bytearray(frame))
    frame = _frame(0, bytes(9), 0, 1, 1)
    frame[7:10] = bytes((0x42, 0x42, 0x0F))  # an id in no dialect
    assert decode_v2(mav, frame) is None
    # a signed frame on a link without a key and an unsigned one on a signing link: the codec
    assert decode_v2(mav, _signed(_frame(0, bytes(9), 0, 1, 1), 0, 5)) is None
    assert decode_v2(_codec(True), _frame(0, bytes(9), 0, 1, 1)) is None


@pytest.mark.parametrize("allow_unsigned", [False, True])
def test_every_message_signed_with_forged_replayed_and_stale_frames(allow_unsigned: bool) -> None:
    rng = np.random.default_rng(18 + allow_unsigned)
    start = wall_timestamp()  # now: a new stream must be within a minute of the wall clock
    fast, ref = _codec(True, start), _codec(True, start)
    if allow_unsigned:
        for mav in (fast, ref):
            mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id % 2 == 0
    ts = {1: start + 100, 2: start + 100}
    kinds: dict[str, int] = {}
    for msg_id in IDS:
        cls = dialect.mavlink_map[msg_id]
        for _ in range(3):
            sysid = int(rng.integers(1, 3))
            frame = _frame(msg_id, _payload(rng, cls), 7, sysid, 1)
            r = rng.random()
            if r < 0.6:
                kind = "good"
                ts[sysid] += int(rng.integers(1, 50))
                frame = _signed(frame, 0, ts[sysid])
            elif r < 0.7:
                kind = "replayed"
                frame = _signed(frame, 0, ts[sysid])  # the stream's newest again: a replay
            elif r < 0.8:
                kind = "forged"
                frame = _signed(frame, 0, ts[sysid] + 1, key=bytes(32))
            elif r < 0.87:
                kind = "stale"  # a new stream (link id 3) older than our start
                frame = _signed(frame, 3, start - 10**8)
            elif r < 0.94:
                kind = "bad_crc"
                ts[sysid] += 1
                frame = _signed(frame, 0, ts[sysid])
                frame[-14] ^= 0x5A
            else:
                kind = "unsigned"
            kinds[kind] = kinds.get(kind, 0) + 1
            got, want = _decode_both(fast, ref, frame)
            if isinstance(want, str):
                assert got == want, (cls.msgname, kind)
            else:
                _assert_same(got, want)
            assert _signing_state(fast) == _signing_state(ref), (cls.msgname, kind)
    assert min(kinds.values()) > 20 and len(kinds) == 6
    assert fast.signing.goodsig_count > 300 and fast.signing.badsig_count > 100
