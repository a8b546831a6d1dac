"""Compiled loops over a batch of frames: forward kinematics and row-wise quaternion products (numba, cached).

They are the same math as :mod:`pegtwin.kinematics` (whose ``Rig.forward`` the
checker uses and a unit test holds these to), written as plain loops so that
a batch of 64 frames costs microseconds instead of a numpy call per joint.
The two-bone IK in :mod:`.ik` is built from the same inlined helpers.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..kinematics import F64


@nb.njit(cache=True, inline="always")
def _qmul(ax: float, ay: float, az: float, aw: float,
          bx: float, by: float, bz: float, bw: float) -> tuple[float, float, float, float]:
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


@nb.njit(cache=True, inline="always")
def _qrot(qx: float, qy: float, qz: float, qw: float,
          vx: float, vy: float, vz: float) -> tuple[float, float, float]:
    # v + w t + q x t with t = 2 q x v, as kinematics.quat_rotate
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (
        vx + qw * tx + (qy * tz - qz * ty),
        vy + qw * ty + (qz * tx - qx * tz),
        vz + qw * tz + (qx * ty - qy * tx),
    )


@nb.njit(cache=True, nogil=True)
def forward_batch(parents: np.ndarray, offsets: F64, root_pos: F64, root_rot: F64,
                  local: F64) -> tuple[F64, F64]:
    """Rig.forward over a batch: root_pos (F, 3), root_rot (F, 4), local (F, J, 4) -> (F, J, 3), (F, J, 4)."""
    f, n = local.shape[0], local.shape[1]
    pos = np.empty((f, n, 3))
    rot = np.empty((f, n, 4))
    for k in range(f):
        r = root_rot[k]
        lq = local[k, 0]
        rot[k, 0, 0], rot[k, 0, 1], rot[k, 0, 2], rot[k, 0, 3] = _qmul(
            r[0], r[1], r[2], r[3], lq[0], lq[1], lq[2], lq[3])
        pos[k, 0, 0], pos[k, 0, 1], pos[k, 0, 2] = root_pos[k, 0], root_pos[k, 1], root_pos[k, 2]
        for i in range(1, n):
            p = parents[i]
            g = rot[k, p]
            lq = local[k, i]
            rot[k, i, 0], rot[k, i, 1], rot[k, i, 2], rot[k, i, 3] = _qmul(
                g[0], g[1], g[2], g[3], lq[0], lq[1], lq[2], lq[3])
            ox, oy, oz = _qrot(g[0], g[1], g[2], g[3], offsets[i, 0], offsets[i, 1], offsets[i, 2])
            pos[k, i, 0] = pos[k, p, 0] + ox
            pos[k, i, 1] = pos[k, p, 1] + oy
            pos[k, i, 2] = pos[k, p, 2] + oz
    return pos, rot


@nb.njit(cache=True, nogil=True)
def mul_rows(a: F64, b: F64) -> F64:
    """Row-wise Hamilton product of (F, 4) quaternions (kinematics.quat_mul, compiled)."""
    out = np.empty((a.shape[0], 4))
    for k in range(a.shape[0]):
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = _qmul(
            a[k, 0], a[k, 1], a[k, 2], a[k, 3], b[k, 0], b[k, 1], b[k, 2], b[k, 3])
    return out


@nb.njit(cache=True, nogil=True)
def rotate_rows(q: F64, v: F64) -> F64:
    """Row-wise rotation of (F, 3) vectors by (F, 4) unit quaternions (kinematics.quat_rotate, compiled)."""
    out = np.empty((q.shape[0], 3))
    for k in range(q.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = _qrot(q[k, 0], q[k, 1], q[k, 2], q[k, 3], v[k, 0], v[k, 1], v[k, 2])
    return out
