"""The planner service on a real mosquitto: moves in (repeated, out of order), checked plans out, bad input
dead-lettered, several instances splitting the games."""

from __future__ import annotations

import random
import time
from collections.abc import Iterator

import pytest

from pegtwin.bus import Bus, rendezvous
from pegtwin.checks.plan import check_plan
from pegtwin.contracts import DeadLetter, GameStatus, Move, PlanSegment
from pegtwin.contracts import topics as t
from pegtwin.game.rules import Jump
from pegtwin.planner.service import PlannerService

from ..games import TABLE_VI, moves_of
from ..helpers import wait_until
from .busutil import Collector

pytestmark = pytest.mark.integration


class Planner:
    """A planner service instance on its own bus connection, returned once a probe has reached its handler.

    ``Bus.start`` already waits for the broker's SUBACK; the probe proves, end to end, that a message
    published now is handled (a move lost here would be a test race: a deployed planner is up long before the games).
    """

    def __init__(self, url: str, instance: str, probe: Bus) -> None:
        self.bus = Bus(url, "planner", instance)
        self.service = PlannerService(self.bus)
        self.bus.start()
        gid = f"probe-{instance}"[:64]
        deadline = time.monotonic() + 10
        while self.bus.stats.per_channel_in.get("status", 0) == 0:
            assert time.monotonic() < deadline, "the planner's subscriptions never became live"
            probe.publish(t.game(gid, "status"), GameStatus(game_id=gid, phase="accepted"), retain=False)
            time.sleep(0.05)

    def close(self) -> None:
        self.service.close()
        self.bus.close()


@pytest.fixture
def solver(broker_url: str) -> Iterator[Bus]:
    bus = Bus(broker_url, "solver", f"s-{random.randrange(1 << 30)}", announce=False)
    bus.start()
    yield bus
    bus.close()


def segments(sink: Collector, game_id: str) -> list[PlanSegment]:
    return sorted((m for m in sink.of(PlanSegment) if m.game_id == game_id), key=lambda s: s.index)


def done(sink: Collector, game_id: str) -> bool:
    return any(s.last for s in segments(sink, game_id))


def publish(bus: Bus, moves: list[Move]) -> None:
    for m in moves:
        bus.publish(t.game(m.game_id, "moves"), m)


def test_a_streamed_game_is_planned_once_in_order_despite_repeats_and_reordering(
        broker_url: str, solver: Bus, game_id: str) -> None:
    sink = Collector(broker_url, t.game(game_id, "plan"))
    planner = Planner(broker_url, f"p-{game_id}", solver)
    try:
        moves = moves_of(game_id, TABLE_VI)
        rng = random.Random(7)
        arrivals = moves + rng.sample(moves, 10)
        rng.shuffle(arrivals)
        publish(solver, arrivals)
        assert sink.wait_for(lambda _: done(sink, game_id), 30), f"{len(segments(sink, game_id))} segments"
        segs = segments(sink, game_id)
        assert [s.index for s in segs] == list(range(len(segs)))  # each segment exactly once
        assert check_plan(segs, TABLE_VI) == []
    finally:
        planner.close()
        sink.close()


def test_segments_stream_before_the_game_is_complete(broker_url: str, solver: Bus, game_id: str) -> None:
    sink = Collector(broker_url, t.game(game_id, "plan"))
    planner = Planner(broker_url, f"p-{game_id}", solver)
    try:
        moves = moves_of(game_id, TABLE_VI)
        publish(solver, moves[:3])
        assert sink.wait_for(lambda _: any(s.seq == 3 and s.primitive == "place" for s in segments(sink, game_id)),
                             15)
        # Every segment the planner published for the three moves has arrived, a wrongly early last one included.
        wait_until(lambda: len(segments(sink, game_id)) >= planner.bus.stats.per_channel_out.get("plan", 0), 10,
                   "the sink to hold every segment the planner published")
        assert not done(sink, game_id) and max(s.seq for s in segments(sink, game_id)) == 3
        publish(solver, moves[3:])
        assert sink.wait_for(lambda _: done(sink, game_id), 30)
        assert check_plan(segments(sink, game_id), TABLE_VI) == []
    finally:
        planner.close()
        sink.close()


def test_bad_input_is_dead_lettered_and_the_game_goes_on(broker_url: str, solver: Bus, game_id: str) -> None:
    sink = Collector(broker_url, t.game(game_id, "plan"))
    letters = Collector(broker_url, t.dead_letter("planner"))
    planner = Planner(broker_url, f"p-{game_id}", solver)
    try:
        moves = moves_of(game_id, TABLE_VI[:8], total=True)
        topic = t.game(game_id, "moves")
        publish(solver, moves[:1])
        solver.publish(topic, moves[1].model_copy(update={"from_cell": 26, "over_cell": 25, "to_cell": 24}))
        solver.publish_raw(topic, b"\x93not a move", qos=1)
        solver.publish(topic, moves[2].model_copy(update={"game_id": "someone-else"}))
        publish(solver, moves[1:])

        def mine(items: object) -> list[DeadLetter]:
            return [d for d in letters.of(DeadLetter) if d.topic == topic]

        assert letters.wait_for(lambda _: len(mine(_)) >= 3, 15), [d.reason for d in mine(None)]
        reasons = " | ".join(d.reason for d in mine(None))
        assert "no peg at from_cell 26" in reasons
        assert "someone-else" in reasons
        assert "not msgpack" in reasons or "invalid" in reasons or "type" in reasons
        assert sink.wait_for(lambda _: done(sink, game_id), 30)
        assert check_plan(segments(sink, game_id), TABLE_VI[:8]) == []
    finally:
        planner.close()
        letters.close()
        sink.close()


def test_two_planners_split_the_games_and_each_game_is_planned_once(broker_url: str, solver: Bus,
                                                                    game_id: str) -> None:
    names = (f"a-{game_id}", f"b-{game_id}")
    games: list[str] = []
    k = 0
    while sum(rendezvous(g, set(names)) == names[0] for g in games) < 2 or \
            sum(rendezvous(g, set(names)) == names[1] for g in games) < 2:
        games.append(f"{game_id}-{k}")
        k += 1
    sink = Collector(broker_url, t.game_filter("plan"))
    first, second = Planner(broker_url, names[0], solver), Planner(broker_url, names[1], solver)
    try:
        wait_until(lambda: first.service.own.live == second.service.own.live == frozenset(names), 10,
                   "both planners to see each other live")
        jumps: list[Jump] = TABLE_VI[:6]
        for g in games:
            publish(solver, moves_of(g, jumps, total=True))
        assert sink.wait_for(lambda _: all(done(sink, g) for g in games), 30)
        for g in games:
            segs = segments(sink, g)
            assert [s.index for s in segs] == list(range(len(segs))), g  # one planner each: no repeats
            assert check_plan(segs, jumps) == []
        assert first.bus.stats.per_channel_out.get("plan", 0) > 0
        assert second.bus.stats.per_channel_out.get("plan", 0) > 0
    finally:
        first.close()
        second.close()
        sink.close()
