"""Planning time per move and per 31-move game, beside a naive planner in the same run.

Prints one JSON object. What it measures (wall clock, one core, this process):
- pegtwin's planner: each move of the paper's Table VI game and of random legal games planned one at a time
  (``GamePlanner.plan_move``: lattice A*, straightening, arcs, speed profile, PlanSegment building);
  p50/p99/max ms per move, and whole 31-move games (``plan_game``, closing segments included).
- baseline: the same moves planned naively: plain Dijkstra on a dense 5 cm grid whose free cells are
  recomputed against every standing peg for each search, straight grid steps at constant speed, no
  smoothing or ramps, segments built the same way.
- quality of both on the Table VI game: path points, metres run, seconds of animation, sharpest turn, and
  what the plan checker says (the naive plan turns on the spot at full speed and breaks Table I's ramps).
Wall times suffer when the machine is shared; CPU times (thread_time) beside them show the work itself.
Targets: p99 per move under 2 ms; a 31-move game under 50 ms.
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import json
import math
import os
import statistics
import time
from pathlib import Path
from typing import Any

from pegtwin.boards import load_board
from pegtwin.checks.plan import check_plan
from pegtwin.contracts import PlanSegment
from pegtwin.game.rules import Jump
from pegtwin.planner.library import load_library
from pegtwin.planner.paths import walk_graph
from pegtwin.planner.plan import GamePlanner, plan_game, random_game

ROOT = Path(__file__).resolve().parents[1]
TABLE_VI_CSV = ROOT / "tests" / "fixtures" / "paper_table_vi.csv"


def table_vi() -> list[Jump]:
    """The paper's game: from the solver's fixture when it is there, else the copy the tests share (tests/games.py)."""
    if TABLE_VI_CSV.exists():
        from pegtwin.game.csvfile import read_games

        return list(read_games(TABLE_VI_CSV.read_text())[0].moves)
    import sys

    sys.path.insert(0, str(ROOT))
    from tests.games import TABLE_VI

    return list(TABLE_VI)


def pctl(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def stats_ms(xs: list[float]) -> dict[str, float]:
    return {"n": len(xs), "p50": round(pctl(xs, 0.5) * 1e3, 3), "p99": round(pctl(xs, 0.99) * 1e3, 3),
            "max": round(max(xs) * 1e3, 3)}


def time_moves(games: list[list[Jump]]) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of each move (CPU time shows the work itself when the machine is shared)."""
    wall, cpu = [], []
    for k, moves in enumerate(games):
        planner = GamePlanner(f"b{k}")
        for f, o, t in moves:
            t0, c0 = time.perf_counter(), time.thread_time()
            planner.plan_move(f, o, t)
            cpu.append(time.thread_time() - c0)
            wall.append(time.perf_counter() - t0)
    return wall, cpu


def quality(segs: list[PlanSegment]) -> dict[str, Any]:
    """Path points, metres run, seconds of animation, sharpest turn and hardest speed change of a plan."""
    points = metres = sharpest = 0.0
    ref = load_library().speed_reference
    keys = [(s.t0 + k.t, k.speed * ref) for s in segs for k in s.params]
    for s in segs:
        points += len(s.path)
        for a, b in itertools.pairwise(s.path):
            d = math.hypot(b.x - a.x, b.z - a.z)
            metres += d
            if d > 1e-6:
                sharpest = max(sharpest, abs(b.heading - a.heading) / d)
    accel = 0.0
    for (ta, va), (tb, vb) in itertools.pairwise(keys):
        if abs(vb - va) > 1e-9:
            accel = max(accel, abs(vb - va) / (tb - ta) if tb > ta else math.inf)
    end = segs[-1].t0 + segs[-1].duration
    return {"path_points": int(points), "metres": round(metres, 2), "seconds": round(end, 2),
            "sharpest_turn_rad_per_m": round(sharpest, 2),
            "hardest_speed_change_m_per_s2": round(accel, 2) if math.isfinite(accel) else "instant"}


class NaivePlanner:
    """Dense-grid Dijkstra, free cells recomputed per search, constant speed, no smoothing."""

    RES = 0.05
    SPEED = 2.5

    def __init__(self, game_id: str) -> None:
        self.board = load_board()
        self.lib = load_library()
        self.graph = walk_graph(self.board, self.lib)
        self.clearance = self.graph.clearance
        self.n = int(4.0 / self.RES) + 1
        self.pegs = set(self.board.start)
        self.ids = {c: c for c in self.pegs}
        self.pos = self.graph.point(self.graph.start)
        self.heading = self.lib.start_heading
        self.game_id = game_id
        self.t = 0.0
        self.index = 0
        self.seq = 0

    def xy(self, i: int, j: int) -> tuple[float, float]:
        return (-2.0 + i * self.RES, -2.0 + j * self.RES)

    def cell(self, x: float, z: float) -> tuple[int, int]:
        return (round((x + 2.0) / self.RES), round((z + 2.0) / self.RES))

    def free(self, standing: set[int]) -> list[list[bool]]:
        pegs = [self.graph.cell_pos[c] for c in standing]
        grid = []
        for i in range(self.n):
            row = []
            for j in range(self.n):
                x, z = self.xy(i, j)
                row.append(self.graph.inside(x, z) and all(math.hypot(x - px, z - pz) >= self.clearance
                                                           for px, pz in pegs))
            grid.append(row)
        return grid

    def search(self, goal_cell: int, standing: set[int]) -> list[tuple[float, float]]:
        free = self.free(standing)
        goals = {self.cell(*self.graph.point(n)) for n in self.graph.stand[goal_cell]}
        start = self.cell(*self.pos)
        dist = {start: 0.0}
        parent: dict[tuple[int, int], tuple[int, int]] = {}
        heap = [(0.0, start)]
        while heap:
            d, node = heapq.heappop(heap)
            if node in goals:
                path = [node]
                while path[-1] != start:
                    path.append(parent[path[-1]])
                return [self.xy(*c) for c in reversed(path)]
            if d > dist[node]:
                continue
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    m = (node[0] + di, node[1] + dj)
                    if (di or dj) and 0 <= m[0] < self.n and 0 <= m[1] < self.n and free[m[0]][m[1]]:
                        nd = d + math.hypot(di, dj) * self.RES
                        if nd < dist.get(m, math.inf):
                            dist[m] = nd
                            parent[m] = node
                            heapq.heappush(heap, (nd, m))
        raise RuntimeError("no path")

    def segment(self, primitive: str, path: list[tuple[float, float]], duration: float | None = None,
                events: tuple[dict[str, Any], ...] = (), held: int | None = None,
                target: int | None = None) -> PlanSegment:
        pts, t = [], 0.0
        for k, (x, z) in enumerate(path):
            if k:
                t += math.dist(path[k - 1], (x, z)) / self.SPEED
                self.heading = math.atan2(x - path[k - 1][0], z - path[k - 1][1])  # turns at once, any angle
            pts.append({"t": t, "x": x, "z": z, "heading": self.heading})
        spec = self.lib[primitive]
        speed = self.SPEED / self.lib.speed_reference if spec.locomotion else 0.0
        seg = PlanSegment.model_validate({
            "game_id": self.game_id, "index": self.index, "seq": self.seq, "primitive": primitive,
            "state": spec.state, "t0": self.t, "duration": duration or max(t, 1e-3), "events": list(events),
            "params": [{"t": p["t"], "speed": speed, "throw": spec.throw, "dance": 0} for p in pts], "path": pts,
            "held": held, "target": None if target is None else self.peg_top(target)})
        self.index += 1
        self.t += seg.duration
        self.pos = path[-1]
        return seg

    def peg_top(self, cell: int) -> tuple[float, float, float]:
        x, y, z = self.board.world(cell)
        return (x, y + self.board.geometry.peg_height, z)

    def plan_move(self, f: int, o: int, t: int) -> list[PlanSegment]:
        self.seq += 1
        peg, jumped = self.ids.pop(f), self.ids.pop(o)
        at = self.lib["pick"].duration / 2
        out = [self.segment("run", self.search(f, self.pegs))]
        out.append(self.segment("pick", [self.pos], self.lib["pick"].duration,
                                ({"t": at, "kind": "grab", "peg": peg, "cell": f},), target=f))
        out.append(self.segment("carry", self.search(t, self.pegs - {f}), held=peg))
        out.append(self.segment("place", [self.pos], self.lib["place"].duration,
                                ({"t": at, "kind": "release", "peg": peg, "cell": t},
                                 {"t": at, "kind": "remove", "peg": jumped, "cell": o}), held=peg, target=t))
        self.pegs -= {f, o}
        self.pegs.add(t)
        self.ids[t] = peg
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=30, help="random games timed move by move")
    ap.add_argument("--repeats", type=int, default=15, help="whole Table VI games timed")
    ap.add_argument("--baseline-moves", type=int, default=31, help="Table VI moves the naive planner plans")
    args = ap.parse_args()

    moves = table_vi()
    plan_game("warm", moves)  # builds the walk graph once, as a running service has
    games = [moves] + [random_game(seed) for seed in range(args.games)]
    per_move, per_move_cpu = time_moves(games)
    whole, whole_cpu = [], []
    for _ in range(args.repeats):
        t0, c0 = time.perf_counter(), time.thread_time()
        segs = plan_game("t6", moves)
        whole_cpu.append(time.thread_time() - c0)
        whole.append(time.perf_counter() - t0)
    problems = check_plan(segs, moves)

    naive = NaivePlanner("naive")
    naive_times, naive_cpu, naive_segs = [], [], []
    for f, o, t in moves[: args.baseline_moves]:
        t0, c0 = time.perf_counter(), time.thread_time()
        naive_segs += naive.plan_move(f, o, t)
        naive_cpu.append(time.thread_time() - c0)
        naive_times.append(time.perf_counter() - t0)
    naive_checks = check_plan(naive_segs, moves[: args.baseline_moves], complete=False)

    p99, game_ms = pctl(per_move, 0.99) * 1e3, statistics.median(whole) * 1e3
    result: dict[str, Any] = {
        "bench": "planner",
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "cpus": os.cpu_count(),
        "planner": {
            "per_move_ms": stats_ms(per_move),
            "per_move_cpu_ms": stats_ms(per_move_cpu),
            "game31_ms": {"p50": round(game_ms, 2), "min": round(min(whole) * 1e3, 2), "n": len(whole)},
            "game31_cpu_ms": {"p50": round(statistics.median(whole_cpu) * 1e3, 2)},
            "table_vi": quality(segs),
            "segments": len(segs),
            "check_problems": len(problems),
        },
        "baseline_dense_dijkstra": {
            "per_move_ms": stats_ms(naive_times),
            "per_move_cpu_ms": stats_ms(naive_cpu),
            "game_ms_extrapolated_to_31": round(sum(naive_times) / len(naive_times) * 31 * 1e3, 1),
            "table_vi_prefix": quality(naive_segs),
            "check_problems_prefix": len(naive_checks),
            "check_problems_first": naive_checks[:3],
        },
        "speedup_per_move_p50": round(pctl(naive_times, 0.5) / pctl(per_move, 0.5), 1),
        "targets": {"per_move_p99_ms": 2.0, "game31_ms": 50.0},
        "met": {"per_move_p99_wall": p99 < 2.0, "per_move_p99_cpu": pctl(per_move_cpu, 0.99) * 1e3 < 2.0,
                "game31_wall": game_ms < 50.0},
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
