"""The planner: each game's moves as timed motion primitives an animator can play.

Pure core: :mod:`.library` (primitives as data), :mod:`.states` (Table I as data),
:mod:`.paths` (collision-free smooth timed paths), :mod:`.plan` (moves to segments),
:mod:`.games` (order, duplicates, game ends) and :mod:`.checker`; :mod:`.service` wires it to the bus.
"""

from .checker import check_plan
from .library import Library, LibraryError, load_library
from .plan import GamePlanner, IllegalMove, plan_game
from .states import StateMachine, StatesError, load_states

__all__ = [
    "GamePlanner", "IllegalMove", "Library", "LibraryError", "StateMachine", "StatesError", "check_plan",
    "load_library", "load_states", "plan_game",
]
