"""Motion a person would believe, judged from the poses alone: no pops, no foot sliding, no feet in the board.

Forward kinematics of the scene's skeleton gives every joint's world position
in every pose.  The rules, one function each, every fault naming its frame and
joint:

- ``pops``: between two consecutive frames no joint moves faster than
  ``max_speed`` (world frame, distance over the frames' time step);
- ``slides``: while a foot is planted, that is while its joint is within
  ``contact_m`` of its standing height (board top plus the skeleton's
  ``foot_clearance``), it stays within ``max_drift`` horizontally of where it
  touched down;
- ``penetrations``: no foot joint is lower than the board top plus
  ``foot_clearance`` (less ``ground_tol`` for rounding).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..animator.kernels import forward_batch
from ..contracts import Pose, Scene
from ..kinematics import F64, Rig, unpack_rotations


@dataclass(frozen=True)
class MotionLimits:
    max_speed: float = 8.0  # m/s, any joint, world frame, between consecutive frames
    max_drift: float = 0.02  # m, horizontal drift of a planted foot from its touchdown spot
    contact_m: float = 0.002  # m over its standing height under which a foot counts as planted
    ground_tol: float = 0.001  # m a foot may dip below its standing height (float32 rotations, rounding)


@dataclass(frozen=True)
class MotionFault:
    rule: str  # "pop", "slide" or "ground"
    frame: int
    joint: str
    value: float  # m/s for a pop, metres of drift for a slide, metres below the standing height for ground
    limit: float
    detail: str

    def __str__(self) -> str:
        return f"frame {self.frame}: {self.rule}: {self.detail}"


@dataclass(frozen=True)
class Motion:
    """World positions of every joint of a pose stream, with what the rules need about the scene."""

    pos: F64  # (F, J, 3) world metres
    frame: np.ndarray  # (F,) frame numbers
    t: F64  # (F,) seconds
    names: tuple[str, ...]
    feet: tuple[int, ...]
    stand_y: float  # world height of a standing foot joint: board top plus foot clearance


def motion_of(scene: Scene, poses: Sequence[Pose]) -> Motion:
    """Forward kinematics of every pose (in the order given)."""
    n = len(scene.skeleton.joints)
    local = np.stack([unpack_rotations(p.rotations, n) for p in poses]) if poses else np.zeros((0, n, 4))
    return motion_arrays(
        scene, np.array([p.frame for p in poses], dtype=np.int64), np.array([p.t for p in poses]),
        np.array([p.root_pos for p in poses], dtype=np.float64).reshape(-1, 3),
        np.array([p.root_rot for p in poses], dtype=np.float64).reshape(-1, 4), local,
    )


def motion_arrays(scene: Scene, frame: np.ndarray, t: F64, root_pos: F64, root_rot: F64, local: F64) -> Motion:
    """Forward kinematics of poses given as arrays: frame (F,), t (F,), root_pos (F, 3), root_rot (F, 4)
    as x, y, z, w, local (F, J, 4) joint rotations as in ``Pose.rotations``."""
    rig = Rig(scene.skeleton)
    if len(frame):
        pos, _ = forward_batch(rig.parents, rig.offsets, np.ascontiguousarray(root_pos),
                               np.ascontiguousarray(root_rot), np.ascontiguousarray(local))
    else:
        pos = np.zeros((0, len(rig), 3))
    return Motion(
        pos=pos, frame=np.asarray(frame, dtype=np.int64), t=np.asarray(t, dtype=np.float64),
        names=tuple(rig.names), feet=tuple(rig.index[f] for f in scene.skeleton.feet),
        stand_y=scene.board.top_y + scene.skeleton.foot_clearance,
    )


def joint_speeds(m: Motion) -> tuple[F64, np.ndarray]:
    """Speed (m/s) of every joint from each pose to the next, (F-1, J), and which steps join consecutive frames."""
    if len(m.frame) < 2:
        return np.zeros((0, len(m.names))), np.zeros(0, dtype=bool)
    dt = np.diff(m.t)
    step = (np.diff(m.frame) == 1) & (dt > 0)
    dist = np.linalg.norm(np.diff(m.pos, axis=0), axis=-1)
    speed = np.where(step[:, None], dist / np.where(dt > 0, dt, 1.0)[:, None], 0.0)
    return speed, step


def pops(m: Motion, limits: MotionLimits | None = None) -> list[MotionFault]:
    """Every (frame, joint) that arrives from the previous frame faster than ``max_speed``."""
    lim = (limits or MotionLimits()).max_speed
    speed, _ = joint_speeds(m)
    out = []
    for i, j in zip(*np.nonzero(speed > lim), strict=True):
        v = float(speed[i, j])
        out.append(MotionFault("pop", int(m.frame[i + 1]), m.names[j], v, lim,
                               f"{m.names[j]} moves at {v:.2f} m/s from frame {int(m.frame[i])}, over {lim:g} m/s"))
    return out


def stances(m: Motion, foot: int, contact_m: float) -> list[tuple[int, int]]:
    """Index ranges [a, b) of consecutive frames in which the foot joint is planted."""
    planted = m.pos[:, foot, 1] - m.stand_y <= contact_m
    out: list[tuple[int, int]] = []
    start = None
    for i, on in enumerate(planted.tolist()):
        joined = i > 0 and m.frame[i] == m.frame[i - 1] + 1
        if start is not None and (not on or not joined):
            out.append((start, i))
            start = None
        if on and start is None:
            start = i
    if start is not None:
        out.append((start, len(planted)))
    return out


def stance_drift(m: Motion, foot: int, a: int, b: int) -> F64:
    """Horizontal distance (m) of the foot from its touchdown spot over the stance [a, b)."""
    xz = m.pos[a:b, foot][:, [0, 2]]
    drift: F64 = np.linalg.norm(xz - xz[0], axis=-1)
    return drift


def slides(m: Motion, limits: MotionLimits | None = None) -> list[MotionFault]:
    """One fault per stance in which a planted foot drifts more than ``max_drift``, at its farthest frame."""
    lim = limits or MotionLimits()
    out = []
    for f in m.feet:
        for a, b in stances(m, f, lim.contact_m):
            drift = stance_drift(m, f, a, b)
            k = int(np.argmax(drift))
            if drift[k] > lim.max_drift:
                out.append(MotionFault(
                    "slide", int(m.frame[a + k]), m.names[f], float(drift[k]), lim.max_drift,
                    f"{m.names[f]}, planted since frame {int(m.frame[a])}, has slid {drift[k] * 100:.1f} cm"
                    f" (at most {lim.max_drift * 100:g} cm)"))
    return out


def penetrations(m: Motion, limits: MotionLimits | None = None) -> list[MotionFault]:
    """Every (frame, foot) whose joint is below the board top plus the foot clearance."""
    lim = limits or MotionLimits()
    out = []
    for f in m.feet:
        below = m.stand_y - m.pos[:, f, 1]
        for i in np.nonzero(below > lim.ground_tol)[0].tolist():
            out.append(MotionFault("ground", int(m.frame[i]), m.names[f], float(below[i]), lim.ground_tol,
                                   f"{m.names[f]} is {below[i] * 100:.1f} cm below its standing height"
                                   " over the board"))
    return out


def check_motion(scene: Scene, poses: Sequence[Pose], limits: MotionLimits | None = None) -> list[MotionFault]:
    """All three rules over one game's poses, faults in frame order."""
    m = motion_of(scene, poses)
    faults = pops(m, limits) + slides(m, limits) + penetrations(m, limits)
    return sorted(faults, key=lambda f: (f.frame, f.rule, f.joint))


def motion_summary(game_id: str, faults: Sequence[MotionFault]) -> str:
    """One line for ``pegtwin check``: ok, or how many faults of each rule and the first of them."""
    if not faults:
        return f"ok game {game_id}: motion: no pops, no sliding feet, no feet in the board"
    counts = {r: sum(f.rule == r for f in faults) for r in ("pop", "slide", "ground")}
    listed = ", ".join(f"{n} {r}" for r, n in counts.items() if n)
    return f"FAIL game {game_id}: motion: {listed}; first: {faults[0]}"
