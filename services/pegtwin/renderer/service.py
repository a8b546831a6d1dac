"""Bus wiring of the renderer: scene, watches and the poses of owned games in, JPEG frames and stats out.

A game is drawn only while a ``pegtwin.watch`` heartbeat for it is alive; the instance that answers for the
game (its claim holder, else the rendezvous winner) takes the watch, the others ignore it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ..bus import Bus
from ..bus.ownership import Ownership
from ..contracts import topics
from ..contracts.frame import Frame, RenderStats, Watch
from ..contracts.game import Solution
from ..contracts.pose import Pose
from ..contracts.scene import Scene
from .live import LiveRenderer
from .scene import ViewOptions

log = logging.getLogger("pegtwin.renderer")


@dataclass(frozen=True)
class ServiceOptions:
    view: ViewOptions = field(default_factory=ViewOptions)
    jpeg_quality: int = 80


class RendererService:
    """One render thread per process; games are split between instances by :class:`Ownership`."""

    def __init__(self, bus: Bus, options: ServiceOptions = ServiceOptions(), *, render_thread: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        """``render_thread=False`` leaves the core unstarted: the caller renders with ``core.step()``.

        ``clock`` (seconds, monotonic) times watches; tests pass a fake one to let a watch run out.
        """
        self.bus = bus
        self.own = Ownership(bus)
        self.core = LiveRenderer(options.view, self._publish_frame, self._publish_stats, self._done,
                                 jpeg_quality=options.jpeg_quality, clock=clock)
        bus.subscribe(topics.SCENE, self._on_scene, Scene)
        bus.subscribe_game("pose", self._on_pose)
        bus.subscribe_game("solution", self._on_solution)
        bus.subscribe_game("watch", self._on_watch)
        if render_thread:
            self.core.start()

    def _on_scene(self, topic: str, scene: Scene) -> None:
        self.core.set_scene(scene)

    def _on_solution(self, topic: str, solution: Solution) -> None:
        """A game's own start board: board requests do not begin at the standard start."""
        self.core.set_start(solution.game_id, solution.start)  # kept for any game: claiming happens on poses

    def _on_watch(self, topic: str, watch: Watch) -> None:
        if self.own.responsible(watch.game_id):  # claims nothing: a watched game may never start
            self.core.watch(watch.game_id, watch.ttl_s)

    def _on_pose(self, topic: str, pose: Pose) -> None:
        if not self.own.acquire(pose.game_id):
            return
        self.core.submit(pose)  # ValueError is dead-lettered by the bus

    def _publish_frame(self, frame: Frame) -> None:
        self.bus.publish(topics.game(frame.game_id, "frame"), frame, qos=0)

    def _publish_stats(self, stats: RenderStats) -> None:
        self.bus.publish(topics.game(stats.game_id, "stats"), stats, qos=0)

    def _done(self, game_id: str) -> None:
        self.own.release(game_id)

    def close(self) -> None:
        self.core.close()


def attach(bus: Bus, options: ServiceOptions | None = None) -> RendererService:
    return RendererService(bus, options or ServiceOptions())
