"""MAVLink FTP of one emulated vehicle: it has no files (no sockets).

Ground stations try FTP first for the parameter list (``@PARAM/param.pck``) and fall back to the
parameter protocol when it fails; an autopilot that never answers makes them wait for their FTP
timeouts. So every request is answered at once (MAVLink FTP payload: ``seq u16, session u8,
opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8, offset u32, data``; the reply
has ``seq + 1``): TerminateSession and ResetSessions -> ACK; any other opcode -> NAK with
ERR_FileNotFound for the open/read/list requests and ERR_UnknownCommand for the rest.
"""

from __future__ import annotations

import struct
from typing import Any

from gcs.dialect import mavlink as mav

MAVLinkMessage = Any

OP_TERMINATE_SESSION = 1
OP_RESET_SESSIONS = 2
OP_ACK = 128
OP_NAK = 129
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_NOT_FOUND = 10
_FILE_OPS = (3, 4, 5, 6, 11, 12, 13, 14, 15)  # list, open RO/WO, read, create, ... burst read
_HEADER = struct.Struct("<HBBBBBBI")
_PAYLOAD_LEN = 251


def reply(msg: MAVLinkMessage) -> MAVLinkMessage | None:
    """The answer to one FILE_TRANSFER_PROTOCOL request (None: not a parsable request)."""
    data = bytes(msg.payload)
    if len(data) < _HEADER.size:
        return None
    seq, session, opcode, _size, _req, _burst, _pad, _offset = _HEADER.unpack_from(data)
    if opcode in (OP_ACK, OP_NAK):
        return None  # a reply, not a request
    if opcode in (OP_TERMINATE_SESSION, OP_RESET_SESSIONS):
        body = _HEADER.pack((seq + 1) & 0xFFFF, session, OP_ACK, 0, opcode, 0, 0, 0)
    else:
        err = ERR_FILE_NOT_FOUND if opcode in _FILE_OPS else ERR_UNKNOWN_COMMAND
        body = _HEADER.pack((seq + 1) & 0xFFFF, session, OP_NAK, 1, opcode, 0, 0, 0) + bytes([err])
    payload = list(body.ljust(_PAYLOAD_LEN, b"\0"))
    return mav.MAVLink_file_transfer_protocol_message(
        0, int(msg.get_srcSystem()), int(msg.get_srcComponent()), payload
    )


__all__ = ["reply"]
