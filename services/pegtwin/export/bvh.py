"""BVH (Biovision hierarchy) of a game's skeleton and motion, the mocap format Blender and most engines import.

The hierarchy is the skeleton's, offsets in metres (the scene's unit; importers
scale on import), +Y up, the rest pose facing +Z.  The root carries
``Xposition Yposition Zposition Zrotation Xrotation Yrotation``, every other
joint ``Zrotation Xrotation Yrotation``: the common order, read as the
intrinsic product ``Rz · Rx · Ry`` of the listed angles in degrees.  The root's
rotation is the pose's root rotation times the root joint's local rotation,
as ``Rig.forward`` composes them, and its position is the pose's root position.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ..contracts.scene import Skeleton
from ..kinematics import quat_mul, quat_to_matrix
from .sampling import Take

F64 = npt.NDArray[np.float64]
ROTATION_CHANNELS = "Zrotation Xrotation Yrotation"
END_SITE_FRACTION = 0.5  # a leaf's end site continues its bone by this fraction (bone tails for importers)
END_SITE_DEFAULT = (0.0, 0.05, 0.0)


def euler_zxy(q: F64) -> F64:
    """Angles (…, 3) in radians, ordered z, x, y, with ``R(q) = Rz(z) · Rx(x) · Ry(y)``."""
    m = quat_to_matrix(q)
    sx = np.clip(m[..., 2, 1], -1.0, 1.0)
    x = np.arcsin(sx)
    cx = np.sqrt(np.maximum(0.0, 1.0 - sx * sx))
    locked = cx < 1e-7  # x = ±90°: only z ± y is fixed, so put it all in z
    z = np.where(locked, np.arctan2(m[..., 1, 0], m[..., 0, 0]), np.arctan2(-m[..., 0, 1], m[..., 1, 1]))
    y = np.where(locked, 0.0, np.arctan2(-m[..., 2, 0], m[..., 2, 2]))
    return np.stack((z, x, y), axis=-1)


def _end_site(skeleton: Skeleton, j: int) -> tuple[float, float, float]:
    off = np.asarray(skeleton.joints[j].offset, dtype=np.float64) * END_SITE_FRACTION
    if j == 0 or float(np.linalg.norm(off)) < 1e-6:
        return END_SITE_DEFAULT
    return (float(off[0]), float(off[1]), float(off[2]))


def _fmt(v: float) -> str:
    return f"{v:.6f}"


def hierarchy(skeleton: Skeleton) -> list[str]:
    """The HIERARCHY section's lines; joints appear in the skeleton's (parent-before-child, depth-first) order."""
    children: list[list[int]] = [[] for _ in skeleton.joints]
    for j, joint in enumerate(skeleton.joints):
        if joint.parent >= 0:
            children[joint.parent].append(j)
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        joint = skeleton.joints[j]
        if j == 0:
            lines.append(f"ROOT {joint.name}")
            offset = (0.0, 0.0, 0.0)  # the position channels place the root
            channels = f"CHANNELS 6 Xposition Yposition Zposition {ROTATION_CHANNELS}"
        else:
            lines.append(f"{pad}JOINT {joint.name}")
            offset = joint.offset
            channels = f"CHANNELS 3 {ROTATION_CHANNELS}"
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {' '.join(_fmt(v) for v in offset)}")
        lines.append(f"{pad}\t{channels}")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            lines.append(f"{pad}\tEnd Site")
            lines.append(f"{pad}\t{{")
            lines.append(f"{pad}\t\tOFFSET {' '.join(_fmt(v) for v in _end_site(skeleton, j))}")
            lines.append(f"{pad}\t}}")
        lines.append(f"{pad}}}")

    roots = [j.name for j in skeleton.joints if j.parent < 0]
    if roots != [skeleton.joints[0].name]:
        raise ValueError(f"skeleton {skeleton.name!r} has roots {roots}: BVH holds one root, listed first")
    emit(0, 0)
    return lines


def _order(skeleton: Skeleton) -> list[int]:
    """Joint indices in the order the hierarchy lists them (depth-first), which is the motion's column order."""
    children: list[list[int]] = [[] for _ in skeleton.joints]
    for j, joint in enumerate(skeleton.joints):
        if joint.parent >= 0:
            children[joint.parent].append(j)
    out: list[int] = []
    stack = [0]
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(reversed(children[j]))
    return out


def game_bvh(take: Take) -> str:
    """The take as BVH text: hierarchy, then one motion line per frame at the stream's rate."""
    skeleton = take.scene.skeleton
    rotations = take.local.copy()
    rotations[:, 0] = quat_mul(take.root_rot, take.local[:, 0])
    order = _order(skeleton)
    # unwrapping each angle keeps every matrix and stops importers' interpolation from spinning through 360°
    angles = np.degrees(np.unwrap(euler_zxy(rotations[:, order]), axis=0))
    columns = np.concatenate((take.root_pos, angles.reshape(take.frames, -1)), axis=1)
    lines = hierarchy(skeleton)
    lines += ["MOTION", f"Frames: {take.frames}", f"Frame Time: {1.0 / take.fps:.8f}"]
    lines += [" ".join(_fmt(v) for v in row) for row in columns.tolist()]
    return "\n".join(lines) + "\n"
