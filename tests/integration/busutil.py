"""Helpers for integration tests: collect messages from a real broker and wait for conditions."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from pegtwin.bus import Bus
from pegtwin.contracts import Message, ServiceStatus
from pegtwin.contracts import topics as t


class Collector:
    """Subscribes (through the real bus) and keeps every message, decoded, with its topic."""

    def __init__(self, broker_url: str, *filters: str, raw: bool = False, service: str = "gateway",
                 persistent: bool = False, instance: str | None = None) -> None:
        """``persistent`` (with a unique ``instance``) keeps the session, so a broker restart loses nothing."""
        self.items: list[tuple[str, Any]] = []
        self._cv = threading.Condition()
        self.bus = Bus(broker_url, service, instance, announce=False, queue_size=1_000_000, persistent=persistent)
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


def wait_online(broker_url: str, instances: dict[str, int], since: float, timeout: float = 60.0) -> None:
    """Block until every instance ``<service>-<i>`` has said online after ``since`` (unix time).

    A fixed sleep is not enough on a loaded machine: a request published before the solver has
    subscribed is lost, as MQTT intends.
    """
    want = {f"{svc}-{i}" for svc, n in instances.items() for i in range(n)}
    sink = Collector(broker_url, t.service_status("+", "+"))

    def online(items: list[tuple[str, Any]]) -> bool:
        state: dict[str, bool] = {}
        for _, m in items:
            if isinstance(m, ServiceStatus) and m.instance in want:
                state[m.instance] = m.state == "online" and (m.started or 0.0) >= since
        return all(state.get(i, False) for i in want)

    try:
        assert sink.wait_for(online, timeout), f"not every service came online in {timeout} s: {sorted(want)}"
    finally:
        sink.close()


def clear_games(broker_url: str, game_ids: list[str]) -> None:
    """Clear the retained solution and status of finished test games: the session broker is shared."""
    bus = Bus(broker_url, "gateway", announce=False)
    bus.start()
    for gid in game_ids:
        for channel in ("solution", "status"):
            bus.clear_retained(t.game(gid, channel))
    bus.close()
