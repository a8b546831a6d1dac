"""The planner's service.py on the in-memory bus: moves in (repeated, reordered), checked plans out, claims,
resends answered on the replay channel, bad input dead-lettered while the game goes on."""

from __future__ import annotations

import random

from pegtwin.bus import rendezvous
from pegtwin.bus.memory import MemoryBroker
from pegtwin.checks.plan import check_plan
from pegtwin.contracts import GameClaim, Move, PlanResend
from pegtwin.contracts import topics as t

from ..games import TABLE_VI, moves_of
from ..memorybus import dead_letters, publisher, retained
from ..wiring import plan, planner

SHORT = TABLE_VI[:6]


def publish(bus: object, moves: list[Move]) -> None:
    for m in moves:
        bus.publish(t.game(m.game_id, "moves"), m)  # type: ignore[attr-defined]


def test_a_game_streamed_with_repeats_and_out_of_order_is_planned_once_in_order() -> None:
    broker = MemoryBroker()
    planner(broker)
    solver = publisher(broker, "solver")
    moves = moves_of("g1", SHORT, total=True)
    rng = random.Random(3)
    arrivals = moves + rng.sample(moves, 4)
    rng.shuffle(arrivals)
    publish(solver, arrivals)
    segs = plan(broker, "g1")
    assert [s.index for s in segs] == list(range(len(segs))) and segs[-1].last
    assert check_plan(segs, SHORT) == []
    assert dead_letters(broker, "planner") == []
    assert t.claim("g1", "planner") not in broker.retained  # released, with an empty retained payload, at its end
    cleared = [m for m in broker.published if m.topic == t.claim("g1", "planner")]
    assert cleared[0].payload and cleared[-1].payload == b"" and cleared[-1].retain


def test_the_claim_records_progress_while_the_game_is_planned() -> None:
    broker = MemoryBroker()
    planner(broker)
    publish(publisher(broker, "solver"), moves_of("g2", SHORT, total=True)[:3])
    claim = retained(broker, t.claim("g2", "planner"), GameClaim)
    segs = plan(broker, "g2")
    assert claim is not None and claim.instance == "p1" and claim.progress == segs[-1].index
    assert not segs[-1].last


def test_bad_moves_are_dead_lettered_with_their_reason_and_the_game_goes_on() -> None:
    broker = MemoryBroker()
    service = planner(broker)
    solver = publisher(broker, "solver")
    moves = moves_of("g3", SHORT, total=True)
    topic = t.game("g3", "moves")
    publish(solver, moves[:1])
    solver.publish(topic, moves[1].model_copy(update={"from_cell": 26, "over_cell": 25, "to_cell": 24}))
    solver.publish_raw(topic, b"\x93not a move", qos=1)
    solver.publish(topic, moves[2].model_copy(update={"game_id": "someone-else"}))
    publish(solver, moves[1:])
    reasons = [d.reason for d in dead_letters(broker, "planner")]
    assert len(reasons) == 3
    assert "no peg at from_cell 26" in reasons[0]
    assert "not a msgpack map" in reasons[1] or "not msgpack" in reasons[1]
    assert reasons[2] == "message of game 'someone-else' on the topic of game 'g3'"
    assert check_plan(plan(broker, "g3"), SHORT) == []
    assert "someone-else" not in service.book.games


def test_two_planners_split_the_games_and_each_game_is_planned_once() -> None:
    broker = MemoryBroker()
    names = ("a", "b")
    services = [planner(broker, n) for n in names]
    assert all(s.own.live == frozenset(names) for s in services)
    games = [f"g{i}" for i in range(8)]
    assert {rendezvous(g, set(names)) for g in games} == set(names)
    solver = publisher(broker, "solver")
    for g in games:
        publish(solver, moves_of(g, SHORT, total=True))
    for g in games:
        segs = plan(broker, g)
        assert [s.index for s in segs] == list(range(len(segs))), g
        assert check_plan(segs, SHORT) == []
    assert all(s.bus.stats.per_channel_out.get("plan", 0) > 0 for s in services)


def test_a_resend_is_answered_on_the_replay_channel_from_the_asked_index() -> None:
    broker = MemoryBroker()
    planner(broker)
    solver = publisher(broker, "solver")
    publish(solver, moves_of("g4", SHORT, total=True))
    live = plan(broker, "g4")
    animator = publisher(broker, "animator")
    animator.publish(t.game("g4", "resend"), PlanResend(game_id="g4", service="animator", instance="a1",
                                                        from_index=3))
    again = plan(broker, "g4", t.replay("g4"))
    assert again == [s for s in live if s.index >= 3]
    assert plan(broker, "g4") == live  # nothing repeated on the live plan channel
    animator.publish(t.game("g4", "resend"), PlanResend(game_id="g5", service="animator", instance="a1"))
    assert dead_letters(broker, "planner")[-1].reason == "message of game 'g5' on the topic of game 'g4'"
