"""The live core: keep only the newest pose per game, render it as fast as the machine allows.

Poses arrive on the bus thread (:meth:`LiveRenderer.submit`); their board events
are applied at once, so skipping a stale pose never loses a grab or removal.
A game is drawn only while it is watched (:meth:`LiveRenderer.watch`, fed by
``pegtwin.watch`` heartbeats, each alive for its ``ttl_s``); an unwatched game
costs its board events and keeps only its newest pose, so a watch that arrives
mid-game is answered with a frame at once.  One render thread (:meth:`start`,
or :meth:`step` called by hand) takes the newest pending pose of the watched
game served least recently, draws it, encodes a JPEG and hands a ``Frame`` and
a ``RenderStats`` to the callbacks.  A pose replaced before it was drawn while
its game was watched counts as dropped.  No bus import here: the service wires
the callbacks to topics.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from ..contracts.frame import Frame, RenderStats
from ..contracts.pose import Pose
from ..contracts.scene import Scene
from ..lru import BoundedLRU
from . import encode
from .board_state import BoardState
from .scene import ViewOptions
from .stats import FrameCost, RateMeter, render_stats

if TYPE_CHECKING:
    from .painter import Painter

log = logging.getLogger("pegtwin.renderer")
MAX_STARTS = 10_000  # start boards of recent games kept (most games start at the standard start)
EARLY_LIMIT = 20_000  # poses kept per game while no scene has arrived yet
IDLE_FORGET_S = 600.0  # a game whose poses stopped (no ``last`` ever came) is forgotten after this
MAX_WATCHES = 65_536  # games with a live watch kept; a flood of watches for made-up games stays bounded


@dataclass
class _GameRenderState:
    """One game as the render thread sees it: its board, the pose to draw next, and what it counted."""

    last_seen: float  # clock time of its latest pose, for forgetting a game whose poses stopped
    board: BoardState | None = None
    pending: Pose | None = None
    early: list[Pose] = field(default_factory=list)
    dropped: int = 0
    skipped: int = 0
    rendered: int = 0
    last_served: float = 0.0
    meter: RateMeter = field(default_factory=RateMeter)


@dataclass(frozen=True)
class GameCounts:
    rendered: int
    dropped: int  # poses replaced before they were drawn, while the game was watched
    pending: bool
    watched: bool
    skipped: int  # poses that arrived while nobody watched: board events applied, nothing drawn


class LiveRenderer:
    """Newest-pose-wins rendering for any number of games, on one render thread."""

    def __init__(
        self,
        options: ViewOptions,
        on_frame: Callable[[Frame], None],
        on_stats: Callable[[RenderStats], None],
        on_done: Callable[[str], None] | None = None,
        jpeg_quality: int = 80,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """``clock`` (seconds, monotonic) times watches and idle games; tests pass a fake one to age them."""
        self.options = options
        self.on_frame = on_frame
        self.on_stats = on_stats
        self.on_done = on_done
        self.jpeg_quality = jpeg_quality
        self._clock = clock
        self._cv = threading.Condition()
        self._scene: Scene | None = None
        self._scene_serial = 0
        self._games: dict[str, _GameRenderState] = {}
        self._starts: BoundedLRU[str, frozenset[int]] = BoundedLRU(MAX_STARTS)  # a game's start board (solution)
        self._watched: BoundedLRU[str, float] = BoundedLRU(MAX_WATCHES)  # game -> clock time its watch ends
        self._ended: BoundedLRU[str, None] = BoundedLRU(MAX_STARTS)  # stopped games: their late poses are ignored
        self._painter: Painter | None = None
        self._painter_serial = -1
        self._thread: threading.Thread | None = None
        self._stop = False
        self.errors = 0  # frames that failed to render (logged)

    # ------------------------------------------------------------ bus side
    def set_scene(self, scene: Scene) -> None:
        """A new scene: boards restart from it, the drawing is rebuilt before the next frame.

        The same scene published again (a restarted animator re-sends the retained one) changes nothing.
        """
        with self._cv:
            if self._scene is not None and _same(self._scene, scene):
                return
            self._scene = scene
            self._scene_serial += 1
            for gid, game in self._games.items():
                early = game.early
                game.board, game.early = self._new_board(scene, self._starts.get(gid)), []
                for pose in early:
                    self._apply(game, pose)
            self._cv.notify_all()

    def submit(self, pose: Pose) -> None:
        """Take a pose; ValueError (nothing changed) when it does not fit the scene."""
        with self._cv:
            scene = self._scene
            if scene is not None and len(pose.rotations) != 16 * len(scene.skeleton.joints):
                raise ValueError(f"pose carries {len(pose.rotations) // 16} rotations, "
                                 f"skeleton has {len(scene.skeleton.joints)} joints")
            if pose.game_id in self._ended:
                return
            game = self._games.get(pose.game_id)
            if game is None:
                start = self._starts.get(pose.game_id)
                game = self._games[pose.game_id] = _GameRenderState(
                    last_seen=self._clock(), board=self._new_board(scene, start) if scene else None)
            if game.board is None:
                if len(game.early) >= EARLY_LIMIT:
                    raise ValueError(f"no scene yet and {EARLY_LIMIT} poses of {pose.game_id} waiting")
                game.early.append(pose)
            else:
                self._apply(game, pose)
            now = self._clock()
            watched = self._watched_at(pose.game_id, now)
            if not watched:
                game.skipped += 1
            elif game.pending is not None:
                game.dropped += 1
            game.pending = pose
            game.last_seen = now
            finished = pose.last and not watched
            if finished:
                del self._games[pose.game_id]  # over while nobody watched: nothing left to draw
            elif watched:  # an unwatched pose wakes nobody: the render thread sleeps while nothing is watched
                self._cv.notify_all()
        if finished and self.on_done is not None:
            self.on_done(pose.game_id)

    def watch(self, game_id: str, ttl_s: float) -> None:
        """Someone wants ``game_id``'s frames for the next ``ttl_s`` seconds: its newest pose is drawn at once."""
        with self._cv:
            until = self._clock() + ttl_s
            if until > self._watched.get(game_id, until - 1.0):
                self._watched.put(game_id, until)
            self._cv.notify_all()

    def watched(self, game_id: str) -> bool:
        with self._cv:
            return self._watched_at(game_id, self._clock())

    def _watched_at(self, game_id: str, now: float) -> bool:
        until = self._watched.get(game_id)
        if until is None:
            return False
        if until <= now:
            self._watched.pop(game_id)
            return False
        return True

    def end(self, game_id: str) -> bool:
        """Stop rendering a game (``pegtwin.game_end``): its state goes and its later poses are ignored.

        True when the game was being rendered.
        """
        with self._cv:
            self._ended.put(game_id, None)
            self._watched.pop(game_id, None)
            self._starts.pop(game_id, None)
            game = self._games.pop(game_id, None)
        if game is not None and self.on_done is not None:
            self.on_done(game_id)
        return game is not None

    def set_start(self, game_id: str, start: Iterable[int]) -> None:
        """A game that does not begin at the standard start (a board request): its pegs before move 1.

        ValueError when the start names a cell that is not a hole of the scene's board.
        """
        cells = frozenset(int(c) for c in start)
        with self._cv:
            if self._starts.get(game_id) == cells:
                return
            game = self._games.get(game_id)
            board = self._new_board(self._scene, cells) if self._scene is not None else None
            self._starts.put(game_id, cells)
            if game is not None and board is not None and game.board is not None:
                game.board = board  # solutions come before the first pose; if not, restart from the right board

    @staticmethod
    def _new_board(scene: Scene, start: frozenset[int] | None = None) -> BoardState:
        return BoardState.from_scene(scene, start)

    @staticmethod
    def _apply(game: _GameRenderState, pose: Pose) -> None:
        assert game.board is not None
        game.board.apply(pose)

    def counts(self, game_id: str) -> GameCounts | None:
        with self._cv:
            g = self._games.get(game_id)
            if g is None:
                return None
            return GameCounts(g.rendered, g.dropped, g.pending is not None,
                              self._watched_at(game_id, self._clock()), g.skipped)

    def board_pegs(self, game_id: str) -> frozenset[int] | None:
        """The pegs on the game's board as the renderer follows it (None before its first pose or scene)."""
        with self._cv:
            g = self._games.get(game_id)
            return None if g is None or g.board is None else frozenset(g.board.positions())

    # ------------------------------------------------------------ render side
    def step(self, timeout: float = 0.0) -> bool:
        """Render one pending pose on the calling thread; False when none came within ``timeout``."""
        deadline = time.monotonic() + timeout
        with self._cv:
            self._forget_idle()
            while True:
                now = self._clock()
                ready = [(g.last_served, gid) for gid, g in self._games.items()
                         if g.pending is not None and g.board is not None and self._watched_at(gid, now)]
                if ready or self._stop:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(left)
            if self._stop or not ready:
                return False
            _, gid = min(ready)
            game = self._games[gid]
            pose, game.pending = game.pending, None
            assert pose is not None and game.board is not None and self._scene is not None
            pegs = {k: v.copy() for k, v in game.board.positions().items()}
            scene, serial = self._scene, self._scene_serial
            game.last_served = time.monotonic()
            dropped = game.dropped
        try:
            painter = self._painter_for(scene, serial)
            painted = painter.paint(pose, pegs)
            t0 = time.perf_counter()
            data = encode.jpeg(painted.image, self.jpeg_quality)
            encode_ms = (time.perf_counter() - t0) * 1000.0
        except Exception:  # a bad pose must not stop the stream
            self.errors += 1
            log.exception("cannot render frame %d of %s", pose.frame, gid)
            return True
        with self._cv:
            game.rendered += 1
            fps = game.meter.tick()
        w, h = painted.image.width, painted.image.height
        self.on_frame(Frame(game_id=gid, frame=pose.frame, t=pose.t, width=w, height=h, jpeg=data))
        cost = FrameCost(painted.cpu_ms, encode_ms, painted.draw_calls, painted.triangles)
        self.on_stats(render_stats(gid, pose.frame, cost, fps, dropped, painter.backend))
        if pose.last:
            with self._cv:
                if self._games.get(gid) is game and game.pending is None:
                    del self._games[gid]
            if self.on_done is not None:
                self.on_done(gid)
        return True

    def _forget_idle(self) -> None:
        now = self._clock()
        idle = [g for g, st in self._games.items() if now - st.last_seen > IDLE_FORGET_S
                and (st.pending is None or not self._watched_at(g, now))]
        for gid in idle:
            log.info("forgetting game %s: no pose for %.0f s", gid, now - self._games[gid].last_seen)
            del self._games[gid]
            if self.on_done is not None:
                self.on_done(gid)

    def _painter_for(self, scene: Scene, serial: int) -> Painter:
        from .painter import Painter  # imports GL: only the render thread gets here

        if self._painter is None or self._painter_serial != serial:
            self._close_painter()
            self._painter = Painter(scene, self.options)
            self._painter_serial = serial
        return self._painter

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="pegtwin-render", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop:
                self.step(timeout=0.5)
        finally:
            self._close_painter()

    def _close_painter(self) -> None:
        if self._painter is not None:
            try:
                self._painter.close()
            except Exception:
                log.exception("closing the GL context failed")
        self._painter = None

    def close(self, timeout: float = 5.0) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout)
        else:
            self._close_painter()


def _same(a: Scene, b: Scene) -> bool:
    return a.model_dump(exclude={"ts"}) == b.model_dump(exclude={"ts"})
