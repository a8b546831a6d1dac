"""Plan segments to poses, a batch of frames at a time: the animator's pure core.

Frame k of a game is at t = k / fps.  Each frame gets its plan time (t minus
the time spent holding while the plan had not yet arrived), the planned
parameters at that time, one Table I step with cross-fade, root motion along
the planned path, the clips of the states in play, leg IK to the clip's foot
targets (stance feet pinned to the board, standing feet stepping rather than
skating), hand IK to the peg top (grab) or hole (release), the held peg at the
hand, and the board events whose time has come.  numpy and compiled kernels
work over the frame axis, and batches are cut at fixed frame numbers; nothing
depends on wall time, so the same plan gives the same bytes.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..boards import Board
from ..contracts.plan import ParamKey, PathPoint, PlanEvent, PlanSegment
from ..contracts.pose import BoardEvent, Pose
from ..kinematics import F64, pack_rotations
from ..statemachine import StateMachine
from .clips import ClipInput, ClipLibrary, ClipPose, Reach
from .ik import two_bone
from .kernels import forward_batch, mul_rows, rotate_rows
from .playback import Playback
from .quats import euler_quat, quat_conj, yaw_quat
from .skeleton import SkeletonData

EPS = 1e-9
UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class _Seg:
    """A plan segment as arrays (plan times absolute)."""

    index: int
    seq: int
    t0: float
    end: float
    key_t: F64
    speed: F64
    throw: np.ndarray
    dance: np.ndarray
    path: F64 | None  # (P, 4): t, x, z, unwrapped heading
    events: tuple[tuple[float, str, int, int], ...]  # (time, kind, peg, cell)
    last: bool
    idle: bool = False  # the idle primitive: a place where a stopped game may end
    board: tuple[int, ...] | None = None  # a new start (a followed game's resync) at the segment's first frame


def _segment(seg: PlanSegment) -> _Seg:
    keys = seg.params
    path = None
    if seg.path:
        arr = np.array([(p.t + seg.t0, p.x, p.z, p.heading) for p in seg.path], dtype=np.float64)
        arr[:, 3] = np.unwrap(arr[:, 3])
        path = arr
    return _Seg(
        index=seg.index, seq=seg.seq, t0=seg.t0, end=seg.t0 + seg.duration,
        key_t=np.array([k.t + seg.t0 for k in keys]), speed=np.array([k.speed for k in keys]),
        throw=np.array([k.throw for k in keys]), dance=np.array([k.dance for k in keys]),
        path=path,
        events=tuple((e.t + seg.t0, e.kind, e.peg, e.cell) for e in sorted(seg.events, key=lambda e: e.t)),
        last=seg.last, idle=seg.primitive == "idle", board=None if seg.board is None else tuple(seg.board),
    )


@dataclass
class Frames:
    """An evaluated batch; ``poses`` turns it into messages."""

    frame: list[int]
    t: list[float]
    seq: list[int]
    state: list[str]
    speed: list[float]
    throw: list[bool]
    dance: list[int]
    root_pos: F64
    root_rot: F64
    local: F64
    hand: F64
    held_peg: list[int | None]
    held_pos: F64
    events: list[list[BoardEvent]]
    last: list[bool]
    board: list[list[int] | None] = field(default_factory=list)  # per frame: a new start there, or None

    def __len__(self) -> int:
        return len(self.frame)

    def poses(self, game_id: str, ts: float | None = None) -> list[Pose]:
        """Pose messages; ``ts`` fixes the envelope time (for byte-for-byte comparisons).

        The service does not build these: ``wire.pack_frames`` packs the same bytes directly.
        """
        rp, rr, hp = self.root_pos.tolist(), self.root_rot.tolist(), self.held_pos.tolist()
        out = []
        for i in range(len(self.frame)):
            held = self.held_peg[i]
            fields: dict[str, Any] = dict(
                game_id=game_id, frame=self.frame[i], t=self.t[i], seq=self.seq[i], state=self.state[i],
                speed=self.speed[i], throw=self.throw[i], dance=self.dance[i],
                root_pos=tuple(rp[i]), root_rot=tuple(rr[i]), rotations=pack_rotations(self.local[i]),
                held_peg=held, held_pos=tuple(hp[i]) if held is not None else None,
                events=self.events[i], last=self.last[i], board=self.board[i] if self.board else None,
            )
            if ts is not None:
                fields["ts"] = ts
            out.append(Pose(**fields))
        return out


@dataclass
class _Carry:
    """What one batch hands the next."""

    x: float
    z: float
    heading: float
    phase: float = 0.0
    held: int | None = None
    pending: list[tuple[float, str, int, int]] = field(default_factory=list)
    plant: dict[int, tuple[int, float, float]] = field(default_factory=dict)  # leg -> (run cycle, world x, z)
    lock: list[_FootLock] = field(default_factory=list)  # right, left: where a standing foot is held


@dataclass
class _FootLock:
    """A standing foot pinned to the board; it steps when the body has moved or turned away from it."""

    x: float
    z: float
    step_from: tuple[float, float] | None = None
    step_start: float = 0.0


class Evaluator:
    """One game's pose stream: add segments as they arrive, take batches of frames as they are due."""

    def __init__(
        self, game_id: str, fps: int, skel: SkeletonData, clips: ClipLibrary, machine: StateMachine, board: Board,
        start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        if fps <= 0:
            raise ValueError("fps must be positive")
        self.game_id = game_id
        self.fps = fps
        self.skel = skel
        self.clips = clips
        self.board = board
        self.playback = Playback(machine, clips.crossfade)
        self.machine = machine
        self.frame = 0
        self.offset = 0.0  # seconds of hold: plan time = frame / fps - offset
        self.done = False
        self._segs: dict[int, _Seg] = {}
        self._cur: _Seg | None = None
        self._next_index = 0
        self._carry = _Carry(*start)
        self._reach: Reach | None = None
        self._seq = 0
        self._new_board: tuple[int, ...] | None = None  # a resync's board, for the next frame evaluated
        rig = skel.rig
        self._parents, self._offsets = rig.parents, rig.offsets
        self._hand = rig.index[clips.grasp_hand]
        self._peg_h = board.geometry.peg_height
        self._top = board.geometry.top_y
        arm = skel.chains["arm_r" if clips.grasp_hand.endswith("_r") else "arm_l"]
        if arm.end != self._hand:
            raise ValueError(f"grasp hand {clips.grasp_hand!r} does not end an arm chain")
        self._arm = arm
        self._arm_reach = float(np.linalg.norm(self._offsets[arm.mid]) + np.linalg.norm(self._offsets[arm.end]))
        self._value_cache: dict[tuple[float, bool, int], dict[str, float | bool | int]] = {}

    # --- input ---------------------------------------------------------------------------------

    def add(self, seg: PlanSegment) -> bool:
        """Take a segment; False when it is a duplicate or already played."""
        if seg.index < self._next_index or seg.index in self._segs or self.done:
            return False
        self._segs[seg.index] = _segment(seg)
        return True

    @property
    def plan_time(self) -> float:
        return self.frame / self.fps - self.offset

    def ready(self) -> bool:
        """Whether the next frame can be evaluated from the plan received so far."""
        if self.done:
            return False
        tau, cur, idx = self.plan_time, self._cur, self._next_index
        while cur is None or (not cur.last and tau >= cur.end - EPS):
            cur = self._segs.get(idx)
            if cur is None:
                return False
            idx += 1
        return True

    # --- output --------------------------------------------------------------------------------

    def next_batch(self) -> Frames | None:
        """Up to ``batch_frames`` frames from the current segment; None when the plan has not arrived yet."""
        if self.done:
            return None
        tau = self.plan_time
        while self._cur is None or (not self._cur.last and tau >= self._cur.end - EPS):
            nxt = self._segs.pop(self._next_index, None)
            if nxt is None:
                return None
            self._enter(nxt)  # a segment shorter than a frame still brings its events
        cur = self._cur
        b = self.clips.batch_frames
        n = b - self.frame % b  # batches end on multiples of b: the same cut however frames are asked for
        count = self._frames_before(cur.end - EPS)
        is_last = False
        if cur.last:
            final = max(1, count)  # the final segment ends at its last frame before the end
            n = min(n, final)
            is_last = n == final
        else:
            n = min(n, count)
        frames = self._evaluate(cur, n, hold=False)
        if is_last:
            frames.last[-1] = True
            frames.events[-1].extend(self._flush_pending())
            self.done = True
        return frames

    def _frames_before(self, limit: float) -> int:
        """How many frames from the next one on have a plan time before ``limit`` (exact, same arithmetic)."""
        j = max(0, math.floor((limit - self.plan_time) * self.fps) - 1)
        while (self.frame + j) / self.fps - self.offset < limit:
            j += 1
        return j

    def hold(self, n: int = 1) -> Frames:
        """Idle frames while the plan lags behind the clock: the plan's time stands still."""
        if self.done:
            raise RuntimeError("the game is over")
        hold = _Seg(
            index=-1, seq=self._seq, t0=self.plan_time, end=self.plan_time, key_t=np.zeros(1),
            speed=np.zeros(1), throw=np.zeros(1, dtype=bool), dance=np.zeros(1, dtype=np.int64),
            path=None, events=(), last=False,
        )
        return self._evaluate(hold, n, hold=True)

    def at_idle(self) -> bool:
        """Whether the avatar idles now: in an idle segment, or holding because the plan has not come."""
        if self.done:
            return False
        cur = self._cur
        return cur is None or cur.idle or not self.ready()

    def stop(self) -> Frames:
        """End the game here, at an idle (a stopped game): one hold frame, the last."""
        frames = self.hold(1)
        frames.last[-1] = True
        self._carry.pending.clear()  # at an idle every event of the moves played has happened
        self.done = True
        return frames

    # --- internals -----------------------------------------------------------------------------

    def _enter(self, seg: _Seg) -> _Seg:
        self._cur = seg
        self._next_index = seg.index + 1
        self._seq = seg.seq
        if seg.board is not None:
            self._new_board = seg.board
            self._carry.held = None  # a new start: nothing in hand, every peg on its cell
        self._carry.pending.extend(seg.events)
        self._carry.pending.sort(key=lambda e: e[0])
        reach = [e for e in seg.events if e[1] in ("grab", "release")]
        if reach:
            self._reach = self._plan_reach(seg, reach[0])
        return seg

    def _hand_target(self, cell: int) -> tuple[float, float, float]:
        x, y, z = self.board.world(cell)
        return (x, y + self._peg_h, z)

    def _root_at(self, seg: _Seg, tau: F64) -> tuple[F64, F64, F64]:
        if seg.path is None:
            c = self._carry
            return np.full(len(tau), c.x), np.full(len(tau), c.z), np.full(len(tau), c.heading)
        p = seg.path
        return np.interp(tau, p[:, 0], p[:, 1]), np.interp(tau, p[:, 0], p[:, 2]), np.interp(tau, p[:, 0], p[:, 3])

    def _plan_reach(self, seg: _Seg, event: tuple[float, str, int, int]) -> Reach:
        """The least crouch that brings the shoulder within reach of the target, found by trying levels."""
        t_ev, _kind, _peg, cell = event
        target = np.array(self._hand_target(cell))
        x, z, h = (float(a[0]) for a in self._root_at(seg, np.array([t_ev])))
        dx, dz = target[0] - x, target[2] - z
        bearing = math.atan2(math.cos(h) * dx - math.sin(h) * dz, math.sin(h) * dx + math.cos(h) * dz)
        p = self.clips.p["reach"]
        lim = math.radians(p["max_yaw_deg"])
        yaw = max(-lim, min(lim, bearing + math.radians(p["twist_deg"])))
        levels = np.linspace(0.0, 1.0, int(p["levels"]))
        m = len(levels)
        x_in = ClipInput(np.full(m, t_ev), np.full(m, t_ev), np.zeros(m), np.zeros(m), np.zeros(m), None)
        ang, pelvis_y = self.clips.reach_angles(x_in, levels, np.full(m, yaw))
        local = euler_quat(ang)
        root = np.stack((np.full(m, x), self._top + pelvis_y, np.full(m, z)), axis=-1)
        pos, _ = forward_batch(self._parents, self._offsets, root, yaw_quat(np.full(m, h)), local)
        dist = np.linalg.norm(pos[:, self._arm.root] - target, axis=-1)
        ok = np.nonzero(dist <= p["reach_fraction"] * self._arm_reach)[0]
        level = float(levels[ok[0]]) if len(ok) else 1.0
        return Reach(seg.t0, seg.end, t_ev, level, yaw, (float(target[0]), float(target[1]), float(target[2])))

    def _values(self, speed: float, throw: bool, dance: int) -> dict[str, float | bool | int]:
        key = (speed, throw, dance)
        v = self._value_cache.get(key)
        if v is None:
            fields = {"speed": speed, "throw": throw, "dance": dance}
            v = {p.name: fields[p.field] for p in self.machine.parameters}
            if len(self._value_cache) < 4096:
                self._value_cache[key] = v
        return v

    def _flush_pending(self) -> list[BoardEvent]:
        out = [BoardEvent(kind=k, peg=p, cell=c) for _, k, p, c in self._carry.pending]  # type: ignore[arg-type]
        for _, k, p, _c in self._carry.pending:
            if k == "grab":
                self._carry.held = p
            elif k == "release":
                self._carry.held = None
        self._carry.pending.clear()
        return out

    def _evaluate(self, seg: _Seg, n: int, hold: bool) -> Frames:
        fps, c = self.fps, self._carry
        k = np.arange(self.frame, self.frame + n)
        t = k / fps
        if hold:
            self.offset += n / fps
            tau = np.full(n, seg.t0)
        else:
            tau = t - self.offset
        # planned parameters (step keys)
        ki = np.clip(np.searchsorted(seg.key_t, tau + EPS, side="right") - 1, 0, len(seg.key_t) - 1)
        speed, throw, dance = seg.speed[ki], seg.throw[ki], seg.dance[ki]
        sp_l, th_l, da_l = speed.tolist(), [bool(v) for v in throw], [int(v) for v in dance]
        values = [self._values(sp_l[i], th_l[i], da_l[i]) for i in range(n)]
        track = self.playback.advance(tau, values)
        # root motion
        x, z, h = self._root_at(seg, tau)
        px = np.concatenate(([c.x], x))
        pz = np.concatenate(([c.z], z))
        step = np.hypot(np.diff(px), np.diff(pz))
        ground = step * fps
        phase = c.phase + np.cumsum(step / self.clips.stride(ground))
        # board events and the held peg
        events: list[list[BoardEvent]] = [[] for _ in range(n)]
        held: list[int | None] = []
        pend = c.pending
        for i in range(n):
            cur_held = c.held
            while pend and pend[0][0] <= tau[i] + EPS:
                _, kind, peg, cell = pend.pop(0)
                events[i].append(BoardEvent(kind=kind, peg=peg, cell=cell))  # type: ignore[arg-type]
                if kind == "grab":
                    cur_held = c.held = peg
                elif kind == "release":
                    cur_held = peg if cur_held is None else cur_held
                    c.held = None
            held.append(cur_held)
        carry_w = np.array([0.0 if hp is None else 1.0 for hp in held])
        # clips, cross-faded
        x_in = ClipInput(t, tau, phase, ground, carry_w, self._reach)
        pose = self._blend(track.state, track.prev, track.weight, x_in, (x, z, h))
        running = [st == "RunForward" or (w < 1.0 and pv == "RunForward")
                   for st, pv, w in zip(track.state, track.prev, track.weight.tolist(), strict=True)]
        self._lock_feet(pose.feet, t, x, z, h, running)
        root_pos = np.stack((x, self._top + pose.pelvis_y, z), axis=-1)
        root_rot = yaw_quat(h)
        local = pose.local.copy()
        pos, rot = forward_batch(self._parents, self._offsets, root_pos, root_rot, local)
        self._legs(local, pos, rot, root_pos, root_rot, h, pose.feet)
        hand = pos[:, self._hand].copy()
        if self._reach is not None and np.any(pose.reach > 0):
            hand = self._reach_arm(local, pos, rot, pose.reach, hand)
        held_pos = hand - UP * self._peg_h
        c.x, c.z, c.heading, c.phase = float(x[-1]), float(z[-1]), float(h[-1]), float(phase[-1])
        self.frame += n
        board: list[list[int] | None] = [None] * n
        if self._new_board is not None:
            board[0], self._new_board = list(self._new_board), None
        return Frames(
            frame=k.tolist(), t=t.tolist(), seq=[seg.seq] * n, state=track.state, speed=sp_l, throw=th_l,
            dance=da_l, root_pos=root_pos, root_rot=root_rot, local=local, hand=hand, held_peg=held,
            held_pos=held_pos, events=events, last=[False] * n, board=board,
        )

    def _blend(self, state: list[str], prev: list[str], w: F64, x_in: ClipInput,
               root: tuple[F64, F64, F64]) -> ClipPose:
        sc = self.clips.state_clip
        cur_names = [sc[s] for s in state]
        fading = w < 1.0
        prev_names = [sc[p] if f else c for p, c, f in zip(prev, cur_names, fading, strict=True)]
        needed = sorted(set(cur_names) | set(prev_names))
        played = {name: self.clips.play(name, x_in) for name in needed}
        if "run" in played:
            self._plant(played["run"], x_in.phase, root)
        cur = self._select(played, cur_names, needed)
        if not np.any(fading):
            return cur
        old = self._select(played, prev_names, needed)
        return old.blend(cur, np.where(fading, w, 1.0))

    def _plant(self, run: ClipPose, phase: F64, root: tuple[F64, F64, F64]) -> None:
        """Pin each stance foot to the board where it touched down; swing it from there to the next step.

        The clip's stance foot already moves back at the stride's pace; pinning it in
        world space also holds it still through speed changes and turns.
        """
        x, z, h = root
        sin, cos = np.sin(h), np.cos(h)
        for leg, offset in ((0, 0.0), (1, 0.5)):
            feet = run.feet[:, leg]
            wx = x + cos * feet[:, 0] + sin * feet[:, 2]  # the clip's target in world x, z
            wz = z - sin * feet[:, 0] + cos * feet[:, 2]
            u = phase + offset
            cyc = np.floor(u)
            q = (u - cyc).tolist()
            cycles = cyc.astype(np.int64).tolist()
            ax, az = wx.tolist(), wz.tolist()
            n0, sx, sz = self._carry.plant.get(leg, (-(2**62), 0.0, 0.0))
            for i, n in enumerate(cycles):
                if n != n0:  # a new cycle: its stance starts where the clip puts the foot now
                    n0, sx, sz = n, ax[i], az[i]
                if q[i] < 0.5:
                    ax[i], az[i] = sx, sz
                else:  # swing: from the lift-off spot to where the clip lands the foot
                    w = min(1.0, (q[i] - 0.5) * 2.0)
                    w = w * w * (3.0 - 2.0 * w)
                    ax[i] += (sx - ax[i]) * (1.0 - w)
                    az[i] += (sz - az[i]) * (1.0 - w)
            self._carry.plant[leg] = (n0, sx, sz)
            rx, rz = np.array(ax) - x, np.array(az) - z
            feet[:, 0] = cos * rx - sin * rz
            feet[:, 2] = sin * rx + cos * rz

    def _lock_feet(self, feet: F64, t: F64, x: F64, z: F64, h: F64, running: list[bool]) -> None:
        """Outside the run cycle, hold each foot where it stands and step it, one foot at a time, when the
        clip's spot for it (which moves with the root) has drifted too far: no skating while turning on the spot.
        """
        p = self.clips.p.get("foot_lock", {})
        limit, step_t = float(p.get("threshold", 0.08)), float(p.get("step_time", 0.25))
        lift = float(p.get("lift", 0.05))
        sin, cos = np.sin(h), np.cos(h)
        wx = x[:, None] + cos[:, None] * feet[:, :, 0] + sin[:, None] * feet[:, :, 2]
        wz = z[:, None] - sin[:, None] * feet[:, :, 0] + cos[:, None] * feet[:, :, 2]
        locks = self._carry.lock
        if not locks:
            locks.extend(_FootLock(float(wx[0, leg]), float(wz[0, leg])) for leg in (0, 1))
        ax, az, lifted = wx.tolist(), wz.tolist(), np.zeros((len(t), 2))
        tl = t.tolist()
        ground = (np.abs(feet[:, :, 1] - self.clips.clearance) < 1e-9).tolist()
        for i in range(len(tl)):
            for leg in (0, 1):
                lk = locks[leg]
                if running[i] or not ground[i][leg]:
                    lk.x, lk.z, lk.step_from = ax[i][leg], az[i][leg], None  # the clip moves this foot
                    continue
                if lk.step_from is None:
                    other = locks[1 - leg]
                    far = math.hypot(ax[i][leg] - lk.x, az[i][leg] - lk.z) > limit
                    if far and other.step_from is None:
                        lk.step_from, lk.step_start = (lk.x, lk.z), tl[i]
                    else:
                        ax[i][leg], az[i][leg] = lk.x, lk.z
                        continue
                assert lk.step_from is not None
                u = min(1.0, (tl[i] - lk.step_start) / step_t)
                w = u * u * (3.0 - 2.0 * u)
                fx, fz = lk.step_from
                ax[i][leg], az[i][leg] = fx + (ax[i][leg] - fx) * w, fz + (az[i][leg] - fz) * w
                lifted[i, leg] = lift * math.sin(math.pi * u)
                if u >= 1.0:
                    lk.x, lk.z, lk.step_from = ax[i][leg], az[i][leg], None
        rx, rz = np.array(ax) - x[:, None], np.array(az) - z[:, None]
        feet[:, :, 0] = cos[:, None] * rx - sin[:, None] * rz
        feet[:, :, 2] = sin[:, None] * rx + cos[:, None] * rz
        feet[:, :, 1] += lifted

    @staticmethod
    def _select(played: dict[str, ClipPose], names: list[str], order: list[str]) -> ClipPose:
        if len(set(names)) == 1:
            return played[names[0]]
        which = np.array([order.index(nm) for nm in names])
        rows = np.arange(len(names))
        stack = [played[nm] for nm in order]
        return ClipPose(
            np.stack([p.local for p in stack])[which, rows],
            np.stack([p.pelvis_y for p in stack])[which, rows],
            np.stack([p.feet for p in stack])[which, rows],
            np.stack([p.reach for p in stack])[which, rows],
        )

    def _legs(self, local: F64, pos: F64, rot: F64, root_pos: F64, root_rot: F64, h: F64, feet: F64) -> None:
        fwd = np.stack((np.sin(h), np.zeros_like(h), np.cos(h)), axis=-1)
        for leg, name in enumerate(("leg_r", "leg_l")):
            ch = self.skel.chains[name]
            rel = feet[:, leg]
            world = rotate_rows(root_rot, np.stack((rel[:, 0], np.zeros(len(h)), rel[:, 2]), axis=-1))
            target = np.stack((root_pos[:, 0] + world[:, 0], self._top + rel[:, 1], root_pos[:, 2] + world[:, 2]), -1)
            la, lb, _ = two_bone(
                pos[:, ch.root], pos[:, ch.mid], pos[:, ch.end], target, fwd,
                rot[:, ch.root], rot[:, ch.mid], local[:, ch.root], local[:, ch.mid],
            )
            local[:, ch.root], local[:, ch.mid] = la, lb
            # The foot stays flat on the board: cancel the leg's rotation, keep the root's heading.
            knee_world = mul_rows(mul_rows(np.ascontiguousarray(rot[:, self._parents[ch.root]]), la), lb)
            local[:, ch.end] = mul_rows(quat_conj(knee_world), root_rot)

    def _reach_arm(self, local: F64, pos: F64, rot: F64, weight: F64, hand: F64) -> F64:
        assert self._reach is not None
        idx = np.nonzero(weight > 0)[0]
        ch = self._arm
        a, b, c = pos[idx, ch.root], pos[idx, ch.mid], pos[idx, ch.end]
        target = c + (np.array(self._reach.target) - c) * weight[idx, None]
        la, lb, end = two_bone(
            a, b, c, target, b - a, rot[idx, ch.root], rot[idx, ch.mid], local[idx, ch.root], local[idx, ch.mid],
        )
        local[idx, ch.root], local[idx, ch.mid] = la, lb
        out = hand.copy()
        out[idx] = end
        # The wrist keeps its world rotation through the IK: nothing below the hand moves.
        return out


def validate_segment(seg: PlanSegment, board: Board) -> None:
    """Reject a segment the evaluator cannot play faithfully; the message says why (for the dead letter)."""
    cells = board.cell_set
    for e in seg.events:
        if e.cell not in cells:
            raise ValueError(f"segment {seg.index}: {e.kind} at cell {e.cell}, which is not a hole of {board.name}")
        if e.t > seg.duration + EPS:
            raise ValueError(f"segment {seg.index}: {e.kind} at t={e.t} after the segment's end {seg.duration}")
    for name, times in (("params", [k.t for k in seg.params]), ("path", [p.t for p in seg.path])):
        if any(b < a for a, b in itertools.pairwise(times)):
            raise ValueError(f"segment {seg.index}: {name} times go backward")


def evaluate_plan(ev: Evaluator, segments: list[PlanSegment]) -> list[Frames]:
    """Every frame of a whole plan (tests, benches, offline checks)."""
    for s in segments:
        ev.add(s)
    out = []
    while (batch := ev.next_batch()) is not None:
        out.append(batch)
    return out


def tiny_plan(game_id: str, board: Board) -> list[PlanSegment]:
    """A made-up plan of 0.7 s that touches every code path: a run, a pick with its grab, a closing dance."""
    cell = board.cells[len(board.cells) // 2]
    x, _, z = board.world(cell)
    key = ParamKey(t=0.0, speed=0.0, throw=False, dance=0)
    return [
        PlanSegment(game_id=game_id, index=0, seq=0, primitive="run", state="RunForward", t0=0.0, duration=0.3,
                    params=[key, key.model_copy(update={"t": 0.05, "speed": 0.6})],
                    path=[PathPoint(t=0.0, x=x, z=z - 1.0, heading=0.0),
                          PathPoint(t=0.3, x=x, z=z - 0.4, heading=0.1)]),
        PlanSegment(game_id=game_id, index=1, seq=1, primitive="pick", state="MiningLoop", t0=0.3, duration=0.3,
                    params=[key.model_copy(update={"throw": True})],
                    events=[PlanEvent(t=0.15, kind="grab", peg=cell, cell=cell)]),
        PlanSegment(game_id=game_id, index=2, seq=1, primitive="dance", state="Dance", t0=0.6, duration=0.1,
                    params=[key.model_copy(update={"dance": 1})], last=True),
    ]


def warm_up(ev: Evaluator) -> int:
    """Play :func:`tiny_plan` so the compiled kernels load before a game waits on them.

    Numba loads (or compiles) a kernel on its first call, for each array layout; a
    service does it here at start rather than while its first game's frames are due.
    """
    return sum(len(b) for b in evaluate_plan(ev, tiny_plan(ev.game_id, ev.board)))
