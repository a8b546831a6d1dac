"""Every message type by its ``type`` string."""

from __future__ import annotations

from . import census, follow, frame, game, metrics, plan, pose, recovery, scene, service
from .base import Message

MODELS: dict[str, type[Message]] = {
    m.TYPE: m
    for mod in (game, follow, service, scene, plan, pose, frame, recovery, census, metrics)
    for m in vars(mod).values()
    if isinstance(m, type) and issubclass(m, Message) and m is not Message and m.TYPE
}


def model_for(type_name: str) -> type[Message] | None:
    return MODELS.get(type_name)
