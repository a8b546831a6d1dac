"""What a peg, a hole and the board look like, learnt from the starting board, and each cell read from a frame.

A frame is warped onto the board's plane (``SCALE`` pixels a cell).  Each cell is read in two places: the
hole's disc (``FOOT``), where a peg stands or the hole shows dark, and a ring of bare board around it
(``RING``).  Colours are clustered (k-means in Lab) over the starting board, and a cluster seen across many
cells is the board, a peg or a hole by where it was seen; one seen in a few cells only (a hand, an arm, a
shadow) and any colour far from every cluster are *other*.  A lookup table takes every quantised colour to
its class, so reading a frame is a warp and a few sums.

A cell is a peg when enough of its disc is peg-coloured and an empty hole when its disc is dark and hardly
peg-coloured, but only where nothing else is near: a cell near *other* pixels, or with board colour in its
disc, or too little bare board in its ring, is uncertain, never guessed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from .geometry import F64, BoardModel

U8 = npt.NDArray[np.uint8]
SCALE = 20  # rectified pixels a cell
FOOT = 0.17  # the hole's disc, in cells (the english board's hole is 0.18 of the spacing)
PEG_CORE = 0.1  # where a standing peg surely is, for learning
RING = (0.3, 0.46)  # bare board around the hole
PATCH = 0.3  # the disc compared with the cell's learnt looks, full and empty (its patch)
# a look is taken when its patch is this much nearer to it than to the other look: a peg's look is its own
# cell's, an empty hole's is learnt at the starting board's empty hole, so it fits other holes less closely
RATIO_FULL, RATIO_EMPTY = 0.75, 0.9
FULL_NEAR, EMPTY_NEAR = 0.5, 0.65  # and at most this far from it (in the distance between the two looks)
# the empty look is matched this far (cells) off each hole's centre, at its best: it was learnt at one hole, and
# the homography puts other holes up to a tenth of a cell off (a peg's look is learnt where it stands)
EMPTY_SHIFT = 0.1
EMPTY_SURE = 0.4  # a patch this near the empty look (farther than every peg's, nearer than a covered hole's)
OTHER_REACH = 0.3  # cells this near (in cells) an *other* pixel are uncertain
HAND_HEIGHT = 0.8  # cells above a hole: a hand on a peg's top (or one holding a peg over it) hides it up to here
HAND_AREA = 0.08  # square cells: a blob of *other* this big seen over a hole's column is a hand
# square cells: a blob of *other* smaller than this, clear of the board's edge, is a glint on a glossy peg (a
# marble's highlight), not a hand; a hand is bigger, or reaches in over the edge
GLINT_AREA = 0.04
CLUSTERS = 10
CONTRAST_MIN = 1.0  # an empty hole's patch differs from the pegs' at least as much as they differ among themselves
BLEND = 20.0  # a colour cluster seen in few cells but this near a common one takes its class
EDGE = 3  # rectified pixels along the board's edge left out of the search for hands
LAB_WEIGHT = np.array([0.8, 1.0, 1.0])  # colour classes weigh lightness a little less: a soft shadow is still the board
QUANT = 3  # bits dropped from each colour channel in the lookup table
PEG, BOARD, HOLE, OTHER = 0, 1, 2, 3


class LearnError(ValueError):
    """The starting board does not show pegs and holes apart (the message says what to do)."""


@dataclass(frozen=True)
class Reading:
    """One frame's cells: occupied and unseen, and how much of the board was unseen."""

    pegs: frozenset[int]
    uncertain: frozenset[int]


class Regions:
    """Pixel indices of every cell's disc and ring, and the board's area, in the rectified image."""

    def __init__(self, model: BoardModel) -> None:
        cols, rows = model.size
        self.shape = (rows * SCALE, cols * SCALE)
        yy, xx = np.mgrid[0:self.shape[0], 0:self.shape[1]]
        px = (xx.ravel() + 0.5) / SCALE
        py = (yy.ravel() + 0.5) / SCALE
        self.patch: list[npt.NDArray[np.intp]] = []
        self.foot: list[npt.NDArray[np.intp]] = []
        self.core: list[npt.NDArray[np.intp]] = []
        self.ring: list[npt.NDArray[np.intp]] = []
        for cx, cy in model.centres:
            d = np.hypot(px - cx, py - cy)
            self.patch.append(np.flatnonzero(d <= PATCH))
            self.foot.append(np.flatnonzero(d <= FOOT))
            self.core.append(np.flatnonzero(d <= PEG_CORE))
            self.ring.append(np.flatnonzero((d >= RING[0]) & (d <= RING[1])))
        inside = np.zeros(self.shape, np.uint8)
        for cx, cy in model.centres:
            x0, y0 = round((cx - 0.5) * SCALE), round((cy - 0.5) * SCALE)
            inside[y0:y0 + SCALE, x0:x0 + SCALE] = 1
        edge = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * EDGE + 1, 2 * EDGE + 1))
        # the board's edge blends with the table in a blurred frame (where the image ends too: the arms' ends)
        self.inside = cv2.erode(inside, edge, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        self.centres_px = model.centres * SCALE
        reach = 2 * round(OTHER_REACH * SCALE) + 1
        self.kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (reach, reach))
        self.speck = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))
        self.off_patches = np.ones(self.shape, np.uint8)  # 0 on every cell's patch
        self.off_patches.ravel()[np.concatenate(self.patch)] = 0
        self.foot_cell = np.concatenate([np.full(len(ix), i) for i, ix in enumerate(self.foot)])  # flat, by cell
        self.foot_idx = np.concatenate(self.foot)
        self.rim = self.inside - cv2.erode(self.inside, self.speck, borderType=cv2.BORDER_CONSTANT, borderValue=0)

    def columns(self, lifted: F64 | None) -> list[npt.NDArray[np.intp]]:
        """Pixel indices where something over each hole may be seen: its disc widened by ``OTHER_REACH``, swept
        from the hole to where a point ``HAND_HEIGHT`` above it is seen (``lifted``, (n, 2) on the plane; None:
        the widened disc alone)."""
        radius = round((FOOT + OTHER_REACH) * SCALE)
        out = []
        for i, (cx, cy) in enumerate(self.centres_px):
            mask = np.zeros(self.shape, np.uint8)
            a = (round(cx), round(cy))
            b = a if lifted is None else (round(lifted[i, 0] * SCALE), round(lifted[i, 1] * SCALE))
            cv2.circle(mask, a, radius, (1,), -1)
            cv2.circle(mask, b, radius, (1,), -1)
            cv2.line(mask, a, b, (1,), 2 * radius + 1)
            out.append(np.flatnonzero(mask))
        return out


def rectify(frame: U8, homography: F64, shape: tuple[int, int]) -> U8:
    """The board's plane as an image (``SCALE`` pixels a cell) from a frame and the plane-to-image homography."""
    to_plane = np.diag([SCALE, SCALE, 1.0]) @ np.linalg.inv(homography)
    out: U8 = cv2.warpPerspective(frame, to_plane, (shape[1], shape[0]), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=(255, 0, 255))
    return out


@dataclass
class Appearance:
    """The learnt colours: cluster centres (Lab), their spread and class, and the thresholds of a cell."""

    centres: F64  # (k, 3) Lab, OpenCV's 8-bit scale
    spread: F64  # (k,) distance within which a colour belongs to its cluster
    classes: npt.NDArray[np.int64]  # (k,) PEG, BOARD, HOLE or OTHER
    peg_min: float  # a peg's disc is at least this peg-coloured
    empty_max: float  # an empty hole's disc is at most this peg-coloured
    full: F64 | None = None  # (cells, patch pixels, 3): each cell's patch with its peg (Lab, lightness centred)
    empty: F64 | None = None  # (patch pixels, 3): an empty hole's patch
    contrast: float = 0.0  # typical distance between a cell's two looks

    def table(self) -> U8:
        """Class of every quantised BGR colour."""
        levels = (np.arange(256 >> QUANT) << QUANT) + (1 << QUANT) // 2
        b, g, r = np.meshgrid(levels, levels, levels, indexing="ij")
        bgr = np.stack((b, g, r), axis=-1).reshape(-1, 1, 3).astype(np.uint8)
        lab = cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB).reshape(-1, 3).astype(np.float64) * LAB_WEIGHT
        d = np.linalg.norm(lab[:, None, :] - self.centres[None, :, :], axis=2)
        nearest = np.argmin(d, axis=1)
        cls = self.classes[nearest].astype(np.uint8)
        cls[d[np.arange(len(d)), nearest] > self.spread[nearest]] = OTHER
        out: U8 = cls
        return out

    def as_json(self) -> dict[str, Any]:
        return {"centres": self.centres.round(2).tolist(), "spread": self.spread.round(2).tolist(),
                "classes": self.classes.tolist(), "peg_min": self.peg_min, "empty_max": self.empty_max,
                "full": None if self.full is None else self.full.round(1).tolist(),
                "empty": None if self.empty is None else self.empty.round(1).tolist(), "contrast": self.contrast}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Appearance:
        try:
            full, empty = data.get("full"), data.get("empty")
            return cls(np.asarray(data["centres"], np.float64).reshape(-1, 3), np.asarray(data["spread"], np.float64),
                       np.asarray(data["classes"], np.int64), float(data["peg_min"]), float(data["empty_max"]),
                       None if full is None else np.asarray(full, np.float64),
                       None if empty is None else np.asarray(empty, np.float64), float(data.get("contrast", 0.0)))
        except (KeyError, TypeError, ValueError) as exc:
            raise LearnError(f"the saved appearance is not one: {exc}") from None

    def dumps(self) -> str:
        return json.dumps(self.as_json())


def learn(rectified: U8, regions: Regions, model: BoardModel, start: frozenset[int]) -> Appearance:
    """Learn the colours from a rectified view of the board at ``start`` (the pegs the player shows)."""
    lab = (cv2.cvtColor(rectified, cv2.COLOR_BGR2LAB).reshape(-1, 3) * LAB_WEIGHT).astype(np.float32)
    samples: list[tuple[int, int, npt.NDArray[np.intp]]] = []  # (role, cell index, pixels)
    for i, cell in enumerate(model.cells):
        if cell in start:
            samples.append((PEG, i, regions.core[i]))
            samples.append((HOLE, i, np.setdiff1d(regions.foot[i], regions.core[i])))
        else:
            samples.append((HOLE, i, regions.foot[i]))
        samples.append((BOARD, i, regions.ring[i]))
    pixels = np.concatenate([lab[idx] for _, _, idx in samples])
    roles = np.concatenate([np.full(len(idx), role) for role, _, idx in samples])
    cells = np.concatenate([np.full(len(idx), i) for _, i, idx in samples])
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.5)
    cv2.setRNGSeed(1)
    _, labels, centres = cv2.kmeans(pixels, CLUSTERS, None, criteria, 3, cv2.KMEANS_PP_CENTERS)
    labels = labels.ravel()
    empty_cells = np.array([i for i, c in enumerate(model.cells) if c not in start], np.int64)
    role_size = np.array([max(1, int(np.sum(roles == r))) for r in (PEG, BOARD, HOLE)], np.float64)
    classes = np.full(CLUSTERS, OTHER, np.int64)
    spread = np.zeros(CLUSTERS)
    for k in range(CLUSTERS):
        mine = labels == k
        if not mine.any():
            continue
        d = np.linalg.norm(pixels[mine] - centres[k], axis=1)
        spread[k] = max(12.0, float(np.percentile(d, 95)) * 2.0)
        share = np.array([np.sum(mine & (roles == r)) for r in (PEG, BOARD, HOLE)]) / role_size
        role = int(np.argmax(share))
        widespread = len(np.unique(cells[mine & (roles == role)])) >= max(6, len(model.cells) // 5)
        if widespread and share[role] >= 0.02:
            classes[k] = role
        elif np.mean(np.isin(cells[mine], empty_cells) & (roles[mine] == HOLE)) >= 0.5:
            classes[k] = HOLE  # the colour of the starting board's own empty holes
    known = np.flatnonzero(classes != OTHER)
    for k in (int(x) for x in np.flatnonzero(classes == OTHER)):  # a rare colour near a common one: a blend
        if len(known) and np.any(labels == k):
            d = np.linalg.norm(centres[known] - centres[k], axis=1)
            if d.min() < BLEND:
                classes[k] = classes[known[int(np.argmin(d))]]
    appearance = Appearance(centres.astype(np.float64), spread, classes, 0.0, 0.0)
    lut = appearance.table()
    fractions = _fractions(rectified, lut, regions)
    peg_cells = [i for i, c in enumerate(model.cells) if c in start]
    if not peg_cells or PEG not in classes:
        raise LearnError("no colour is found on the pegs that is not also elsewhere: show the starting board, "
                         "unhidden, in even light")
    peg_fp = fractions[peg_cells, PEG]
    typical = float(np.median(peg_fp))
    if typical < 0.25:
        raise LearnError(f"the pegs fill only {typical:.0%} of their holes in colour: show the starting board "
                         "unhidden, or calibrate closer")
    empty = [i for i, c in enumerate(model.cells) if c not in start]
    colour_alike = bool(empty) and float(np.median(fractions[empty, PEG])) > typical * 0.8
    appearance.peg_min = max(0.15, typical * 0.45)
    appearance.empty_max = min(0.08, appearance.peg_min / 3)
    patches = _patches(rectified, regions)
    hidden = near_hand(_hand_pixels(classify_pixels(rectified, lut), regions), regions)
    good = [i for i in peg_cells if not hidden[i]]
    if len(good) < len(peg_cells) // 2:
        raise LearnError("more than half the pegs are hidden: show the starting board, unhidden")
    full = patches.copy()
    # a cell seen without its peg, or hidden, gets its peg's look from its neighbours' (rectified, alike nearby)
    for i in range(len(model.cells)):
        if i in good:
            continue
        near = sorted(good, key=lambda j: float(np.sum((model.centres[j] - model.centres[i]) ** 2)))[:4]
        full[i] = np.mean(patches[near], axis=0)
    appearance.full = full
    seen_empty = [i for i in empty if not hidden[i]]
    if seen_empty:
        appearance.empty = np.median(patches[seen_empty], axis=0)
        contrast = np.abs(patches[good] - appearance.empty[None]).mean(axis=(1, 2))
        appearance.contrast = float(np.median(contrast))
        # pegs of the board's own wood share its colours, but not the look of their hole: the patches decide
        alike = np.abs(patches[good] - np.median(patches[good], axis=0)[None]).mean(axis=(1, 2))
        if appearance.contrast < CONTRAST_MIN * float(np.median(alike)):
            raise LearnError("the empty hole looks like a peg: show the starting board (one hole empty, in the "
                             "centre)")
    elif colour_alike:
        raise LearnError("the empty hole looks like a peg: show the starting board (one hole empty, in the centre)")
    return appearance


def near_hand(other: U8, regions: Regions) -> npt.NDArray[np.bool_]:
    """Cells with hand pixels (``other``, from :func:`_hand_pixels`) within ``OTHER_REACH`` of the hole's disc:
    their looks cannot be read or learnt."""
    near = cv2.dilate(other, regions.kernel).ravel()
    out: npt.NDArray[np.bool_] = np.bincount(regions.foot_cell[near[regions.foot_idx] > 0],
                                             minlength=len(regions.foot)) > 0
    return out


def _hand_pixels(classes: U8, regions: Regions) -> U8:
    """1 where something not learnt (a hand, an arm, a sleeve) may be over the board: pixels of *other* colour
    inside it, less the specks a peg's blended rim leaves and the glints of a glossy peg."""
    other: U8 = ((classes.reshape(regions.shape) == OTHER) & (regions.inside > 0)).astype(np.uint8)
    other = cv2.morphologyEx(other, cv2.MORPH_OPEN, regions.speck)  # a peg's rim blends colours: no hand
    count, labels, stats, _ = cv2.connectedComponentsWithStats(other, connectivity=8)
    if count <= 1:
        return other
    glint = stats[:, cv2.CC_STAT_AREA] < GLINT_AREA * SCALE * SCALE
    glint[0] = False  # the background
    glint[np.unique(labels[regions.rim > 0])] = False  # reaching in over the edge: a hand, however little is seen
    if glint.any():
        other[glint[labels]] = 0
    return other


def _patches(rectified: U8, regions: Regions) -> F64:
    """(cells, patch pixels, 3): every cell's patch in Lab, its lightness less the median of its ring."""
    lab, ring_l = _normalised(rectified, regions)
    out: F64 = lab[np.stack(regions.patch)]
    out[:, :, 0] -= ring_l[:, None]
    return out


def _normalised(rectified: U8, regions: Regions) -> tuple[F64, F64]:
    """The rectified frame in Lab, flat, its colour weighed double (it tells peg from hole better than light
    does); and the median lightness of every cell's ring, which its patch's lightness is taken from."""
    lab = cv2.cvtColor(rectified, cv2.COLOR_BGR2LAB).reshape(-1, 3).astype(np.float64)
    ring_l = np.array([np.median(lab[ix, 0]) for ix in regions.ring])
    lab[:, 1:] *= 2.0
    return lab, ring_l


def _fractions(rectified: U8, lut: U8, regions: Regions) -> F64:
    """(cells, 4) share of each class in every cell's disc."""
    classes = classify_pixels(rectified, lut)
    out = np.zeros((len(regions.foot), 4))
    for i, idx in enumerate(regions.foot):
        out[i] = np.bincount(classes[idx], minlength=4)[:4] / max(1, len(idx))
    return out


def classify_pixels(rectified: U8, lut: U8) -> U8:
    q = (rectified >> QUANT).astype(np.intp)
    n = 256 >> QUANT
    out: U8 = lut[(q[..., 0] * n + q[..., 1]) * n + q[..., 2]].ravel()
    return out


class Reader:
    """Reads cells from rectified frames with a learnt appearance."""

    def __init__(self, model: BoardModel, regions: Regions, appearance: Appearance,
                 lifted: F64 | None = None) -> None:
        """``lifted``: where a point ``HAND_HEIGHT`` above each hole is seen on the plane (see
        :func:`~.geometry.lifted`); a hand there is over the hole."""
        self.model = model
        self.regions = regions
        self.appearance = appearance
        self.lut = appearance.table()
        n = len(model.cells)
        self._ring_cell = np.concatenate([np.full(len(ix), i) for i, ix in enumerate(regions.ring)])
        self._ring_idx = np.concatenate(regions.ring)
        self._foot_n = np.maximum(1, np.bincount(self.regions.foot_cell, minlength=n))
        self._ring_n = np.maximum(1, np.bincount(self._ring_cell, minlength=n))
        columns = regions.columns(lifted)
        self._column_cell = np.concatenate([np.full(len(ix), i) for i, ix in enumerate(columns)])
        self._column_idx = np.concatenate(columns)
        self._centre_idx = np.array([round(cy - 0.5) * regions.shape[1] + round(cx - 0.5)
                                     for cx, cy in regions.centres_px])
        self._patch_idx = np.stack(regions.patch)
        reach = round(EMPTY_SHIFT * SCALE)  # a patch moved this far stays inside its cell
        width = regions.shape[1]
        self._offsets = np.array([dy * width + dx for dy in range(-reach, reach + 1) for dx in range(-reach, reach + 1)
                                  if dx or dy], np.intp)

    def _hidden(self, other: U8) -> npt.NDArray[np.bool_]:
        """Cells a hand may hide: hand pixels within ``OTHER_REACH`` of the hole's disc, or a hand-sized blob of
        them up the column over it (further up only a blob a hand's size counts: a glossy peg's own highlight
        is seen there too)."""
        column = np.bincount(self._column_cell[other.ravel()[self._column_idx] > 0], minlength=len(self.model.cells))
        out: npt.NDArray[np.bool_] = near_hand(other, self.regions) | (column >= HAND_AREA * SCALE * SCALE)
        return out

    def read(self, rectified: U8) -> Reading:
        cls = classify_pixels(rectified, self.lut)
        n = len(self.model.cells)
        foot = cls[self.regions.foot_idx]
        ring = cls[self._ring_idx]
        fp = np.bincount(self.regions.foot_cell[foot == PEG], minlength=n) / self._foot_n
        fb = np.bincount(self.regions.foot_cell[foot == BOARD], minlength=n) / self._foot_n
        fh = np.bincount(self.regions.foot_cell[foot == HOLE], minlength=n) / self._foot_n
        ro = np.bincount(self._ring_cell[ring == OTHER], minlength=n) / self._ring_n
        rb = np.bincount(self._ring_cell[ring == BOARD], minlength=n) / self._ring_n
        a = self.appearance
        looks = a.full is not None and a.empty is not None and a.contrast > 0
        if looks:
            assert a.full is not None and a.empty is not None
            lab, ring_l = _normalised(rectified, self.regions)
            patches = lab[self._patch_idx]
            patches[:, :, 0] -= ring_l[:, None]
            d_full = np.abs(patches - a.full).mean(axis=(1, 2)) / a.contrast
            d_empty = np.abs(patches - a.empty[None]).mean(axis=(1, 2)) / a.contrast
        other = _hand_pixels(cls, self.regions)
        hidden = self._hidden(other)
        if looks:
            # a patch this like the empty look has nothing over it: an unlearnt colour on it is the hole's own
            # (light falls into a hole by the edge more than into the one the looks were learnt at), and only a
            # hand beyond the patch hides the hole
            sure = (d_empty <= EMPTY_SURE) & (d_empty <= RATIO_EMPTY * d_full)
            if (sure & hidden).any():
                hidden = np.where(sure, self._hidden(other * self.regions.off_patches), hidden)
        self.last_hidden = hidden
        seen = ~hidden & (ro <= 0.25) & (fb <= 0.35)
        self.last_why = {"hidden": hidden, "ring_other": ro > 0.25, "disc_board": fb > 0.35}
        if looks:
            assert a.empty is not None
            peg = seen & (d_full <= RATIO_FULL * d_empty) & (d_full <= FULL_NEAR)
            empty = seen & (d_empty <= RATIO_EMPTY * d_full) & (d_empty <= EMPTY_NEAR)
            retry = np.flatnonzero(seen & ~peg & ~empty)  # neither look here: is the empty one a little off?
            if retry.size and self._offsets.size:
                moved = lab[self._patch_idx[retry][None] + self._offsets[:, None, None]]
                moved[..., 0] -= ring_l[retry][None, :, None]
                best = np.abs(moved - a.empty[None, None]).mean(axis=(2, 3)).min(axis=0) / a.contrast
                d_empty[retry] = np.minimum(d_empty[retry], best)
                empty = seen & ~peg & (d_empty <= RATIO_EMPTY * d_full) & (d_empty <= EMPTY_NEAR)
            self.last_distances = (d_full, d_empty)
        else:
            peg = seen & (fp >= a.peg_min)
            empty = seen & (fp <= a.empty_max) & (fh >= 0.4) & (rb >= 0.6)  # bare board around: no dark sleeve
        cells = self.model.cells
        return Reading(frozenset(cells[i] for i in np.flatnonzero(peg)),
                       frozenset(cells[i] for i in np.flatnonzero(~peg & ~empty)))
