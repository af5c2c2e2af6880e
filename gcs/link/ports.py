"""One ground station per ``udpin:`` port.

pymavlink opens a listening UDP socket with SO_REUSEADDR, and on Linux two sockets that both set
it share the port: a second daemon on the same ``udpin:`` port would start without error and
take the fleet's datagrams from the first. :func:`claim_udp_port` refuses a port another socket
already holds (a probe bind without SO_REUSEADDR fails with EADDRINUSE), and
:func:`keep_udp_port` clears SO_REUSEADDR on our own bound socket, so that any later socket,
with or without the option, is refused the port while we hold it.
"""

from __future__ import annotations

import errno
import socket
from typing import Any


class PortInUseError(OSError):
    """The ``udpin:`` port is held by another process (``str()`` names the URL and the port)."""


def _host_port(url: str) -> tuple[str, int]:
    rest = url.split(":", 1)[1]
    host, _, port = rest.rpartition(":")
    return host or "0.0.0.0", int(port)


def claim_udp_port(url: str) -> None:
    """Raise :class:`PortInUseError` if the port of ``udpin:HOST:PORT`` is already bound.

    Port 0 (any free port) is never in use.
    """
    host, port = _host_port(url)
    if port == 0:
        return
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host, port))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise PortInUseError(
                errno.EADDRINUSE,
                f"{url}: UDP port {port} is already in use by another process "
                "(another standoff-gcs or ground station?); refusing to share it",
            ) from None
        raise
    finally:
        probe.close()


def keep_udp_port(sock: Any) -> None:
    """Stop later sockets from sharing our bound UDP port (clear SO_REUSEADDR)."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
    except OSError:
        pass


__all__ = ["PortInUseError", "claim_udp_port", "keep_udp_port"]
