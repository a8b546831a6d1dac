"""Retained game state ages out: the expiry bookkeeping (3.1.1) and the MQTT 5 property (in-memory bus)."""

from __future__ import annotations

import pytest

from pegtwin.bus.expiry import RetainedExpiry, expiry_from_env
from pegtwin.bus.memory import MemoryBroker
from pegtwin.contracts import GameStatus
from pegtwin.contracts import topics as t


def test_topics_are_due_once_their_last_publish_is_old_enough() -> None:
    e = RetainedExpiry(10.0)
    e.published("a", False, 0.0)
    e.published("b", False, 5.0)
    e.published("a", False, 6.0)  # republished: its clock restarts
    assert e.due(9.9) == []
    assert e.due(15.0) == ["b"]
    assert e.due(15.0) == [] and len(e) == 1
    e.published("a", True, 16.0)  # cleared by hand: nothing left to expire
    assert e.due(100.0) == [] and len(e) == 0


def test_expiry_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("PEGTWIN_RETAINED_EXPIRY_S", raising=False)
    assert expiry_from_env() == 86400.0
    monkeypatch.setenv("PEGTWIN_RETAINED_EXPIRY_S", "90")
    assert expiry_from_env() == 90.0
    for bad in ("soon", "0", "-5"):
        monkeypatch.setenv("PEGTWIN_RETAINED_EXPIRY_S", bad)
        with pytest.raises(ValueError, match="PEGTWIN_RETAINED_EXPIRY_S"):
            expiry_from_env()


def test_only_retained_game_state_is_noted_for_expiry_on_3_1_1() -> None:
    now = [100.0]
    broker = MemoryBroker()
    bus = broker.bus("solver", "s", protocol="3.1.1", retained_expiry_s=60.0, clock=lambda: now[0], announce=False)
    bus.start()
    bus.publish(t.game("g1", "status"), GameStatus(game_id="g1", phase="done"))
    bus.publish(t.game("g1", "moves"), GameStatus(game_id="g1", phase="done"), qos=1)  # not retained: not noted
    assert bus.expiry.due(159.0) == [] and bus.expiry.due(160.0) == [t.game("g1", "status")]
