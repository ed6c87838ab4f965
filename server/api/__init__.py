"""The REST and WebSocket API, ``create_app(settings)``. Its modules: ``_app`` (the app
factory), ``_lifespan`` (start-up and shutdown), ``_deps`` (the app state and what the
routes share), ``_errors`` (the 422 handler, the body limit) and ``routes`` (one module per
resource)."""

from ._app import create_app

__all__ = ["create_app"]
