"""MAVLink endpoint URLs as the commands take them (``udpin:HOST:PORT`` and friends), checked
before anything is opened, so a mistyped endpoint is a one-line error, never a traceback."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

SCHEMES = ("udpin", "udpout", "tcp", "tcpin")


@dataclass(frozen=True)
class MavlinkUrl:
    """A parsed endpoint: ``scheme:host:port``; port 0 (listening schemes only) asks the OS."""

    scheme: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.scheme}:{self.host}:{self.port}"


def parse_mavlink_url(text: str) -> MavlinkUrl:
    """Parse and check ``text``; raises ValueError saying what is wrong and what was expected."""
    scheme, sep, rest = text.partition(":")
    if not sep or scheme not in SCHEMES:
        raise ValueError(
            f"{text!r}: unknown scheme, expected one of {', '.join(s + ':' for s in SCHEMES)} "
            "followed by HOST:PORT (e.g. udpin:0.0.0.0:14550)"
        )
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise ValueError(f"{text!r}: expected {scheme}:HOST:PORT")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"{text!r}: port {port_text!r} is not a number") from None
    low = 0 if scheme in ("udpin", "tcpin") else 1
    if not low <= port <= 65535:
        raise ValueError(f"{text!r}: port {port} is outside {low}..65535")
    return MavlinkUrl(scheme, host, port)


def mavlink_url_arg(text: str) -> str:
    """argparse ``type=`` for an endpoint option: the text itself once it parses."""
    try:
        parse_mavlink_url(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text
