"""The REST and WebSocket API: ``create_app(settings)``, its lifespan, middleware and routes."""

from ._app import create_app

__all__ = ["create_app"]
