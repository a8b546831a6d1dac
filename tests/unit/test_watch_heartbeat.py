"""Watch heartbeats: announced at once, repeated every ttl_s/2, counted per holder; the gateway's hub holds a game
while an MJPEG or frame-taking WebSocket viewer is connected, and a 3D viewer that draws from poses holds none."""

from __future__ import annotations

import asyncio

import pytest

from pegtwin.bus.memory import MemoryBroker
from pegtwin.bus.watch import WatchHeartbeat
from pegtwin.contracts import Watch
from pegtwin.contracts import topics as t
from pegtwin.gateway.hub import DEFAULT_VIEWER_CHANNELS, Hub
from pegtwin.gateway.metrics import Metrics
from pegtwin.gateway.state import Games

from ..helpers import wait_until
from ..memorybus import publisher, sent


def test_a_game_added_is_announced_at_once_and_beats_go_to_every_held_game() -> None:
    broker = MemoryBroker()
    heartbeat = WatchHeartbeat(publisher(broker, "gateway"), ttl_s=4.0, watcher="me")
    heartbeat.add("g1")
    (first,) = sent(broker, Watch, t.game("g1", "watch"))
    assert (first.game_id, first.ttl_s, first.watcher) == ("g1", 4.0, "me")
    assert not broker.published[-1].retain and broker.published[-1].qos == 0
    heartbeat.add("g1")  # a second holder: no extra announcement
    heartbeat.add("g2")
    assert len(sent(broker, Watch)) == 2
    heartbeat.discard("g1")
    heartbeat.beat_all()
    assert [w.game_id for w in sent(broker, Watch)][-2:] == ["g1", "g2"]  # g1 still has one holder
    heartbeat.discard("g1")
    heartbeat.beat_all()
    assert [w.game_id for w in sent(broker, Watch)][-1:] == ["g2"] and heartbeat.games == {"g2"}
    with pytest.raises(ValueError):
        heartbeat.add("not/a game")
    with pytest.raises(ValueError):
        WatchHeartbeat(publisher(broker, "gateway"), ttl_s=0)


def test_the_thread_repeats_the_beat_until_closed() -> None:
    broker = MemoryBroker()
    with WatchHeartbeat(publisher(broker, "client"), ["g1"], ttl_s=0.02) as heartbeat:
        wait_until(lambda: len(sent(broker, Watch)) >= 3, what="three beats")  # one each 10 ms
    count = len(sent(broker, Watch))
    assert count >= 3
    heartbeat.beat_all()  # closed: the thread sent nothing more, a beat by hand still goes out
    assert len(sent(broker, Watch)) == count + 1


def test_the_hub_holds_a_game_while_a_frame_client_is_connected() -> None:
    broker = MemoryBroker()
    heartbeat = WatchHeartbeat(publisher(broker, "gateway"), watcher="gateway")
    hub = Hub(Games(), Metrics(), lambda request: None, heartbeat)

    async def run() -> None:
        poses_only = hub.join("g1", DEFAULT_VIEWER_CHANNELS)  # the 3D viewer draws from poses
        assert heartbeat.games == frozenset()
        framed = hub.join("g1", DEFAULT_VIEWER_CHANNELS | {"frame"})
        mjpeg = hub.join_mjpeg("g1")
        assert heartbeat.games == {"g1"} and len(sent(broker, Watch)) == 1
        hub.leave(framed)
        assert heartbeat.games == {"g1"}
        hub.leave_mjpeg(mjpeg)
        assert heartbeat.games == frozenset()
        hub.leave(poses_only)
        hub.watch_once("g2")  # frame.jpg: one beat, nothing held
        assert heartbeat.games == frozenset() and sent(broker, Watch)[-1].game_id == "g2"

    asyncio.run(run())
