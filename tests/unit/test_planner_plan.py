"""Plans of real games: the paper's Table VI game and random legal games pass the plan checker."""

from __future__ import annotations

import dataclasses
import math

import pytest

from pegtwin.boards import load_board
from pegtwin.checks.plan import check_plan
from pegtwin.contracts import PlanSegment, decode, encode
from pegtwin.game.rules import Jump
from pegtwin.planner.library import load_library
from pegtwin.planner.plan import GamePlanner, IllegalMove, plan_game, random_game
from tests.games import TABLE_VI


@pytest.fixture(scope="module")
def table_vi_plan() -> list[PlanSegment]:
    return plan_game("paper101", TABLE_VI)


def test_table_vi_plan_passes_the_checker(table_vi_plan: list[PlanSegment]) -> None:
    assert check_plan(table_vi_plan, TABLE_VI) == []
    assert max(s.seq for s in table_vi_plan) == 31


def test_each_move_follows_the_papers_cycle(table_vi_plan: list[PlanSegment]) -> None:
    by_move: dict[int, list[str]] = {}
    for seg in table_vi_plan:
        by_move.setdefault(seg.seq, []).append(seg.primitive)
    assert by_move[0] == ["idle"]
    for seq in range(1, 31):
        prims = [p for p in by_move[seq] if p != "idle"]
        assert prims == ["run", "pick", "carry", "place"] or prims == ["pick", "carry", "place"], (seq, prims)
        assert by_move[seq][-1] == "idle"
    assert by_move[31][-3:] == ["idle", "idle", "dance"]  # between-moves idle, the score, the dance
    final = table_vi_plan[-1]
    assert final.last and final.state == "Dance" and final.params[0].dance == 1
    assert [s.index for s in table_vi_plan] == list(range(len(table_vi_plan)))


def test_the_game_ends_with_one_peg_in_the_centre(table_vi_plan: list[PlanSegment]) -> None:
    pegs = {c: c for c in load_board().start}
    for seg in table_vi_plan:
        for ev in seg.events:
            if ev.kind == "grab":
                assert pegs.pop(ev.cell) == ev.peg
            elif ev.kind == "release":
                pegs[ev.cell] = ev.peg
            else:
                assert pegs.pop(ev.cell) == ev.peg
    assert list(pegs) == [24]
    # a peg keeps the name of the cell it started on through all its moves
    assert pegs[24] == _start_cell_of_last_peg()


def _start_cell_of_last_peg() -> int:
    where = {c: c for c in load_board().start}  # cell -> starting cell of its peg
    for f, o, t in TABLE_VI:
        where[t] = where.pop(f)
        del where[o]
    return where[24]


def test_avatar_stands_beside_the_hole_facing_it_and_reaches_the_peg_top(table_vi_plan: list[PlanSegment]) -> None:
    board = load_board()
    for seg in table_vi_plan:
        if seg.primitive not in ("pick", "place"):
            continue
        assert seg.cell is not None and seg.target is not None
        x, y, z = board.world(seg.cell)
        assert seg.target == pytest.approx((x, y + board.geometry.peg_height, z))
        p = seg.path[0]
        dist = math.hypot(p.x - x, p.z - z)
        assert 0.3 <= dist <= 0.45  # beside the hole, not on it
        facing = math.atan2(x - p.x, z - p.z)
        assert math.remainder(p.heading - facing, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)


def test_speed_crosses_table_i_thresholds_in_every_run(table_vi_plan: list[PlanSegment]) -> None:
    for seg in table_vi_plan:
        if seg.primitive in ("run", "carry"):
            speeds = [k.speed for k in seg.params]
            assert speeds[0] == 0.0 and speeds[-1] < 0.2
            assert max(speeds) > 0.4
            assert all(not k.throw for k in seg.params)
        elif seg.primitive in ("pick", "place"):
            assert all(k.throw and k.speed == 0.0 for k in seg.params)


@pytest.mark.parametrize("seed", range(12))
def test_random_legal_games_pass_the_checker(seed: int) -> None:
    moves = random_game(seed)
    assert moves
    plan = plan_game(f"r{seed}", moves)
    assert check_plan(plan, moves) == []


def test_a_mid_game_board_plans_from_its_own_start() -> None:
    board = load_board()
    start = random_game(99)  # play 10 moves of a random game, then start from there
    pegs = set(board.start)
    for f, o, t in start[:10]:
        pegs -= {f, o}
        pegs.add(t)
    rest = random_game(5, start=pegs)
    plan = plan_game("mid", rest, start=pegs)
    assert check_plan(plan, rest, start=pegs) == []
    assert check_plan(plan, rest) != []  # from the standard start the same plan is wrong


def test_incremental_planning_equals_whole_game_planning(table_vi_plan: list[PlanSegment]) -> None:
    planner = GamePlanner("paper101")
    segs: list[PlanSegment] = []
    for seq, (f, o, t) in enumerate(TABLE_VI, start=1):
        segs += planner.plan_move(f, o, t, seq)
        assert not segs[-1].last
    segs += planner.finish()
    assert [s.model_dump(exclude={"ts"}) for s in segs] == [s.model_dump(exclude={"ts"}) for s in table_vi_plan]


def test_segments_round_trip_through_the_wire_format(table_vi_plan: list[PlanSegment]) -> None:
    for seg in table_vi_plan[:12]:
        assert decode(encode(seg), PlanSegment) == seg


@pytest.mark.parametrize(
    ("move", "reason"),
    [((26, 25, 24), "no peg at from_cell 26"), ((26, 24, 22), "not a jump"), ((27, 26, 25), "no peg at over_cell 26"),
     ((38, 31, 24), "to_cell 24 is not empty")],
)
def test_illegal_moves_are_refused_and_leave_the_plan_untouched(move: Jump, reason: str) -> None:
    planner = GamePlanner("bad")
    first = planner.plan_move(*TABLE_VI[0], seq=1)  # 26 -> 24 over 25: 25 and 26 are empty, 24 full
    state = (planner.index, planner.t, planner.seq, dict(planner.pegs), planner.node, planner.heading)
    with pytest.raises(IllegalMove, match=reason):
        planner.plan_move(*move)
    assert (planner.index, planner.t, planner.seq, dict(planner.pegs), planner.node, planner.heading) == state
    segs = planner.plan_move(*TABLE_VI[1], seq=2)
    assert segs[0].index == first[-1].index + 1
    assert segs[0].t0 == pytest.approx(first[-1].t0 + first[-1].duration)


def test_moves_must_come_in_order_and_not_after_the_end() -> None:
    planner = GamePlanner("order")
    with pytest.raises(IllegalMove, match="not the next move"):
        planner.plan_move(*TABLE_VI[0], seq=2)
    planner.plan_move(*TABLE_VI[0], seq=1)
    closing = planner.finish()
    assert [s.primitive for s in closing] == ["idle", "dance"] and closing[-1].last
    assert planner.finish() == []
    with pytest.raises(IllegalMove, match="finished"):
        planner.plan_move(*TABLE_VI[1])


def test_a_game_without_moves_still_opens_scores_and_dances() -> None:
    segs = GamePlanner("empty").finish()
    assert [s.primitive for s in segs] == ["idle", "idle", "dance"]
    assert check_plan(segs, []) == []


def test_planning_is_deterministic() -> None:
    a = plan_game("d", TABLE_VI[:8])
    b = plan_game("d", TABLE_VI[:8])
    assert [s.model_dump(exclude={"ts"}) for s in a] == [s.model_dump(exclude={"ts"}) for s in b]


def test_the_avatar_picks_from_the_side_free_of_pegs() -> None:
    start = {31, 32, 39}  # 31 jumps 32 into 33; 32 and 39 stand on the near side of 31
    stand = {}
    for cost in (0.0, load_library().free_side_cost):
        lib = dataclasses.replace(load_library(), free_side_cost=cost)
        plan = plan_game("side", [(31, 32, 33)], start=start, library=lib)
        assert check_plan(plan, [(31, 32, 33)], start=start, library=lib) == []
        pick = next(s for s in plan if s.primitive == "pick")
        stand[cost] = (round(pick.path[0].x, 3), round(pick.path[0].z, 3))
    assert stand[0.0] == (0.25, 0.75)  # nearest the start, beside 32 and 39
    assert stand[load_library().free_side_cost] == (-0.25, 0.75)  # a few steps more, nothing in the way
