"""The bus against real brokers: every message type round-trips, bad input is dead-lettered, instances split work."""

from __future__ import annotations

import socket
import threading
import uuid
from typing import Any

import paho.mqtt.client as mqtt
import pytest
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion

from pegtwin.bus import Bus, Ownership, rendezvous
from pegtwin.contracts import DeadLetter, GameRequest, Move, ServiceStatus, encode
from pegtwin.contracts import topics as t
from pegtwin.contracts.examples import examples
from pegtwin.runtime.broker import MosquittoBroker

from ..helpers import wait_until
from .busutil import Collector

pytestmark = pytest.mark.integration


def topic_for(type_name: str, gid: str) -> str:
    channel = next(c for c in t.CHANNELS if c.message == type_name)
    return channel.address.format(game_id=gid, service="solver", instance=f"i-{gid}")


@pytest.mark.parametrize("which", ["mosquitto", "amqtt"])
def test_every_type_round_trips(which: str, broker_url: str, amqtt_url: str) -> None:
    url = broker_url if which == "mosquitto" else amqtt_url
    gid = f"rt-{uuid.uuid4().hex[:8]}"
    samples = examples()
    sink = Collector(url, f"{t.ROOT}/#")
    pub = Bus(url, "solver", f"pub-{gid}", announce=False)
    pub.start()
    assert pub.protocol == ("5" if which == "mosquitto" else "3.1.1")
    for name, msg in samples.items():
        pub.publish(topic_for(name, gid), msg, qos=1, retain=False)
    want = {topic_for(n, gid) for n in samples}
    assert sink.wait_for(lambda items: want <= {tp for tp, _ in items}, 10)
    got = {tp: m for tp, m in sink.items if tp in want}
    for name, msg in samples.items():
        assert got[topic_for(name, gid)] == msg
    pub.close()
    sink.close()


def test_malformed_input_is_dead_lettered_and_service_keeps_serving(broker_url: str, game_id: str) -> None:
    letters = Collector(broker_url, t.dead_letter("planner"))
    got: list[Move] = []
    svc = Bus(broker_url, "planner", f"p-{game_id}")
    svc.subscribe(t.game(game_id, "moves"), lambda tp, m: got.append(m), Move)

    def boom(tp: str, m: GameRequest) -> None:
        raise RuntimeError("core refused it")

    svc.subscribe(t.REQUESTS_GAME + f"/{game_id}", boom, GameRequest)  # a private topic for the handler error
    svc.start()
    pub = Bus(broker_url, "solver", f"s-{game_id}", announce=False)
    pub.start()
    bad = [b"\xc1garbage", encode(GameRequest(score=1)), b"\x81\xa4type\xacpegtwin.move"]
    for i in range(1, 4):
        pub.publish_raw(t.game(game_id, "moves"), bad[i - 1], qos=1)
        pub.publish(t.game(game_id, "moves"),
                    Move(game_id=game_id, seq=i, from_cell=26, to_cell=24, over_cell=25, pegs_left=32 - i))
    pub.publish(t.REQUESTS_GAME + f"/{game_id}", GameRequest(score=1))
    assert letters.wait_for(lambda items: len(items) >= 4, 10)
    reasons = [m.reason for m in letters.of(DeadLetter)]
    assert any("not msgpack" in r for r in reasons)
    assert any("not accepted here" in r for r in reasons)
    assert any("unsupported version" in r for r in reasons)
    assert any("handler error: RuntimeError: core refused it" in r for r in reasons)
    assert all(m.service == "planner" for m in letters.of(DeadLetter))
    assert {m.payload for m in letters.of(DeadLetter)} >= set(bad)
    wait_until(lambda: len(got) >= 3, 5, "the three good moves to reach the handler")
    assert [m.seq for m in got] == [1, 2, 3]
    for b in (svc, pub, letters):
        b.close()


def test_v5_content_type_and_user_property(broker_url: str, game_id: str) -> None:
    seen: list[mqtt.MQTTMessage] = []
    subscribed = threading.Event()
    host, port = broker_url.removeprefix("mqtt://").split(":")
    raw = mqtt.Client(callback_api_version=CallbackAPIVersion.VERSION2, protocol=MQTTProtocolVersion.MQTTv5)
    raw.on_message = lambda c, u, m: seen.append(m)
    raw.on_subscribe = lambda *_: subscribed.set()
    raw.connect(host, int(port))
    raw.subscribe(t.game(game_id, "moves"), qos=1)
    raw.loop_start()
    assert subscribed.wait(10), "the broker did not acknowledge the subscription"
    pub = Bus(broker_url, "solver", f"s-{game_id}", announce=False)
    pub.start()
    pub.publish(t.game(game_id, "moves"), Move(game_id=game_id, seq=1, from_cell=26, to_cell=24, over_cell=25,
                                               pegs_left=31))
    wait_until(lambda: seen, 5, "the move to reach the plain paho client")
    raw.loop_stop()
    raw.disconnect()
    pub.close()
    props = seen[0].properties
    assert props.ContentType == "application/vnd.pegtwin.move.v1+msgpack"  # type: ignore[union-attr]
    assert ("type", "pegtwin.move") in props.UserProperty  # type: ignore[union-attr]


def test_birth_and_last_will(broker_url: str) -> None:
    inst = f"w-{uuid.uuid4().hex[:8]}"
    watcher = Collector(broker_url, t.service_status("animator", inst))
    victim = Bus(broker_url, "animator", inst)
    victim.start()
    assert watcher.wait_for(lambda items: any(m.state == "online" for _, m in items), 5)
    # Kill the socket without DISCONNECT: the broker must publish the will.
    victim._client._sock.shutdown(socket.SHUT_RDWR)  # type: ignore[union-attr]
    victim._client.loop_stop()  # type: ignore[union-attr]
    assert watcher.wait_for(lambda items: isinstance(items[-1][1], ServiceStatus)
                            and items[-1][1].state == "offline", 10)
    watcher.close()


def test_tcp_nodelay_is_set(broker_url: str) -> None:
    bus = Bus(broker_url, "gateway", announce=False)
    bus.start()
    sock = bus._client.socket()  # type: ignore[union-attr]
    assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) == 1
    bus.close()


@pytest.mark.parametrize("which", ["mosquitto", "amqtt"])
def test_bursts_arrive_whole_and_in_order(which: str, broker_url: str, amqtt_url: str, game_id: str) -> None:
    """Packets the bus builds itself (QoS 0 bursts) beside paho's own, on MQTT 5 and 3.1.1, at every length size."""
    url = broker_url if which == "mosquitto" else amqtt_url
    sink = Collector(url, f"{t.ROOT}/games/{game_id}/#", raw=True)
    pub = Bus(url, "animator", f"burst-{game_id}", announce=False)
    pub.start()
    sizes = [0, 1, 100, 127, 128, 16_000, 16_384, 70_000]  # remaining lengths of one, two and three bytes
    topics = [t.game(game_id, "pose"), f"{t.ROOT}/games/{game_id}/naïve/x"]  # a multi-byte UTF-8 topic too
    sent = [(topics[i % 2], bytes([i]) * n) for i, n in enumerate(sizes)]
    pub.publish_burst(sent[:4])
    pub.publish_raw(topics[0], b"between", qos=1)  # paho's own packet between two bursts keeps its place
    pub.publish_burst(sent[4:])
    want = [*sent[:4], (topics[0], b"between"), *sent[4:]]
    assert sink.wait_for(lambda items: len(items) >= len(want), 10)
    assert sink.items == want
    client = pub._client
    assert client is not None and client.direct_writes >= 3 and client.handed_over == 0
    pub.close()
    sink.close()


def test_publishes_leave_from_the_sending_thread(broker_url: str, game_id: str) -> None:
    """No hand-over to paho's network thread while the socket takes the bytes: the sender writes them."""
    sink = Collector(broker_url, t.game(game_id, "moves"))
    pub = Bus(broker_url, "solver", f"direct-{game_id}", announce=False)
    pub.start()
    client = pub._client
    assert client is not None
    before = client.direct_writes
    for seq in range(1, 41):
        pub.publish(t.game(game_id, "moves"), Move(game_id=game_id, seq=seq, from_cell=10, over_cell=17, to_cell=24,
                                                   pegs_left=31, total=31))
    assert sink.wait_for(lambda items: len(items) >= 40, 10)
    assert [m.seq for _, m in sink.items] == list(range(1, 41))
    assert client.direct_writes - before >= 40 and client.handed_over == 0
    pub.close()
    sink.close()


def test_burst_while_the_broker_is_away_is_counted_not_sent(fresh_mosquitto: MosquittoBroker, game_id: str) -> None:
    pub = Bus(fresh_mosquitto.url, "animator", f"away-{game_id}", announce=False)
    pub.start()
    fresh_mosquitto.stop()
    wait_until(lambda: pub._client is not None and pub._client._sock is None, 10, "the bus to notice the broker left")
    pub.publish_burst([(t.game(game_id, "pose"), b"x")] * 3)
    assert pub.stats.unsent == 3
    pub.close()


def test_shared_subscription_splits_requests(broker_url: str) -> None:
    topic = f"{t.REQUESTS_GAME}"
    counts: dict[str, list[str]] = {"a": [], "b": []}
    lock = threading.Lock()
    group = uuid.uuid4().hex[:6]
    buses = []
    for name in counts:
        # A per-test group name keeps other tests' solvers out of this split.
        bus = Bus(broker_url, "solver", f"{group}-{name}", share_group=f"solver{group}")

        def h(tp: str, m: GameRequest, n: str = name) -> None:
            with lock:
                counts[n].append(m.game_id or "")

        bus.subscribe(topic, h, GameRequest, shared=True)
        bus.start()
        buses.append(bus)
    pub = Bus(broker_url, "gateway", announce=False)
    pub.start()
    ids = [f"{group}-{i}" for i in range(40)]
    for gid in ids:
        pub.publish(topic, GameRequest(game_id=gid, score=1))

    def arrived() -> int:
        with lock:
            return sum(1 for v in counts.values() for g in v if g.startswith(group))

    wait_until(lambda: arrived() >= len(ids), 10, f"all {len(ids)} requests to reach one of the two solvers")
    mine = {n: [g for g in v if g.startswith(group)] for n, v in counts.items()}
    assert sorted(mine["a"] + mine["b"]) == sorted(ids)  # complete and disjoint
    assert mine["a"] and mine["b"]  # both instances got work
    for b in [*buses, pub]:
        b.close()


def test_ownership_splits_games_and_fails_over(broker_url: str) -> None:
    svc = "renderer"
    group = uuid.uuid4().hex[:6]
    buses: dict[str, Bus] = {}
    owners: dict[str, Ownership] = {}
    for name in ("x", "y", "z"):
        inst = f"{group}-{name}"
        bus = Bus(broker_url, svc, inst)
        owners[inst] = Ownership(bus)
        bus.start()
        buses[inst] = bus
    wait_until(lambda: all(set(buses) <= o.live for o in owners.values()), 5, "every instance to see the others live")
    games = [f"{group}-g{i}" for i in range(30)]
    claimed: dict[str, list[str]] = {g: [i for i, o in owners.items() if o.acquire(g)] for g in games}
    assert all(len(v) == 1 for v in claimed.values())
    assert len({v[0] for v in claimed.values()}) == 3
    for g, (owner,) in claimed.items():
        assert owner == rendezvous(g, frozenset(buses))
    # A newcomer leaves claimed games where they are.
    late = Bus(broker_url, svc, f"{group}-w")
    late_own = Ownership(late)
    late.start()
    # Until the newcomer has read the retained claims it would rightly think some games its own.
    wait_until(lambda: not any(late_own.responsible(g) for g in games), 10,
               "the newcomer to learn every game's live holder from the retained claims")
    assert not any(late_own.acquire(g) for g in games)
    # The owner of the first game dies: a survivor takes it over.
    victim = claimed[games[0]][0]
    buses[victim].close()
    survivors = {i: o for i, o in owners.items() if i != victim} | {f"{group}-w": late_own}
    wait_until(lambda: all(victim not in o.live and set(survivors) <= o.live for o in survivors.values()), 10,
               "every survivor to see the newcomer live and the victim gone")
    takers = [i for i, o in survivors.items() if o.acquire(games[0])]
    assert len(takers) == 1
    for i, b in buses.items():
        if i != victim:
            b.close()
    late.close()


def test_reconnects_and_resubscribes_after_broker_restart(fresh_mosquitto: MosquittoBroker, game_id: str) -> None:
    got: list[Any] = []
    sub = Bus(fresh_mosquitto.url, "planner", f"r-{game_id}")
    sub.subscribe(t.game(game_id, "moves"), lambda tp, m: got.append(m.seq), Move)
    sub.start()
    pub = Bus(fresh_mosquitto.url, "solver", f"rp-{game_id}", announce=False)
    pub.start()
    fresh_mosquitto.restart()
    # connects counts the second CONNACK; _subscribed is set again only once the broker acknowledged the
    # resubscription (it is cleared before connected is set), so a move published now cannot be lost.
    wait_until(lambda: sub.stats.connects >= 2 and sub.connected and sub._subscribed.is_set() and pub.connected,
               30, "both buses to reconnect and the subscriber to resubscribe")
    pub.publish(t.game(game_id, "moves"), Move(game_id=game_id, seq=7, from_cell=26, to_cell=24, over_cell=25,
                                               pegs_left=25))
    wait_until(lambda: got, 10, "the move published after the restart")
    assert got == [7]
    assert sub.stats.connects >= 2
    sub.close()
    pub.close()
