"""Two-bone analytic IK over a batch of frames: shoulder-elbow-hand or hip-knee-ankle to a target.

The bend plane holds the limb root, the target and a pole direction (elbows
out and back, knees forward), so a limb that starts straight still bends the
right way; the law of cosines gives the angles, and the two world-space deltas
are folded back into the joints' local rotations.
"""

from __future__ import annotations

import numpy as np

from ..kinematics import F64, quat_mul, quat_rotate
from .quats import quat_conj

EPS = 1e-9


def _unit(v: F64) -> F64:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, EPS)


def rotation_between(u: F64, v: F64) -> F64:
    """Shortest rotation taking unit vectors u to v (F, 3) -> (F, 4)."""
    d = np.sum(u * v, axis=-1, keepdims=True)
    c = np.cross(u, v)
    q = np.concatenate((c, 1.0 + d), axis=-1)
    # u opposite v: any axis perpendicular to u will do.
    flip = d[:, 0] < -1.0 + 1e-9
    if np.any(flip):
        alt = np.cross(u[flip], np.array([1.0, 0.0, 0.0]))
        bad = np.linalg.norm(alt, axis=-1) < 1e-6
        alt[bad] = np.cross(u[flip][bad], np.array([0.0, 0.0, 1.0]))
        q[flip] = np.concatenate((_unit(alt), np.zeros((alt.shape[0], 1))), axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def two_bone(
    a: F64, b: F64, c: F64, target: F64, pole: F64,
    ga: F64, gb: F64, la: F64, lb: F64,
) -> tuple[F64, F64, F64]:
    """New local rotations of the root and middle joint, and where the end lands.

    a, b, c: world positions of root, middle, end (F, 3); ga, gb: their world
    rotations, la, lb: their local rotations (F, 4).  The end reaches the target
    exactly when it is within reach, else stops on the line toward it.
    """
    lab = np.linalg.norm(b - a, axis=-1)
    lbc = np.linalg.norm(c - b, axis=-1)
    to_t = target - a
    dist = np.linalg.norm(to_t, axis=-1)
    lat = np.clip(dist, np.abs(lab - lbc) + 1e-6, lab + lbc - 1e-6)
    u = _unit(to_t)
    side = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    v = _unit(side)
    cos_a = np.clip((lab * lab + lat * lat - lbc * lbc) / (2.0 * lab * lat), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a * cos_a)
    b_new = a + lab[:, None] * (cos_a[:, None] * u + sin_a[:, None] * v)
    c_new = a + lat[:, None] * u
    ra = rotation_between(_unit(b - a), _unit(b_new - a))
    lower = quat_rotate(ra, c - b)
    rb = rotation_between(_unit(lower), _unit(c_new - b_new))
    # L' = L * inv(G) * R * G keeps the parent's frame and turns the joint by R in world space.
    la_new = quat_mul(la, quat_mul(quat_conj(ga), quat_mul(ra, ga)))
    gb_turned = quat_mul(ra, gb)
    lb_new = quat_mul(lb, quat_mul(quat_conj(gb_turned), quat_mul(rb, gb_turned)))
    end = b_new + quat_rotate(rb, lower)
    return la_new, lb_new, end
