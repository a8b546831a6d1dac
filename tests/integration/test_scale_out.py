"""Scale-out on one mosquitto: 2 solvers, 2 planners, 3 animators, 12 concurrent games.

Each game must be handled by exactly one instance of each service (no duplicated moves, segments or
frames in the output), and the games must be spread across the instances.
"""

from __future__ import annotations

import os
import time
import uuid
from collections import Counter, defaultdict

import pytest

from pegtwin.bus import Bus
from pegtwin.contracts import GameClaim, GameRequest, GameStatus, Move, PlanSegment, Pose
from pegtwin.contracts import topics as t
from pegtwin.runtime.stack import Stack

from .busutil import Collector, clear_games, wait_online

pytestmark = [pytest.mark.integration, pytest.mark.slow]
INSTANCES = {"solver": 2, "planner": 2, "animator": 3}


def test_twelve_games_on_seven_instances(broker_url: str) -> None:
    run = uuid.uuid4().hex[:6]
    games = [f"scale-{run}-{i}" for i in range(12)]
    sink = Collector(broker_url, *(t.game_filter(ch) for ch in ("moves", "plan", "pose", "status")),
                     t.claim("+", "+"))
    since = time.time()
    with Stack(broker_url, tuple(INSTANCES), instances=INSTANCES, quiet=True,
               log_dir=os.environ.get("PEGTWIN_TEST_LOGS")):
        # every instance online and aware of its peers (their retained births) before the first game
        wait_online(broker_url, INSTANCES, since, timeout=120)
        # Not a wait on a condition, because none is visible from here: the instances do not expose the peers they
        # know, and each hears a peer's birth in the same broker fan-out as wait_online did. This settles their
        # dispatch; an instance that missed a peer would claim a game twice, which the test then reports.
        time.sleep(1.0)
        client = Bus(broker_url, "gateway", f"scale-{run}", announce=False)
        client.start()
        for i, gid in enumerate(games):
            client.publish(t.REQUESTS_GAME, GameRequest(game_id=gid, score=[1, 2, 3, 26][i % 4], realtime=False,
                                                                   fps=10))

        def all_done(items: list[tuple[str, object]]) -> bool:
            return {m.game_id for _, m in items if isinstance(m, Pose) and m.last} >= set(games)

        if not sink.wait_for(all_done, 240):
            pytest.fail("not every game finished: " + "; ".join(_where(sink.items, gid) for gid in games))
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
    clear_games(broker_url, games)


def _where(items: list[tuple[str, object]], gid: str) -> str:
    """How far a game got: its phase, moves, segments and poses (for a failure message)."""
    mine = [m for _, m in items if getattr(m, "game_id", None) == gid]
    phases = [m.phase for m in mine if isinstance(m, GameStatus)]
    segs = [m for m in mine if isinstance(m, PlanSegment)]
    poses = [m for m in mine if isinstance(m, Pose)]
    return (f"{gid}: phase {phases[-1] if phases else None}, {sum(isinstance(m, Move) for m in mine)} moves, "
            f"{len(segs)} segments{' (last)' if any(s.last for s in segs) else ''}, {len(poses)} poses"
            f"{' (last)' if any(p.last for p in poses) else ''}")
