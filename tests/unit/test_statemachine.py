"""Table I as data: the shipped file is the paper's table, evaluated as the animator does."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from pegtwin.contracts import ParamKey
from pegtwin.planner.library import LibraryError, load_library
from pegtwin.statemachine import StatesError, load_states, parse_states

TABLE_I = {
    ("Idle", "RunForward"), ("Idle", "MiningLoop"), ("Idle", "Dance"), ("RunForward", "Idle"),
    ("RunForward", "MiningLoop"), ("MiningLoop", "RunForward"), ("MiningLoop", "Idle"),
}


def raw() -> dict[str, Any]:
    path = Path(__file__).resolve().parents[2] / "services" / "pegtwin" / "data" / "animator_states.json"
    data: dict[str, Any] = json.loads(path.read_text())
    return data


def test_the_shipped_machine_is_table_i() -> None:
    m = load_states()
    assert m.edges == TABLE_I
    assert set(m.states) == {"Idle", "RunForward", "MiningLoop", "Dance"}
    assert (m.initial, m.final) == ("Idle", "Dance")
    assert [p.name for p in m.parameters] == ["Speed", "Throw", "Dance"]
    assert m.threshold("Idle", "RunForward", "Speed") == 0.4
    assert m.threshold("RunForward", "Idle", "Speed") == 0.2


@pytest.mark.parametrize(
    ("state", "speed", "throw", "dance", "expected"),
    [
        ("Idle", 0.41, False, 0, "RunForward"), ("Idle", 0.4, False, 0, "Idle"), ("Idle", 0.0, True, 0, "MiningLoop"),
        ("Idle", 0.0, False, 1, "Dance"), ("RunForward", 0.19, False, 0, "Idle"),
        ("RunForward", 0.3, False, 0, "RunForward"), ("RunForward", 1.0, True, 0, "MiningLoop"),
        ("MiningLoop", 0.0, False, 0, "Idle"), ("MiningLoop", 0.5, False, 0, "RunForward"),
        ("MiningLoop", 0.5, True, 0, "MiningLoop"), ("Dance", 0.0, False, 0, "Dance"),
        ("Dance", 1.0, True, 1, "Dance"),
    ],
)
def test_one_step_takes_the_first_transition_that_fires(state: str, speed: float, throw: bool, dance: int,
                                                        expected: str) -> None:
    m = load_states()
    values = m.values(ParamKey(t=0, speed=speed, throw=throw, dance=dance))
    assert m.step(state, values) == expected


def test_settle_follows_transitions_until_none_fires() -> None:
    m = load_states()
    # a carry starts standing: Throw drops, the animator leaves MiningLoop for Idle, then runs once Speed > 0.4
    assert m.settle("MiningLoop", {"Speed": 0.0, "Throw": False, "Dance": 0}) == ["MiningLoop", "Idle"]
    assert m.settle("MiningLoop", {"Speed": 0.9, "Throw": False, "Dance": 0}) == ["MiningLoop", "RunForward"]
    assert m.settle("RunForward", {"Speed": 0.0, "Throw": False, "Dance": 1}) == ["RunForward", "Idle", "Dance"]


def test_a_swapped_file_changes_the_machine(tmp_path: Path) -> None:
    data = raw()
    data["transitions"][0]["when"][0]["value"] = 0.6
    path = tmp_path / "states.json"
    path.write_text(json.dumps(data))
    m = load_states(str(path))
    assert m.threshold("Idle", "RunForward", "Speed") == 0.6
    assert m.step("Idle", {"Speed": 0.5, "Throw": False, "Dance": 0}) == "Idle"


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["transitions"].append({"from": "Idle", "to": "Fly", "when": []}), "names a state not in"),
        (lambda d: d["transitions"].append({"from": "Idle", "to": "Idle",
                                            "when": [{"param": "Speed", "op": ">", "value": 1}]}), "self-transition"),
        (lambda d: d["transitions"][0]["when"][0].update(param="Jump"), "unknown parameter 'Jump'"),
        (lambda d: d["transitions"][0]["when"][0].update(op="~"), "unknown operator"),
        (lambda d: d["transitions"][1]["when"][0].update(value=1), "is a bool"),
        (lambda d: d["transitions"][0].update(when=[]), "has no condition"),
        (lambda d: d.pop("initial"), "lacks 'initial'"),
        (lambda d: d.update(final="Sleep"), "final state 'Sleep'"),
        (lambda d: d["parameters"]["Speed"].update(field="velocity"), "not a ParamKey field"),
    ],
)
def test_a_broken_file_is_refused_with_the_reason(edit: Any, message: str) -> None:
    data = raw()
    edit(data)
    with pytest.raises(StatesError, match=message):
        parse_states(data)


@pytest.mark.parametrize(("load", "error"), [(load_states, StatesError), (load_library, LibraryError)])
def test_unreadable_data_files_name_the_problem(tmp_path: Path, load: Any, error: type[Exception]) -> None:
    with pytest.raises(error, match="cannot read"):
        load(str(tmp_path / "missing.json"))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(error, match="not JSON"):
        load(str(bad))
    bad.write_text("[1, 2]")
    with pytest.raises(error, match="JSON object"):
        load(str(bad))
