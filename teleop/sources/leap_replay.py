"""`leap-replay`: a Leap recording file (leapjs-playback .json.lz/.json, or a WebSocket capture) as a source.

Open-loop and not paced: frames come as fast as they are read, with the recording's own timestamps; the
resampler (teleop.timing) puts them on control ticks.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from teleop import leap
from teleop.frames import HandFrame
from teleop.sources.base import Source, SourceError, register
from teleop.sources.hands import HandHold, check_side


@dataclass(frozen=True)
class LeapReplayConfig:
    path: str = field(metadata={"flag": "input"})  # the recording
    hand: str = "right"  # "right" | "left": the side that drives the Shadow hand


@register
class LeapReplay(Source):
    """Settings: `LeapReplayConfig`.

    stats: frames, missing_hand (frames without that hand: its last pose held), nan_frames (frames where a
    hand had NaN positions and was dropped), fps (from the frames' timestamps), format, duration_s.
    """

    name = "leap-replay"
    Config = LeapReplayConfig

    def __init__(self, config: LeapReplayConfig):
        super().__init__()
        self.path = Path(config.path)
        self.hand = check_side(config.hand)
        self._frames: Iterator[tuple[HandFrame, int]] | None = None
        self._hold = HandHold(config.hand)

    def open(self) -> None:
        if self._frames is None:
            if leap.is_stream_file(self.path):  # a capture can run for hours: checked, then read a line at a time
                info = leap.check_stream(self.path)
                sides, fps, fmt = info.sides, info.fps, "stream"
                first_us, last_us = info.first_us, info.last_us
                frames = leap.stream_frames(self.path)
            else:
                rec = leap.load_recording(self.path)  # a playback file: small, and it is one document
                sides, fps = rec.sides(), rec.fps
                fmt = rec.format_version if rec.kind == "playback" else "stream"
                first_us, last_us = rec.frames[0].timestamp_us, rec.frames[-1].timestamp_us
                frames = zip(rec.frames, rec.dropped, strict=True)
            if self.hand not in sides:
                seen = ", ".join(sorted(sides))
                raise SourceError(f"{self.path}: no {self.hand} hand in the recording (hands seen: {seen})")
            self._frames = iter(frames)
            self.stats.update(frames=0, missing_hand=0, nan_frames=0, fps=round(fps, 2), format=fmt,
                              duration_s=round((last_us - first_us) / 1e6, 3))  # fmt: skip
        super().open()

    def read(self, observation=None) -> HandFrame | None:
        if self._frames is None:
            self.open()
        item = next(self._frames, None)
        if item is None:
            return None
        raw, dropped = item
        frame = self._hold(raw)
        self.stats["frames"] += 1
        self.stats["missing_hand"] = self._hold.missing
        self.stats["nan_frames"] += dropped > 0
        return frame

    def close(self) -> None:
        close = getattr(self._frames, "close", None)
        if close is not None:  # a capture read line by line: its file
            close()
        super().close()
