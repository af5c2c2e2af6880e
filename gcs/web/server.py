"""The live map's server: Zenoh feed in, one page and a WebSocket push out (Starlette/uvicorn).

* :class:`Hub` holds the :class:`~gcs.web.picture.LivePicture` and the latest ``map`` and
  ``state`` messages, serialised once per step, and wakes every WebSocket client on a new one
  (a slow client skips to the newest state, it never holds the feed up).
* :class:`ZenohFeed` subscribes to ``standoff/<mission>/**`` and the daemon's liveliness token
  ``standoff/<mission>/alive/gcs`` (ring channels drained by an asyncio task: no work in Zenoh
  callbacks), queries the snapshot at start and again whenever the token comes back (the
  daemon restarted), and publishes a state at the end of every step (the health sample, sent
  last) and at least every :data:`HEARTBEAT_S` (so the page can tell a silent feed from a dead
  server).
* :func:`create_app` is the ASGI app: ``/`` the page (``gcs/web/static/index.html``, no
  external resources), ``/ws`` the push, ``/api/picture`` the current ``{"map", "state"}``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import AsyncIterator, Callable, Coroutine
from importlib import resources
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from gcs.feed.schema import KEY_PREFIX
from gcs.web.picture import LivePicture

log = logging.getLogger(__name__)

HEARTBEAT_S = 1.0  # a state is pushed at least this often
POLL_S = 0.02  # the feed task drains its channels this often
SNAPSHOT_TIMEOUT_S = 3.0


def _dumps(msg: Any) -> str:
    return json.dumps(msg, separators=(",", ":"), allow_nan=False)


class Hub:
    """The picture and the latest messages for the page; :meth:`publish` after each change."""

    def __init__(self, picture: LivePicture | None = None) -> None:
        self.picture = picture if picture is not None else LivePicture()
        self.version = 0
        self.map_version = 0
        self.map_json: str | None = None
        self.state_json: str = _dumps({"type": "state", "mission": None, "uavs": [], "targets": []})
        self.published_wall: float | None = None
        self._cond = asyncio.Condition()

    async def publish(self) -> None:
        """Serialise the current map (when rebuilt) and state, and wake the clients."""
        m = self.picture.map_message()
        if m is not None and self.picture.map_version != self.map_version:
            self.map_json = _dumps(m)
            self.map_version = self.picture.map_version
        age = self.picture.last_update_wall
        self.state_json = self.picture.state_json(
            feed_age_s=round(time.monotonic() - age, 3) if age is not None else None
        )
        self.published_wall = time.monotonic()
        async with self._cond:
            self.version += 1
            self._cond.notify_all()

    async def wait_newer(self, seen: int) -> int:
        """Block until :attr:`version` exceeds ``seen``; return it."""
        async with self._cond:
            await self._cond.wait_for(lambda: self.version > seen)
            return self.version

    def picture_json(self) -> dict[str, Any]:
        return {
            "map": json.loads(self.map_json) if self.map_json else None,
            "state": json.loads(self.state_json),
        }


def _mission_of_key(key: str) -> str | None:
    """``standoff/<mission>/...`` -> ``<mission>``."""
    parts = str(key).split("/")
    return parts[1] if len(parts) > 2 and parts[0] == KEY_PREFIX else None


class ZenohFeed:
    """The feed's side of the hub, on an open Zenoh session (see the module docstring).

    ``mission_key`` is a key chunk, or ``"*"`` for whichever mission answers first.
    """

    def __init__(self, session: Any, mission_key: str, hub: Hub) -> None:
        self.session = session
        self.mission_key = mission_key
        self.hub = hub
        self._query: asyncio.Task[None] | None = None
        self.snapshots = 0

    async def _requery(self, key: str) -> None:
        from gcs.feed.watch import query_snapshot

        snap = await asyncio.to_thread(query_snapshot, self.session, key, SNAPSHOT_TIMEOUT_S)
        if snap is None:
            log.warning("web: no snapshot from %s/%s/snapshot", KEY_PREFIX, key)
            return
        if self.hub.picture.apply_snapshot(snap):
            self.snapshots += 1
            log.info(
                "web: snapshot of mission %s at t=%s s", snap["mission"]["name"], snap["time_s"]
            )
            await self.hub.publish()

    def _start_query(self, key: str) -> None:
        if self._query is not None and not self._query.done():
            return
        self._query = asyncio.get_running_loop().create_task(self._requery(key))

    async def run(self) -> None:
        import zenoh

        root = f"{KEY_PREFIX}/{self.mission_key}"
        sub = self.session.declare_subscriber(f"{root}/**", zenoh.handlers.RingChannel(2048))
        alive = self.session.liveliness().declare_subscriber(
            f"{root}/alive/gcs", zenoh.handlers.RingChannel(64), history=True
        )
        pic = self.hub.picture
        try:
            self._start_query(self.mission_key)
            last_pub = 0.0
            while True:
                changed = step_end = False
                while (s := sub.try_recv()) is not None:
                    try:
                        payload = json.loads(s.payload.to_bytes())
                    except ValueError:
                        pic.ignored += 1
                        continue
                    if not isinstance(payload, dict):
                        pic.ignored += 1
                        continue
                    if pic.mission is None:
                        # nothing to draw on before the snapshot (mission, threats): ask for it
                        mk = _mission_of_key(str(s.key_expr))
                        if mk is not None:
                            self._start_query(mk)
                    changed = True
                    step_end = pic.apply(payload) or step_end
                while (tok := alive.try_recv()) is not None:
                    mk = _mission_of_key(str(tok.key_expr))
                    shown = pic.mission.get("key") if pic.mission else None
                    if shown is not None and mk != shown and pic.gcs_alive:
                        continue  # another mission's daemon while ours is alive
                    is_put = tok.kind == zenoh.SampleKind.PUT
                    log.info("web: ground station %s %s", mk, "alive" if is_put else "gone")
                    pic.set_alive(is_put)
                    changed = step_end = True  # said at once
                    if is_put and mk is not None:
                        self._start_query(mk)  # first contact or the daemon came back
                now = time.monotonic()
                if (
                    step_end
                    or (changed and now - last_pub >= 0.25)
                    or now - last_pub >= HEARTBEAT_S
                ):
                    await self.hub.publish()
                    last_pub = now
                await asyncio.sleep(POLL_S)
        finally:
            if self._query is not None:
                self._query.cancel()
            sub.undeclare()
            alive.undeclare()


def _feed_ended(task: asyncio.Task[None]) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.error(
            "web: the feed task failed; the page shows no new steps", exc_info=task.exception()
        )


def _index_html() -> str:
    return resources.files("gcs.web").joinpath("static/index.html").read_text(encoding="utf-8")


def create_app(
    hub: Hub,
    feed: Callable[[], Coroutine[Any, Any, None]] | None = None,
    *,
    title: str = "standoff",
) -> Starlette:
    """The ASGI app serving ``hub``; ``feed`` (e.g. :meth:`ZenohFeed.run`) runs for the app's
    lifetime (started at startup, cancelled at shutdown)."""
    page = _index_html()

    async def index(request: Request) -> Response:
        # the current map and state ride along with the page, so that it draws the fleet at
        # once, before its WebSocket is even open ("</" escaped: valid JSON, no early </script>)
        if hub.version == 0 or (hub.map_json is None and hub.picture.mission is not None):
            await hub.publish()
        initial = f'{{"map":{hub.map_json or "null"},"state":{hub.state_json}}}'
        escaped = initial.replace("</", "<\\/")
        tag = '<script id="initial" type="application/json">' + escaped + "</script>"
        html = page.replace("<!--INITIAL-->", tag, 1)
        return HTMLResponse(html, headers={"Cache-Control": "no-store"})

    async def picture(request: Request) -> Response:
        return JSONResponse(hub.picture_json(), headers={"Cache-Control": "no-store"})

    async def ws(websocket: WebSocket) -> None:
        await websocket.accept()
        seen, sent_map = -1, -1
        try:
            if hub.version == 0:
                await hub.publish()
            while True:
                seen = await hub.wait_newer(seen)
                if hub.map_json is not None and hub.map_version != sent_map:
                    sent_map = hub.map_version
                    await websocket.send_text(hub.map_json)
                await websocket.send_text(hub.state_json)
        except (WebSocketDisconnect, RuntimeError, OSError):
            return  # the page went away (closed, reloaded, network)

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        task: asyncio.Task[None] | None = None
        if feed is not None:
            task = asyncio.get_running_loop().create_task(feed())
            task.add_done_callback(_feed_ended)
        try:
            yield
        finally:
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task

    return Starlette(
        routes=[
            Route("/", index),
            Route("/api/picture", picture),
            WebSocketRoute("/ws", ws),
        ],
        lifespan=lifespan,
    )


__all__ = ["HEARTBEAT_S", "Hub", "ZenohFeed", "create_app"]
