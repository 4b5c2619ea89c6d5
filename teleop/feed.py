"""The tick feed: a source's frames converted to joint targets (HandFrames through the retargeter, at
the device's rate) and resampled onto control ticks, one episode at a time."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shadowhand_env.joints import JOINT_NAMES, N_JOINTS
from teleop.errors import RecordError
from teleop.frames import HandFrame, JointFrame
from teleop.retarget import Retargeter
from teleop.sources.base import Source
from teleop.timing import Mode, Resampler


@dataclass(frozen=True)
class _Targets(JointFrame):
    """A frame converted to joint targets, carrying the frame it came from (for /source_frame)."""

    source_frame: Any = field(default=None, compare=False, repr=False)


class _Converter:
    """Reads the source and converts every frame as it arrives: HandFrames go through the per-frame
    retargeter here, before resampling, so its low-pass filter runs at the device's rate exactly as
    `sagail retarget` runs it over a whole file; bad targets (NaN, wrong shape) stop the recording."""

    def __init__(self, source: Source, retarget_fn) -> None:
        self.source, self.retarget_fn, self.frames = source, retarget_fn, 0

    def read(self, observation=None) -> _Targets | None:
        frame = self.source.read(observation)
        if frame is None:
            return None
        q = _joint_targets(frame, self.retarget_fn, self.frames)
        self.frames += 1
        return _Targets(int(frame.timestamp_us), q, getattr(frame, "episode", None), source_frame=frame)


class _EpisodeView:
    """The frames of one episode of a stream that carries its own (JointFrame.episode): ends where the
    next episode's first frame arrives, which is kept back for that episode."""

    def __init__(self, feed: TickFeed, episode: int) -> None:
        self.feed, self.episode = feed, episode

    def read(self, observation=None):
        f = self.feed.take(observation)
        if f is not None and f.episode != self.episode:
            self.feed.hold_back(f)
            return None
        return f


class TickFeed:
    """A source as joint targets on control ticks: `teleop.timing.Resampler` in `latest` mode (the
    newest frame at or before each tick; a frame on a tick passes unchanged, so an exported joint
    stream replays bit-exactly) over the converted frames.

    A stream cut into consecutive episodes runs on one clock (tick k at t0 + k * period for the whole
    stream); a stream with its own episodes gets one clock per episode, from its first frame.
    Closed-loop sources get the observation with every read. The resampler reads one frame ahead (to
    know that a frame is the latest at its tick), so a closed-loop frame for tick k is made from the
    observation of tick k-1: one control period (40 ms) of latency, deterministic, which the synthetic
    teleoperator counts as part of its reaction lag.
    """

    def __init__(self, source: Source, period_us: int, retarget_fn=None) -> None:
        self.period_us = int(period_us)
        self._conv = _Converter(source, retarget_fn)
        self._pending: _Targets | None = None
        self._resampler = None
        self._continuous = None
        self._stats: list[dict] = []
        self.frames_skipped = 0

    def take(self, observation):
        """The next converted frame: the one held back, else a new one from the source."""
        if self._pending is not None:
            f, self._pending = self._pending, None
            return f
        return self._conv.read(observation)

    def hold_back(self, frame: _Targets) -> None:
        """Keep `frame` for the next `take` (the first frame of the next episode)."""
        self._pending = frame

    def begin_episode(self, observation, episode: int | None = None) -> bool:
        """Get ready for the next episode; False when the stream has nothing left for it. With an
        `episode` id, frames of other episodes before it are skipped (a resumed session)."""
        if episode is None:
            if self._continuous is None:
                self._continuous = Resampler(self, self.period_us, Mode.LATEST)
            self._resampler = self._continuous
            return True
        while True:
            f = self.take(observation)
            if f is None:
                return False
            if f.episode == episode:
                self._pending = f
                break
            self.frames_skipped += 1
        if self._resampler is not None and self._resampler is not self._continuous:
            self._stats.append(self._resampler.summary())
        self._resampler = Resampler(_EpisodeView(self, episode), self.period_us, Mode.LATEST)
        return True

    def read(self, observation=None):  # the continuous clock reads the converted stream directly
        return self.take(observation)

    def next(self, observation) -> tuple[Any, np.ndarray] | None:
        """(source frame, joint targets) at the next tick, or None when the stream (or its episode)
        has ended: an episode is not padded with a frozen pose past the end of its frames."""
        tick = self._resampler.next(observation)
        if tick is None:
            return None
        return tick.frame.source_frame, tick.frame.positions

    @property
    def stats(self) -> dict:
        """The resampler's counters (input rate, gaps, jitter, dropped and held frames), over the run."""
        parts = self._stats + ([self._resampler.summary()] if self._resampler is not None else [])
        if self._continuous is not None and self._continuous is not self._resampler:
            parts.append(self._continuous.summary())
        out: dict[str, Any] = {"frames_converted": self._conv.frames, "frames_skipped": self.frames_skipped}
        for part in parts:
            for key, value in part.items():
                if key == "max_gap_us":
                    out[key] = max(out.get(key, 0), value)
                elif isinstance(value, float):
                    out.setdefault(key + "_per_episode", []).append(value)
                else:
                    out[key] = out.get(key, 0) + value
        for key in [k for k in out if k.endswith("_per_episode")]:
            values = out.pop(key)
            out[key[: -len("_per_episode")]] = round(float(np.mean(values)), 2)
        return out


def make_retargeter(hand: str):
    """The per-frame HandFrame -> 24 joint targets path of teleop.retarget (filter state inside)."""
    return Retargeter(side=hand)


def _joint_targets(frame, retarget_fn, index: int) -> np.ndarray:
    if isinstance(frame, JointFrame):
        q = np.asarray(frame.positions, dtype=np.float64)
    elif isinstance(frame, HandFrame):
        if retarget_fn is None:
            raise RecordError(f"frame {index}: a HandFrame from a source that declared joint frames")
        q = np.asarray(retarget_fn(frame), dtype=np.float64)
    else:
        raise RecordError(f"frame {index}: a {type(frame).__name__}, not a HandFrame or JointFrame")
    if q.shape != (N_JOINTS,):
        raise RecordError(f"frame {index}: {q.shape} joint targets, expected ({N_JOINTS},)")
    if not np.all(np.isfinite(q)):
        bad = JOINT_NAMES[int(np.flatnonzero(~np.isfinite(q))[0])]
        raise RecordError(f"frame {index} (t={frame.timestamp_us} us): non-finite joint target {bad}")
    return q
