"""glTF 2.0 binary (GLB) of the twin: the renderer's avatar on its joint nodes, the board, the pegs, one animation.

The avatar needs no skin: each joint node carries the rigid body parts that
ride on that bone (``renderer.meshes.avatar_mesh`` keeps them in bone-local
coordinates), so a node's world transform places its part exactly as the
renderer's forward kinematics does.  Joint nodes are named as in the
skeleton, the board node ``board``, each peg ``peg_{cell}`` by its starting
cell.  The root joint's node carries the pose's root translation, and its
rotation is the root rotation composed with the joint's own (as
``Rig.forward`` composes them).  Units and axes are the scene's: metres, +Y
up, which is glTF's own convention.  pygltflib writes the container; this
module only lays out arrays.
"""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt
from pygltflib import (
    ANIM_LINEAR,
    ARRAY_BUFFER,
    ELEMENT_ARRAY_BUFFER,
    FLOAT,
    GLTF2,
    SCALAR,
    TRIANGLES,
    UNSIGNED_INT,
    VEC3,
    VEC4,
    Accessor,
    Animation,
    AnimationChannel,
    AnimationChannelTarget,
    AnimationSampler,
    Asset,
    Attributes,
    Buffer,
    BufferView,
    Material,
    Mesh,
    Node,
    PbrMetallicRoughness,
    Primitive,
)
from pygltflib import Scene as GltfScene

from .. import __version__
from ..contracts.scene import BoardGeometry, Skeleton
from ..kinematics import quat_mul
from ..renderer import meshes
from .sampling import Take

F64 = npt.NDArray[np.float64]
GENERATOR = f"pegtwin {__version__}"
MEDIA_TYPE = "model/gltf-binary"


class _Document:
    """A GLTF2 being filled: arrays go into one binary buffer, each in its own 4-byte aligned buffer view."""

    def __init__(self) -> None:
        self.gltf = GLTF2(asset=Asset(version="2.0", generator=GENERATOR))
        self.blob = bytearray()

    def accessor(self, data: npt.NDArray[np.generic], kind: str, target: int | None = None,
                 bounds: bool = False) -> int:
        arr = np.ascontiguousarray(data, dtype="<u4" if data.dtype.kind in "ui" else "<f4")
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        view = BufferView(buffer=0, byteOffset=len(self.blob), byteLength=arr.nbytes, target=target)
        self.blob.extend(arr.tobytes())
        self.gltf.bufferViews.append(view)
        rows = arr.reshape(len(arr), -1)
        acc = Accessor(bufferView=len(self.gltf.bufferViews) - 1, componentType=UNSIGNED_INT
                       if arr.dtype.kind == "u" else FLOAT, count=len(arr), type=kind)
        if bounds:
            acc.min = [float(v) for v in rows.min(axis=0)]
            acc.max = [float(v) for v in rows.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def material(self, name: str, roughness: float) -> int:
        # White base colour: the meshes' vertex colours (linear RGBA, as glTF's COLOR_0 wants) are the colour.
        pbr = PbrMetallicRoughness(baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0,
                                   roughnessFactor=roughness)
        self.gltf.materials.append(Material(name=name, pbrMetallicRoughness=pbr))
        return len(self.gltf.materials) - 1

    def mesh(self, name: str, g: meshes.TriangleMesh, material: int) -> int:
        normals = g.normals / np.maximum(np.linalg.norm(g.normals, axis=1, keepdims=True), 1e-12)
        attrs = Attributes(POSITION=self.accessor(g.positions, VEC3, ARRAY_BUFFER, bounds=True),
                           NORMAL=self.accessor(normals, VEC3, ARRAY_BUFFER),
                           COLOR_0=self.accessor(np.clip(g.colors, 0.0, 1.0), VEC4, ARRAY_BUFFER))
        indices = self.accessor(g.indices.reshape(-1), SCALAR, ELEMENT_ARRAY_BUFFER)
        prim = Primitive(attributes=attrs, indices=indices, material=material, mode=TRIANGLES)
        self.gltf.meshes.append(Mesh(name=name, primitives=[prim]))
        return len(self.gltf.meshes) - 1

    def node(self, node: Node) -> int:
        self.gltf.nodes.append(node)
        return len(self.gltf.nodes) - 1

    def glb(self, roots: list[int], extras: dict[str, object]) -> bytes:
        self.gltf.scenes = [GltfScene(name="pegtwin", nodes=roots, extras=extras)]
        self.gltf.scene = 0
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        self.gltf.buffers = [Buffer(byteLength=len(self.blob))]
        self.gltf.set_binary_blob(bytes(self.blob))
        return b"".join(self.gltf.save_to_bytes())


def _avatar(doc: _Document, skeleton: Skeleton, palette: meshes.Palette) -> list[int]:
    """One node per joint, in the skeleton's order and hierarchy, in the rest pose; returns their indices."""
    avatar = meshes.avatar_mesh(skeleton, palette)
    body = doc.material("body", roughness=0.8)
    part_mesh: dict[int, int] = {}
    loc = avatar.local
    for bone, a, b in avatar.bone_ranges:
        tris = loc.indices[(loc.indices >= a).all(axis=1) & (loc.indices < b).all(axis=1)]
        part = meshes.TriangleMesh(loc.positions[a:b], loc.normals[a:b], loc.colors[a:b], (tris - a).astype(np.uint32))
        part_mesh[bone] = doc.mesh(f"{skeleton.joints[bone].name}_part", part, body)
    first = len(doc.gltf.nodes)
    nodes = []
    for j, joint in enumerate(skeleton.joints):
        # the root's rest offset is its height over the soles, so the rest pose stands on y = 0
        nodes.append(doc.node(Node(name=joint.name, translation=[float(v) for v in joint.offset],
                                   rotation=[0.0, 0.0, 0.0, 1.0], mesh=part_mesh.get(j))))
    for j, joint in enumerate(skeleton.joints):
        if joint.parent >= 0:
            doc.gltf.nodes[first + joint.parent].children.append(first + j)
    return nodes


def _board(doc: _Document, board: BoardGeometry, palette: meshes.Palette) -> int:
    mesh = doc.mesh("board", meshes.board_mesh(board, palette), doc.material("wood", roughness=0.6))
    return doc.node(Node(name="board", mesh=mesh))


def _continuous(q: F64) -> F64:
    """Quaternions (N, 4) with signs chosen so each is in the same hemisphere as the one before (no long-way blends)."""
    if len(q) < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    signs = np.concatenate(([1.0], np.cumprod(np.where(dots < 0.0, -1.0, 1.0))))
    out: F64 = q * signs[:, None]
    return out


def game_glb(take: Take, palette: meshes.Palette | None = None) -> bytes:
    """The whole game: avatar, board and pegs, with one animation ``game`` keyed at every frame."""
    palette = palette or meshes.Palette()
    doc = _Document()
    skeleton, board = take.scene.skeleton, take.scene.board
    joints = _avatar(doc, skeleton, palette)
    board_node = _board(doc, board, palette)
    peg_mesh = doc.mesh("peg", meshes.peg_geometry(board, palette), doc.material("peg", roughness=0.35))
    peg_nodes = {peg: doc.node(Node(name=f"peg_{peg}", mesh=peg_mesh, translation=[float(v) for v in track[0]]))
                 for peg, track in take.pegs.items()}

    times = doc.accessor(take.times, SCALAR, bounds=True)
    anim = Animation(name="game", extras={"fps": take.fps, "game_id": take.game_id})

    def channel(node: int, path: str, values: F64) -> None:
        out = doc.accessor(values, VEC4 if path == "rotation" else VEC3)
        anim.samplers.append(AnimationSampler(input=times, output=out, interpolation=ANIM_LINEAR))
        anim.channels.append(AnimationChannel(sampler=len(anim.samplers) - 1,
                                              target=AnimationChannelTarget(node=node, path=path)))

    # Rig.forward: the root joint's world rotation is the root's rotation times its own local rotation
    rotations = take.local.copy()
    rotations[:, 0] = quat_mul(take.root_rot, take.local[:, 0])
    root = doc.gltf.nodes[joints[0]]
    root.translation = [float(v) for v in take.root_pos[0]]
    channel(joints[0], "translation", take.root_pos)
    for j, node in enumerate(joints):
        track = _continuous(rotations[:, j])
        doc.gltf.nodes[node].rotation = [float(v) for v in track[0]]
        channel(node, "rotation", track)
    for peg, node in peg_nodes.items():
        channel(node, "translation", take.pegs[peg])
    doc.gltf.animations = [anim]
    extras = {"units": "m", "up": "+Y", "game_id": take.game_id, "fps": take.fps, "duration_s": take.duration}
    return doc.glb([joints[0], board_node, *peg_nodes.values()], extras)


@functools.lru_cache(maxsize=4)
def _avatar_glb(skeleton_json: str) -> bytes:
    skeleton = Skeleton.model_validate_json(skeleton_json)
    doc = _Document()
    joints = _avatar(doc, skeleton, meshes.Palette())
    return doc.glb([joints[0]], {"units": "m", "up": "+Y", "skeleton": skeleton.name})


def avatar_glb(skeleton: Skeleton) -> bytes:
    """The avatar alone in its rest pose (no board, no animation): what a viewer poses from the live stream."""
    return _avatar_glb(skeleton.model_dump_json())
