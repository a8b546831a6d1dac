"""The viewer's JavaScript forward kinematics and board replay agree with the Python ones (run with node)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pegtwin.contracts import Joint, Skeleton
from pegtwin.gateway.app import static_dir
from pegtwin.kinematics import Rig, pack_rotations, quat_from_axis_angle

MODEL = static_dir() / "js" / "model.js"


def run_node(script: str, data: object) -> object:
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is not installed: run deploy/setup.sh")
    code = f"import * as m from '{MODEL.as_uri()}';\nconst data = JSON.parse(process.argv[1]);\n{script}"
    out = subprocess.run([node, "--input-type=module", "-e", code, json.dumps(data)],
                         capture_output=True, text=True, timeout=30, check=True)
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
