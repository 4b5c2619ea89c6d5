"""The source registry and the lifecycle every hand source shares.

A source is opened, read until `read()` returns None (the stream ended), and closed; it is a context
manager. `read(observation)` returns the next frame in the source's own time: a `HandFrame` (goes through
the retargeter) or a `JointFrame` (already Shadow joint targets). Closed-loop sources (a synthetic
teleoperator) look at the env observation passed to `read`; open-loop ones ignore it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

from teleop.errors import SourceError
from teleop.frames import HandFrame, JointFrame

_REGISTRY: dict[str, type[Source]] = {}


class Source(ABC):
    name: ClassVar[str] = ""
    produces: ClassVar[str] = "hand"  # "hand" (HandFrame) or "joints" (JointFrame)
    closed_loop: ClassVar[bool] = False
    realtime: ClassVar[bool] = False  # paced by a wall clock (live sources)

    def __init__(self) -> None:
        self.stats: dict[str, Any] = {"frames": 0}
        self._opened = False

    def open(self) -> None:
        self._opened = True

    @abstractmethod
    def read(self, observation=None) -> HandFrame | JointFrame | None:
        """Next frame, or None when the stream has ended."""

    def close(self) -> None:
        self._opened = False

    def episodes(self) -> list[dict] | None:
        """Episode boundaries and goals carried by the stream itself (seed, initial_quat, goal_quat, ...),
        or None when the recorder should cut the stream into 100-step episodes with seeded goals."""
        return None

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def register(cls: type[Source]) -> type[Source]:
    """Class decorator: make a source available under `cls.name`."""
    if not cls.name:
        raise TypeError(f"{cls.__name__} needs a name")
    _REGISTRY[cls.name] = cls
    return cls


def available() -> list[str]:
    return sorted(_REGISTRY)


def make_source(name: str, **kwargs) -> Source:
    if name not in _REGISTRY:
        raise SourceError(f"unknown source {name!r}; available: {', '.join(available())}")
    return _REGISTRY[name](**kwargs)
