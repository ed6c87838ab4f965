"""What the routes share: the per-app state (``AppState``: settings, store, managers, the 3D
view, the Zenoh bridge), the typed dependencies ``Ctx``, ``Read`` and ``Auth`` (with
``full_access``: who may see server paths), the route class ``OffLoop`` (large JSON bodies
decoded in a thread), the look-ups that answer 404 / 409 (``live_run``, ``load_preset``) and
``submit``, which applies a command on a run's worker and maps the engine's errors to
HTTP."""

from __future__ import annotations

import asyncio
import base64
import binascii
import hmac
import json
from collections.abc import Callable, Coroutine
from typing import TYPE_CHECKING, Annotated, Any, Generic, TypeVar

from fastapi import Depends, HTTPException, Request, Response, WebSocketException
from fastapi.routing import APIRoute
from starlette.requests import HTTPConnection

from covcon import sim

from .._settings import Settings
from ..runs import (
    Busy,
    Conflict,
    EngineDied,
    FieldError,
    LiveRun,
    NotFound,
    RunManager,
    SweepManager,
)
from ..store import Maintenance, Store
from ._errors import invalid

if TYPE_CHECKING:
    from ..bridge import ZenohBridge
    from ..replay import ReplayService
    from ..view import View

__all__ = ["WS_PROTOCOL", "AppState", "Auth", "Ctx", "OffLoop", "Read", "full_access",
           "live_run", "load_preset", "submit"]

T = TypeVar("T")


class NotStarted(RuntimeError):
    """The app's store or a manager was asked for before the lifespan opened it."""


class _Opened(Generic[T]):
    """An app-state attribute that the lifespan sets before any request: read as a plain
    (never None) value, :class:`NotStarted` when read before that."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: object, owner: type | None = None) -> T:
        value = vars(obj).get(self.name)
        if value is None:
            raise NotStarted(f"the {self.name} is not open (the app's lifespan has not "
                             f"started)")
        return value

    def __set__(self, obj: object, value: T) -> None:
        vars(obj)[self.name] = value


class AppState:
    """What the routes share; one per app (``app.state.covcon``), filled in by the
    lifespan: ``store``, ``runs`` and ``sweeps`` before any request is served (see
    :class:`_Opened`); ``view`` and ``zenoh`` are optional by design (``None`` when
    switched off)."""

    store: _Opened[Store] = _Opened()
    runs: _Opened[RunManager] = _Opened()
    sweeps: _Opened[SweepManager] = _Opened()

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.api_url = f"http://{settings.host}:{settings.port}"
        self.viser_url: str | None = None
        self.view: View | None = None  # while the 3D view runs
        self.zenoh: ZenohBridge | None = None  # when enabled
        self.replay: ReplayService | None = None  # GET /frame's replays (the lifespan's)
        self.retention: Maintenance | None = None  # the retention thread, once started
        self.foxglove: Any = None  # the live Foxglove channel (export.FoxgloveLive), if on

    @property
    def started(self) -> bool:
        """Whether the lifespan has opened the run manager."""
        return "runs" in vars(self)


# Dependencies are ``async``: FastAPI runs a plain ``def`` one on its thread pool, two
# thread hops per request that wait on the GIL behind the engine under load.
async def _ctx(conn: HTTPConnection) -> AppState:
    return conn.app.state.covcon


Ctx = Annotated[AppState, Depends(_ctx)]


#: the WebSocket subprotocol the stream answers with; a browser, which cannot set headers
#: on a WebSocket, sends its token as a second one, ``bearer.<base64url(token)>``
WS_PROTOCOL = "covcon"


def _bearer(conn: HTTPConnection) -> str | None:
    """The token a request carries: ``Authorization: Bearer <token>``, or on a WebSocket
    the ``bearer.`` subprotocol."""
    scheme, _, given = conn.headers.get("authorization", "").partition(" ")
    if scheme.lower() == "bearer" and given:
        return given
    for proto in conn.scope.get("subprotocols", ()) if conn.scope["type"] == "websocket" else ():
        if proto.startswith("bearer."):
            b64 = proto[7:]
            try:
                return base64.urlsafe_b64decode(b64 + "=" * (-len(b64) % 4)).decode()
            except (binascii.Error, UnicodeDecodeError):
                return None
    return None


def _matches(given: str | None, token: str | None) -> bool:
    return given is not None and token is not None and hmac.compare_digest(
        given.encode(), token.encode())


def _refuse(conn: HTTPConnection, status: int, detail: str) -> Exception:
    if conn.scope["type"] == "websocket":  # closed before the handshake: 403 to the client
        return WebSocketException(code=4401 if status == 401 else 4403, reason=detail)
    return HTTPException(status, detail, headers={"WWW-Authenticate": "Bearer"})


def full_access(conn: HTTPConnection) -> bool:
    """Whether the client may do everything: no token is set, or it carries the token."""
    token = conn.app.state.covcon.settings.token
    return token is None or _matches(_bearer(conn), token)


async def _read(conn: HTTPConnection) -> None:
    """Beyond loopback, or with a read token set, every route and the stream need the
    token or the read token (``Settings.reads_need_token``)."""
    s = conn.app.state.covcon.settings
    if s.reads_need_token and not (_matches(given := _bearer(conn), s.token)
                                   or _matches(given, s.read_token)):
        raise _refuse(conn, 401, "missing or wrong bearer token (this server's reads need "
                                 "one)")


async def _auth(conn: HTTPConnection) -> None:
    """Mutating routes need ``Authorization: Bearer <COVCON_TOKEN>`` when a token is set
    (403 for the read token)."""
    s = conn.app.state.covcon.settings
    if s.token is None or _matches(given := _bearer(conn), s.token):
        return
    if _matches(given, s.read_token):
        raise _refuse(conn, 403, "the read token cannot change anything")
    raise _refuse(conn, 401, "missing or wrong bearer token")


Read = Depends(_read)  # on the whole ``/api`` router
Auth = Depends(_auth)  # for ``dependencies=[Auth]`` on the routes that change something


class _ThreadedJSON(Request):
    async def json(self) -> object:
        if not hasattr(self, "_json"):
            body = await self.body()
            self._json = (await asyncio.to_thread(json.loads, body) if len(body) > 65_536
                          else json.loads(body))
        return self._json


class OffLoop(APIRoute):
    """A route whose JSON body, when over 64 KB (an inline scenario: up to the 4 MB body
    limit, about 0.3 s to decode), is decoded in a thread instead of on the event loop."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def threaded(request: Request) -> Response:
            return await handler(_ThreadedJSON(request.scope, request.receive))

        return threaded


def live_run(ctx: AppState, run_id: str) -> LiveRun:
    """The live run ``run_id``: 404 for an unknown run, 409 for one that is stored only.

    Called in the route's body, not as a dependency, so that a bad body or query is still
    answered 422 before the run is looked up."""
    try:
        return ctx.runs.get(run_id)
    except NotFound:
        if ctx.store.run(run_id) is None:
            raise HTTPException(404, f"unknown run {run_id!r}") from None
        raise HTTPException(409, f"run {run_id!r} is stored only (ended, or from an earlier "
                                 f"server); it can be read, not changed") from None


def load_preset(name: str) -> sim.Scenario:
    """The preset scenario ``name``; 404 for an unknown one."""
    if name not in sim.list_presets():
        raise HTTPException(404, f"unknown preset {name!r}")
    return sim.load_preset(name)


async def submit(run: LiveRun, fn: Callable[[], T], quick: bool = False) -> T:
    """Apply a command on the run's worker thread (``quick``: one that does not need the
    engine, served even while it computes) and map engine errors to HTTP (503: the worker
    did not take it in time, and it was cancelled; 404, 409, 422)."""
    try:
        return await run.submit_async(fn, quick=quick)
    except Busy as exc:
        raise HTTPException(503, str(exc), headers={"Retry-After": "1"}) from None
    except EngineDied as exc:  # (the run fails at once: its worker sees it too)
        raise HTTPException(503, f"run {run.id}: {exc.cause}; the run has failed") from None
    except NotFound as exc:
        raise HTTPException(404, str(exc)) from None
    except Conflict as exc:
        raise HTTPException(409, str(exc)) from None
    except FieldError as exc:
        raise invalid(tuple(exc.loc), exc.msg) from None
