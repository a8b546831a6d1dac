"""Bounded soak: many concurrent realtime games for a fixed time on the whole stack.

Starts a private mosquitto and every service as its own process (``pegtwin.runtime.stack``), keeps
``--games`` games running for ``--seconds`` (starting a new one whenever one ends), and prints one JSON
object: each service's RSS at start and end and its growth, QoS 1 messages lost (moves the planner never
planned, plan segments missing from a game's contiguous index range), poses seen, dead letters, games
finished. The baseline in the same run is the first minute's RSS of each service: growth is measured
against it, so start-up allocations do not count as a leak.
"""

from __future__ import annotations

import argparse
import json
import random
import threading
import time
import uuid
from collections import defaultdict
from pathlib import Path
from typing import Any

from pegtwin.bus import Bus
from pegtwin.contracts import DeadLetter, GameRequest, Move, PlanSegment, Pose
from pegtwin.contracts import topics as t
from pegtwin.runtime.broker import MosquittoBroker
from pegtwin.runtime.stack import Stack


def rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


class Tally:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.moves: dict[str, set[int]] = defaultdict(set)
        self.planned: dict[str, set[int]] = defaultdict(set)
        self.segments: dict[str, list[int]] = defaultdict(list)
        self.poses: dict[str, int] = defaultdict(int)
        self.finished: set[str] = set()
        self.dead_letters = 0

    def on(self, topic: str, msg: Any) -> None:
        with self.lock:
            if isinstance(msg, Move):
                self.moves[msg.game_id].add(msg.seq)
            elif isinstance(msg, PlanSegment):
                self.segments[msg.game_id].append(msg.index)
                if msg.seq > 0:
                    self.planned[msg.game_id].add(msg.seq)
            elif isinstance(msg, Pose):
                self.poses[msg.game_id] += 1
                if msg.last:
                    self.finished.add(msg.game_id)
            elif isinstance(msg, DeadLetter):
                self.dead_letters += 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--games", type=int, default=50, help="concurrent games")
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--services", default="solver,planner,animator,renderer",
                    help="services to run (the gateway adds nothing to the bus load)")
    ap.add_argument("--renderer-size", default="320x240")
    args = ap.parse_args()
    broker = MosquittoBroker(persistence=False)
    broker.start()
    services = tuple(args.services.split(","))
    extra = {"renderer": ["--size", args.renderer_size]} if "renderer" in services else {}
    tally = Tally()
    with Stack(broker.url, services, extra, quiet=True) as stack:
        watch = Bus(broker.url, "gateway", "soak-watch", announce=False, queue_size=1_000_000)
        for ch in ("moves", "plan", "pose"):
            watch.subscribe(t.game_filter(ch), tally.on, qos=1)
        watch.subscribe(f"{t.ROOT}/deadletter/+", tally.on, DeadLetter)
        watch.start()
        client = Bus(broker.url, "gateway", "soak-client", announce=False)
        client.start()
        time.sleep(3.0)
        pids = {p.instance: p.popen.pid for p in stack.procs if p.popen}
        rss0: dict[str, float] = {}
        started: list[str] = []
        rng = random.Random(7)
        t0 = time.monotonic()
        samples: list[dict[str, float]] = []
        while time.monotonic() - t0 < args.seconds:
            with tally.lock:
                running = [g for g in started if g not in tally.finished]
            for _ in range(args.games - len(running)):
                gid = f"soak-{uuid.uuid4().hex[:10]}"
                started.append(gid)
                client.publish(t.REQUESTS_GAME, GameRequest(game_id=gid, score=rng.choice([1, 2, 3, 8, 18, 26]),
                                                            realtime=True, fps=60))
            elapsed = time.monotonic() - t0
            sample = {name: rss_mb(pid) for name, pid in pids.items()}
            samples.append(sample)
            if not rss0 and elapsed >= min(60.0, args.seconds / 3):
                rss0 = sample
            time.sleep(1.0)
        time.sleep(5.0)
        end = {name: rss_mb(pid) for name, pid in pids.items()}
        with tally.lock:
            lost_moves = sum(len(tally.moves[g] - tally.planned[g]) for g in tally.finished)
            lost_segments = sum(max(ix) + 1 - len(set(ix)) for ix in tally.segments.values() if ix)
            out = {
                "games_concurrent": args.games,
                "seconds": args.seconds,
                "games_started": len(started),
                "games_finished": len(tally.finished),
                "poses_received": sum(tally.poses.values()),
                "qos1_lost": {"moves_not_planned_in_finished_games": lost_moves,
                              "plan_segments_missing": lost_segments},
                "dead_letters": tally.dead_letters,
                "rss_mb": {name: {"baseline": round(rss0.get(name, float("nan")), 1), "end": round(v, 1),
                                  "growth": round(v - rss0.get(name, v), 1),
                                  "peak": round(max(s.get(name, 0.0) for s in samples), 1)}
                           for name, v in end.items()},
                "restarts": {p.instance: p.restarts for p in stack.procs},
                "watcher_dropped_qos0": watch.stats.dropped,
            }
        watch.close()
        client.close()
    broker.close()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
