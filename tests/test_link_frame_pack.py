"""gcs.link.frame_pack: the frames the daemon sends, packed with struct, are byte for byte the
generated codec's ``msg.pack`` (unsigned and signed), and the codec's state moves the same way."""

from __future__ import annotations

import random
import struct
from typing import Any

import numpy as np
import pytest

from gcs.dialect import MAVLink
from gcs.dialect import mavlink as mav
from gcs.link import open_link
from gcs.link.autopilots import setpoint_commands
from gcs.link.codec import gcs_heartbeat
from gcs.link.frame_pack import fast_spec, pack_frame

KEY = bytes(range(7, 39))

_RANGES = {"B": (0, 255), "b": (-128, 127), "H": (0, 65535), "h": (-32768, 32767)}
_RANGES |= {"I": (0, 2**32 - 1), "i": (-(2**31), 2**31 - 1)}
_RANGES |= {"Q": (0, 2**64 - 1), "q": (-(2**63), 2**63 - 1)}


def _scalar_classes() -> list[type]:
    out = []
    for cls in vars(mav).values():
        if isinstance(cls, type) and issubclass(cls, mav.MAVLink_message) and "pack" in vars(cls):
            if fast_spec(cls) is not None:
                out.append(cls)
    return out


def _random_message(cls: type, rng: random.Random, zeros: bool) -> Any:
    """An instance of ``cls`` with random field values (``zeros``: most of them 0, so that the
    trailing-zero cut of MAVLink 2 is exercised)."""
    fmt = bytes(cls.native_format)[1:].decode()  # type: ignore[attr-defined]
    vals = []
    for code in fmt:
        if zeros and rng.random() < 0.7:
            vals.append(0.0 if code in "fd" else 0)
        elif code in "fd":
            vals.append(rng.choice([rng.uniform(-1e6, 1e6), float("nan"), -0.0, 1e-30]))
        else:
            lo, hi = _RANGES[code]
            vals.append(rng.randint(lo, hi))
    msg = cls.__new__(cls)
    mav.MAVLink_message.__init__(msg, cls.id, cls.msgname)  # type: ignore[attr-defined]
    for name, v in zip(cls.ordered_fieldnames, vals, strict=True):  # type: ignore[attr-defined]
        setattr(msg, name, v)
    return msg


def _codecs(signed: bool, seq: int) -> tuple[Any, Any]:
    a = MAVLink(None, srcSystem=255, srcComponent=190)
    b = MAVLink(None, srcSystem=255, srcComponent=190)
    for m in (a, b):
        m.seq = seq
        if signed:
            m.signing.secret_key = KEY
            m.signing.sign_outgoing = True
            m.signing.link_id = 3
            m.signing.timestamp = 0x123456789A
    return a, b


def test_the_scalar_messages_are_most_of_the_dialect() -> None:
    """The fast path covers every message the daemon sends (COMMAND_INT / _LONG, TIMESYNC,
    HEARTBEAT, SET_MODE ...) and refuses arrays and strings (e.g. STATUSTEXT, PARAM_SET)."""
    fast = set(_scalar_classes())
    for cls in (
        mav.MAVLink_command_int_message,
        mav.MAVLink_command_long_message,
        mav.MAVLink_timesync_message,
        mav.MAVLink_heartbeat_message,
        mav.MAVLink_set_mode_message,
        mav.MAVLink_bearing_report_message,
        mav.MAVLink_global_position_int_message,
    ):
        assert cls in fast, cls
    for cls in (mav.MAVLink_statustext_message, mav.MAVLink_param_set_message):
        assert fast_spec(cls) is None
        assert pack_frame(cls.__new__(cls), MAVLink(None)) is None
    assert len(fast) > 100


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_every_scalar_message_packs_to_the_codecs_bytes(signed: bool) -> None:
    rng = random.Random(16)
    for cls in _scalar_classes():
        for k in range(3):
            msg = _random_message(cls, rng, zeros=k == 2)
            a, b = _codecs(signed, seq=rng.randint(0, 255))
            try:
                want = bytes(msg.pack(a))
            except struct.error:  # a value the format refuses: both refuse it
                with pytest.raises(struct.error):
                    pack_frame(msg, b)
                continue
            got = pack_frame(msg, b)
            assert got == want, (cls.__name__, signed, got.hex(), want.hex())
            assert b.signing.timestamp == a.signing.timestamp


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_the_links_setpoint_frames_are_the_codecs_and_decode_back(signed: bool) -> None:
    """Through Link._pack (what send_batch and send use): the frames of a setpoint and of the
    heartbeat are the codec's bytes, the sequence moves on by one a frame, and a receiver
    (checking signatures when signed) decodes the same messages back."""
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    ref = MAVLink(None, srcSystem=255, srcComponent=190)
    rx = MAVLink(None)
    try:
        if signed:
            for m in (link.mav, ref, rx):
                m.signing.secret_key = KEY
                m.signing.sign_outgoing = m is not rx
            ref.signing.timestamp = link.mav.signing.timestamp = 0xABCDEF
        rx.robust_parsing = True
        cmds = [m for _, m in setpoint_commands("ardupilot", 3, 1, 271.5, 21.0, 150.0, 640.0)]
        cmds += [m for _, m in setpoint_commands("px4", 4, 1, 10.0, 18.0, 150.0, 640.0)]
        for msg in [*cmds, gcs_heartbeat(), mav.MAVLink_timesync_message(0, 123456789)]:
            seq = link.mav.seq
            ref.seq = seq
            ts = link.mav.signing.timestamp
            got = link._pack(link.mav, msg)
            if signed:  # the link moved its timestamp up to the wall clock, then signed once
                assert link.mav.signing.timestamp >= ts + 1
                ref.signing.timestamp = link.mav.signing.timestamp - 1
            want = bytes(msg.pack(ref))
            assert got == want, (msg.get_type(), got.hex(), want.hex())
            assert link.mav.seq == (seq + 1) % 256
            back = rx.parse_char(got)
            assert back is not None and back.get_type() == msg.get_type()
            assert bytes(back.get_msgbuf()) == got
            for name in msg.ordered_fieldnames:
                v, w = getattr(back, name), getattr(msg, name)
                assert v == (float(np.float32(w)) if isinstance(w, float) else w), name
    finally:
        link.close()
