"""Table I played per frame, with cross-fades: the animator's AnimationNodeStateMachine.

The states and transitions are data (``data/animator_states.json``, loaded by
``pegtwin.statemachine``, so planner and animator share one table).  Every frame the
current state takes the first transition whose condition holds on that
frame's planned parameters; a change starts a cross-fade of configurable length
from the old state's clip to the new one (quaternion slerp in the evaluator).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..statemachine import StateMachine, Value


@dataclass
class FadeTrack:
    """Per frame of a batch: the state, the state faded from, and the weight of the new one (1 = no fade)."""

    state: list[str]
    prev: list[str]
    weight: np.ndarray
    changes: list[tuple[int, str, str]]  # (frame offset in the batch, from, to)


class Playback:
    """The state machine's running state across batches of frames."""

    def __init__(self, machine: StateMachine, crossfade: float) -> None:
        if crossfade < 0:
            raise ValueError("crossfade must be 0 or more seconds")
        self.machine = machine
        self.crossfade = crossfade
        self.state = machine.initial
        self.prev = machine.initial
        self.fade_start = -1e9
        self._last_values: dict[str, Value] | None = None

    def advance(self, times: np.ndarray, values: list[dict[str, Value]]) -> FadeTrack:
        """Evaluate one transition per frame at ``times`` (plan seconds) on each frame's parameters."""
        states, prevs, changes = [], [], []
        weight = np.ones(len(times))
        for i, (t, vals) in enumerate(zip(times, values, strict=True)):
            # A state that did not change under the same values cannot change now: skip the table walk.
            if vals != self._last_values or self._last_values is None or self._changed_last:
                nxt = self.machine.step(self.state, vals)
                self._changed_last = nxt != self.state
                if self._changed_last:
                    changes.append((i, self.state, nxt))
                    self.prev, self.state, self.fade_start = self.state, nxt, float(t)
                self._last_values = vals
            states.append(self.state)
            prevs.append(self.prev)
            if self.crossfade > 0:
                weight[i] = min(1.0, (float(t) - self.fade_start) / self.crossfade)
        return FadeTrack(states, prevs, weight, changes)

    _changed_last: bool = True
