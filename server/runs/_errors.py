"""The errors of run operations, each with its HTTP status (``server/api/_errors.py`` maps
them)."""

from __future__ import annotations

__all__ = ["Busy", "Conflict", "FieldError", "NotFound"]


class NotFound(LookupError):
    """An unknown id (HTTP 404)."""


class Conflict(RuntimeError):
    """An operation the run's status does not allow (HTTP 409)."""


class Busy(RuntimeError):
    """The run's worker did not take the command in time; it was cancelled (HTTP 503)."""


class FieldError(ValueError):
    """A value that passed the schema but not the run's own rules (HTTP 422)."""

    def __init__(self, loc: list[str | int], msg: str) -> None:
        super().__init__(msg)
        self.loc = loc
        self.msg = msg
