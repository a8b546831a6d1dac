"""The avatar's skeleton as data: ``data/skeleton.json`` (or a file a user swaps in) to a contract Skeleton.

The file names parents by joint name, which reads better than indices; the IK
chains (shoulder-elbow-hand, hip-knee-ankle) travel beside the skeleton because
only the animator needs them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..contracts.scene import Joint, Skeleton
from ..kinematics import Rig

CHAINS = ("arm_r", "arm_l", "leg_r", "leg_l")


@dataclass(frozen=True)
class Chain:
    """Three joints of a two-bone limb: root (shoulder or hip), middle (elbow or knee), end (hand or ankle)."""

    root: int
    mid: int
    end: int


@dataclass(frozen=True)
class SkeletonData:
    skeleton: Skeleton
    rig: Rig
    chains: dict[str, Chain]

    @property
    def rest_pelvis_height(self) -> float:
        """Pelvis height over the soles in the rest pose: the root joint's offset."""
        return float(self.skeleton.joints[0].offset[1])


def parse_skeleton(data: dict[str, Any]) -> SkeletonData:
    """Validate a skeleton file's content; raises ValueError naming what is wrong."""
    try:
        raw = data["joints"]
        names = [str(j["name"]) for j in raw]
        index = {n: i for i, n in enumerate(names)}
        if len(index) != len(names):
            raise ValueError("a joint name is used twice")
        joints = []
        for i, j in enumerate(raw):
            parent = j.get("parent")
            if parent is None:
                p = -1
            elif parent in index:
                p = index[parent]
            else:
                raise ValueError(f"joint {names[i]!r} names unknown parent {parent!r}")
            if (p == -1) != (i == 0):
                raise ValueError("exactly the first joint must be the root (parent null)")
            joints.append(Joint(name=names[i], parent=p, offset=tuple(float(v) for v in j["offset"])))
        skeleton = Skeleton(
            name=str(data["name"]), joints=joints, hands=list(data["hands"]), feet=list(data["feet"]),
            foot_clearance=float(data.get("foot_clearance", 0.0)),
        )
        for n in [*skeleton.hands, *skeleton.feet]:
            if n not in index:
                raise ValueError(f"hand or foot {n!r} is not a joint")
        chains: dict[str, Chain] = {}
        for c in CHAINS:
            a, b, e = (index[n] for n in data["chains"][c])
            if not (skeleton.joints[e].parent == b and skeleton.joints[b].parent == a):
                raise ValueError(f"chain {c!r} is not three joints in a parent line")
            chains[c] = Chain(a, b, e)
        rig = Rig(skeleton)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"skeleton file lacks or mistypes {exc}") from None
    except ValidationError as exc:
        raise ValueError(f"skeleton file is invalid: {exc.errors()[0]['msg']}") from None
    return SkeletonData(skeleton, rig, chains)


def read_data(name: str, path: str | Path | None) -> Any:
    """JSON of a shipped data file (``pegtwin/data/<name>``) or of a user's file; ValueError says why not."""
    where = name if path is None else str(path)
    try:
        text = (resources.files("pegtwin") / "data" / name).read_text() if path is None else Path(path).read_text()
        return json.loads(text)
    except OSError as exc:
        raise ValueError(f"cannot read {where}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where} is not JSON: {exc}") from None


def load_skeleton(path: str | Path | None = None) -> SkeletonData:
    """The shipped skeleton, or one from ``path``."""
    data = read_data("skeleton.json", path)
    if not isinstance(data, dict):
        raise ValueError("a skeleton file holds a JSON object")
    return parse_skeleton(data)
