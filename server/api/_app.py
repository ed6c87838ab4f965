"""The application factory, ``create_app(settings)``: the app and its state, the lifespan,
the Host / Origin guard, CORS and the body limit, the 422 handler, the ``/api`` routes,
and the console (``/`` with its Content-Security-Policy, and its ``/assets``)."""

from __future__ import annotations

from importlib import resources

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from .._settings import Settings
from ..store import DiskFull
from . import routes
from ._deps import AppState
from ._errors import BodyLimit, disk_full, validation_error
from ._fast import LiveState
from ._guard import Guard, console_headers
from ._lifespan import lifespan
from ._links import install as install_links
from .routes.meta import version

__all__ = ["create_app"]

#: the console's files: package data of ``covcon.web_assets`` (read from the installed package)
WEB = "covcon.web_assets"


def create_app(settings: Settings | None = None) -> FastAPI:
    """The CovCon server application (start it with uvicorn, one process, one worker)."""
    settings = settings or Settings()
    settings.check()
    app = FastAPI(title="CovCon", version=version(), lifespan=lifespan,
                  description="Cooperative coverage mission console: scenarios, live runs, "
                              "operator edits, metrics and sweeps.")
    app.state.covcon = AppState(settings)
    # Innermost middleware (each one added later wraps it): CORS and every check apply.
    app.add_middleware(LiveState)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["*"], allow_headers=["*"],
                           expose_headers=["X-Next-Since-Step", "X-Next-Since-Seq"])
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    app.add_middleware(Guard, host=settings.host, trusted_hosts=settings.trusted_hosts,
                       origins=settings.cors_origins)  # outermost: before anything answers
    app.add_exception_handler(RequestValidationError, validation_error)
    app.add_exception_handler(DiskFull, disk_full)
    app.include_router(routes.router)
    install_links(app)  # OpenAPI links: the ids one operation returns and others take
    app.add_api_route("/", console, methods=["GET"], include_in_schema=False)
    app.mount("/assets", StaticFiles(packages=[(WEB, ".")]), name="assets")
    return app


async def console(request: Request) -> HTMLResponse:
    """The operator's console page."""
    return HTMLResponse(resources.files(WEB).joinpath("index.html").read_text("utf-8"),
                        headers=console_headers(request.headers.get("host", ""),
                                                request.app.state.covcon.viser_url))
