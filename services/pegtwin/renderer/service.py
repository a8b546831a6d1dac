"""Bus wiring of the renderer: scene and the poses of owned games in, JPEG frames and stats out."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from ..bus import Bus
from ..bus.ownership import Ownership
from ..contracts import topics
from ..contracts.frame import Frame, RenderStats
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

    def __init__(self, bus: Bus, options: ServiceOptions = ServiceOptions(), *, render_thread: bool = True) -> None:
        """``render_thread=False`` leaves the core unstarted: the caller renders with ``core.step()``."""
        self.bus = bus
        self.own = Ownership(bus)
        self.core = LiveRenderer(options.view, self._publish_frame, self._publish_stats, self._done,
                                 jpeg_quality=options.jpeg_quality)
        bus.subscribe(topics.SCENE, self._on_scene, Scene)
        bus.subscribe_game("pose", self._on_pose)
        bus.subscribe_game("solution", self._on_solution)
        if render_thread:
            self.core.start()

    def _on_scene(self, topic: str, scene: Scene) -> None:
        self.core.set_scene(scene)

    def _on_solution(self, topic: str, solution: Solution) -> None:
        """A game's own start board: board requests do not begin at the standard start."""
        self.core.set_start(solution.game_id, solution.start)  # kept for any game: claiming happens on poses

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
