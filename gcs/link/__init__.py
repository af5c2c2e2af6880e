"""MAVLink edge of the ground station: transport (:mod:`.connection`) and codec (:mod:`.codec`).

Importing this package sets ``MAVLINK20=1`` before pymavlink's mavutil is imported (see
:mod:`gcs.link.connection` for why).
"""

from gcs.link.codec import (
    AssembledScan,
    GlobalPosition,
    ScanAssembler,
    decode_global_position_int,
    encode_bearing_scan,
    encode_enu_state,
    encode_global_position_int,
    finite,
)
from gcs.link.connection import Link, Signing, bound_address, open_link, open_tlog

__all__ = [
    "AssembledScan",
    "GlobalPosition",
    "Link",
    "ScanAssembler",
    "Signing",
    "bound_address",
    "decode_global_position_int",
    "encode_bearing_scan",
    "encode_enu_state",
    "encode_global_position_int",
    "finite",
    "open_link",
    "open_tlog",
]
