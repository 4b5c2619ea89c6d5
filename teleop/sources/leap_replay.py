"""`leap-replay`: a Leap recording file (leapjs-playback .json.lz/.json, or a WebSocket capture) as a source.

Open-loop and not paced: frames come as fast as they are read, with the recording's own timestamps; the
resampler (teleop.timing) puts them on control ticks.
"""

from __future__ import annotations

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
        self.recording: leap.LeapRecording | None = None
        self._i = 0
        self._hold = HandHold(config.hand)

    def open(self) -> None:
        if self.recording is None:
            rec = leap.load_recording(self.path)
            if self.hand not in rec.sides():
                seen = ", ".join(sorted(rec.sides()))
                raise SourceError(f"{self.path}: no {self.hand} hand in the recording (hands seen: {seen})")
            self.recording = rec
            self.stats.update(
                frames=0,
                missing_hand=0,
                nan_frames=0,
                fps=round(rec.fps, 2),
                format=rec.format_version if rec.kind == "playback" else "stream",
                duration_s=round((rec.frames[-1].timestamp_us - rec.frames[0].timestamp_us) / 1e6, 3),
            )
        super().open()

    def read(self, observation=None) -> HandFrame | None:
        if self.recording is None:
            self.open()
        if self._i >= len(self.recording.frames):
            return None
        raw = self.recording.frames[self._i]
        self._i += 1
        frame = self._hold(raw)
        self.stats["frames"] += 1
        self.stats["missing_hand"] = self._hold.missing
        if raw.raw is not None and _had_nan(raw):
            self.stats["nan_frames"] += 1
        return frame


def _had_nan(frame: HandFrame) -> bool:
    """The parser dropped a hand of this frame for NaN positions (its raw dict has more hands)."""
    return len(frame.raw.get("hands") or ()) > len(frame.hands)
