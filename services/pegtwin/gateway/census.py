"""The census table (how many games end with each score), read once, on first request.

The solver owns the computation and caches its table on disk; the gateway only
opens that table off the event loop the first time someone asks and keeps the
answer. It never builds the table itself: on a fresh machine the solver is doing
that already, and two builds would fight over the same cores. Until the table
exists the census is unavailable, with the reason, and asked again next time.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

Provider = Callable[[], Any]


class CensusNotReady(RuntimeError):
    """The solver has not finished its table yet."""


def solver_census() -> Any:
    """The solver's census (layers, dead ends per score, build time) as JSON-ready data."""
    from ..solver.bitboard import load_geometry  # late: the solver pulls in numba
    from ..solver.table import cache_root, open_table

    table = open_table(load_geometry())
    if table is None:
        raise CensusNotReady(f"the solver has not built its table under {cache_root()} yet; try again shortly")
    return table.census.to_json()



class Census:
    """Computes ``provider()`` at most once, in a worker thread; concurrent callers wait for the same result."""

    def __init__(self, provider: Provider = solver_census) -> None:
        self._provider = provider
        self._result: Any = None
        self._done = False
        self._lock: asyncio.Lock | None = None

    async def get(self) -> Any:
        if self._done:
            return self._result
        if self._lock is None:
            self._lock = asyncio.Lock()
        async with self._lock:
            if not self._done:
                self._result = await asyncio.get_running_loop().run_in_executor(None, self._provider)
                self._done = True
        return self._result
