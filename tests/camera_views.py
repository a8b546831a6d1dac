"""Randomised camera views of a rendered game, with the truth of every frame (for the camera adapter's tests and
bench; not shipped).

A view is a camera (elevation 35 to 90 degrees, any azimuth, the fitted distance within +-30 %), a key light, a
peg look (wooden, plastic or marble: colour and gloss) and a sensor (JPEG quality 50 to 95, noise, motion blur,
a white-balance shift).  :func:`render_views` draws a recorded game's poses through it with the avatar, whose
body, hands and arms hide what they hide; the peg ledger (``BoardState``) gives each frame's true board.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import random
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from pegtwin.contracts import Pose, Scene

U8 = npt.NDArray[np.uint8]

PEG_LOOKS: dict[str, tuple[tuple[str, ...], tuple[float, float]]] = {  # colours, roughness range
    "wooden": (("#e8c48a", "#8a5a30", "#f0dcb0", "#5a3a20"), (0.7, 0.95)),
    "plastic": (("#c8302a", "#2a60c8", "#e8c020", "#20a050", "#f0f0f0", "#202020"), (0.3, 0.5)),
    "marble": (("#3080e0", "#30c0a0", "#e04080", "#d0d8e8", "#80e0ff"), (0.02, 0.15)),
}


@dataclass(frozen=True)
class View:
    azimuth: float
    elevation: float
    distance_scale: float
    light_azimuth: float
    light_elevation: float
    light_intensity: float
    look: str
    peg_colour: str
    peg_roughness: float
    jpeg_quality: int
    noise: float  # sensor noise, standard deviation in levels of 255
    blur: int  # motion blur length in pixels (0: none)
    blur_angle: float
    white_balance: tuple[float, float, float]  # gains on B, G, R
    seed: int

    def label(self) -> str:
        return (f"az{self.azimuth:.0f} el{self.elevation:.0f} d{self.distance_scale:.2f} {self.look} "
                f"{self.peg_colour} q{self.jpeg_quality} n{self.noise:.1f} b{self.blur}")


def random_view(rng: random.Random, look: str | None = None) -> View:
    look = look or rng.choice(sorted(PEG_LOOKS))
    colours, (r0, r1) = PEG_LOOKS[look]
    return View(
        azimuth=rng.uniform(0, 360), elevation=rng.uniform(35, 90), distance_scale=rng.uniform(0.7, 1.3),
        light_azimuth=rng.uniform(0, 360), light_elevation=rng.uniform(30, 85), light_intensity=rng.uniform(2.0, 4.5),
        look=look, peg_colour=rng.choice(colours), peg_roughness=rng.uniform(r0, r1),
        jpeg_quality=rng.randint(50, 95), noise=rng.uniform(0, 6), blur=rng.choice((0, 0, 3, 5, 7)),
        blur_angle=rng.uniform(0, 180), white_balance=(rng.uniform(0.85, 1.15), 1.0, rng.uniform(0.85, 1.15)),
        seed=rng.randrange(2**31))


def view_options(scene: Scene, view: View, size: tuple[int, int] = (640, 480)):  # type: ignore[no-untyped-def]
    from pegtwin.renderer.camera import CameraSpec, LightSpec, _direction, board_center, fit_view
    from pegtwin.renderer.meshes import Palette
    from pegtwin.renderer.pyrender_scene import ViewOptions

    w, h = size
    b = scene.board
    corners = np.array([(c.x + dx, b.top_y, c.z + dz) for c in b.cells for dx in (-b.spacing / 2, b.spacing / 2)
                        for dz in (-b.spacing / 2, b.spacing / 2)])
    target, tight = fit_view(corners, board_center(b), _direction(view.azimuth, view.elevation),
                             math.radians(CameraSpec().fov_deg), w / h, 0.04)
    # +-30 % about a distance that keeps the whole board in frame even 30 % nearer
    distance = tight / 0.7 * view.distance_scale
    camera = CameraSpec(azimuth_deg=view.azimuth, elevation_deg=view.elevation, distance=distance,
                        target=tuple(float(x) for x in target))  # type: ignore[arg-type]
    return ViewOptions(width=w, height=h, shadows=True, camera=camera, palette=Palette(peg=view.peg_colour),
                       light=LightSpec(view.light_azimuth, view.light_elevation, view.light_intensity),
                       peg_roughness=view.peg_roughness)


def degrade(image: U8, view: View, rng: np.random.Generator) -> U8:
    """What a cheap webcam does to a frame (RGB in, BGR out): white balance, motion blur, noise, JPEG."""
    return decode(degrade_jpeg(image, view, rng))


def decode(jpeg: bytes) -> U8:
    frame: U8 = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    return frame


def degrade_jpeg(image: U8, view: View, rng: np.random.Generator) -> bytes:
    """:func:`degrade`'s frame as the camera's JPEG bytes (what the frame cache keeps)."""
    img = image[:, :, ::-1].astype(np.float32) * np.array(view.white_balance, np.float32)
    if view.blur > 1:
        k = np.zeros((view.blur, view.blur), np.float32)
        k[view.blur // 2, :] = 1.0 / view.blur
        rot = cv2.getRotationMatrix2D((view.blur / 2 - 0.5, view.blur / 2 - 0.5), view.blur_angle, 1.0)
        k = cv2.warpAffine(k, rot, (view.blur, view.blur))
        k /= max(float(k.sum()), 1e-6)
        img = cv2.filter2D(img, -1, k)
    if view.noise > 0:
        img = img + rng.normal(0, view.noise, img.shape).astype(np.float32)
    out = np.clip(img, 0, 255).astype(np.uint8)
    ok, jpeg = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, view.jpeg_quality])
    assert ok
    return jpeg.tobytes()


@dataclass(frozen=True)
class Shot:
    t: float  # seconds into the game
    frame: U8  # BGR, as a camera gives it
    truth: frozenset[int]  # the cells where a peg stands (a peg in hand stands nowhere)
    held: bool  # a peg is in the avatar's hand
    jpeg: bytes = b""  # the frame as the camera's JPEG (``frame`` is it decoded)
    occluded: frozenset[int] = frozenset()  # cells the avatar (or the peg it holds) hides, hole or ring


def render_views(scene: Scene, poses: Sequence[Pose], view: View, *, every: int = 1, avatar: bool = True,
                 size: tuple[int, int] = (640, 480), start: Sequence[int] | None = None) -> Iterator[Shot]:
    """Every ``every``-th pose of a game drawn through ``view``, with its truth; ``avatar=False`` hides the
    avatar (the board alone, unoccluded)."""
    from pegtwin.game.board_state import BoardState
    from pegtwin.renderer.painter import Painter

    board = BoardState.from_scene(scene, start)
    painter = Painter(scene, view_options(scene, view, size))
    rng = np.random.default_rng(view.seed)
    cells = _cell_pixels(scene, view, size) if avatar else {}
    try:
        for i, pose in enumerate(poses):
            board.apply(pose)
            if i % every:
                continue
            painter.twin.set_pose(pose)
            pegs = board.positions()
            if not avatar:  # the board alone: no avatar, and no peg in the air
                painter.twin.body_mesh.is_visible = False
                pegs = {peg: pegs[peg] for peg in board.standing}
            painter.twin.set_pegs(pegs)
            image = painter.twin.render(painter.target)
            rgb = image.array()
            jpeg = degrade_jpeg(rgb, view, rng)
            hidden = _avatar_pixels(painter).ravel() if avatar else None
            occluded = frozenset(c for c, ix in cells.items() if hidden is not None and hidden[ix].any())
            yield Shot(pose.t, decode(jpeg), frozenset(board.occupied), board.held is not None, jpeg, occluded)
    finally:
        painter.close()


def _avatar_pixels(painter) -> npt.NDArray[np.bool_]:  # type: ignore[no-untyped-def]
    """Where the avatar and what it carries are seen in the frame just drawn: they alone, drawn without shadows
    (a shadow does not hide a hole), differ from the empty background."""
    twin = painter.twin
    was = [(mesh, mesh.is_visible) for mesh in twin.pr.meshes]
    try:
        for mesh, _ in was:
            mesh.is_visible = mesh is twin.body_mesh or mesh is twin.moving_peg_mesh
        alone = painter.target.render(twin.pr, shadows=False).array()
        for mesh, _ in was:
            mesh.is_visible = False
        empty = painter.target.render(twin.pr, shadows=False).array()
    finally:
        for mesh, visible in was:
            mesh.is_visible = visible
    out: npt.NDArray[np.bool_] = np.any(alone != empty, axis=2)
    return out


def _cell_pixels(scene: Scene, view: View, size: tuple[int, int]) -> dict[int, npt.NDArray[np.intp]]:
    """Every cell's hole and bare ring (0.46 of a cell about its centre, as the adapter reads it), as flat
    pixel indices of the frame."""
    from pegtwin.boards import load_board
    from pegtwin.camera.geometry import BoardModel, project

    model = BoardModel(load_board())
    hom = true_homography(scene, view, size)
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    out = {}
    for cell, (cx, cy) in zip(model.cells, model.centres, strict=True):
        ring = np.stack((cx + 0.46 * np.cos(angles), cy + 0.46 * np.sin(angles)), axis=1)
        mask = np.zeros((size[1], size[0]), np.uint8)
        cv2.fillPoly(mask, [np.round(project(hom, ring)).astype(np.int32)], (1,))
        out[cell] = np.flatnonzero(mask)
    return out


def true_homography(scene: Scene, view: View, size: tuple[int, int] = (640, 480)) -> npt.NDArray[np.float64]:
    """The board plane (grid units, the adapter's) to image pixels, from the view's own camera."""
    from pegtwin.renderer.camera import view_camera

    opts = view_options(scene, view, size)
    w, h = size
    cam = view_camera(scene.board, opts.camera, w / h)
    b = scene.board
    s = b.spacing
    cx = min(c.x for c in b.cells) - s / 2  # grid x = 0 at the left edge of column 0
    cz = min(c.z for c in b.cells) - s / 2
    world = np.array([[cx, b.top_y, cz, 1], [cx + 7 * s, b.top_y, cz, 1], [cx + 7 * s, b.top_y, cz + 7 * s, 1],
                      [cx, b.top_y, cz + 7 * s, 1]])
    v = (np.linalg.inv(cam.pose) @ world.T).T
    f = (h / 2) / math.tan(math.radians(cam.fov_deg) / 2)
    px = np.stack((w / 2 + f * v[:, 0] / -v[:, 2], h / 2 - f * v[:, 1] / -v[:, 2]), axis=1)
    grid = np.array([[0, 0], [7, 0], [7, 7], [0, 7]], np.float32)
    hom: npt.NDArray[np.float64] = cv2.getPerspectiveTransform(grid, px.astype(np.float32)).astype(np.float64)
    return hom


def standard_view(**changes: object) -> View:
    """A plain view (no noise), changed where asked."""
    base = View(azimuth=20, elevation=60, distance_scale=1.0, light_azimuth=-35, light_elevation=58,
                light_intensity=3.2, look="plastic", peg_colour="#c8302a", peg_roughness=0.35, jpeg_quality=90,
                noise=0.0, blur=0, blur_angle=0.0, white_balance=(1.0, 1.0, 1.0), seed=1)
    return replace(base, **changes)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Published:
    t: float
    pegs: frozenset[int]
    uncertain: frozenset[int]
    truth: frozenset[int]

    @property
    def wrong(self) -> frozenset[int]:
        return frozenset((self.pegs ^ self.truth) - self.uncertain)


def learn_and_follow(start: Sequence[Shot], game: Sequence[Shot], still_s: float = 0.25):  # type: ignore[no-untyped-def]
    """An adapter shown the starting board (``start``: its frames, the avatar away), then the game; what it
    published, and the adapter."""
    from pegtwin.boards import load_board
    from pegtwin.camera.adapter import Adapter

    adapter = Adapter(load_board(), still_s=still_s)
    t = 0.0
    for shot in start:
        adapter.frame(t, shot.frame)
        t += 0.1
    published: list[Published] = []
    offset = t - game[0].t + 0.1 if game else 0.0
    for shot in game:
        step = adapter.frame(shot.t + offset, shot.frame)
        if step.board is not None:
            published.append(Published(shot.t, step.board.pegs, step.board.uncertain, shot.truth))
    return published, adapter


def cell_map(adapter, scene: Scene, view: View, size: tuple[int, int] = (640, 480)) -> dict[int, int]:  # type: ignore[no-untyped-def]
    """The adapter's cell numbers to the scene's (they differ by the quarter turn the adapter chose)."""
    from pegtwin.camera.geometry import project

    model = adapter.model
    found = project(adapter.calibration.homography, model.centres)
    true = project(true_homography(scene, view, size), model.centres)
    d = np.linalg.norm(found[:, None] - true[None], axis=2)
    return {model.cells[i]: model.cells[int(np.argmin(d[i]))] for i in range(len(model.cells))}


def still_boards(shots: Sequence[Shot], still_s: float = 1.0) -> list[tuple[float, float, frozenset[int]]]:
    """(from, to, board) of every stretch where the true board held still for ``still_s`` or longer."""
    out = []
    i = 0
    while i < len(shots):
        j = i
        while j + 1 < len(shots) and shots[j + 1].truth == shots[i].truth:
            j += 1
        if shots[j].t - shots[i].t >= still_s:
            out.append((shots[i].t, shots[j].t, shots[i].truth))
        i = j + 1
    return out


def seen_stretches(shots: Sequence[Shot], t0: float, t1: float, cells: frozenset[int],
                   still_s: float = 1.0) -> list[tuple[float, float]]:
    """(from, to) of every stretch within ``t0``..``t1`` of ``still_s`` or longer where no shot had any of
    ``cells`` hidden by the avatar (the cells that changed: what a camera must see to tell the new board)."""
    out = []
    run: list[float] = []
    for shot in shots:
        if not t0 <= shot.t <= t1:
            continue
        if cells & shot.occluded:
            if run and run[-1] - run[0] >= still_s:
                out.append((run[0], run[-1]))
            run = []
        else:
            run.append(shot.t)
    if run and run[-1] - run[0] >= still_s:
        out.append((run[0], run[-1]))
    return out


def start_shots(scene: Scene, poses: Sequence[Pose], view: View, frames: int = 6,
                size: tuple[int, int] = (640, 480)) -> list[Shot]:
    """The starting board alone, ``frames`` times (each with its own sensor noise), as a player shows it."""
    return list(render_views(scene, [poses[0]] * frames, view, avatar=False, size=size))


def game_video(path: str, scene: Scene, poses: Sequence[Pose], view: View, *, every: int = 3,
               intro_s: float = 2.0, outro_s: float = 2.0, size: tuple[int, int] = (640, 480)) -> list[Shot]:
    """An MP4 a camera could have taken: the starting board alone for ``intro_s`` (the player shows it), the
    game with the avatar, then the last board alone for ``outro_s`` (the player's hand gone); the game's
    shots, with their truth."""
    fps = round(1.0 / ((poses[1].t - poses[0].t) * every)) if len(poses) > 1 else 10
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {path}")
    shots: list[Shot] = []
    try:
        for shot in start_shots(scene, poses, view, round(intro_s * fps), size):
            writer.write(shot.frame)
        for shot in render_views(scene, poses, view, every=every, size=size):
            writer.write(shot.frame)
            shots.append(shot)
        outro = list(render_views(scene, poses, view, every=len(poses) - 1, avatar=False, size=size))[-1]
        for _ in range(round(outro_s * fps)):
            writer.write(outro.frame)
    finally:
        writer.release()
    return shots


def drawn_board(pegs: frozenset[int] | set[int], *, px: int = 40, tilt: float = 0.25, shape: str = "cross",
                hand: tuple[float, float] | None = None, size: tuple[int, int] = (640, 480)) -> U8:
    """A board drawn with OpenCV (no renderer): wood on a grey table, dark holes, red pegs, seen at a slant;
    ``hand`` draws a skin-coloured hand over that point (grid units); ``shape="square"`` draws a 7x7 board."""
    from pegtwin.boards import load_board

    board = load_board()
    n = 7 * px
    top = np.full((n + 2 * px, n + 2 * px, 3), (120, 125, 130), np.uint8)
    for r in range(7):
        for c in range(7):
            cell = r * 7 + c
            if shape == "cross" and cell not in board.cells:
                continue
            x0, y0 = px + c * px, px + r * px
            cv2.rectangle(top, (x0, y0), (x0 + px - 1, y0 + px - 1), (90, 150, 200), -1)
            centre = (x0 + px // 2, y0 + px // 2)
            cv2.circle(top, centre, round(px * 0.18), (20, 25, 40), -1)
            if cell in pegs:
                cv2.circle(top, centre, round(px * 0.14), (40, 40, 200), -1)
                cv2.circle(top, (centre[0] - 2, centre[1] - 2), round(px * 0.05), (120, 140, 255), -1)
    if hand is not None:
        hx, hy = px + hand[0] * px, px + hand[1] * px
        cv2.ellipse(top, (round(hx), round(hy)), (round(px * 0.7), round(px * 0.45)), 30, 0, 360, (150, 180, 225), -1)
        cv2.rectangle(top, (round(hx), round(hy) - px // 4), (n + 2 * px, round(hy) + px // 4), (180, 110, 50), -1)
    w, h = size
    m = n + 2 * px
    src = np.float32([[0, 0], [m, 0], [m, m], [0, m]])
    inset = tilt * w / 2
    dst = np.float32([[w / 2 - 200 + inset, 30], [w / 2 + 200 - inset, 30], [w / 2 + 230, h - 20],
                      [w / 2 - 230, h - 20]])
    warp = cv2.getPerspectiveTransform(src, dst)
    out: U8 = cv2.warpPerspective(top, warp, (w, h), borderValue=(120, 125, 130))
    return out


@dataclass(frozen=True)
class Frames:
    """What a camera sees of one game through one view: the starting board alone (``start``), the game with the
    avatar, ending with two seconds of the last board alone (``shots``), and unoccluded boards along it
    (``clear``)."""

    start: list[Shot]
    shots: list[Shot]
    clear: list[Shot]


def view_frames(scene: Scene, poses: Sequence[Pose], view: View, every: int = 6,
                cache: Path | None = None) -> Frames:
    """A recorded game's :class:`Frames` through ``view``, drawn by the renderer, or read from ``cache`` (a
    folder) where an earlier call drew the same game through the same view with the same code.

    Drawing is most of the camera bench's time; the cache lets adapters be compared on the very same frames.
    Its key covers the view, the game's poses, ``every`` and the source of the renderer and of the functions
    here that draw."""
    path = None if cache is None else frames_path(cache, poses, view, every)
    if path is not None and path.exists():
        return load_frames(path)
    clear = list(render_views(scene, poses, view, every=max(1, len(poses) // 8), avatar=False))
    shots = list(render_views(scene, poses, view, every=every))
    shots += [replace(clear[-1], t=shots[-1].t + (k + 1) * 0.1) for k in range(20)]
    frames = Frames(start_shots(scene, poses, view), shots, clear)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        _save_frames(path, frames)
    return frames


def frames_path(cache: Path, poses: Sequence[Pose], view: View, every: int) -> Path:
    """Where :func:`view_frames` keeps these frames in ``cache``."""
    import pegtwin.renderer

    digest = hashlib.sha256(repr((view, every, len(poses))).encode())
    for pose in poses[::max(1, len(poses) // 50)]:
        digest.update(pose.model_dump_json(exclude={"ts"}).encode())  # ts: when it was made, not what it shows
    for source in sorted(Path(pegtwin.renderer.__file__).parent.glob("*.py")):
        digest.update(source.read_bytes())
    for function in (view_frames, render_views, start_shots, view_options, degrade_jpeg, _avatar_pixels,
                     _cell_pixels, true_homography, _save_frames):  # what draws the frames, not what scores them
        digest.update(inspect.getsource(function).encode())
    return cache / f"{digest.hexdigest()[:20]}.npz"


def _save_frames(path: Path, frames: Frames) -> None:
    parts = (frames.start, frames.shots, frames.clear)
    every = [shot for part in parts for shot in part]
    sizes = np.array([len(shot.jpeg) for shot in every], np.int64)
    truth = np.zeros((len(every), 49), bool)
    occluded = np.zeros((len(every), 49), bool)
    for i, shot in enumerate(every):
        truth[i, sorted(shot.truth)] = True
        occluded[i, sorted(shot.occluded)] = True
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, jpeg=np.frombuffer(b"".join(shot.jpeg for shot in every), np.uint8), sizes=sizes,
             t=np.array([shot.t for shot in every]), truth=truth, occluded=occluded,
             held=np.array([shot.held for shot in every]),
             part=np.concatenate([np.full(len(part), k) for k, part in enumerate(parts)]))
    tmp.replace(path)


def load_frames(path: Path) -> Frames:
    data = np.load(path)
    ends = np.cumsum(data["sizes"])
    raw = data["jpeg"].tobytes()
    parts: tuple[list[Shot], list[Shot], list[Shot]] = ([], [], [])
    for i, end in enumerate(ends):
        jpeg = raw[int(end - data["sizes"][i]):int(end)]
        truth = frozenset(int(c) for c in np.flatnonzero(data["truth"][i]))
        occluded = frozenset(int(c) for c in np.flatnonzero(data["occluded"][i]))
        parts[int(data["part"][i])].append(Shot(float(data["t"][i]), decode(jpeg), truth, bool(data["held"][i]), jpeg,
                                                occluded))
    return Frames(*parts)


def follow_frames(frames: Frames, scene: Scene, view: View):  # type: ignore[no-untyped-def]
    """An adapter shown the starting board, then the game: the boards it published (in the scene's cell
    numbers) and the adapter."""
    published, adapter = learn_and_follow(frames.start, frames.shots)
    if adapter.state != "following":
        return [], adapter
    m = cell_map(adapter, scene, view)
    mapped = [Published(p.t, frozenset(m[c] for c in p.pegs), frozenset(m[c] for c in p.uncertain), p.truth)
              for p in published]
    return mapped, adapter


def follow_game(scene: Scene, poses: Sequence[Pose], view: View, every: int = 6):  # type: ignore[no-untyped-def]
    """A recorded game through ``view`` for an adapter that is shown the starting board first: the boards it
    published (in the scene's cell numbers), the adapter, the game's shots (ending with two seconds of the last
    board alone: the player's hand gone) and unoccluded shots of boards along the game."""
    frames = view_frames(scene, poses, view, every)
    mapped, adapter = follow_frames(frames, scene, view)
    return mapped, adapter, frames.shots, frames.clear
