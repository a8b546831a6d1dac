"""Replay planning: pacing, channel choice and renaming, from a real MCAP recording."""

from __future__ import annotations

import threading
from pathlib import Path

from pegtwin.contracts import GameRequest, GameStatus, Move, ServiceStatus, decode, encode
from pegtwin.contracts import topics as t
from pegtwin.recording import RecordingWriter, read_recording
from pegtwin.runtime.replay import Outgoing, plan_replay, publish_paced
from tests.helpers import FakeClock


def write(path: Path) -> None:
    with RecordingWriter(path) as rec:
        rec.write(t.service_status("solver", "0"),
                  encode(ServiceStatus(service="solver", instance="0", state="online")), 100.0)
        rec.write(t.REQUESTS_GAME, encode(GameRequest(game_id="g", score=1)), 100.0)
        rec.write(t.game("g", "status"), encode(GameStatus(game_id="g", phase="solving")), 100.5)
        rec.write(t.game("g", "moves"),
                  encode(Move(game_id="g", seq=1, from_cell=10, over_cell=17, to_cell=24, pegs_left=31)), 101.5)


def test_plan_keeps_game_channels_paced_from_the_first(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    write(path)
    plan = plan_replay(read_recording(path))
    assert [(p.topic, p.delay) for p in plan] == [(t.game("g", "status"), 0.0), (t.game("g", "moves"), 1.0)]
    assert plan[0].retain is True and plan[0].qos == 1 and plan[1].retain is False
    fast = plan_replay(read_recording(path), speed=4.0)
    assert [p.delay for p in fast] == [0.0, 0.25]


def test_plan_renames_the_game_in_topic_and_payload(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    write(path)
    plan = plan_replay(read_recording(path), frozenset({"moves"}), as_game="again")
    assert [p.topic for p in plan] == [t.game("again", "moves")]
    assert decode(plan[0].payload, Move).game_id == "again"


class RecordingBus:
    def __init__(self, clock: FakeClock) -> None:
        self.clock = clock
        self.sent: list[tuple[float, str]] = []

    def publish_raw(self, topic: str, payload: bytes, *, qos: int = 0, retain: bool = False) -> None:
        self.sent.append((self.clock.now, topic))


class SteppingStop(threading.Event):
    def __init__(self, clock: FakeClock) -> None:
        super().__init__()
        self.clock = clock

    def wait(self, timeout: float | None = None) -> bool:
        self.clock.now += timeout or 0.0
        return self.is_set()


def test_publish_paced_waits_until_each_offset() -> None:
    clock = FakeClock()
    bus = RecordingBus(clock)
    plan = [Outgoing(0.0, "a", b"x", 0, False), Outgoing(0.5, "b", b"y", 0, False), Outgoing(2.0, "c", b"z", 0, False)]
    sent = publish_paced(bus, plan, SteppingStop(clock), clock=lambda: clock.now)  # type: ignore[arg-type]
    assert sent == 3
    assert bus.sent == [(0.0, "a"), (0.5, "b"), (2.0, "c")]
