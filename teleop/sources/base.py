"""The source registry and the lifecycle every hand source shares.

A source is opened, read until `read()` returns None (the stream ended), and closed; it is a context
manager. `read(observation)` returns the next frame in the source's own time: a `HandFrame` (goes through
the retargeter) or a `JointFrame` (already Shadow joint targets). Closed-loop sources (a synthetic
teleoperator) look at the env observation passed to `read`; open-loop ones ignore it.

Each registered source declares its settings as a frozen dataclass (`Source.Config`) and is built from it;
a field's `metadata["flag"]` names the `sagail record` flag that sets it (`input`, `generator`, `url`), so
the command line builds a source from the dataclass without guessing constructor parameters.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar

from teleop.errors import SourceError
from teleop.frames import HandFrame, JointFrame

_REGISTRY: dict[str, type[Source]] = {}


class Source(ABC):
    name: ClassVar[str] = ""
    produces: ClassVar[str] = "hand"  # "hand" (HandFrame) or "joints" (JointFrame)
    closed_loop: ClassVar[bool] = False
    realtime: ClassVar[bool] = False  # paced by a wall clock (live sources)
    Config: ClassVar[type | None] = None  # the dataclass of its settings; the constructor takes one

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
    """Class decorator: make a source available under `cls.name`. A built-in one declares its `Config`
    (tests/test_sources.py checks each); one without takes its settings as keywords."""
    if not cls.name:
        raise TypeError(f"{cls.__name__} needs a name")
    if cls.Config is not None and not dataclasses.is_dataclass(cls.Config):
        raise TypeError(f"{cls.__name__}.Config must be a dataclass")
    _REGISTRY[cls.name] = cls
    return cls


def available() -> list[str]:
    return sorted(_REGISTRY)


def sources() -> Mapping[str, type[Source]]:
    """The registry, read-only: name -> source class."""
    return MappingProxyType(_REGISTRY)


def source_class(name: str) -> type[Source]:
    if name not in _REGISTRY:
        raise SourceError(f"unknown source {name!r}; available: {', '.join(available())}")
    return _REGISTRY[name]


def flag_field(name: str, flag: str) -> str | None:
    """The name of the setting of source `name` that a record flag (`input`, `generator`, `url`) sets, if any
    (the recorder asks for `input`: the file that goes into every episode's `source_file`)."""
    config = source_class(name).Config
    fields = dataclasses.fields(config) if config is not None else ()
    return next((f.name for f in fields if f.metadata.get("flag") == flag), None)


def make_source(name: str, **settings) -> Source:
    """The source `name` built from its Config(**settings), or given them as keywords where it has none."""
    cls = source_class(name)
    if cls.Config is None:
        return cls(**settings)
    try:
        config = cls.Config(**settings)
    except TypeError as exc:  # a setting the source does not have, or one it needs missing
        raise SourceError(f"source {name!r}: {exc}") from None
    return cls(config)
