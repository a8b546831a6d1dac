"""The Foxglove channels of a recording, read back with the official MCAP reader and decoded with their own schemas.

A short real game (planner and animator cores, no broker) is written through :class:`RecordingWriter`; the
protobuf channels are decoded from the FileDescriptorSet embedded in the file (``mcap-protobuf-support``
builds the dynamic message classes), the JSON channels with their JSON Schema.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from pegtwin.animator.skeleton import load_skeleton
from pegtwin.boards import load_board
from pegtwin.contracts import Move, Pose, encode
from pegtwin.contracts import topics as tp
from pegtwin.foxglove.twin import GameTwin, move_line
from pegtwin.kinematics import Rig, unpack_rotations
from pegtwin.recording import RecordingWriter, read_recording
from tests.foxglove_game import GAME, T0, compose, decoded, game_messages

FOXGLOVE_TOPICS = {f"/pegtwin/{GAME}/{k}" for k in ("tf", "scene", "log", "status", "moves", "score")}


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fox") / "recording.mcap"
    with RecordingWriter(path) as rec:
        for topic, msg, when in game_messages():
            rec.write(topic, encode(msg), when)
        rec.write(tp.game(GAME, "stats"), b"\xc1 not msgpack", T0 + 100)  # kept raw, ignored by the twin
    return path


def test_every_foxglove_channel_decodes_with_its_embedded_schema(recording: Path) -> None:
    with open(recording, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert {k: v for k, v in schemas.items() if k.startswith("/pegtwin/")} == {
        f"/pegtwin/{GAME}/tf": "foxglove.FrameTransforms", f"/pegtwin/{GAME}/scene": "foxglove.SceneUpdate",
        f"/pegtwin/{GAME}/log": "foxglove.Log", f"/pegtwin/{GAME}/status": "pegtwin.game_status",
        f"/pegtwin/{GAME}/moves": "pegtwin.move", f"/pegtwin/{GAME}/score": "pegtwin.score"}
    msgs = decoded(recording)
    assert set(msgs) == FOXGLOVE_TOPICS
    poses = [m for _, m, _ in [(0, m, 0) for _, m, _ in game_messages()] if isinstance(m, Pose)]
    assert len(msgs[f"/pegtwin/{GAME}/tf"]) == len(poses) + 1  # the rest pose at the scene, then one a pose
    lines = [m.message for _, m in msgs[f"/pegtwin/{GAME}/log"] if m.level == 2]  # INFO
    moves = [m for _, m, _ in game_messages() if isinstance(m, Move)]
    assert lines == [move_line(m) for m in moves]
    assert lines[0] == f"move 1: {moves[0].from_cell} -> {moves[0].to_cell} over {moves[0].over_cell}, 31 pegs left"
    assert [s["pegs_left"] for _, s in msgs[f"/pegtwin/{GAME}/score"]][-1] == 29
    assert [s["phase"] for _, s in msgs[f"/pegtwin/{GAME}/status"]] == ["streaming", "done"]


def test_raw_channels_stay_and_are_all_read_recording_yields(recording: Path) -> None:
    raw = list(read_recording(recording))
    written = [(topic, encode(msg)) for topic, msg, _ in game_messages()]
    assert [(r.topic, r.payload) for r in raw][:-1] == written
    assert raw[-1].payload == b"\xc1 not msgpack"
    assert not any(r.topic.startswith("/pegtwin/") for r in raw)


def tf_per_pose(recording: Path) -> list[dict[str, Any]]:
    frames = [{t.child_frame_id: t for t in m.transforms} for _, m in decoded(recording)[f"/pegtwin/{GAME}/tf"]]
    return frames[1:]  # the first is the scene's rest pose


def test_composed_transforms_are_rig_forward(recording: Path) -> None:
    scene = next(m for _, m, _ in game_messages() if m.type == "pegtwin.scene")
    rig = Rig(scene.skeleton)  # type: ignore[attr-defined]
    poses = [m for _, m, _ in game_messages() if isinstance(m, Pose)]
    tfs = tf_per_pose(recording)
    assert len(tfs) == len(poses)
    worst = 0.0
    for pose, tf in list(zip(poses, tfs, strict=True))[:: max(1, len(poses) // 60)]:
        want, want_rot = rig.forward(pose.root_pos, pose.root_rot, unpack_rotations(pose.rotations, len(rig)))
        for j, name in enumerate(rig.names):
            got, got_rot = compose(tf, f"{GAME}/{name}", f"{GAME}/board")
            worst = max(worst, float(np.max(np.abs(got - want[j]))))
            assert abs(abs(float(np.dot(got_rot, want_rot[j]))) - 1.0) < 1e-5
    assert worst < 1e-5, f"composed transforms are {worst} m from Rig.forward"
    board = tfs[0][f"{GAME}/board"]
    assert board.parent_frame_id == "world"
    up, _ = compose({f"{GAME}/board": board, "p": type(board)(parent_frame_id=f"{GAME}/board",
                                                               translation={"y": 1.0}, rotation={"w": 1.0})},
                     "p", "world")
    assert np.allclose(up, (0.0, 0.0, 1.0)), "board +Y is not world +Z"


def test_the_hand_at_each_grab_is_over_the_pegs_cell(recording: Path) -> None:
    scene = next(m for _, m, _ in game_messages() if m.type == "pegtwin.scene")
    cells = {c.cell: np.array([c.x, c.y, c.z]) for c in scene.board.cells}  # type: ignore[attr-defined]
    hands = scene.skeleton.hands  # type: ignore[attr-defined]
    poses = [m for _, m, _ in game_messages() if isinstance(m, Pose)]
    grabs = 0
    for pose, tf in zip(poses, tf_per_pose(recording), strict=True):
        for ev in pose.events:
            if ev.kind != "grab":
                continue
            grabs += 1
            gap = min(float(np.linalg.norm((compose(tf, f"{GAME}/{h}", f"{GAME}/board")[0] - cells[ev.cell])[[0, 2]]))
                      for h in hands)
            assert gap < 0.01, f"hand is {gap * 100:.1f} cm off cell {ev.cell} at its grab"
    assert grabs == 3


def test_scene_shows_board_pegs_avatar_and_follows_the_carried_peg(recording: Path) -> None:
    updates = [m for _, m in decoded(recording)[f"/pegtwin/{GAME}/scene"]]
    first = {e.id: e for e in updates[0].entities}
    assert "board" in first and len(first["board"].cylinders) == 33
    assert sum(i.startswith("peg-") for i in first) == 32
    joints = load_skeleton().skeleton.joints
    assert {i for i in first if i.startswith("avatar-")} == {f"avatar-{j.name}" for j in joints}
    assert first["avatar-hand_r"].frame_id == f"{GAME}/hand_r" and first["avatar-hand_r"].frame_locked
    moves = [m for _, m, _ in game_messages() if isinstance(m, Move)]
    deleted = [d.id for u in updates for d in u.deletions if d.type == 0]  # MATCHING_ID
    assert deleted == [f"peg-{peg}" for peg in _removed_pegs(moves)]
    carried = [e for u in updates[1:] for e in u.entities if e.id == f"peg-{moves[0].from_cell}"]
    heights = {round(e.cylinders[0].pose.position.y, 3) for e in carried}
    assert len(heights) > 5, "the carried peg does not follow the hand"
    last = {e.id for e in updates[-1].entities}
    full = [u for u in updates if any(e.id == "board" for e in u.entities)]
    assert len(full) >= 2 and last is not None  # the whole scene again while poses flow, for seeking


def _removed_pegs(moves: list[Move]) -> list[int]:
    """Pegs (named by start cell) jumped over, following each peg's cell through the moves."""
    where = {c: c for c in load_board().start}  # cell -> peg
    out = []
    for m in moves:
        out.append(where.pop(m.over_cell))
        where[m.to_cell] = where.pop(m.from_cell)
    return out


def as_protobuf(message: Any) -> Any:
    """An SDK message object decoded with its own schema, as a reader of the wire would."""
    sdk_schema = message.get_schema()
    schema = Schema(id=1, name=sdk_schema.name, encoding=sdk_schema.encoding, data=sdk_schema.data)
    decode = DecoderFactory().decoder_for("protobuf", schema)
    assert decode is not None
    return decode(message.encode())


def test_late_join_gives_scene_and_current_transforms_at_once() -> None:
    twin = GameTwin(GAME)
    msgs = game_messages()
    assert twin.late_join("scene", 0.0) == []
    for _, msg, when in msgs:
        if msg.type == "pegtwin.scene":
            twin.set_scene(msg, when)  # type: ignore[arg-type]
        elif isinstance(msg, Pose) and msg.frame < 200:
            twin.on_pose(msg, when, frozenset())  # nobody subscribed: nothing built, the ledger still follows
    (scene,) = twin.late_join("scene", T0 + 10)
    pegs = [e for e in as_protobuf(scene.message).entities if e.id.startswith("peg-")]
    assert twin.ledger is not None and len(pegs) == len(twin.ledger.positions()) == 31
    (tf,) = twin.late_join("tf", T0 + 10)
    transforms = as_protobuf(tf.message).transforms
    assert len(transforms) == 1 + len(load_skeleton().skeleton.joints)
    root = transforms[1]
    last = twin.last_pose
    assert last is not None and last.frame == 199
    assert (root.translation.x, root.translation.z) == pytest.approx((last.root_pos[0], last.root_pos[2]))


def test_layout_file_is_the_generated_one_and_names_the_games_topics() -> None:
    from pegtwin.foxglove.layout import EXAMPLE_GAME, layout_json

    checked_in = Path(__file__).resolve().parents[2] / "deploy" / "foxglove" / "layout.json"
    assert checked_in.read_text() == layout_json(EXAMPLE_GAME), "regenerate deploy/foxglove/layout.json"
    text = layout_json(GAME)
    panels = {p["panelType"]: p for p in _panels(json.loads(text)["content"])}
    assert set(panels) == {"ThreeDee", "Plot", "Log"}
    assert panels["ThreeDee"]["config"]["topics"] == {f"/pegtwin/{GAME}/scene": {"visible": True}}
    assert panels["ThreeDee"]["config"]["followTf"] == f"{GAME}/board"
    assert panels["Plot"]["config"]["paths"][0]["value"] == f"/pegtwin/{GAME}/score.pegs_left"
    assert panels["Log"]["config"]["topicToRender"] == f"/pegtwin/{GAME}/log"


def _panels(node: dict[str, Any]) -> list[dict[str, Any]]:
    if node.get("type") == "panel":
        return [node]
    return [p for item in node.get("items", []) for p in _panels(item["content"])]
