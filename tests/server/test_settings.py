"""Server settings: the engine's threads per live run."""

import pytest
from pydantic import ValidationError

from covcon.server._settings import Settings


def test_engine_threads_default_is_automatic(monkeypatch):
    monkeypatch.delenv("COVCON_ENGINE_THREADS", raising=False)
    monkeypatch.setenv("COVCON_THREADS", "3")  # read by sim.fit_threads, not a setting
    assert Settings().engine_threads is None


def test_engine_threads_explicit(monkeypatch):
    assert Settings(engine_threads=2).engine_threads == 2
    monkeypatch.setenv("COVCON_ENGINE_THREADS", "4")
    assert Settings().engine_threads == 4
    for bad in (0, 257):
        with pytest.raises(ValidationError, match="engine_threads"):
            Settings(engine_threads=bad)
