"""Helpers for unit tests that drive a service's wiring through the in-memory bus (``pegtwin.bus.memory``)."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

from pegtwin.bus.memory import MemoryBroker
from pegtwin.contracts import DeadLetter, Message, decode
from pegtwin.contracts import topics as t

M = TypeVar("M", bound=Message)
_watches = itertools.count(1)


def sent(broker: MemoryBroker, kind: type[M], topic: str | None = None) -> list[M]:
    """Every ``kind`` message published on the broker (on ``topic`` when given), in order."""
    out: list[M] = []
    for msg in broker.published:
        if msg.payload and (topic is None or msg.topic == topic) and _is(msg.payload, kind):
            out.append(decode(msg.payload, kind))
    return out


def dead_letters(broker: MemoryBroker, service: str) -> list[DeadLetter]:
    return sent(broker, DeadLetter, t.dead_letter(service))


def _is(payload: bytes, kind: type[Message]) -> bool:
    try:
        decode(payload, kind)
    except ValueError:
        return False
    return True


def retained(broker: MemoryBroker, topic: str, kind: type[M]) -> M | None:
    held = broker.retained.get(topic)
    return None if held is None else decode(held.payload, kind)


def publisher(broker: MemoryBroker, service: str = "test", **options: Any) -> Any:
    """A started bus that says nothing about itself: the test's hand on the wire."""
    bus = broker.bus(service, f"{service}-hand", announce=False, **options)
    bus.start()
    return bus


class Watch:
    """Decoded messages of some filters, kept as they arrive (from any thread), with a wait on a condition."""

    def __init__(self, broker: MemoryBroker, *filters: str) -> None:
        self.items: list[tuple[str, Any]] = []
        self._cv = threading.Condition()
        self.bus = broker.bus("gateway", f"watch-{next(_watches)}", announce=False)
        for f in filters:
            self.bus.subscribe(f, self._add)
        self.bus.start()

    def _add(self, topic: str, message: Any) -> None:
        with self._cv:
            self.items.append((topic, message))
            self._cv.notify_all()

    def wait_for(self, pred: Callable[[list[tuple[str, Any]]], bool], timeout: float = 30.0) -> bool:
        with self._cv:
            return self._cv.wait_for(lambda: pred(self.items), timeout)

    def of(self, kind: type[M]) -> list[M]:
        with self._cv:
            return [m for _, m in self.items if isinstance(m, kind)]


def wait_until(pred: Callable[[], bool], timeout: float = 30.0, every: float = 0.01) -> bool:
    """Poll a condition another thread makes true (a claim cleared after a game's last frame, say)."""
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            return False
        time.sleep(every)
    return True
