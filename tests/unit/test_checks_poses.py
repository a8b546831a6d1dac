"""The pose-stream checker (``pegtwin check``): it names the first rule a stream breaks, on real animator output."""

from __future__ import annotations

import pytest

from pegtwin.boards import load_board
from pegtwin.checks.poses import check_messages
from pegtwin.contracts import Pose, Solution
from pegtwin.contracts import topics as tp

from ..games import game, greedy_game, messages, played, verdict


def _tampered(change: str) -> list[Pose]:
    poses = list(played())
    grab = next(i for i, p in enumerate(poses) if any(e.kind == "grab" for e in p.events))
    release = next(i for i, p in enumerate(poses) if any(e.kind == "release" for e in p.events))
    run = next(i for i, p in enumerate(poses) if p.state == "RunForward" and poses[i - 1].state == "RunForward")
    p = poses[grab]
    if change == "grab":
        poses[grab] = p.model_copy(update={"root_pos": (p.root_pos[0] + 0.05, p.root_pos[1], p.root_pos[2])})
    elif change == "release":
        q = poses[release]
        hp = q.held_pos
        assert hp is not None
        poses[release] = q.model_copy(update={"held_pos": (hp[0] + 0.012, hp[1], hp[2])})
    elif change == "held":
        q = poses[grab + 5]
        hp = q.held_pos
        assert hp is not None
        poses[grab + 5] = q.model_copy(update={"held_pos": (hp[0], hp[1] - 0.02, hp[2])})
    elif change == "state":
        poses[run] = poses[run].model_copy(update={"state": "Dance"})
    elif change == "board":
        q = poses[release]
        poses[release] = q.model_copy(update={"events": [e for e in q.events if e.kind != "remove"]})
    elif change == "speed":
        q = poses[run]
        poses[run] = q.model_copy(update={"root_pos": (q.root_pos[0] + 0.2, q.root_pos[1], q.root_pos[2])})
    elif change == "frames":
        del poses[run]
    elif change == "end":
        del poses[-1]
    return poses


@pytest.mark.parametrize("change", ["grab", "release", "held", "state", "board", "speed", "frames", "end"])
def test_checker_names_the_first_violation(change: str) -> None:
    moves, _ = game()
    assert verdict(_tampered(change), moves) == change


def test_checker_judges_against_the_solvers_board() -> None:
    moves, _ = game()
    other = greedy_game(load_board(), 3, seed=7)
    assert other != list(moves)
    assert verdict(played(), tuple(other)) == "board"


def test_checker_needs_a_scene() -> None:
    moves, _ = game()
    (report,) = check_messages(messages(played(), moves)[1:])
    assert report.violation is not None and report.violation.rule == "scene"


def test_checker_reads_the_moves_when_no_solution_was_seen() -> None:
    from pegtwin.contracts import Move

    moves, _ = game()
    msgs = messages(played(), moves)
    board_msgs = [m for m in msgs if not isinstance(m[1], Solution)]
    move_msgs = [
        (tp.game("g1", "moves"), Move(game_id="g1", seq=i, from_cell=f, over_cell=o, to_cell=t, pegs_left=32 - i))
        for i, (f, o, t) in enumerate(moves, start=1)
    ]
    (report,) = check_messages(move_msgs + board_msgs)
    assert report.ok, report.summary()
    (report,) = check_messages(move_msgs[:-1] + board_msgs)
    assert report.violation is not None and report.violation.rule == "board"


def test_checker_reports_a_scene_it_cannot_use() -> None:
    moves, _ = game()
    msgs = messages(played(), moves)
    scene = msgs[0][1]
    broken = scene.model_copy(update={"skeleton": scene.skeleton.model_copy(update={"hands": ["paw"]})})
    (report,) = check_messages([(tp.SCENE, broken), *msgs[1:]])
    assert report.violation is not None and report.violation.rule == "scene" and "paw" in report.violation.detail
