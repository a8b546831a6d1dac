"""The planner's game bookkeeping: order, repeats, gaps, start boards, game ends, pacing."""

from __future__ import annotations

import random

from pegtwin.boards import load_board
from pegtwin.checks.plan import check_plan
from pegtwin.contracts import GameRequest, GameStatus, Move, MoveStep, PlanSegment, Solution
from pegtwin.game.rules import Jump
from pegtwin.planner.games import IDLE_EXPIRY_S, PlanBook
from pegtwin.planner.library import load_library
from pegtwin.planner.plan import random_game
from tests.games import TABLE_VI, moves_of


def solution_of(game_id: str, jumps: list[Jump], start: frozenset[int] | None = None) -> Solution:
    start = start if start is not None else load_board().start
    return Solution(game_id=game_id, start=sorted(start), moves=[MoveStep(from_cell=f, over_cell=o, to_cell=t)
                                                                 for f, o, t in jumps],
                    score=len(start) - len(jumps), source="table")


def test_moves_in_order_are_planned_one_by_one_and_the_game_closes_at_its_dead_end() -> None:
    book = PlanBook()
    segs: list[PlanSegment] = []
    for move in moves_of("g", TABLE_VI):
        out = book.on_move(move)
        assert out.segments and not out.rejects
        assert {s.seq for s in out.segments} <= {0, move.seq}
        segs += out.segments
        if move.seq < 31:
            assert not out.finished and not segs[-1].last
    assert out.finished == ["g"] and segs[-1].last  # one peg left: a dead end, so score and dance follow
    assert check_plan(segs, TABLE_VI) == []
    assert book.is_finished("g") and not book.games


def test_repeats_are_dropped_and_gaps_wait_until_filled() -> None:
    book = PlanBook()
    moves = moves_of("g", TABLE_VI)
    rng = random.Random(4)
    arrivals = moves + rng.sample(moves, 12)  # every move at least once, a dozen twice
    rng.shuffle(arrivals)
    segs: list[PlanSegment] = []
    for move in arrivals:
        out = book.on_move(move)
        assert not out.rejects
        segs += out.segments
    assert check_plan(segs, TABLE_VI) == []
    assert [s.index for s in segs] == list(range(len(segs)))
    assert book.on_move(moves[3]).segments == []  # a repeat after the end


def test_a_move_that_contradicts_one_already_planned_is_rejected() -> None:
    book = PlanBook()
    moves = moves_of("g", TABLE_VI)
    book.on_move(moves[0])
    clash = moves[0].model_copy(update={"from_cell": 38, "over_cell": 31})
    out = book.on_move(clash)
    assert not out.segments and "conflicts" in out.rejects[0][1]
    early = moves[5]
    book.on_move(early)
    # another jump of the board (a move that is no jump at all is refused before it is compared)
    f, o, t = next(j for j in book.board.jumps() if j != (early.from_cell, early.over_cell, early.to_cell))
    out = book.on_move(early.model_copy(update={"from_cell": f, "over_cell": o, "to_cell": t}))
    assert "already received" in out.rejects[0][1]


def test_an_illegal_move_is_rejected_and_a_corrected_one_accepted() -> None:
    book = PlanBook()
    moves = moves_of("g", TABLE_VI)
    book.on_move(moves[0])
    wrong = moves[1].model_copy(update={"from_cell": 26, "over_cell": 25, "to_cell": 24})
    out = book.on_move(wrong)
    assert not out.segments and "no peg at from_cell 26" in out.rejects[0][1]
    out = book.on_move(moves[1])
    assert out.segments and not out.rejects


def test_total_on_the_move_ends_a_game_before_its_dead_end() -> None:
    book = PlanBook()
    jumps = TABLE_VI[:5]
    out = None
    for move in moves_of("g", jumps, total=True):
        out = book.on_move(move)
    assert out is not None and out.finished == ["g"]
    assert out.segments[-1].last and out.segments[-1].primitive == "dance"


def test_the_solution_or_a_done_status_tells_the_end() -> None:
    jumps = TABLE_VI[:7]
    book = PlanBook()
    for move in moves_of("s", jumps):
        assert not book.on_move(move).finished
    out = book.on_solution(solution_of("s", jumps))
    assert out.finished == ["s"] and out.segments[-1].last
    book = PlanBook()
    for move in moves_of("d", jumps):
        book.on_move(move)
    assert book.on_status(GameStatus(game_id="d", phase="streaming")).segments == []
    out = book.on_status(GameStatus(game_id="d", phase="done", moves_total=7))
    assert out.finished == ["d"]
    book = PlanBook()  # the streaming status tells the total before the first move
    assert book.on_status(GameStatus(game_id="e", phase="streaming", moves_total=7)).segments == []
    outs = [book.on_move(m) for m in moves_of("e", jumps)]
    assert [o.finished for o in outs] == [[]] * 6 + [["e"]]


def test_a_solution_that_arrives_first_gives_the_total_and_the_start() -> None:
    board = load_board()
    pegs = set(board.start)
    for f, o, t in random_game(8)[:6]:
        pegs -= {f, o}
        pegs.add(t)
    start = frozenset(pegs)
    jumps = random_game(2, start=start)[:4]  # stops before its dead end: only the total can end it
    book = PlanBook()
    assert book.on_solution(solution_of("m", jumps, start)).segments == []  # not ours yet: a hint
    segs: list[PlanSegment] = []
    for move in moves_of("m", jumps, start=start):
        out = book.on_move(move)
        assert not out.rejects
        segs += out.segments
    assert out.finished == ["m"]
    assert check_plan(segs, jumps, start=start) == []


def test_a_mid_game_first_move_waits_for_the_solution_to_say_where_it_starts() -> None:
    start = frozenset({30, 31, 4})  # 30 over 31 into 32 (full at the standard start), then a dead end
    book = PlanBook()
    jumps = [(30, 31, 32)]
    move = Move(game_id="w", seq=1, from_cell=30, over_cell=31, to_cell=32, pegs_left=2)
    out = book.on_move(move)
    assert not out.segments and not out.rejects  # held, not rejected: the start board is not known yet
    out = book.on_solution(solution_of("w", jumps, start))
    assert not out.rejects and out.finished == ["w"]
    assert check_plan(out.segments, jumps, start=start) == []


def test_a_first_move_that_fits_no_known_start_is_rejected_when_the_game_is_done() -> None:
    book = PlanBook()
    move = Move(game_id="x", seq=1, from_cell=30, over_cell=31, to_cell=32, pegs_left=2)
    assert not book.on_move(move).rejects
    out = book.on_status(GameStatus(game_id="x", phase="done", moves_total=1))
    assert "to_cell 32 is not empty from the standard start" in out.rejects[0][1]
    assert not book.games["x"].pending


def test_a_board_request_gives_the_start_and_the_pacing() -> None:
    start = frozenset({30, 31, 4})
    book = PlanBook()
    book.on_request(GameRequest(game_id="q", board=sorted(start), realtime=False, fps=30))
    out = book.on_move(Move(game_id="q", seq=1, from_cell=30, over_cell=31, to_cell=32, pegs_left=2))
    assert out.finished == ["q"] and not out.rejects
    assert all(s.realtime is False and s.fps == 30 for s in out.segments)
    assert check_plan(out.segments, [(30, 31, 32)], start=start) == []


def test_a_move_that_leaves_the_wrong_peg_count_is_rejected() -> None:
    book = PlanBook()
    first = moves_of("c", TABLE_VI)[0]
    out = book.on_move(first.model_copy(update={"pegs_left": 30}))
    # not the standard start's count, and no solution yet: it waits rather than being planned on a wrong board
    assert not out.segments and not out.rejects
    out = book.on_solution(solution_of("c", TABLE_VI))
    assert "leaves 30 pegs, the board would have 31" in out.rejects[0][1]


def test_a_failed_game_is_dropped_and_silent_games_expire() -> None:
    book = PlanBook()
    moves = moves_of("f", TABLE_VI)
    book.on_move(moves[0], now=0.0)
    assert book.on_status(GameStatus(game_id="f", phase="failed", error="solver died")).dropped == ["f"]
    assert not book.games
    book.on_move(moves_of("e", TABLE_VI)[0], now=10.0)
    assert book.expire(now=10.0 + IDLE_EXPIRY_S / 2).dropped == []
    assert book.expire(now=11.0 + IDLE_EXPIRY_S).dropped == ["e"]


def test_a_rejected_first_move_lets_a_later_solution_set_the_start() -> None:
    start = frozenset({30, 31, 4})
    book = PlanBook()
    move = Move(game_id="y", seq=1, from_cell=30, over_cell=31, to_cell=32, pegs_left=2)
    book.on_move(move)
    assert book.on_status(GameStatus(game_id="y", phase="done", moves_total=1)).rejects
    out = book.on_solution(solution_of("y", [(30, 31, 32)], start))
    assert not out.rejects
    out = book.on_move(move)  # redelivered
    assert out.finished == ["y"] and check_plan(out.segments, [(30, 31, 32)], start=start) == []


def test_a_followed_games_avatar_catches_up_when_the_player_is_faster_and_drops_no_move() -> None:
    lib = load_library()
    book = PlanBook()
    opening = book.on_request(GameRequest(game_id="f1", follow=True), -10.0).segments
    assert [s.primitive for s in opening] == ["idle"]  # the avatar comes on at the request and waits
    jumps = TABLE_VI[:5]
    moves = moves_of("f1", jumps)
    arrivals = [0.0, 0.3, 0.6, 500.0, 1000.0]  # three moves in a burst, then a slow player
    segs = list(opening)
    for move, now in zip(moves, arrivals, strict=True):
        segs += book.on_move(move, now).segments

    def picks(seq: int) -> list[float]:
        return [s.duration for s in segs if s.seq == seq and s.primitive == "pick"]

    def idles(seq: int) -> list[float]:
        return [s.duration for s in segs if s.seq == seq and s.primitive == "idle"]

    assert picks(1) == [lib["pick"].duration] and idles(1)[-1] == lib.idle_between_moves
    for seq in (2, 3):  # the avatar is still on move 1: a moment's idle; a pick keeps its time (a faster clip pops)
        assert picks(seq) == [lib["pick"].duration]
        assert idles(seq)[-1] == lib["idle"].duration_range[0]
    for seq in (4, 5):  # it caught up long before: the usual pace again
        assert picks(seq) == [lib["pick"].duration] and idles(seq)[-1] == lib.idle_between_moves
    assert [s.index for s in segs] == list(range(len(segs)))
    assert check_plan(segs, jumps, complete=False) == []  # every move, in order, legal and reachable
