"""Bad input on every input topic while a valid game runs: every service survives, every bad payload is
dead-lettered with its reason, and the valid game plays on as if nothing had happened.

Over 10,000 malformed payloads (tests/fuzz_payloads.py) go out at QoS 1 to every topic a service reads,
many of them named after the valid game itself, plus moves no game can hold on every game's move topic.
A payload counts as handled when at least one service that reads its topic dead-letters it; a service
that rejects a decoded message re-encodes it (the marker field is dropped on decode), so such a dead
letter is paired with what was sent by the re-encoded bytes.
"""

from __future__ import annotations

import re
import time
import uuid
from collections import Counter
from dataclasses import dataclass
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from pegtwin.boards import load_board
from pegtwin.bus import Bus
from pegtwin.contracts import (
    DeadLetter,
    DecodeError,
    GameRequest,
    GameStatus,
    Move,
    PlanSegment,
    Pose,
    Solution,
    decode,
    encode,
)
from pegtwin.contracts import topics as t
from pegtwin.runtime.stack import SERVICES, Stack
from tests.fuzz_payloads import illegal_moves, malformed

from .busutil import Collector, wait_online

pytestmark = [pytest.mark.integration, pytest.mark.slow]

N_MALFORMED = 10_000
N_ILLEGAL = 1_000
BATCH = 20  # payloads drawn per hypothesis example: the per-example overhead dominates otherwise
VALID_SCORE = 26  # a short game: six moves, played in real time while the payloads go out
MARKER = re.compile(rb"FZ\d{7}")
OWN_CLAIMS = ("planner", "animator", "renderer")  # the services whose Ownership reads claims
EXTRA_ARGS = {"gateway": ["--port", "0"], "renderer": ["--size", "160x120", "--no-shadows"]}


@dataclass(frozen=True)
class Target:
    topic: str
    type_name: str
    game_id: str | None


def input_targets(game_ids: tuple[str, ...]) -> list[Target]:
    """Every topic some service reads, from the contract's channel table, for each game id."""
    out: list[Target] = []
    for ch in t.CHANNELS:
        if ch.name == "deadletter" or ch.encoding != "msgpack":
            continue  # the gateway drops a bad dead letter rather than answer it with another; JSON has no reader
        names = set(re.findall(r"\{(\w+)\}", ch.address))
        if not names:
            out += [Target(ch.address, ch.message, gid) for gid in game_ids]
        elif names == {"game_id"}:
            out += [Target(ch.address.format(game_id=gid), ch.message, gid) for gid in game_ids]
        elif names == {"service", "game_id"}:
            out += [Target(ch.address.format(service=s, game_id=gid), ch.message, gid)
                    for s in OWN_CLAIMS for gid in game_ids]
        elif names == {"service", "instance"}:
            out += [Target(ch.address.format(service=s, instance="fz-instance"), ch.message, None) for s in SERVICES]
        else:
            raise AssertionError(f"channel {ch.name} ({ch.address}): say which services read it")
    return out


def draw_payloads(targets: list[Target], game_ids: tuple[str, ...]) -> list[tuple[str, str, bytes]]:
    """(marker, topic, payload) for N_MALFORMED malformed payloads and N_ILLEGAL illegal moves to ``game_ids``."""
    board = load_board()
    jumps, holes = frozenset(board.jumps()), len(board.cells)
    out: list[tuple[str, str, bytes]] = []
    pick_target, pick_game = st.sampled_from(targets), st.sampled_from(game_ids)  # built once: cheaper draws

    @settings(max_examples=N_MALFORMED // BATCH, database=None, deadline=None,
              suppress_health_check=list(HealthCheck), phases=[Phase.generate])
    @given(st.data())
    def collect(data: st.DataObject) -> None:
        batch: list[tuple[str, str, bytes]] = []  # kept only when the example completes (no overrun)
        for i in range(BATCH + BATCH * N_ILLEGAL // N_MALFORMED):
            marker = f"FZ{len(out) + i:07d}"
            if i < BATCH:
                target = data.draw(pick_target)
                batch.append((marker, target.topic, data.draw(malformed(target.type_name, marker, target.game_id))))
                continue
            gid = data.draw(pick_game)
            payload = data.draw(illegal_moves(gid, marker, jumps, holes))
            # a distinct timestamp makes the re-encoded move (the planner's dead letter) one of a kind
            unpacked = msgpack.unpackb(payload, raw=False)
            unpacked["ts"] = 1_700_000_000.0 + len(out) + i
            batch.append((marker, t.game(gid, "moves"), msgpack.packb(unpacked, use_bin_type=True)))
        out.extend(batch)

    collect()
    return out


def _canonical(payload: bytes) -> bytes | None:
    """The bytes a service that decoded the payload would dead-letter: the message re-encoded."""
    try:
        return encode(decode(payload))
    except DecodeError:
        return None


def _decoded(items: list[tuple[str, Any]]) -> list[Any]:
    """The valid game's own messages: fuzz payloads (which carry a marker) and cleared retains left out."""
    out: list[Any] = []
    for _, payload in items:
        if not payload or MARKER.search(payload):
            continue
        out.append(decode(payload))
    return out


def test_fuzz_every_input_topic_while_a_game_runs(broker_url: str) -> None:
    run = uuid.uuid4().hex[:8]
    valid = f"fzvalid-{run}"
    game_ids = (valid, f"fz-{run}-a", f"fz-{run}-b", f"fz-{run}-c")
    started = time.time()
    with Stack(broker_url, SERVICES, EXTRA_ARGS, quiet=True) as stack:
        letters = Collector(broker_url, t.dead_letter("+"), raw=True, service="fuzzwatch")
        game = Collector(broker_url, f"{t.ROOT}/games/{valid}/#", raw=True, service="fuzzwatch")
        t0 = time.monotonic()
        # topics may name odd games too (MQTT allows them; the payload names the same id, so the contract refuses it)
        odd_ids = ("x" * 80, "ü", "a b", "$x")
        sent = draw_payloads(input_targets(game_ids + odd_ids), game_ids)  # while the services start
        drawn_s = time.monotonic() - t0
        assert len(sent) == N_MALFORMED + N_ILLEGAL
        channels = {ch.name for ch in t.CHANNELS if ch.name != "deadletter" and ch.encoding == "msgpack"}
        assert {ch.name for _, topic, _ in sent if (ch := t.channel_for(topic))} == channels, "a channel got nothing"
        wait_online(broker_url, {s: 1 for s in SERVICES}, since=started)

        pub = Bus(broker_url, "fuzzpub", announce=False)
        pub.start()
        pub.publish(t.REQUESTS_GAME, GameRequest(game_id=valid, score=VALID_SCORE, realtime=True, fps=30))
        assert game.wait_for(lambda items: any(tp.endswith("/pose") and not MARKER.search(p) for tp, p in items),
                             60), "the valid game never started"
        t1 = time.monotonic()
        for _, topic, payload in sent:
            pub.publish_raw(topic, payload, qos=1)
        published_s = time.monotonic() - t1

        by_marker = {m: topic for m, topic, _ in sent}
        by_canonical = {c: m for m, _, p in sent if (c := _canonical(p)) is not None}
        handled: dict[str, list[DeadLetter]] = {}
        stray: list[DeadLetter] = []

        def pair(items: list[tuple[str, bytes]]) -> bool:
            for _, payload in items[pair.seen:]:  # type: ignore[attr-defined]
                letter = decode(payload, DeadLetter)
                if letter.service not in SERVICES:
                    continue
                found = MARKER.search(letter.payload)
                marker = found.group().decode() if found else by_canonical.get(letter.payload)
                if marker is None:
                    stray.append(letter)
                else:
                    handled.setdefault(marker, []).append(letter)
            pair.seen = len(items)  # type: ignore[attr-defined]
            return len(handled) >= len(sent)

        pair.seen = 0  # type: ignore[attr-defined]
        all_handled = letters.wait_for(pair, 120)
        handled_s = time.monotonic() - t1
        assert game.wait_for(lambda items: any(isinstance(m, Pose) and m.last for m in _decoded(items)), 120), \
            "the valid game never finished"
        game_s = time.monotonic() - t1

        missing = [(m, by_marker[m], p[:120]) for m, _, p in sent if m not in handled]
        assert all_handled and not missing, f"{len(missing)} bad payloads never dead-lettered, e.g. {missing[:5]}"
        wrong_topic = [(m, ls[0].topic) for m, ls in handled.items() if all(lt.topic != by_marker[m] for lt in ls)]
        assert not wrong_topic, f"dead letters name another topic: {wrong_topic[:5]}"
        assert all(lt.reason for ls in handled.values() for lt in ls)
        assert not stray, f"dead letters of payloads nobody sent (the valid game's?): {stray[:3]}"
        # A service rejects a decoded message by raising ValueError; any other exception is a bug it hit.
        crashes = [(lt.service, lt.topic, lt.reason[:300]) for ls in handled.values() for lt in ls
                   if (r := re.match(r"handler error: (\w+)", lt.reason)) and r.group(1) != "ValueError"]
        assert not crashes, f"handlers raised on bad input: {crashes[:5]}"

        for proc in stack.procs:
            assert proc.popen is not None and proc.popen.poll() is None, f"{proc.instance} died"
            assert proc.restarts == 0, f"{proc.instance} restarted {proc.restarts} times"
        check_valid_game(game, broker_url, valid)
        services_per = Counter(lt.service for ls in handled.values() for lt in ls)
        print(f"\nfuzz: {len(sent)} payloads to {len(by_marker and set(by_marker.values()))} topics; drawn in "
              f"{drawn_s:.1f} s, published in {published_s:.1f} s, all dead-lettered {handled_s:.1f} s after the "
              f"first, valid game over at {game_s:.1f} s; dead letters per service {dict(services_per)}")
        assert game_s > published_s, "the valid game ended before the payloads were all out"
        pub.close()
        for collector in (letters, game):
            collector.close()


def check_valid_game(game: Collector, url: str, gid: str) -> None:
    """Every move once, the plan whole and in order, the poses in order up to the last, the right end."""
    messages = _decoded(game.items)
    moves = [m for m in messages if isinstance(m, Move)]
    segments = [m for m in messages if isinstance(m, PlanSegment)]
    poses = [m for m in messages if isinstance(m, Pose)]
    solution = next(m for m in reversed(messages) if isinstance(m, Solution))
    status = next(m for m in reversed(messages) if isinstance(m, GameStatus))
    assert solution.score == VALID_SCORE and status.phase == "done", (solution, status)
    assert [m.seq for m in moves] == list(range(1, len(solution.moves) + 1))
    assert [(m.from_cell, m.over_cell, m.to_cell) for m in moves] == \
        [(s.from_cell, s.over_cell, s.to_cell) for s in solution.moves]
    indices = [s.index for s in segments]
    assert indices == list(range(len(segments))), "plan segments missing, repeated or out of order"
    assert segments[-1].last and not any(s.last for s in segments[:-1])
    assert sorted({s.seq for s in segments if s.seq > 0}) == [m.seq for m in moves]
    frames = [p.frame for p in poses]
    assert frames == sorted(set(frames)), "poses repeated or out of order"
    assert poses[-1].last and not any(p.last for p in poses[:-1])
    assert all(p.game_id == gid for p in poses)
