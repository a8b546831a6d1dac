"""Retained game state ages out: on MQTT 5 the broker drops it (message expiry); on 3.1.1 the publisher does.

MQTT 3.1.1 has no message expiry, so a broker keeps a retained message until someone clears it.
:class:`RetainedExpiry` remembers when this process last published each expiring retained topic and says
which are due to be cleared. Pure: the bus feeds it and asks it, with its own clock.
"""

from __future__ import annotations

import os

DEFAULT_EXPIRY_S = 24 * 3600.0


def expiry_from_env() -> float:
    """``PEGTWIN_RETAINED_EXPIRY_S`` (seconds, > 0), else a day."""
    raw = os.environ.get("PEGTWIN_RETAINED_EXPIRY_S")
    if raw is None or raw == "":
        return DEFAULT_EXPIRY_S
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"PEGTWIN_RETAINED_EXPIRY_S must be a number of seconds, not {raw!r}") from None
    if not value > 0:
        raise ValueError(f"PEGTWIN_RETAINED_EXPIRY_S must be more than 0, not {raw!r}")
    return value


class RetainedExpiry:
    """Expiring retained topics this process published, by the time of their last publish."""

    def __init__(self, expiry_s: float) -> None:
        if not expiry_s > 0:
            raise ValueError("expiry_s must be more than 0")
        self.expiry_s = expiry_s
        self._published: dict[str, float] = {}

    def __len__(self) -> int:
        return len(self._published)

    def published(self, topic: str, payload_empty: bool, now: float) -> None:
        """A retained publish: a payload starts (or restarts) the topic's clock; an empty one clears it."""
        if payload_empty:
            self._published.pop(topic, None)
        else:
            self._published.pop(topic, None)  # re-insert: the dict stays in publish order
            self._published[topic] = now

    def due(self, now: float) -> list[str]:
        """Topics whose last publish is at least ``expiry_s`` old; they are forgotten as they are returned."""
        out = []
        for topic, at in list(self._published.items()):
            if now - at < self.expiry_s:
                break  # publish order: every later topic is younger
            out.append(topic)
            del self._published[topic]
        return out
