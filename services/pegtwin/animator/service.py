"""The animator on the bus: plan segments in, poses out, the scene retained at every connect."""

from __future__ import annotations

import logging
from collections import OrderedDict

from ..boards import Board, load_board
from ..bus import Bus
from ..bus.ownership import Ownership
from ..contracts import GameRequest, PlanSegment
from ..contracts import topics as tp
from ..planner.states import StateMachine, load_states
from .clips import ClipLibrary, load_clips
from .evaluator import Evaluator, validate_segment, warm_up
from .scene import build_scene
from .scheduler import Scheduler
from .skeleton import SkeletonData, load_skeleton

log = logging.getLogger("pegtwin.animator")
REQUESTS_KEPT = 4096
POSE_QOS = next(c.qos for c in tp.CHANNELS if c.name == "pose")


class AnimatorService:
    def __init__(self, bus: Bus, skel: SkeletonData, clips: ClipLibrary, machine: StateMachine, board: Board) -> None:
        self.bus = bus
        self.own = Ownership(bus)
        self.board = board
        self.scene = build_scene(board, skel.skeleton)
        self._requests: OrderedDict[str, GameRequest] = OrderedDict()

        def make(game_id: str, fps: int) -> Evaluator:
            return Evaluator(game_id, fps, skel, clips, machine, board)

        warm_up(make("warm-up", 60))
        self.scheduler = Scheduler(make, self._publish, on_done=self.own.release)
        bus.subscribe(tp.game_filter("plan"), self._on_plan, PlanSegment)
        bus.subscribe(tp.REQUESTS_GAME, self._on_request, GameRequest, shared=False)
        bus.on_connect_hooks.append(self._publish_scene)
        self.scheduler.start()

    def _publish_scene(self) -> None:
        self.bus.publish(tp.SCENE, self.scene)

    def _publish(self, game_id: str, payload: bytes) -> None:
        # Raw: the payload is already the codec's bytes (see wire.py); QoS as the channel table says.
        self.bus.publish_raw(tp.game(game_id, "pose"), payload, qos=POSE_QOS)

    def _on_request(self, topic: str, req: GameRequest) -> None:
        if req.game_id is not None:
            self._requests[req.game_id] = req
            while len(self._requests) > REQUESTS_KEPT:
                self._requests.popitem(last=False)

    def _on_plan(self, topic: str, seg: PlanSegment) -> None:
        if tp.game_id_of(topic) != seg.game_id:
            raise ValueError(f"segment of game {seg.game_id!r} on {topic}")
        if not self.own.owns(seg.game_id):
            return
        validate_segment(seg, self.board)
        req = self._requests.get(seg.game_id)
        realtime, fps = (req.realtime, req.fps) if req is not None else (seg.realtime, seg.fps)
        self.scheduler.add(seg, realtime, fps)

    def close(self) -> None:
        self.scheduler.close()


def attach(bus: Bus) -> AnimatorService:
    skel = load_skeleton()
    return AnimatorService(bus, skel, load_clips(skel), load_states(), load_board())
