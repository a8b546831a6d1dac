"""The census table (how many games end with each score), computed once, on first request.

The solver owns the computation; the gateway only runs it off the event loop
the first time someone asks and keeps the answer.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

Provider = Callable[[], Any]


def solver_census() -> Any:
    """The solver's census table as JSON-ready data."""
    from ..solver.census import census_table  # imported late: the solver pulls in numba

    return census_table()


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
