"""The Foxglove layout for one game: the 3D panel on its scene, a plot of pegs left, and the move log.

Built with foxglove-sdk's typed layout classes.  Foxglove panels name topics exactly, so a layout is made
for one game id: ``deploy/foxglove/layout.json`` is the one for :data:`EXAMPLE_GAME`, and
``pegtwin record --layout FILE`` writes the one for the game it records.
"""

from __future__ import annotations

import json

import foxglove.layouts as fl

from .twin import WORLD, board_frame, topic

EXAMPLE_GAME = "demo"


def layout_for(game_id: str) -> fl.Layout:
    three_d = fl.ThreeDeePanel(title="pegtwin 3D", config=fl.ThreeDeeConfig(
        follow_tf=board_frame(game_id), fixed_frame=WORLD,
        topics={topic(game_id, "scene"): fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    plot = fl.PlotPanel(title="pegs left", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{topic(game_id, 'score')}.pegs_left", label="pegs left")],
        min_y_value=0, show_legend=True))
    moves = fl.LogPanel(title="moves", config=fl.LogConfig(topic_to_render=topic(game_id, "log"), min_log_level=2))
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=three_d),
        fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=plot), fl.SplitItem(proportion=1, content=moves)])),
    ]))


def layout_json(game_id: str) -> str:
    """The layout as the text of a Foxglove layout file (stable key order, so a checked-in copy can be compared)."""
    return json.dumps(json.loads(layout_for(game_id).to_json()), indent=2, sort_keys=True) + "\n"
