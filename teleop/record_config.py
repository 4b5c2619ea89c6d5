"""A recording's settings: `RecordConfig` (what determines the episodes, and the run-control options), the
error a recording stops with, and the source registry as the recorder loads it."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from teleop.hold import DEFAULT_HOLD_STEPS
from teleop.sources.base import available, flag_field

DEFAULT_ENV = "ShadowHandBlockRotateZ-v0"
# Source kwargs that only set how long a generated stream runs (the CLI sizes them to --episodes): they
# change no frame of it, so they are not recording settings and a resume may extend them.
STREAM_LENGTH = ("duration_s", "frames")
# Source kwargs that only say where a live stream comes from, where its copy goes or when it counts as
# dead: not recording settings either (a resumed live session saves to a new file, maybe from a new port).
RUN_ONLY = ("url", "save", "stall_s", "max_message_bytes")


@dataclass
class RecordConfig:
    """Everything a recording needs; the CLI fills it from its flags, tests build it directly."""

    source: str
    out_dir: str | os.PathLike
    source_kwargs: dict[str, Any] = field(default_factory=dict)
    env_id: str = DEFAULT_ENV
    episodes: int | None = 10  # attempted, in total over the session; None: all the stream holds
    seed: int = 0
    hold_steps: int = DEFAULT_HOLD_STEPS
    hand: str = "right"
    resume: bool = False
    episode_length: int | None = None  # None: the env's own limit (100 for the hand tasks)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    created: str | None = None  # the files' `created` stamp; None = now (set it for byte-equal files)
    progress: bool = True  # a line per episode on stderr
    keep: int | None = None  # stop once the session has kept this many (None: run all attempts)
    # The operator's side (`teleop.live`), run-control options too:
    display: str = "none"  # the live view: none, spawn, serve, rrd:PATH
    controls: str | None = None  # a file or FIFO of commands (next, redo, pause, resume, quit)
    keyboard: bool = False  # the terminal's keys (when stdin is a TTY)
    reset_s: float | None = None  # the countdown between attempts; None: 2 s for a live source, else 0

    def recording_settings(self) -> dict[str, Any]:
        """What determines the episodes' content (stored in every file, checked on resume); the
        run-control options (episode count, resume, output dir, progress, created) are not in it."""
        return {
            "source": self.source,
            "source_kwargs": {
                k: _jsonable(v) for k, v in sorted(self.source_kwargs.items()) if k not in STREAM_LENGTH + RUN_ONLY
            },
            "env_id": self.env_id,
            "env_kwargs": {k: _jsonable(v) for k, v in sorted(self.env_kwargs.items())},
            "seed": int(self.seed),
            "hold_steps": int(self.hold_steps),
            "hand": self.hand,
            "episode_length": self.episode_length,
        }


def _jsonable(v):
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    if isinstance(v, np.generic):
        return v.item()
    return v


def load_sources() -> list[str]:
    """Import every module of `teleop.sources` so each registers its sources; returns the names.
    A module whose optional dependency is missing is skipped (its source is then not offered)."""
    import importlib
    import pkgutil

    import teleop.sources as pkg
    from teleop.sources.base import available

    for mod in pkgutil.iter_modules(pkg.__path__):
        try:
            importlib.import_module(f"{pkg.__name__}.{mod.name}")
        except ImportError:
            continue
    return available()


def input_file(cfg: RecordConfig):
    """The source's input file, as given (None for a generated or live stream): the setting its Config
    marks as `--input`'s; a source without a Config (a test's) calls it `path`."""
    key = flag_field(cfg.source, "input") if cfg.source in available() else None
    return cfg.source_kwargs.get(key or "path")


def source_file(cfg: RecordConfig) -> str:
    """The input file as the episodes store it: relative to the session folder (`out_dir`), so a demo set
    moved together with its input still names it; "" for a stream without a file."""
    path = input_file(cfg)
    if not path:
        return ""
    try:
        return os.path.relpath(os.path.abspath(path), os.path.abspath(cfg.out_dir))
    except ValueError:  # another drive (Windows): no relative path exists
        return os.path.abspath(path)
