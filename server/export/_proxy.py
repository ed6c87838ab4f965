"""The token in front of the live Foxglove channel beyond loopback.

The Foxglove SDK's WebSocket server has no authentication, so beyond loopback it listens on
loopback only and :class:`TokenProxy` listens on the asked address: a client that presents
the REST token (``COVCON_TOKEN``, or ``COVCON_READ_TOKEN``: the channel only reads) gets
its frames relayed both ways; any other gets 401 before the WebSocket opens. The token
goes as ``Authorization: Bearer <token>``, as a subprotocol ``bearer.<base64url(token)>``
(as the console's stream) or, for the Foxglove app, which takes only a URL, as
``?token=<token>`` (docs/foxglove.md). Put TLS in front of it (as of REST) where the
network is not trusted.
"""

from __future__ import annotations

import asyncio
import base64
import binascii
import hmac
import threading
from collections.abc import Sequence
from http import HTTPStatus
from typing import Any
from urllib.parse import parse_qs, urlsplit

from websockets.asyncio.client import connect
from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response
from websockets.typing import Subprotocol

__all__ = ["FOXGLOVE_PROTOCOLS", "TokenProxy", "given_token"]

#: the Foxglove WebSocket subprotocols, newest first (the SDK answers the first it knows)
FOXGLOVE_PROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


def given_token(request: Request) -> str | None:
    """The token a handshake carries (header, ``bearer.`` subprotocol or ``?token=``)."""
    scheme, _, value = request.headers.get("Authorization", "").partition(" ")
    if scheme.lower() == "bearer" and value:
        return value
    for offer in request.headers.get_all("Sec-WebSocket-Protocol"):
        for proto in (p.strip() for p in offer.split(",")):
            if proto.startswith("bearer."):
                b64 = proto[7:]
                try:
                    return base64.urlsafe_b64decode(b64 + "=" * (-len(b64) % 4)).decode()
                except (binascii.Error, UnicodeDecodeError):
                    return None
    values = parse_qs(urlsplit(request.path).query).get("token")
    return values[0] if values else None


class TokenProxy:
    """Relays authenticated WebSocket clients on ``host:port`` (0: any free port) to the
    loopback server on ``upstream_port``; ``start`` runs it on a thread of its own."""

    def __init__(self, host: str, port: int, upstream_port: int,
                 tokens: Sequence[str]) -> None:
        if not tokens:
            raise ValueError("a token proxy needs a token")
        self.host, self.requested_port = host, port
        self.upstream = f"ws://127.0.0.1:{upstream_port}"
        self.tokens = [t.encode() for t in tokens]
        self.port: int | None = None
        self._loop = asyncio.new_event_loop()
        self._server: Any = None
        self._thread = threading.Thread(target=self._loop.run_forever,
                                        name="covcon-foxglove-proxy", daemon=True)

    def _allowed(self, given: str | None) -> bool:
        return given is not None and any(hmac.compare_digest(given.encode(), t)
                                         for t in self.tokens)

    def _check(self, conn: ServerConnection, request: Request) -> Response | None:
        if not self._allowed(given_token(request)):
            return conn.respond(HTTPStatus.UNAUTHORIZED, "missing or wrong token (this "
                                "server's Foxglove channel needs COVCON_TOKEN)\n")
        return None

    @staticmethod
    def _select(conn: ServerConnection, offered: Sequence[Subprotocol]) -> Subprotocol | None:
        for proto in FOXGLOVE_PROTOCOLS:
            if proto in offered:
                return Subprotocol(proto)
        return None

    async def _relay(self, client: ServerConnection) -> None:
        proto = client.subprotocol
        try:
            async with connect(self.upstream, subprotocols=[proto] if proto else None,
                               max_size=None, compression=None) as up:
                async def pump(src: Any, dst: Any) -> None:
                    async for msg in src:
                        await dst.send(msg)

                tasks = [asyncio.create_task(pump(client, up)),
                         asyncio.create_task(pump(up, client))]
                _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
                for t in pending:
                    t.cancel()
        except (ConnectionClosed, OSError):
            pass

    def start(self) -> TokenProxy:
        self._thread.start()
        fut = asyncio.run_coroutine_threadsafe(self._serve(), self._loop)
        try:
            fut.result(timeout=10)
        except BaseException:
            self.close()
            raise
        return self

    async def _serve(self) -> None:
        self._server = await serve(self._relay, self.host, self.requested_port,
                                   process_request=self._check,
                                   select_subprotocol=self._select, max_size=None,
                                   compression=None)
        self.port = self._server.sockets[0].getsockname()[1]

    def close(self) -> None:
        if self._server is not None:
            server = self._server

            async def stop() -> None:
                server.close()
                await server.wait_closed()

            fut = asyncio.run_coroutine_threadsafe(stop(), self._loop)
            try:
                fut.result(timeout=5)
            except Exception:
                pass
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=5)
