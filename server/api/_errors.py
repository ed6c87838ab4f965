"""How the API answers what it refuses: the 422 handler naming each bad field (``invalid``
raises one from a route), the 507 of a full database (``disk_full``), and ``BodyLimit``,
the middleware answering 413 for request bodies over the limit."""

from __future__ import annotations

import math
from typing import Any

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

__all__ = ["BodyLimit", "disk_full", "invalid", "validation_error"]


def invalid(loc: tuple[str | int, ...], msg: str) -> RequestValidationError:
    """A 422 for one field the schema let through (raise it)."""
    return RequestValidationError([{"loc": loc, "msg": msg, "type": "value_error"}])


async def validation_error(request: Request, exc: Exception) -> JSONResponse:
    """422 naming each field; the offending input is echoed only when JSON can hold it.

    Registered for :class:`RequestValidationError` only; typed ``Exception`` because that
    is what Starlette's handler type takes."""
    if not isinstance(exc, RequestValidationError):
        raise exc
    detail = []
    for err in exc.errors():
        item: dict[str, Any] = {"type": err.get("type", "value_error"),
                                "loc": list(err.get("loc", ())), "msg": err.get("msg", "")}
        value = err.get("input")
        if isinstance(value, str | int | bool) or (
                isinstance(value, float) and math.isfinite(value)):
            item["input"] = value
        detail.append(item)
    return JSONResponse({"detail": detail}, status_code=422)


async def disk_full(request: Request, exc: Exception) -> JSONResponse:
    """507 Insufficient Storage for a command whose write found the database full
    (``DiskFull``): nothing stored was lost; a run it hit is paused."""
    return JSONResponse({"detail": str(exc), "cause": getattr(exc, "cause", None)},
                        status_code=507, headers={"Retry-After": "60"})


class BodyLimit:
    """413 for request bodies over ``limit`` bytes, declared or streamed (chunked)."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length" and value.isdigit() and int(value) > self.limit:
                await self._too_large(send)
                return
        seen = 0
        started = False
        over = False

        async def counted() -> Message:
            nonlocal seen, over
            if over:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:  # stop reading: the app sees a gone client
                    over = True
                    return {"type": "http.disconnect"}
            return message

        async def tracked_send(message: Message) -> None:
            nonlocal started
            if over and not started:  # the app's reply to a cut body: 413 replaces it
                return
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted, tracked_send)
        except Exception:
            if not over:
                raise
        if over and not started:
            await self._too_large(send)

    async def _too_large(self, send: Send) -> None:
        body = f'{{"detail":"request body over {self.limit} bytes"}}'.encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})
