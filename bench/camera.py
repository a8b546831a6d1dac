"""The camera adapter: time a frame takes, how soon a settled board is published, and how right it is.

Prints one JSON object.  Frames are drawn by the renderer through randomised views (tests/camera_views.py:
elevation 35 to 90 degrees, any azimuth, +-30 % distance, JPEG 50 to 95, noise, motion blur, white balance,
wooden, plastic and marble pegs) of ``--games`` recorded games; the peg ledger gives each frame's truth.
- ``frame_ms``: one 640x480 frame through the following adapter (warp, read, stabilise), on one core
  (OpenCV's threads set to 1); ``baseline_search_ms`` the same frame through a board search each time (what a
  frame would cost without a calibration), and ``baseline_decode_ms`` only decoding it from JPEG, the floor.
- ``settle_ms``: a board seen for a second, then the next board held still at 30 frames a second: media time
  from its first frame to the frame that publishes it, plus that frame's processing (target <= 300 ms).
- accuracy: ``cell_accuracy`` over the cells of unoccluded frames (the board alone: a cell read right; an
  uncertain one counts as not right), ``boards_wrong`` the share of published boards wrong in any seen cell,
  ``still_published`` the share of boards still for a second (truth) for which an observation agreeing with
  them and seeing every cell that changed was published, ``still_seen_published`` the same share of those boards
  whose changed cells the avatar left unhidden for a second of it (the renderer's own truth: the avatar drawn
  alone), ``games_moves_right`` games whose every move the
  solver's own follow core inferred in order from the published boards, ``games_with_a_wrong_move`` those where
  it inferred a move that was not played (or resynced).
``load_avg`` says how busy the shared machine was.

Drawing the frames is most of the time (about a minute a view), so they are kept in ``--frames`` and read
back by the next run with the same views and the same renderer.  ``--baseline REF`` scores a worktree of that
git ref's adapter on the very same frames in the same run.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path[0] = str(ROOT)  # the repo, for tests/
sys.path.insert(1, str(ROOT / "bench"))

import worktree  # noqa: E402
from pegtwin.renderer import gl  # noqa: E402

gl.init(None)

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from pegtwin.boards import load_board  # noqa: E402
from pegtwin.camera.adapter import Adapter  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--games", type=int, default=3)
    ap.add_argument("--moves", type=int, default=3, help="moves of each game")
    ap.add_argument("--every", type=int, default=3, help="one frame every this many poses (30 a second)")
    ap.add_argument("--seed", type=int, default=26)
    ap.add_argument("--frames", type=Path, default=Path.home() / ".cache" / "pegtwin-bench" / "camera",
                    help="folder the drawn frames are kept in for the next run")
    ap.add_argument("--baseline", default=None, help="a git ref whose adapter reads the same frames in the same run")
    ap.add_argument("--draw-part", default=None, metavar="K/N",
                    help="only draw every N-th view from the K-th into --frames, and stop (N processes draw at once)")
    ap.add_argument("--score", type=Path, default=None, help=argparse.SUPPRESS)  # internal: score a run list
    args = ap.parse_args()
    if args.score is not None:
        print(json.dumps(score(json.loads(args.score.read_text()))))
        return 0
    t_start = time.time()
    runs = draw(args)
    if args.draw_part:
        return 0
    result: dict[str, Any] = {"bench": "camera", "views": args.views, "games": args.games, "moves": args.moves,
                              "seed": args.seed, "frames": str(args.frames),
                              "drawing_s": round(time.time() - t_start, 1)}
    listing = Path(tempfile.mkdtemp(prefix="camera-bench-")) / "runs.json"
    listing.write_text(json.dumps(runs))
    checkouts = [("this", ROOT / "services")]
    with contextlib.ExitStack() as stack:
        if args.baseline:
            base = stack.enter_context(worktree.checkout(args.baseline, prefix="pegtwin-camera-base-"))
            checkouts.append((f"baseline {args.baseline}", base / "services"))
        for label, services in checkouts:
            t0 = time.time()
            env = {**os.environ, "PYTHONPATH": str(services)}
            done = subprocess.run([sys.executable, __file__, "--score", str(listing)], env=env, check=True,
                                  stdout=subprocess.PIPE, text=True)
            result[label] = {**json.loads(done.stdout), "code": str(services), "seconds": round(time.time() - t0, 1)}
    result["load_avg"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(result))
    return 0


def draw(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Every view's frames of every game, drawn or found in ``--frames``: the runs to score."""
    from tests.camera_views import frames_path, random_view, view_frames
    from tests.export_game import record_game

    t_start = time.time()
    part, parts = (int(x) for x in (args.draw_part or "0/1").split("/"))
    tmp = Path(tempfile.mkdtemp(prefix="camera-bench-"))
    games = [record_game(tmp / f"g{s}.mcap", moves=args.moves, seed=s) for s in range(1, args.games + 1)]
    rng = random.Random(args.seed)
    runs = []
    for v_index in range(args.views):
        view = random_view(rng)
        for g_index, game in enumerate(games):
            path = frames_path(args.frames, game.poses, view, args.every)
            if not path.exists() and v_index % parts == part:
                view_frames(game.scene, game.poses, view, args.every, cache=args.frames)
            runs.append({"view": dataclasses.asdict(view), "game": g_index, "moves": args.moves, "frames": str(path)})
        print(json.dumps({"drawn": v_index + 1, "of": args.views, "seconds": round(time.time() - t_start)}),
              file=sys.stderr, flush=True)
    return runs


def score(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The adapter importable here (``PYTHONPATH``: this checkout's or the baseline's) over every run's frames."""
    from tests.camera_views import View, cell_map, follow_frames, load_frames, seen_stretches, still_boards

    from pegtwin.animator.scene_message import build_scene
    from pegtwin.animator.skeleton import load_skeleton
    from pegtwin.camera import look
    from pegtwin.camera.find import find_board
    from pegtwin.planner.plan import random_game
    from pegtwin.solver.bitboard import load_geometry
    from pegtwin.solver.follow import start_game

    cv2.setNumThreads(1)
    board = load_board()
    scene = build_scene(board, load_skeleton().skeleton)
    geom = load_geometry()
    frame_ms: list[float] = []
    search_ms: list[float] = []
    decode_ms: list[float] = []
    settle: list[float] = []
    cells = right = published = wrong = still_n = still_ok = seen_n = seen_ok = 0
    games_right = games_wrong = not_following = 0
    per_view: list[dict[str, Any]] = []
    for run in runs:
        d = dict(run["view"])
        view = View(**{**d, "white_balance": tuple(d["white_balance"])})
        g_index = run["game"]
        frames = load_frames(Path(run["frames"]))
        pub, adapter = follow_frames(frames, scene, view)
        if adapter.state != "following" or adapter.reader is None:
            not_following += 1
            per_view.append({"view": view.label(), "game": g_index, "state": adapter.state})
            cells += len(board.cells) * len(frames.clear)
            continue
        m = cell_map(adapter, scene, view)  # the scene's cell numbers from the adapter's
        run_cells = run_right = 0
        for shot in frames.clear:  # unoccluded frames: every cell
            r = adapter.reader.read(look.rectify(shot.frame, adapter.calibration.homography, adapter.regions.shape))
            pegs = {m[c] for c in r.pegs}
            unsure = {m[c] for c in r.uncertain}
            for cell in board.cells:
                run_cells += 1
                run_right += cell not in unsure and (cell in pegs) == (cell in shot.truth)
        cells += run_cells
        right += run_right
        published += len(pub)
        bad = [p for p in pub if p.wrong]
        wrong += len(bad)
        previous: frozenset[int] | None = None
        missed = seen_missed = 0
        for t0, t1, b in still_boards(frames.shots):
            still_n += 1
            changed = b ^ previous if previous is not None else frozenset()
            ok = any(t0 <= p.t <= t1 + 0.05 and not p.wrong and not (changed & p.uncertain) for p in pub)
            still_ok += ok
            missed += not ok
            if seen_stretches(frames.shots, t0, t1, changed):  # its changed cells unhidden for a second
                seen_n += 1
                seen_ok += ok
                seen_missed += not ok
            previous = b
        followed = start_game(geom, "g", None, 0.0)
        moves = []
        for i, p in enumerate(pub, 1):
            out = followed.observe(i, sorted(p.pegs), p.t, uncertain=sorted(p.uncertain))
            moves += [mv[1] for mv in out.moves]
            if out.resync:
                moves.append((-1, -1, -1))
        truth_moves = [tuple(j) for j in random_game(g_index + 1, board=board)[:run["moves"]]]
        games_right += moves == truth_moves
        games_wrong += moves != truth_moves[:len(moves)]  # a wrong move (or a resync), not only one missing
        per_view.append({"view": view.label(), "game": g_index, "published": len(pub), "wrong": len(bad),
                         "cells_right": round(run_right / run_cells, 4), "still_missed": missed,
                         "still_seen_missed": seen_missed,
                         "moves_right": moves == truth_moves, "moves": len(moves)})
        if g_index == 0:  # timing, on this view's frames
            for shot in frames.shots[:60]:
                t0 = time.perf_counter()
                cv2.imdecode(np.frombuffer(shot.jpeg, np.uint8), cv2.IMREAD_COLOR)
                decode_ms.append((time.perf_counter() - t0) * 1000)
                t0 = time.perf_counter()
                adapter.frame(1000.0 + shot.t, shot.frame)
                frame_ms.append((time.perf_counter() - t0) * 1000)
            for shot in frames.shots[:10]:
                t0 = time.perf_counter()
                with contextlib.suppress(ValueError):
                    find_board(shot.frame, adapter.model)
                search_ms.append((time.perf_counter() - t0) * 1000)
            settle.append(_settle(frames.clear))
    q = statistics.quantiles
    import pegtwin

    return {
        "pegtwin": str(Path(pegtwin.__file__).parent),
        "frame_ms": {"p50": round(statistics.median(frame_ms), 2), "p95": round(q(frame_ms, n=20)[18], 2),
                     "max": round(max(frame_ms), 2)} if frame_ms else None,
        "baseline_search_ms": {"p50": round(statistics.median(search_ms), 2)} if search_ms else None,
        "baseline_decode_ms": {"p50": round(statistics.median(decode_ms), 2)} if decode_ms else None,
        "settle_ms": {"p50": round(statistics.median(settle), 1), "max": round(max(settle), 1)} if settle else None,
        "cell_accuracy": round(right / cells, 5) if cells else None,
        "boards_published": published, "boards_wrong": round(wrong / published, 5) if published else None,
        "boards_wrong_n": wrong, "still_boards": still_n,
        "still_published": round(still_ok / still_n, 4) if still_n else None,
        "still_seen_boards": seen_n, "still_seen_published": round(seen_ok / seen_n, 4) if seen_n else None,
        "games_moves_right": f"{games_right}/{len(runs)}", "games_with_a_wrong_move": f"{games_wrong}/{len(runs)}",
        "runs_not_following": not_following, "per_view": per_view,
    }


def _settle(clear: list[Any]) -> float:
    """Media time plus processing from a new still board's first frame to its publication, at 30 fps."""
    adapter = Adapter(load_board())
    t = 0.0
    for _ in range(6):
        adapter.frame(t, clear[0].frame)
        t += 1 / 30
    a, b = clear[1], clear[-1]
    for _ in range(30):
        adapter.frame(t, a.frame)
        t += 1 / 30
    changed = {c for c in adapter.model.cells if (c in a.truth) != (c in b.truth)}
    start = t
    for _ in range(60):
        t0 = time.perf_counter()
        step = adapter.frame(t, b.frame)
        spent = time.perf_counter() - t0  # frames come every 33 ms and take less: only the last one adds
        if step.board is not None and not changed & step.board.uncertain:
            return (t - start) * 1000 + spent * 1000
        t += 1 / 30
    return float("inf")


if __name__ == "__main__":
    raise SystemExit(main())
