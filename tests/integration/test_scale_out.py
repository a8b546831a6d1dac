"""Scale-out on one mosquitto: 2 solvers, 2 planners, 3 animators, 12 concurrent games.

Each game must be handled by exactly one instance of each service (no duplicated moves, segments or
frames in the output), and the games must be spread across the instances.
"""

from __future__ import annotations

import time
import uuid
from collections import Counter, defaultdict

import pytest

from pegtwin.bus import Bus
from pegtwin.contracts import GameClaim, GameRequest, GameStatus, Move, PlanSegment, Pose
from pegtwin.contracts import topics as t
from pegtwin.runtime.stack import Stack

from .busutil import Collector

pytestmark = [pytest.mark.integration, pytest.mark.slow]
INSTANCES = {"solver": 2, "planner": 2, "animator": 3}


def test_twelve_games_on_seven_instances(broker_url: str) -> None:
    run = uuid.uuid4().hex[:6]
    games = [f"scale-{run}-{i}" for i in range(12)]
    sink = Collector(broker_url, *(t.game_filter(ch) for ch in ("moves", "plan", "pose", "status")),
                     t.claim("+", "+"))
    with Stack(broker_url, tuple(INSTANCES), instances=INSTANCES, quiet=True):
        time.sleep(3.0)  # every instance online and aware of its peers before the first game
        client = Bus(broker_url, "gateway", f"scale-{run}", announce=False)
        client.start()
        for i, gid in enumerate(games):
            client.publish(t.REQUESTS_GAME, GameRequest(game_id=gid, score=[1, 2, 3, 26][i % 4], realtime=False,
                                                                   fps=10))

        def all_done(items: list[tuple[str, object]]) -> bool:
            return {m.game_id for _, m in items if isinstance(m, Pose) and m.last} >= set(games)

        assert sink.wait_for(all_done, 240), "not every game finished"
        client.close()
    mine = [(tp, m) for tp, m in sink.items if getattr(m, "game_id", None) in games]
    # Exactly once: no move, segment or frame twice.
    for kind, key in ((Move, "seq"), (PlanSegment, "index"), (Pose, "frame")):
        per_game = Counter((m.game_id, getattr(m, key)) for _, m in mine if isinstance(m, kind))
        assert max(per_game.values()) == 1, f"{kind.__name__} duplicated: {per_game.most_common(1)}"
    # One instance per service per game, spread over the instances.
    owners: dict[str, dict[str, set[str]]] = defaultdict(lambda: defaultdict(set))
    for _, m in mine:
        if isinstance(m, GameClaim):
            owners[m.service][m.game_id].add(m.instance)
        if isinstance(m, GameStatus) and m.instance:
            owners["solver"][m.game_id].add(m.instance)
    for service, count in INSTANCES.items():
        per_game = owners[service]
        assert set(per_game) == set(games), f"{service}: games without an owner"
        assert all(len(v) == 1 for v in per_game.values()), f"{service}: a game had two owners"
        used = {next(iter(v)) for v in per_game.values()}
        assert len(used) >= 2, f"{service}: all games went to one instance"
        assert len(used) <= count
    sink.close()
