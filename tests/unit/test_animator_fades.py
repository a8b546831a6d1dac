"""Cross-fades as data: a length per transition, an eased weight, and an interrupted fade that goes on from the
blend as it stood rather than jumping to the state it was leaving."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pegtwin.animator.clips import load_clips
from pegtwin.animator.playback import Playback
from pegtwin.animator.skeleton import load_skeleton
from pegtwin.statemachine import load_states

RUN = {"Speed": 0.5, "Throw": False, "Dance": 0}
STOP = {"Speed": 0.1, "Throw": False, "Dance": 0}
DANCE = {"Speed": 0.0, "Throw": False, "Dance": 1}


def test_a_transition_may_fade_for_its_own_length_on_an_eased_curve() -> None:
    pb = Playback(load_states(), crossfade=0.2, fades={("Idle", "Dance"): 0.8}, curve="smoothstep")
    times = np.arange(11) / 10.0
    track = pb.advance(times, [DANCE] * 11)
    assert track.changes == [(0, "Idle", "Dance")]
    u = np.clip(times / 0.8, 0, 1)
    np.testing.assert_allclose(track.weight, u * u * (3 - 2 * u))
    assert track.weight[8] == 1.0 and 0 < track.weight[1] < 0.1 / 0.8  # eased: slow at the start


def test_an_interrupted_fade_goes_on_from_the_blend_as_it_stood() -> None:
    pb = Playback(load_states(), crossfade=0.4)
    times = np.arange(8) / 10.0
    # Idle -> RunForward at 0.0, interrupted at 0.2 (weight 0.5) by RunForward -> Idle
    track = pb.advance(times, [RUN, RUN, STOP, STOP, STOP, STOP, STOP, STOP])
    assert [c[1:] for c in track.changes] == [("Idle", "RunForward"), ("RunForward", "Idle")]
    assert track.state[2] == "Idle" and track.prev[2] == "RunForward" and track.base is not None
    assert track.base[2] == "Idle" and track.base_weight is not None
    np.testing.assert_allclose(track.base_weight[2:], 0.5)  # the old blend's weight, frozen
    np.testing.assert_allclose(track.weight[2:], [0.0, 0.25, 0.5, 0.75, 1.0, 1.0])
    # an uninterrupted fade has nothing nested
    assert track.base_weight[1] == 1.0


def test_bad_fades_are_refused_with_the_reason(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="fade curve"):
        Playback(load_states(), 0.2, curve="bounce")
    with pytest.raises(ValueError, match="0 or more"):
        Playback(load_states(), 0.2, fades={("Idle", "Dance"): -1.0})
    shipped = json.loads((Path(load_clips.__code__.co_filename).parents[1] / "data" / "clips.json").read_text())
    shipped["crossfades"] = {"Idle->Moonwalk": 0.5}
    bad = tmp_path / "clips.json"
    bad.write_text(json.dumps(shipped))
    with pytest.raises(ValueError, match="Idle->Moonwalk"):
        load_clips(load_skeleton(), bad)


def test_the_shipped_clips_give_the_dance_a_long_eased_fade() -> None:
    clips = load_clips(load_skeleton())
    assert clips.fade_curve == "smoothstep"
    assert clips.fades[("Idle", "Dance")] > clips.crossfade
