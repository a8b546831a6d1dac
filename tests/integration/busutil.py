"""Helpers for integration tests: collect messages from a real broker and wait for conditions."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from pegtwin.bus import Bus
from pegtwin.contracts import Message


class Collector:
    """Subscribes (through the real bus) and keeps every message, decoded, with its topic."""

    def __init__(self, broker_url: str, *filters: str, raw: bool = False, service: str = "gateway") -> None:
        self.items: list[tuple[str, Any]] = []
        self._cv = threading.Condition()
        self.bus = Bus(broker_url, service, announce=False, queue_size=1_000_000)
        for f in filters:
            if raw:
                self.bus.subscribe_raw(f, self._add)
            else:
                self.bus.subscribe(f, self._add)
        self.bus.start()

    def _add(self, topic: str, item: Any) -> None:
        with self._cv:
            self.items.append((topic, item))
            self._cv.notify_all()

    def wait_for(self, pred: Callable[[list[tuple[str, Any]]], bool], timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        with self._cv:
            while not pred(self.items):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(left)
            return True

    def of(self, kind: type[Message]) -> list[Any]:
        with self._cv:
            return [m for _, m in self.items if isinstance(m, kind)]

    def close(self) -> None:
        self.bus.close()
