"""Two-bone analytic IK over a batch of frames: shoulder-elbow-hand or hip-knee-ankle to a target (numba).

The bend plane holds the limb root, the target and a pole direction (knees
forward; for the arm, the elbow's current side, so the IK blends in without a
jump), so a limb that starts straight still bends the right way; the law of
cosines gives the angles, and the two world-space turns are folded back into
the joints' local rotations.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..kinematics import F64
from .kernels import _qmul, _qrot


@nb.njit(cache=True, inline="always")
def _between(ux: float, uy: float, uz: float, vx: float, vy: float, vz: float) -> tuple[float, float, float, float]:
    """Shortest rotation from unit u to unit v."""
    d = ux * vx + uy * vy + uz * vz
    if d < -1.0 + 1e-9:
        # opposite: half a turn about any axis perpendicular to u
        ax, ay, az = uy * 0.0 - uz * 0.0, uz * 1.0 - ux * 0.0, ux * 0.0 - uy * 1.0
        n = np.sqrt(ax * ax + ay * ay + az * az)
        if n < 1e-6:
            ax, ay, az = uy, -ux, 0.0
            n = np.sqrt(ax * ax + ay * ay)
        return ax / n, ay / n, az / n, 0.0
    x, y, z, w = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx, 1.0 + d
    n = np.sqrt(x * x + y * y + z * z + w * w)
    return x / n, y / n, z / n, w / n


@nb.njit(cache=True, inline="always")
def _unit3(x: float, y: float, z: float) -> tuple[float, float, float]:
    n = max(np.sqrt(x * x + y * y + z * z), 1e-12)
    return x / n, y / n, z / n


@nb.njit(cache=True, nogil=True)
def two_bone(a: F64, b: F64, c: F64, target: F64, pole: F64,
             ga: F64, gb: F64, la: F64, lb: F64) -> tuple[F64, F64, F64]:
    """New local rotations of a limb's root and middle joints, and where its end lands, per row.

    a, b, c: world positions of root, middle, end (F, 3); ga, gb: world and
    la, lb: local rotations of root and middle (F, 4).  The bend plane holds the
    root, the target and the pole direction; the law of cosines gives the
    angles; a world-space turn R of a joint becomes L' = L * inv(G) * R * G.
    The end reaches the target when it is within reach, else stops on the line to it.
    """
    f = a.shape[0]
    la_out = np.empty((f, 4))
    lb_out = np.empty((f, 4))
    end = np.empty((f, 3))
    for k in range(f):
        abx, aby, abz = b[k, 0] - a[k, 0], b[k, 1] - a[k, 1], b[k, 2] - a[k, 2]
        bcx, bcy, bcz = c[k, 0] - b[k, 0], c[k, 1] - b[k, 1], c[k, 2] - b[k, 2]
        lab = np.sqrt(abx * abx + aby * aby + abz * abz)
        lbc = np.sqrt(bcx * bcx + bcy * bcy + bcz * bcz)
        tx, ty, tz = target[k, 0] - a[k, 0], target[k, 1] - a[k, 1], target[k, 2] - a[k, 2]
        dist = np.sqrt(tx * tx + ty * ty + tz * tz)
        lat = min(max(dist, abs(lab - lbc) + 1e-6), lab + lbc - 1e-6)
        ux, uy, uz = _unit3(tx, ty, tz)
        px, py, pz = pole[k, 0], pole[k, 1], pole[k, 2]
        d = px * ux + py * uy + pz * uz
        vx, vy, vz = _unit3(px - d * ux, py - d * uy, pz - d * uz)
        cos_a = min(1.0, max(-1.0, (lab * lab + lat * lat - lbc * lbc) / (2.0 * lab * lat)))
        sin_a = np.sqrt(1.0 - cos_a * cos_a)
        bnx = a[k, 0] + lab * (cos_a * ux + sin_a * vx)
        bny = a[k, 1] + lab * (cos_a * uy + sin_a * vy)
        bnz = a[k, 2] + lab * (cos_a * uz + sin_a * vz)
        cnx, cny, cnz = a[k, 0] + lat * ux, a[k, 1] + lat * uy, a[k, 2] + lat * uz
        e1 = _unit3(abx, aby, abz)
        e2 = _unit3(bnx - a[k, 0], bny - a[k, 1], bnz - a[k, 2])
        rax, ray, raz, raw = _between(e1[0], e1[1], e1[2], e2[0], e2[1], e2[2])
        lox, loy, loz = _qrot(rax, ray, raz, raw, bcx, bcy, bcz)
        e3 = _unit3(lox, loy, loz)
        e4 = _unit3(cnx - bnx, cny - bny, cnz - bnz)
        rbx, rby, rbz, rbw = _between(e3[0], e3[1], e3[2], e4[0], e4[1], e4[2])
        # root: L * inv(Ga) * Ra * Ga
        g = ga[k]
        m = _qmul(rax, ray, raz, raw, g[0], g[1], g[2], g[3])
        m = _qmul(-g[0], -g[1], -g[2], g[3], m[0], m[1], m[2], m[3])
        la_out[k, 0], la_out[k, 1], la_out[k, 2], la_out[k, 3] = _qmul(
            la[k, 0], la[k, 1], la[k, 2], la[k, 3], m[0], m[1], m[2], m[3])
        # middle: its world rotation after the root turned is Ra * Gb
        gt = _qmul(rax, ray, raz, raw, gb[k, 0], gb[k, 1], gb[k, 2], gb[k, 3])
        m = _qmul(rbx, rby, rbz, rbw, gt[0], gt[1], gt[2], gt[3])
        m = _qmul(-gt[0], -gt[1], -gt[2], gt[3], m[0], m[1], m[2], m[3])
        lb_out[k, 0], lb_out[k, 1], lb_out[k, 2], lb_out[k, 3] = _qmul(
            lb[k, 0], lb[k, 1], lb[k, 2], lb[k, 3], m[0], m[1], m[2], m[3])
        ex, ey, ez = _qrot(rbx, rby, rbz, rbw, lox, loy, loz)
        end[k, 0], end[k, 1], end[k, 2] = bnx + ex, bny + ey, bnz + ez
    return la_out, lb_out, end
