"""The viewer's JavaScript forward kinematics and board replay agree with the Python ones (run with node).

node is installed by deploy/setup.sh, so a machine without it fails these tests rather than skipping them.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pegtwin.animator.clips import load_clips
from pegtwin.animator.evaluator import Evaluator, evaluate_plan
from pegtwin.animator.skeleton import load_skeleton
from pegtwin.boards import load_board
from pegtwin.contracts import Joint, MoveStep, Pose, Skeleton, Solution, decode, encode
from pegtwin.contracts import topics as tp
from pegtwin.game.ledger import PegLedger
from pegtwin.game.rules import replay
from pegtwin.gateway.app import static_dir
from pegtwin.kinematics import Rig, pack_rotations, quat_from_axis_angle
from pegtwin.planner.plan import plan_game, random_game
from pegtwin.recording import RecordingWriter, read_recording
from pegtwin.statemachine import load_states

MODEL = static_dir() / "js" / "model.js"


def run_node(script: str, data: object) -> object:
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is not installed: run deploy/setup.sh")
    code = (f"import * as m from '{MODEL.as_uri()}';\nimport {{ readFileSync }} from 'node:fs';\n"
            f"const data = JSON.parse(readFileSync(0, 'utf8'));\n{script}")
    out = subprocess.run([node, "--input-type=module", "-e", code], input=json.dumps(data),
                         capture_output=True, text=True, timeout=60, check=True)
    return json.loads(out.stdout)


def test_forward_kinematics_matches_python() -> None:
    rng = np.random.default_rng(7)
    n = 20
    joints = [Joint(name=f"j{i}", parent=(-1 if i == 0 else int(rng.integers(0, i))),
                    offset=tuple(float(v) for v in rng.normal(0, 0.2, 3))) for i in range(n)]
    rig = Rig(Skeleton(name="random", joints=joints, hands=[], feet=[]))
    local = quat_from_axis_angle(rng.normal(size=(n, 3)), rng.uniform(-np.pi, np.pi, n))
    blob = pack_rotations(local)
    local32 = np.frombuffer(blob, dtype="<f4").reshape(n, 4).astype(np.float64)  # what the wire carries
    root_pos = [0.3, 0.9, -1.2]
    root_rot = quat_from_axis_angle([0.2, 1.0, 0.1], 1.1).tolist()
    pos, _ = rig.forward(root_pos, root_rot, local32)
    got = run_node("""
        const rig = m.makeRig({joints: data.joints});
        const local = m.decodeRotations(new Uint8Array(data.blob), rig.n);
        const {pos} = m.forward(rig, data.root_pos, data.root_rot, local);
        console.log(JSON.stringify(Array.from(pos)));
    """, {"joints": [j.model_dump() for j in joints], "blob": list(blob), "root_pos": root_pos,
          "root_rot": root_rot})
    np.testing.assert_allclose(np.array(got).reshape(n, 3), pos, atol=1e-9)


def test_board_replay_and_event_playback() -> None:
    start = [10, 16, 17, 23]
    moves = [{"from_cell": 10, "over_cell": 17, "to_cell": 24}, {"from_cell": 16, "over_cell": 23, "to_cell": 30}]
    got = run_node("""
        const pb = new m.Playback();
        pb.reset(data.start);
        const occ = (o) => [...o.entries()].sort((a, b) => a[0] - b[0]);
        const out = {};
        pb.advance({seq: 1, events: []}, 2);
        out.before = occ(pb.occupancy(data.moves));
        pb.advance({seq: 1, events: [{kind: 'grab', peg: 10, cell: 10}, {kind: 'release', peg: 10, cell: 24}]}, 2);
        out.released = occ(pb.occupancy(data.moves));
        pb.advance({seq: 1, events: [{kind: 'remove', peg: 17, cell: 17}]}, 2);
        out.completed1 = pb.completed;
        pb.advance({seq: 2, events: [], last: true}, 2);
        out.final = occ(pb.occupancy(data.moves));
        out.completed = pb.completed;
        console.log(JSON.stringify(out));
    """, {"start": start, "moves": moves})
    assert got == {  # (cell, peg named by its starting cell)
        "before": [[10, 10], [16, 16], [17, 17], [23, 23]],
        "released": [[16, 16], [17, 17], [23, 23], [24, 10]],  # the jumped peg stays until its removal
        "completed1": 1,
        "final": [[24, 10], [30, 16]],
        "completed": 2,
    }


def test_playout_clock_follows_and_skips_ahead() -> None:
    got = run_node("""
        const c = new m.PlayoutClock(0.1, 1.0);
        c.arrived(0, 100);
        const a = c.time(100.5);       // half a second later: 0.4 s into the game
        c.arrived(10, 100.6);          // the stream ran 9.5 s ahead: skip to it
        const b = c.time(100.6);
        console.log(JSON.stringify([a, b]));
    """, {})
    assert got == pytest.approx([0.4, 9.9])


def test_vendored_libraries_are_present_with_licences() -> None:
    vendor = Path(static_dir()) / "vendor"
    for name in ("three.module.min.js", "OrbitControls.js", "msgpack.min.js", "LICENSE.three.txt",
                 "LICENSE.msgpack.txt"):
        assert (vendor / name).stat().st_size > 500, name
    assert "sourceMappingURL" not in (vendor / "msgpack.min.js").read_text()


def recorded_game(path: Path, start: frozenset[int], moves: list[tuple[int, int, int]]) -> tuple[Solution, list[Pose]]:
    """Plan and animate a game, record its solution and poses as the demo does, and read them back."""
    board = load_board()
    skel = load_skeleton()
    poses = [p for batch in evaluate_plan(Evaluator("g", 30, skel, load_clips(skel), load_states(), board),
                                          plan_game("g", moves, board=board, start=start))
             for p in batch.poses("g", ts=0.0)]
    solution = Solution(game_id="g", start=sorted(start), score=len(start) - len(moves), source="search",
                        moves=[MoveStep(from_cell=f, over_cell=o, to_cell=t) for f, o, t in moves])
    with RecordingWriter(path) as rec:
        rec.write(tp.game("g", "solution"), encode(solution))
        for p in poses:
            rec.write(tp.game("g", "pose"), encode(p))
    records = list(read_recording(path))
    return (decode(records[0].payload, Solution),
            [decode(r.payload, Pose) for r in records if r.topic == tp.game("g", "pose")])


@pytest.mark.parametrize("opening", [0, 9])  # the standard start, and a board nine moves into a game
def test_the_viewer_ledger_equals_the_python_ledger_on_a_recorded_stream(tmp_path: Path, opening: int) -> None:
    board = load_board()
    game = random_game(3)
    start = replay(board, board.start, game[:opening])
    solution, poses = recorded_game(tmp_path / "game.mcap", start, game[opening:opening + 4])
    ledger = PegLedger(solution.start)
    expected = []  # after each pose: (cell, peg) of the board the viewer shows
    lifted_from: int | None = None
    for p in poses:
        for ev in p.events:
            ledger.apply(ev.kind, ev.peg, ev.cell)
            lifted_from = ev.cell if ev.kind == "grab" else lifted_from
        shown = dict(ledger.pegs)
        if ledger.held is not None and lifted_from is not None:
            shown[lifted_from] = ledger.held  # the viewer keeps a lifted peg on the board until it is placed
        expected.append(sorted([c, peg] for c, peg in shown.items()))
    got = run_node("""
        const pb = new m.Playback();
        pb.reset(data.start);
        const out = [];
        for (const pose of data.poses) {
          pb.advance(pose, data.moves.length);
          out.push([...pb.occupancy(data.moves).entries()].sort((a, b) => a[0] - b[0]));
        }
        console.log(JSON.stringify(out));
    """, {"start": solution.start, "moves": [m.model_dump() for m in solution.moves],
          "poses": [{"seq": p.seq, "last": p.last, "events": [e.model_dump() for e in p.events]} for p in poses]})
    assert isinstance(got, list) and len(got) == len(poses)
    events = sum(len(p.events) for p in poses)
    assert events == 3 * len(solution.moves)
    for i, (js, py) in enumerate(zip(got, expected, strict=True)):
        assert js == py, f"pose {i} (frame {poses[i].frame}): the viewer shows {js}, the Python ledger {py}"
    assert {c for c, _ in expected[-1]} == replay(board, solution.start, [(m.from_cell, m.over_cell, m.to_cell)
                                                                          for m in solution.moves])
