"""The board in its own plane, in grid units: cell (row, col) is the unit square [col, col+1] x [row, row+1].

A homography maps this plane to image pixels.  Which way round the board is cannot be seen on a symmetric
board, so the convention is the viewer's: row 6 (the board's front in the twin's scene) is the side nearest
the bottom of the image, unless four clicked holes say otherwise (:data:`CALIBRATION_CELLS`, in order).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
import numpy.typing as npt

from ..boards import Board

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]


@dataclass(frozen=True)
class BoardModel:
    """A board's holes and outline in grid units."""

    board: Board

    @property
    def cells(self) -> tuple[int, ...]:
        return self.board.cells

    @cached_property
    def centres(self) -> F64:
        """(n, 2) hole centres (x = col + 0.5, y = row + 0.5), in the order of ``cells``."""
        rc = np.array([self.board.rc(c) for c in self.board.cells], dtype=np.float64)
        return np.stack((rc[:, 1] + 0.5, rc[:, 0] + 0.5), axis=1)

    @cached_property
    def outline(self) -> F64:
        """The outline's corners (x, y), clockwise in the image (y down), starting at the top-left-most one."""
        mask = np.zeros((self.board.rows * 8 + 2, self.board.cols * 8 + 2), np.uint8)
        for cell in self.board.cells:
            r, c = self.board.rc(cell)
            mask[1 + r * 8:1 + (r + 1) * 8, 1 + c * 8:1 + (c + 1) * 8] = 255
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        pts = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
        # CHAIN_APPROX_SIMPLE keeps the pixel corners of the outline; snap them onto the grid corners
        pts = np.round((pts - 1) / 8.0 * 2) / 2
        pts = np.round(pts + (pts % 1 > 0))  # the contour runs on the last pixel inside: the far edge is +1
        out = [p for i, p in enumerate(pts) if not np.array_equal(p, pts[i - 1])]
        poly = np.array(out)
        keep = [i for i in range(len(poly)) if _turns(poly[i - 1], poly[i], poly[(i + 1) % len(poly)])]
        poly = poly[keep]
        if _area(poly) < 0:
            poly = poly[::-1]
        start = int(np.argmin(poly[:, 0] + poly[:, 1] * 1e-3 + poly[:, 1]))
        return np.roll(poly, -start, axis=0)

    @property
    def size(self) -> tuple[int, int]:
        return self.board.cols, self.board.rows

    def rotated(self, quarter_turns: int) -> npt.NDArray[np.int64]:
        """Index permutation: position ``i`` of ``cells`` goes to the returned index under the turn."""
        cols, rows = self.size
        where = {c: i for i, c in enumerate(self.cells)}
        out = []
        for cell in self.cells:
            r, c = self.board.rc(cell)
            for _ in range(quarter_turns % 4):
                r, c = c, rows - 1 - r
            out.append(where[r * cols + c])
        return np.array(out)


def _turns(a: F64, b: F64, c: F64) -> bool:
    return bool(abs((b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])) > 1e-9)


def _area(poly: F64) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) / 2)


CALIBRATION_CELLS = (3, 27, 45, 21)  # the holes to click, in order: the ends of the arms, row 0, col 6, row 6, col 0


def calibration_points(model: BoardModel, cells: tuple[int, ...] = CALIBRATION_CELLS) -> F64:
    index = {c: i for i, c in enumerate(model.cells)}
    return model.centres[[index[c] for c in cells]]


def homography_from_points(model: BoardModel, image_points: F64) -> F64:
    """The plane-to-image homography from the four calibration holes' pixel positions (in their order)."""
    src = calibration_points(model).astype(np.float32)
    dst = np.asarray(image_points, dtype=np.float32).reshape(4, 2)
    h: F64 = cv2.getPerspectiveTransform(src, dst).astype(np.float64)
    return h


def project(h: F64, points: F64) -> F64:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
    out: F64 = cv2.perspectiveTransform(pts, h).reshape(-1, 2)
    return out


def lifted(model: BoardModel, h: F64, size: tuple[int, int], height: float) -> F64:
    """(n, 2) where, on the board's plane, a point ``height`` cells above each hole is seen (what it hides).

    Something above a hole (a hand on a peg's top) is seen, at a slant, over the board further from the
    camera.  The camera is found from the holes' image positions (OpenCV's calibration from one view of a
    plane: its focal length, the principal point at the frame's centre, no distortion); where that cannot be
    told (a view straight from above, where height hardly moves anything), a focal length as wide as the
    frame is taken.
    """
    w, hgt = size
    obj = np.hstack((model.centres, np.zeros((len(model.centres), 1)))).astype(np.float32)
    img = project(h, model.centres).astype(np.float32)
    guess = np.array([[w, 0, w / 2], [0, w, hgt / 2], [0, 0, 1]], np.float64)
    flags = (cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_PRINCIPAL_POINT | cv2.CALIB_FIX_ASPECT_RATIO
             | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3)
    try:
        # a copy: OpenCV writes its estimate into the matrix it is given, and the guess is the fallback
        _, k, dist, _, _ = cv2.calibrateCamera([obj], [img], (w, hgt), guess.copy(), np.zeros(5), flags=flags)
    except cv2.error:
        k, dist = guess, np.zeros(5)
    if not (np.isfinite(k).all() and 0.3 * w <= k[0, 0] <= 6 * w):
        k, dist = guess, np.zeros(5)
    ok, rvec, tvec = cv2.solvePnP(obj, img, k, dist)
    if not ok:
        return model.centres.copy()
    # the plane's third axis points into the table or out of it, as the homography's handedness has it: above
    # is the camera's side
    r, _ = cv2.Rodrigues(rvec)
    camera = (-r.T @ tvec).ravel()
    up = -1.0 if camera[2] < 0 else 1.0
    above = np.hstack((model.centres, np.full((len(model.centres), 1), up * height)))
    seen, _ = cv2.projectPoints(above, rvec, tvec, k, dist)
    out = project(np.linalg.inv(h).astype(np.float64), np.asarray(seen, np.float64).reshape(-1, 2))
    return out


def front_first(model: BoardModel, h: F64) -> F64:
    """``h`` turned (by quarter turns of the board) so that row 6 is the side nearest the image's bottom."""
    best, best_y = h, -np.inf
    cols, rows = model.size
    cx, cy = cols / 2, rows / 2
    for k in range(4):
        turn = _quarter_turn(k, cx, cy)
        hk = h @ turn
        front = project(hk, np.array([[cx, rows - 0.5]]))[0]
        if front[1] > best_y:
            best, best_y = hk, front[1]
    return best


def _quarter_turn(k: int, cx: float, cy: float) -> F64:
    """A plane map turning the grid k quarter turns about its centre."""
    a = np.pi / 2 * k
    c, s = round(np.cos(a)), round(np.sin(a))
    t = np.array([[1, 0, cx], [0, 1, cy], [0, 0, 1]], dtype=np.float64)
    r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)
    ti = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1]], dtype=np.float64)
    out: F64 = t @ r @ ti
    return out
