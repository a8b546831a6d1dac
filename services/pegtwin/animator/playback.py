"""Table I played per frame, with cross-fades: the animator's AnimationNodeStateMachine.

The states and transitions are data (``data/animator_states.json``, loaded by
``pegtwin.statemachine``, so planner and animator share one table).  Every frame the
current state takes the first transition whose condition holds on that
frame's planned parameters; a change starts a cross-fade from the old state's
clip to the new one (quaternion slerp in the evaluator).  Each transition may
have its own fade length and the weight may follow an eased curve (both data,
``data/clips.json``), so a large change of pose (arms raised for the dance)
takes long enough that no joint jumps.  A change that interrupts a fade keeps
the pose being faded from: the interrupted blend goes on with its weight
frozen, and the new fade starts from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..statemachine import StateMachine, Value

__all__ = ["FADE_CURVES", "FadeTrack", "Playback", "StateMachine"]

FADE_CURVES = ("linear", "smoothstep")


@dataclass
class FadeTrack:
    """Per frame of a batch: the state, the state faded from, and the weight of the new one (1 = no fade).

    ``prev`` may itself be a frozen blend: ``base`` faded toward ``prev`` by ``base_weight`` (1 = plain ``prev``).
    """

    state: list[str]
    prev: list[str]
    weight: np.ndarray
    changes: list[tuple[int, str, str]]  # (frame offset in the batch, from, to)
    base: list[str] | None = None
    base_weight: np.ndarray | None = None


class Playback:
    """The state machine's running state across batches of frames."""

    def __init__(self, machine: StateMachine, crossfade: float, fades: Mapping[tuple[str, str], float] | None = None,
                 curve: str = "linear") -> None:
        if crossfade < 0 or any(v < 0 for v in (fades or {}).values()):
            raise ValueError("crossfade must be 0 or more seconds")
        if curve not in FADE_CURVES:
            raise ValueError(f"fade curve {curve!r} is not one of {', '.join(FADE_CURVES)}")
        self.machine = machine
        self.crossfade = crossfade
        self.fades = dict(fades or {})
        self.curve = curve
        self.state = machine.initial
        self.prev = machine.initial
        self.base = machine.initial
        self.base_weight = 1.0
        self.fade_start = -1e9
        self.fade_len = crossfade
        self._last_values: dict[str, Value] | None = None

    def fade_of(self, src: str, dst: str) -> float:
        return self.fades.get((src, dst), self.crossfade)

    def _weight(self, t: float) -> float:
        if self.fade_len <= 0:
            return 1.0
        u = min(1.0, max(0.0, (t - self.fade_start) / self.fade_len))
        return u * u * (3.0 - 2.0 * u) if self.curve == "smoothstep" else u

    def advance(self, times: np.ndarray, values: list[dict[str, Value]]) -> FadeTrack:
        """Evaluate one transition per frame at ``times`` (plan seconds) on each frame's parameters."""
        states, prevs, bases, changes = [], [], [], []
        weight = np.ones(len(times))
        base_weight = np.ones(len(times))
        for i, (t, vals) in enumerate(zip(times, values, strict=True)):
            # A state that did not change under the same values cannot change now: skip the table walk.
            if vals != self._last_values or self._last_values is None or self._changed_last:
                nxt = self.machine.step(self.state, vals)
                self._changed_last = nxt != self.state
                if self._changed_last:
                    changes.append((i, self.state, nxt))
                    w_now = self._weight(float(t))
                    if w_now < 1.0:  # interrupted: fade from the blend as it stands
                        self.base, self.base_weight = self.prev, w_now
                    else:
                        self.base, self.base_weight = self.state, 1.0
                    self.fade_len = self.fade_of(self.state, nxt)
                    self.prev, self.state, self.fade_start = self.state, nxt, float(t)
                self._last_values = vals
            states.append(self.state)
            prevs.append(self.prev)
            bases.append(self.base)
            weight[i] = self._weight(float(t))
            base_weight[i] = self.base_weight
        return FadeTrack(states, prevs, weight, changes, bases, base_weight)

    _changed_last: bool = True
