"""Helpers for unit tests that drive a service's wiring through the in-memory bus (``pegtwin.bus.memory``)."""

from __future__ import annotations

from typing import Any, TypeVar

from pegtwin.bus.memory import MemoryBroker
from pegtwin.contracts import DeadLetter, Message, decode
from pegtwin.contracts import topics as t

M = TypeVar("M", bound=Message)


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
