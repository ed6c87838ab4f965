"""Untrusted scenarios are parsed and built in a worker process, under a time budget
(:func:`vet`): past the budget the worker is killed and the request answered 413, so a
scenario that would take minutes (a placement that cannot succeed, a huge YAML file)
neither blocks the event loop nor keeps one of the server's threads (and the GIL) busy.

One worker per server process, started on first use (its start-up is not counted in the
budget) and shared by the process's apps (the tests start many); it ends with the
process. One scenario is checked at a time: others wait their budget for it, then 503.
"""

from __future__ import annotations

import asyncio
import atexit
import multiprocessing as mp
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from fastapi import HTTPException

from covcon import sim

from ._errors import invalid

__all__ = ["close", "vet"]

START_S = 120.0  # s for a fresh worker to import the engine


def _ready() -> None:
    """A no-op: returns once the worker has started and imported the engine."""


def _check(text: str | None, data: dict | None, name: str, seed: int | None) -> dict:
    """Parse (``text`` in the format ``name`` gives, or ``data``), build, and return the
    scenario as JSON data; ScenarioError / ValueError naming what is wrong."""
    sc = sim.parse_scenario_text(text, name) if text is not None else sim.parse_scenario(data)
    sim.build(sc, seed)
    return sc.model_dump(mode="json", by_alias=True)


class _Worker:
    def __init__(self) -> None:
        self._slot = threading.Lock()  # one check at a time
        self._pool: ProcessPoolExecutor | None = None

    async def run(self, budget: float, *args: Any) -> dict:
        """``_check(*args)`` in the worker; TimeoutError past ``budget`` (the worker is
        killed), Busy while another check holds the worker for over ``budget``."""
        end = time.monotonic() + budget
        while not self._slot.acquire(blocking=False):
            if time.monotonic() > end:
                raise _Busy
            await asyncio.sleep(0.02)
        try:
            pool = self._pool or await self._start()
            return await asyncio.wait_for(asyncio.wrap_future(pool.submit(_check, *args)),
                                          budget)
        except (TimeoutError, asyncio.CancelledError, BrokenProcessPool):
            # over budget, the client gone, or the worker died (killed, out of memory)
            await asyncio.to_thread(self.close)
            raise
        finally:
            self._slot.release()

    async def _start(self) -> ProcessPoolExecutor:
        self._pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"),
                                         initializer=sim.init_worker)
        try:
            await asyncio.wait_for(asyncio.wrap_future(self._pool.submit(_ready)), START_S)
        except TimeoutError:  # not the scenario's doing: the machine is overloaded
            await asyncio.to_thread(self.close)
            raise _Busy from None
        return self._pool

    def close(self) -> None:
        """Kill the worker (a fresh one starts on the next check)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        sim.end_pool(pool)


class _Busy(Exception):
    pass


_WORKER = _Worker()
close = _WORKER.close  #: end the worker process (the app's shutdown; a later check starts one)
atexit.register(close)


async def vet(budget: float, loc: tuple[str, ...], *, text: str | None = None,
              data: dict | None = None, name: str = "scenario", seed: int | None = None
              ) -> dict:
    """The scenario (``text`` in format ``name``, or ``data``) parsed, built (with ``seed``)
    and returned as JSON data, within ``budget`` s: 422 naming ``loc`` when it is invalid,
    413 when it takes longer, 503 while another check holds the worker."""
    try:
        return await _WORKER.run(budget, text, data, name, seed)
    except TimeoutError:
        raise HTTPException(413, f"the scenario took over {budget:g} s to parse and build "
                                 f"(the limit); make it smaller: fewer agents, vertices or "
                                 f"links, a placement that fits") from None
    except _Busy:
        raise HTTPException(503, "another scenario is being checked; retry",
                            headers={"Retry-After": "1"}) from None
    except BrokenProcessPool:
        raise HTTPException(413, "checking the scenario ended its worker process (out of "
                                 "memory?); make it smaller") from None
    except ValueError as exc:  # ScenarioError, and the engine's own
        raise invalid(loc, str(exc)) from None
    except ArithmeticError as exc:  # (values the checks let by that still overflow)
        raise invalid(loc, f"the scenario cannot be built: {type(exc).__name__}: {exc}"
                      ) from None
