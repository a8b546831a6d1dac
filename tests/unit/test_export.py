"""``pegtwin export``: a recorded game to glTF 2.0 binary and BVH, checked with the other side's own software.

The Khronos validator (npm ``gltf-validator``, run by node) judges the GLB; a BVH
library (``bvhio``) reads the BVH back and its joint world positions must match
``Rig.forward``. Both must be installed: ``npm ci --prefix tests/node`` and the test extra.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import bvhio
import numpy as np
import pytest
from pygltflib import GLTF2

from pegtwin.cli import main
from pegtwin.contracts import Pose, encode, topics
from pegtwin.export.bvh import euler_zxy, game_bvh
from pegtwin.export.gltf import avatar_glb, game_glb
from pegtwin.export.sampling import ExportError, read_take, take_of
from pegtwin.kinematics import Rig, quat_from_axis_angle, quat_mul, quat_to_matrix, unpack_rotations
from pegtwin.recording import RecordingWriter

from ..export_game import GAME_ID, RecordedGame

pytestmark = pytest.mark.slow  # the game is played by the animator's cores once per session

NODE_DIR = Path(__file__).resolve().parents[1] / "node"


def validate(path: Path) -> dict[str, Any]:
    """The Khronos validator's report; fails (never skips) when node or the npm package is missing."""
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is not installed: apt-get install nodejs npm")
    if not (NODE_DIR / "node_modules" / "gltf-validator").is_dir():
        pytest.fail(f"gltf-validator is not installed: npm ci --prefix {NODE_DIR}")
    res = subprocess.run([node, str(NODE_DIR / "validate.mjs"), str(path)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    report: dict[str, Any] = json.loads(res.stdout)
    return report


@pytest.fixture(scope="module")
def exported(recorded_game: RecordedGame, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export") / "game.glb"
    assert main(["export", str(recorded_game.path), "--out", str(out)]) == 0
    return out


def _read_floats(gltf: GLTF2, accessor: int) -> np.ndarray:
    acc = gltf.accessors[accessor]
    view = gltf.bufferViews[acc.bufferView]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc.type]
    blob = gltf.binary_blob()
    start = view.byteOffset + (acc.byteOffset or 0)
    return np.frombuffer(blob, dtype="<f4", count=acc.count * width, offset=start).reshape(acc.count, width)


def _tracks(gltf: GLTF2) -> tuple[np.ndarray, dict[tuple[str, str], np.ndarray]]:
    anim = gltf.animations[0]
    times = _read_floats(gltf, anim.samplers[0].input)[:, 0]
    out = {}
    for ch in anim.channels:
        sampler = anim.samplers[ch.sampler]
        assert sampler.input == anim.samplers[0].input and sampler.interpolation == "LINEAR"
        out[(gltf.nodes[ch.target.node].name, ch.target.path)] = _read_floats(gltf, sampler.output)
    return times, out


def test_the_khronos_validator_finds_no_errors_in_an_exported_game(exported: Path) -> None:
    report = validate(exported)
    issues = report["issues"]
    assert issues["numErrors"] == 0, issues["messages"][:10]
    assert issues["numWarnings"] == 0, issues["messages"][:10]
    info = report["info"]
    assert info["animationCount"] == 1 and info["hasSkins"] is False and info["totalTriangleCount"] > 5000


def test_the_khronos_validator_finds_no_errors_in_the_avatar(recorded_game: RecordedGame, tmp_path: Path) -> None:
    path = tmp_path / "avatar.glb"
    path.write_bytes(avatar_glb(recorded_game.scene.skeleton))
    report = validate(path)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    assert report["info"]["animationCount"] == 0 and report["info"]["drawCallCount"] > 10


def test_nodes_are_named_for_the_user(exported: Path, recorded_game: RecordedGame) -> None:
    gltf = GLTF2.load_binary(exported)
    names = [n.name for n in gltf.nodes]
    joints = [j.name for j in recorded_game.scene.skeleton.joints]
    pegs = [f"peg_{c}" for c in recorded_game.scene.board.start]
    assert sorted(names) == sorted([*joints, "board", *pegs])
    # the joint hierarchy is the skeleton's, each joint's rest offset its node's translation
    index = {n.name: i for i, n in enumerate(gltf.nodes)}
    for j, joint in enumerate(recorded_game.scene.skeleton.joints):
        if joint.parent >= 0:
            parent = gltf.nodes[index[joints[joint.parent]]]
            assert index[joint.name] in parent.children
            assert np.allclose(gltf.nodes[index[joint.name]].translation, joint.offset)
        assert (gltf.nodes[index[joint.name]].mesh is None) == joint.name.startswith("toe"), j
    assert gltf.scenes[0].nodes == [index["pelvis"], index["board"], *(index[p] for p in pegs)]


def test_the_animation_lasts_the_game_at_the_stream_rate(exported: Path, recorded_game: RecordedGame) -> None:
    gltf = GLTF2.load_binary(exported)
    times, tracks = _tracks(gltf)
    poses = recorded_game.poses
    assert len(times) == len(poses)
    assert np.allclose(np.diff(times), 1.0 / recorded_game.fps, atol=1e-5)
    game_seconds = poses[-1].t - poses[0].t
    assert times[0] == 0.0 and abs(float(times[-1]) - game_seconds) < 1e-5
    assert abs(game_seconds - recorded_game.plan_seconds) < 1.0 / recorded_game.fps  # the poses cover the plan
    joints = [j.name for j in recorded_game.scene.skeleton.joints]
    assert set(tracks) == ({(n, "rotation") for n in joints} | {("pelvis", "translation")}
                           | {(f"peg_{c}", "translation") for c in recorded_game.scene.board.start})


def test_the_animation_is_the_pose_stream(exported: Path, recorded_game: RecordedGame) -> None:
    """Joint world positions from the glTF node tracks equal Rig.forward's of each pose, to float32 precision."""
    gltf = GLTF2.load_binary(exported)
    _, tracks = _tracks(gltf)
    skeleton = recorded_game.scene.skeleton
    rig = Rig(skeleton)
    for k, pose in enumerate(recorded_game.poses):
        want, _ = rig.forward(pose.root_pos, pose.root_rot, unpack_rotations(pose.rotations, len(rig)))
        pos = np.empty_like(want)
        rot = np.empty((len(rig), 4))
        for j, joint in enumerate(skeleton.joints):
            q = tracks[(joint.name, "rotation")][k].astype(np.float64)
            assert abs(np.linalg.norm(q) - 1.0) < 1e-5
            if j == 0:
                pos[0], rot[0] = tracks[("pelvis", "translation")][k], q
            else:
                p = joint.parent
                pos[j] = pos[p] + quat_to_matrix(rot[p]) @ np.asarray(joint.offset)
                rot[j] = quat_mul(rot[p], q)
        assert np.abs(pos - want).max() < 1e-4, k


def test_a_carried_peg_follows_the_hand_and_a_removed_peg_leaves_the_board(exported: Path,
                                                                           recorded_game: RecordedGame) -> None:
    gltf = GLTF2.load_binary(exported)
    _, tracks = _tracks(gltf)
    scene = recorded_game.scene
    rig = Rig(scene.skeleton)
    hands = [rig.index[h] for h in scene.skeleton.hands]
    lift = np.array([0.0, scene.board.peg_height, 0.0])  # a held peg hangs its height below the hand
    grabs = removes = 0
    for k, pose in enumerate(recorded_game.poses):
        if pose.held_peg is None:
            continue
        world, _ = rig.forward(pose.root_pos, pose.root_rot, unpack_rotations(pose.rotations, len(rig)))
        peg = tracks[(f"peg_{pose.held_peg}", "translation")][k]
        gap = min(float(np.linalg.norm(peg + lift - world[h])) for h in hands)
        assert gap < 0.01, (k, pose.held_peg, gap)
        grabs += any(e.kind == "grab" for e in pose.events)
    board = scene.board
    xs, zs = [c.x for c in board.cells], [c.z for c in board.cells]
    half = board.spacing / 2
    for pose in recorded_game.poses:
        for ev in (e for e in pose.events if e.kind == "remove"):
            removes += 1
            after = tracks[(f"peg_{ev.peg}", "translation")][pose.frame:]
            off = (after[:, 0] > max(xs) + half) | (after[:, 0] < min(xs) - half)
            off |= (after[:, 2] > max(zs) + half) | (after[:, 2] < min(zs) - half)
            assert off.all(), ev
    assert grabs == 3 and removes == 3


def test_a_bvh_read_back_by_a_bvh_library_gives_the_rig_positions(recorded_game: RecordedGame,
                                                                  tmp_path: Path) -> None:
    out = tmp_path / "game.bvh"
    assert main(["export", str(recorded_game.path), "--out", str(out), "--format", "bvh"]) == 0
    root = bvhio.readAsHierarchy(str(out))
    nodes = {joint.Name: joint for joint, _index, _depth in root.layout()}
    rig = Rig(recorded_game.scene.skeleton)
    assert sorted(nodes) == sorted(rig.names)
    text = out.read_text()
    assert f"Frames: {len(recorded_game.poses)}\n" in text and f"Frame Time: {1 / recorded_game.fps:.8f}" in text
    worst = 0.0
    for k, pose in enumerate(recorded_game.poses):
        root.loadPose(k)
        want, _ = rig.forward(pose.root_pos, pose.root_rot, unpack_rotations(pose.rotations, len(rig)))
        got = np.array([list(nodes[name].PositionWorld) for name in rig.names])
        worst = max(worst, float(np.abs(got - want).max()))
    assert worst < 0.001, worst


def test_euler_angles_rebuild_every_rotation_including_gimbal_lock() -> None:
    rng = np.random.default_rng(7)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    locked = quat_mul(quat_from_axis_angle([1.0, 0.0, 0.0], np.full(2, np.pi / 2) * [1, -1]),
                      quat_from_axis_angle([0.0, 1.0, 0.0], np.full(2, 0.4)))
    q = np.concatenate((q, locked))
    z, x, y = np.moveaxis(euler_zxy(q), -1, 0)

    def axis(a: np.ndarray, v: list[float]) -> np.ndarray:
        return quat_to_matrix(quat_from_axis_angle(np.tile(v, (len(a), 1)), a))

    rebuilt = axis(z, [0, 0, 1]) @ axis(x, [1, 0, 0]) @ axis(y, [0, 1, 0])
    assert np.abs(rebuilt - quat_to_matrix(q)).max() < 1e-9


def test_missing_frames_are_interpolated(recorded_game: RecordedGame) -> None:
    poses = recorded_game.poses
    full = take_of(recorded_game.scene, GAME_ID, poses)
    gappy = take_of(recorded_game.scene, GAME_ID, [p for p in poses if p.frame % 3 != 2])
    assert gappy.frames == full.frames and gappy.fps == full.fps
    assert np.abs(gappy.root_pos - full.root_pos).max() < 0.02
    assert gappy.duration == full.duration
    # a replay of the game (frames starting over) is exported from its last run
    replay = take_of(recorded_game.scene, GAME_ID, poses[:40] + poses)
    assert replay.frames == full.frames and np.array_equal(replay.local, full.local)


def test_glb_and_bvh_are_deterministic(recorded_game: RecordedGame) -> None:
    take = read_take(recorded_game.path)
    assert game_glb(take) == game_glb(take) and game_bvh(take) == game_bvh(take)
    GLTF2.load_from_bytes(game_glb(take))  # pygltflib reads what it wrote
    assert io.StringIO(game_bvh(take)).readline() == "HIERARCHY\n"


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    try:
        code = main(["export", *args])
    except SystemExit as exc:  # argparse's own refusals exit
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("case", ["missing", "no-scene", "two-games", "bad-dir", "bad-suffix", "bad-format",
                                  "no-game", "not-mcap", "one-pose"])
def test_bad_input_is_one_clear_line(tmp_path: Path, case: str, capsys: pytest.CaptureFixture[str],
                                     recorded_game: RecordedGame) -> None:
    rec = tmp_path / "r.mcap"
    out = tmp_path / "o.glb"
    extra: list[str] = []
    poses = recorded_game.poses[:5]

    def write(games: tuple[str, ...] = ("a",), scene: bool = True, pose_list: list[Pose] = poses) -> None:
        with RecordingWriter(rec) as w:
            if scene:
                w.write(topics.SCENE, encode(recorded_game.scene), 1.0)
            for gid in games:
                for p in pose_list:
                    w.write(topics.game(gid, "pose"), encode(p.model_copy(update={"game_id": gid})), 2.0 + p.t)

    if case != "missing":
        write(scene=case != "no-scene", games=("a", "b") if case == "two-games" else ("a",),
              pose_list=poses[:1] if case == "one-pose" else poses)
    if case == "bad-dir":
        out = tmp_path / "nowhere" / "o.glb"
    elif case == "bad-suffix":
        out = tmp_path / "o.bvh"
    elif case == "bad-format":
        extra = ["--format", "fbx"]
    elif case == "no-game":
        extra = ["--game", "zz"]
    elif case == "not-mcap":
        rec.write_bytes(b"not an mcap file at all")
    code, _, err = run(capsys, str(rec), "--out", str(out), *extra)
    assert code != 0
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    expect = {"missing": "no recording", "no-scene": "no scene", "two-games": "--game", "bad-dir": "cannot write",
              "bad-suffix": "must end in .glb", "bad-format": "invalid choice", "no-game": "no poses of game 'zz'",
              "not-mcap": "not a readable MCAP", "one-pose": "single pose"}
    assert expect[case] in lines[0]
    assert not out.exists() and not list(tmp_path.glob(".*.part"))


def test_the_pegs_start_where_the_games_solution_says(recorded_game: RecordedGame, tmp_path: Path) -> None:
    from pegtwin.contracts import MoveStep, Solution

    first = recorded_game.poses[0]
    grabbed = next(e.peg for p in recorded_game.poses for e in p.events if e.kind == "grab")
    for start, fails in ((recorded_game.scene.board.start, False), ([c for c in recorded_game.scene.board.start
                                                                      if c != grabbed], True)):
        rec = tmp_path / "r.mcap"
        with RecordingWriter(rec) as w:
            w.write(topics.SCENE, encode(recorded_game.scene), 1.0)
            solution = Solution(game_id=GAME_ID, start=start, score=31, source="search",
                                moves=[MoveStep(from_cell=22, over_cell=23, to_cell=24)])
            w.write(topics.game(GAME_ID, "solution"), encode(solution), 1.5)
            for p in recorded_game.poses:
                w.write(topics.game(GAME_ID, "pose"), encode(p), 2.0 + p.t)
        if fails:  # the ledger starts from the solution's board, which has no peg for the first grab
            with pytest.raises(ExportError, match=f"peg {grabbed}, which no starting cell holds"):
                read_take(rec)
        else:
            take = read_take(rec)
            assert sorted(take.pegs) == sorted(start) and take.frames == len(recorded_game.poses) > first.frame


def test_a_bad_pose_in_the_recording_is_named(recorded_game: RecordedGame) -> None:
    bad = recorded_game.poses[3].model_copy(update={"rotations": b"\0" * 16 * len(recorded_game.scene.skeleton.joints)})
    with pytest.raises(ExportError, match="frame 3: rotations are not unit quaternions"):
        take_of(recorded_game.scene, GAME_ID, [*recorded_game.poses[:3], bad])
