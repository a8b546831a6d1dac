"""Solver census, JIT, request latency and cold-start figures, beside a naive search from the same run.

Prints one JSON object:
- census: the full cold census of the English board (empty cache dir, warm JIT) in a subprocess of its own,
  so its peak RSS is its own: wall and CPU seconds of the census (forward enumeration with every figure) and
  of the score table (the backward fold), both passes on two threads, peak RSS in MB, time per canonical and
  distinct position (the machine is shared: ``load_avg_*`` says how busy it was, and CPU seconds are the steadier
  figure);
- naive: a pure-Python breadth-first search without symmetry or bits over the first levels, in this run,
  with its time per distinct position (the baseline the census's per-position time is set beside);
- jit: seconds to compile the kernels with an empty numba cache, and to load them from a warm one;
- warm: request-to-first-move latency p50/p99 in ms with the table cached, for the core (lookup walk) and end to
  end over a private mosquitto (client publish -> solver service -> first Move received by the client);
- cold: for every achievable score, seconds to the first move by search from the start with no table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import defaultdict
from pathlib import Path
from typing import Any

CHILD_CENSUS = """
import json, resource, sys, time
from pathlib import Path
from pegtwin.solver import table
from pegtwin.solver.bitboard import load_geometry
t = time.perf_counter()
tb = table.build(load_geometry(), Path(sys.argv[1]), show_progress=False)
wall = time.perf_counter() - t
print(json.dumps({"wall_s": wall, "phases": tb.census.phases,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "canonical": len(tb), "positions": sum(x.positions for x in tb.census.layers)}))
"""

CHILD_JIT = """
import json, sys, time, tempfile
from pathlib import Path
t0 = time.perf_counter()
from pegtwin.solver import table
from pegtwin.solver.bitboard import geometry_of, load_geometry
from pegtwin.solver.games import cold_start
from pegtwin.boards import parse_board
t1 = time.perf_counter()
small = geometry_of(parse_board({"name": "jit", "rows": 3, "cols": 5, "layout": ["ooooo"] * 3, "start_empty": [7],
    "directions": [[-1, 0], [1, 0], [0, -1], [0, 1]], "symmetry": "dihedral8", "geometry": {"spacing": 0.5,
    "top_y": 0, "thickness": 0.1, "hole_radius": 0.1, "peg_radius": 0.05, "peg_height": 0.2}}))
tb = table.build(small, Path(tempfile.mkdtemp()), show_progress=False)
tb.walk(small.start, tb.scores[0], [0.5] * 16)
t2 = time.perf_counter()
cold_start(load_geometry(), 26, 5.0)
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "census_kernels_s": t2 - t1, "search_kernels_s": t3 - t2}))
"""


def _child(code: str, *args: str, env: dict[str, str] | None = None) -> dict[str, Any]:
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True,
                         env={**os.environ, **(env or {})})
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def naive_bfs(levels: int) -> dict[str, Any]:
    """Sets of occupied cells, every jump tried on every position, no symmetry: what a first try looks like."""
    from pegtwin.boards import load_board

    board = load_board()
    jumps = board.jumps()
    level: dict[frozenset[int], int] = {frozenset(board.start): 1}
    seen = 0
    t = time.perf_counter()
    for _ in range(levels + 1):
        seen += len(level)
        nxt: dict[frozenset[int], int] = defaultdict(int)
        for pos, n in level.items():
            for f, o, to in jumps:
                if f in pos and o in pos and to not in pos:
                    nxt[(pos - {f, o}) | {to}] += n
        level = nxt
    wall = time.perf_counter() - t
    return {"levels": levels, "positions": seen, "wall_s": round(wall, 3),
            "us_per_position": round(wall / seen * 1e6, 2)}


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def warm_core(n: int) -> dict[str, Any]:
    from pegtwin.solver import table
    from pegtwin.solver.bitboard import load_geometry
    from pegtwin.solver.games import seeded_rng, table_steps

    geom = load_geometry()
    tb = table.load(geom, show_progress=False)
    scores = tb.scores
    times = []
    for i in range(n):
        t = time.perf_counter()
        next(table_steps(tb, geom.start, scores[i % len(scores)], seeded_rng(i)))
        times.append(time.perf_counter() - t)
    whole = []
    for i in range(min(n, 200)):
        t = time.perf_counter()
        list(table_steps(tb, geom.start, scores[i % len(scores)], seeded_rng(i)))
        whole.append(time.perf_counter() - t)
    return {"requests": n, "first_move_p50_ms": round(_pct(times, 0.5) * 1e3, 3),
            "first_move_p99_ms": round(_pct(times, 0.99) * 1e3, 3),
            "whole_game_p99_ms": round(_pct(whole, 0.99) * 1e3, 3)}


def warm_bus(n: int) -> dict[str, Any]:
    from pegtwin.bus import Bus
    from pegtwin.contracts import topics
    from pegtwin.contracts.game import GameRequest, Move
    from pegtwin.runtime.broker import MosquittoBroker
    from pegtwin.solver.service import SolverService

    broker = MosquittoBroker(persistence=False)
    broker.start()
    solver_bus = Bus(broker.url, "solver", "bench")
    service = SolverService(solver_bus)
    solver_bus.start()
    client = Bus(broker.url, "gateway", announce=False)
    first: dict[str, float] = {}
    sent: dict[str, float] = {}
    got = threading.Condition()

    def on_move(topic: str, m: Move) -> None:
        if m.seq == 1:
            with got:
                first[m.game_id] = time.perf_counter()
                got.notify_all()

    client.subscribe(topics.game_filter("moves"), on_move, Move)
    client.start()
    time.sleep(0.5)
    try:
        for i in range(n):
            gid = f"b-{uuid.uuid4().hex[:10]}"
            sent[gid] = time.perf_counter()
            client.publish(topics.REQUESTS_GAME, GameRequest(game_id=gid, score=1 + i % 15, seed=i))
            with got:
                got.wait_for(lambda gid=gid: gid in first, 5)
            time.sleep(0.005)
        lat = [first[g] - sent[g] for g in sent if g in first]
        service_side = list(service.first_move_s)
    finally:
        client.close()
        service.close()
        solver_bus.close()
        broker.close()
    return {"requests": n, "answered": len(lat), "first_move_p50_ms": round(_pct(lat, 0.5) * 1e3, 3),
            "first_move_p99_ms": round(_pct(lat, 0.99) * 1e3, 3),
            "in_service_p99_ms": round(_pct(service_side, 0.99) * 1e3, 3)}


def cold(limit: float) -> dict[str, Any]:
    from pegtwin.solver import table
    from pegtwin.solver.bitboard import load_geometry
    from pegtwin.solver.games import cold_start

    geom = load_geometry()
    scores = table.load(geom, show_progress=False).scores  # which scores to ask for; the search never sees it
    cold_start(geom, 26, 1.0)  # kernels loaded
    per: dict[str, float | None] = {}
    for s in scores:
        t = time.perf_counter()
        game = cold_start(geom, s, limit)
        per[str(s)] = round(time.perf_counter() - t, 4) if game is not None else None
    found = [v for v in per.values() if v is not None]
    return {"first_move_s": per, "max_s": max(found), "all_found": len(found) == len(scores)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=300)
    ap.add_argument("--naive-levels", type=int, default=7)
    ap.add_argument("--skip-census", action="store_true")
    args = ap.parse_args()
    out: dict[str, Any] = {"cpus": len(os.sched_getaffinity(0)), "load_avg_start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as empty:
        out["jit"] = {"compile_cold": _child(CHILD_JIT, env={"NUMBA_CACHE_DIR": empty}),
                      "load_warm": _child(CHILD_JIT)}
    out["naive"] = naive_bfs(args.naive_levels)
    if not args.skip_census:
        with tempfile.TemporaryDirectory() as cache:
            c = _child(CHILD_CENSUS, cache)
        c["census_s"] = c["phases"]["forward"]
        c["census_cpu_s"] = c["phases"]["forward_cpu"]
        c["table_s"] = c["phases"]["scores"]
        c["table_cpu_s"] = c["phases"]["scores_cpu"]
        c["us_per_canonical"] = round(c["census_s"] / c["canonical"] * 1e6, 3)
        c["us_per_position"] = round(c["census_s"] / c["positions"] * 1e6, 4)
        c["speedup_per_position_vs_naive"] = round(out["naive"]["us_per_position"] / c["us_per_position"], 1)
        out["census"] = c
    out["warm"] = {"core": warm_core(args.requests), "bus": warm_bus(min(args.requests, 200))}
    out["cold"] = cold(5.0)
    out["load_avg_end"] = os.getloadavg()[0]
    print(json.dumps(out))


if __name__ == "__main__":
    Path(tempfile.gettempdir()).mkdir(exist_ok=True)
    main()
