"""``standoff-gcs web``: the live mission map in a browser, fed by the operator status feed.

    standoff-gcs web --connect tcp/127.0.0.1:7447                 # http://127.0.0.1:8080/
    standoff-gcs web --connect tcp/10.0.0.5:7447 --listen 0.0.0.0:8080 --mission paper-4uav
    standoff-gcs web --zenoh-config config/zenoh/operator.json5

Subscribes to the Zenoh feed like ``watch`` (a peer that keeps retrying, so it may start before
the ground station) and serves one page that draws the map offline. ``--listen HOST:0`` takes a
free port from the OS; the line ``standoff-gcs web: serving http://HOST:PORT/`` on stdout says
which. Ctrl-C or SIGTERM stops it (exit 0).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import socket
import sys
from collections.abc import Iterator
from typing import Any

log = logging.getLogger(__name__)

DEFAULT_LISTEN = "127.0.0.1:8080"


def register(subparsers: Any) -> None:
    from gcs.feed.watch import add_feed_source_arguments

    p = subparsers.add_parser(
        "web",
        help="live mission map in the browser, from the operator status feed (Zenoh)",
        description="Serve a live map of the mission (threats, UAVs, targets, allocation, "
        "health, problems) to a browser, fed by the ground station's Zenoh status feed.",
    )
    add_feed_source_arguments(p)
    p.add_argument("--mission", metavar="NAME", help="mission name (default: the first to answer)")
    p.add_argument(
        "--listen",
        metavar="HOST:PORT",
        type=_listen_arg,
        default=DEFAULT_LISTEN,
        help=f"HTTP address of the page (default {DEFAULT_LISTEN}; port 0: any free port)",
    )
    p.add_argument(
        "--trail",
        type=_trail_arg,
        default=400,
        metavar="N",
        help="points kept per UAV trail (default 400)",
    )
    p.set_defaults(func=run)


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` for IPv6) -> (host, port); ValueError with the reason."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host:
        raise ValueError(f"--listen: expected HOST:PORT, got {text!r}")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"--listen: port: expected an integer, got {port!r}") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"--listen: port: expected 0..65535, got {p}")
    return host, p


def _listen_arg(text: str) -> str:
    try:
        parse_listen(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--listen: ")) from None
    return text


def _trail_arg(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if n < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= 2")
    return n


def bind_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound to (host, port), ready for uvicorn (which listens on it)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    sock.set_inheritable(True)
    return sock


def _quiet_server_class() -> type:
    import uvicorn

    class QuietServer(uvicorn.Server):
        """uvicorn's server without its signal handling (it re-raises SIGTERM after shutdown,
        so the process would die by the signal, not exit 0 with its Zenoh session closed)."""

        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            yield

    return QuietServer


def run(args: argparse.Namespace) -> int:
    import asyncio

    import uvicorn
    import zenoh

    from gcs.feed.schema import key_chunk
    from gcs.feed.watch import watch_config
    from gcs.web.picture import LivePicture
    from gcs.web.server import Hub, ZenohFeed, create_app

    _QuietServer = _quiet_server_class()

    try:
        host, port = parse_listen(args.listen)
        sock = bind_socket(host, port)
    except (ValueError, OSError) as exc:
        print(f"standoff-gcs web: {exc}", file=sys.stderr)
        return 2
    mission_key = key_chunk(args.mission) if args.mission else "*"
    try:
        session = zenoh.open(watch_config(args.zenoh_config, args.connect))
    except (zenoh.ZError, OSError, ValueError) as exc:
        sock.close()
        print(f"standoff-gcs web: cannot open the Zenoh session: {exc}", file=sys.stderr)
        return 2
    hub = Hub(LivePicture(trail_points=args.trail))
    feed = ZenohFeed(session, mission_key, hub)
    app = create_app(hub, feed.run)
    bound = sock.getsockname()
    shown = f"[{bound[0]}]" if ":" in bound[0] else bound[0]
    url = f"http://{shown}:{bound[1]}/"
    config = uvicorn.Config(
        app, log_level="warning", ws="websockets-sansio", lifespan="on", access_log=False
    )
    server = _QuietServer(config)

    async def serve() -> None:
        loop = asyncio.get_running_loop()

        def stop() -> None:
            if server.should_exit:
                server.force_exit = True  # a second Ctrl-C: do not wait for the pages
            server.should_exit = True

        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop)
        task = loop.create_task(server.serve(sockets=[sock]))
        while not server.started and not task.done():
            await asyncio.sleep(0.01)
        if server.started:  # listening now: the page can be opened
            print(f"standoff-gcs web: serving {url}", flush=True)
            log.info("web: serving %s, feed %s", url, args.zenoh_config or args.connect)
        await task

    try:
        asyncio.run(serve())
    finally:
        sock.close()
        session.close()
    return 0


__all__ = ["DEFAULT_LISTEN", "bind_socket", "parse_listen", "register", "run"]
