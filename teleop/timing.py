"""Resample a source's frames (its own clock: 13-120 fps, jittery, with gaps) onto control ticks.

The env runs at 25 Hz, so tick k is at t0 + k * 40 ms, t0 the first frame's timestamp. Two modes:
- `latest`: the newest frame with timestamp <= tick time (what a live teleoperator would see);
- `linear`: interpolate between the frames around the tick, except across a gap (> `gap_us`), where the
  last frame is held rather than inventing motion that never happened.
A frame exactly on a tick is returned as it is (the same object, bit for bit) in both modes, so a stream
already on the tick times (a joint-stream exported by the recorder) passes through unchanged.
Ticks continue while their time is <= the last frame's; then `next()` returns None.

Stats count what a reviewer of a demo wants to know: input rate, gaps (intervals > gap_us, and the ticks
that fell in them), jitter (std of the intervals, and intervals off the median by more than half of it),
frames never shown (several arrived within one tick), ticks that repeated a frame, out-of-order frames.
The interval statistics are kept as a histogram of the integer intervals (`IntervalStats`): exact, and
bounded in memory however long a recording runs.
"""

from __future__ import annotations

from enum import Enum
from typing import NamedTuple

import numpy as np

from shadowhand_env.physics import PhysicsConfig
from teleop.frames import Digit, Hand, HandFrame, JointFrame

# The env's control period, read from the physics (not restated), in the units each user needs.
CONTROL_PERIOD_S = PhysicsConfig().control_dt
CONTROL_PERIOD_US = round(CONTROL_PERIOD_S * 1e6)
CONTROL_PERIOD_NS = round(CONTROL_PERIOD_S * 1e9)
CONTROL_RATE_HZ = 1.0 / CONTROL_PERIOD_S
DEFAULT_GAP_US = 100_000


class Mode(str, Enum):
    LATEST = "latest"
    LINEAR = "linear"


class Tick(NamedTuple):
    index: int
    time_us: int
    frame: HandFrame | JointFrame
    fresh: bool  # a frame newer than the previous tick's
    in_gap: bool  # the tick fell inside an input gap (the last frame is held)


def tick_indices(timestamps_us, period_us: int = CONTROL_PERIOD_US, start_us: int | None = None):
    """Offline `latest` resampling: (tick_times (K,), frame index per tick (K,)), vectorised."""
    ts = np.asarray(timestamps_us, dtype=np.int64)
    if ts.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    t0 = int(ts[0]) if start_us is None else int(start_us)
    n = (int(ts[-1]) - t0) // period_us + 1 if ts[-1] >= t0 else 0
    times = t0 + period_us * np.arange(n, dtype=np.int64)
    idx = np.searchsorted(ts, times, side="right") - 1
    keep = idx >= 0
    return times[keep], idx[keep]


def _lerp(a: np.ndarray | None, b: np.ndarray | None, w: float):
    if a is None or b is None:
        return a
    return a + w * (b - a)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


def _lerp_hand(a: Hand, b: Hand, w: float) -> Hand:
    digits = tuple(
        Digit(type=da.type, joints=da.joints + w * (db.joints - da.joints), bases=da.bases)
        for da, db in zip(a.digits, b.digits, strict=False)
    )
    return Hand(
        side=a.side,
        palm_position=_lerp(a.palm_position, b.palm_position, w),
        palm_normal=_unit(_lerp(a.palm_normal, b.palm_normal, w)),
        direction=_unit(_lerp(a.direction, b.direction, w)),
        digits=digits,
        wrist=_lerp(a.wrist, b.wrist, w),
        elbow=_lerp(a.elbow, b.elbow, w),
        arm_basis=a.arm_basis,
        confidence=a.confidence,
        hand_id=a.hand_id,
    )


def interpolate(a, b, time_us: int):
    """The frame at `time_us` between frames a (at or before) and b (after), linearly."""
    if time_us == a.timestamp_us or b.timestamp_us == a.timestamp_us:
        return a
    w = (time_us - a.timestamp_us) / (b.timestamp_us - a.timestamp_us)
    if isinstance(a, JointFrame):
        return JointFrame(int(time_us), a.positions + w * (b.positions - a.positions), a.episode)
    hands = []
    for h in a.hands:
        hb = b.hand(h.side)
        hands.append(_lerp_hand(h, hb, w) if hb is not None else h)
    return HandFrame(timestamp_us=int(time_us), hands=tuple(hands), frame_id=a.frame_id)


class IntervalStats:
    """Frame intervals (integer us) as counts per value: the median, the std and the count off the median
    are exact while the stream has at most `max_bins` distinct intervals (a clocked stream has a handful, a
    live one a few hundred); beyond that, values are merged into bins twice as wide (a quantised estimate),
    so memory stays O(max_bins) instead of growing with every frame of a long recording."""

    def __init__(self, max_bins: int = 4096) -> None:
        self.counts: dict[int, int] = {}
        self.width = 1  # bin width in us; a bin's key is its lower edge
        self.max_bins = max_bins
        self.n, self.total = 0, 0

    def add(self, dt: int) -> None:
        key = dt - dt % self.width
        self.counts[key] = self.counts.get(key, 0) + 1
        self.n += 1
        self.total += dt
        if len(self.counts) > self.max_bins:
            self.width *= 2
            merged: dict[int, int] = {}
            for k, c in self.counts.items():
                k2 = k - k % self.width
                merged[k2] = merged.get(k2, 0) + c
            self.counts = merged

    def summary(self) -> tuple[float, int, float]:
        """(std, intervals off the median by more than half of it, input fps), as over the full list."""
        values = np.fromiter(self.counts, dtype=float, count=len(self.counts))
        weights = np.fromiter(self.counts.values(), dtype=float, count=len(self.counts))
        if self.width > 1:
            values = values + (self.width - 1) / 2  # a merged bin's centre
        order = np.argsort(values)
        values, weights = values[order], weights[order]
        cum = np.cumsum(weights)
        lo = values[np.searchsorted(cum, (self.n - 1) // 2 + 1)]  # np.median's two middle values
        hi = values[np.searchsorted(cum, self.n // 2 + 1)]
        med = (lo + hi) / 2
        mean = float(np.dot(values, weights) / self.n)
        std = float(np.sqrt(np.dot(weights, (values - mean) ** 2) / self.n))
        off = int(weights[np.abs(values - med) > 0.5 * med].sum())
        fps = round(self.n * 1e6 / self.total, 2) if self.total > 0 else 0.0
        return std, off, fps


class Resampler:
    """Pulls frames from a source and hands out one `Tick` per control period (`next()` / iteration).

    `next(observation)` passes the env observation on to the source's `read`, so closed-loop sources see
    the scene. The resampler reads at most one frame beyond the tick time (for a live source that is one
    frame of latency, ~10 ms at 100 fps).
    """

    def __init__(
        self,
        source,
        period_us: int = CONTROL_PERIOD_US,
        mode: Mode | str = Mode.LATEST,
        gap_us: int = DEFAULT_GAP_US,
        start_us: int | None = None,
    ):
        if period_us <= 0:
            raise ValueError("period_us must be positive")
        self.source, self.period_us, self.mode, self.gap_us = source, int(period_us), Mode(mode), int(gap_us)
        self._start = start_us
        self._t0: int | None = None
        self._k = 0
        self._prev = None  # newest frame at or before the current tick
        self._ahead = None  # first frame after it (read, not yet due)
        self._ended = False
        self._last_emitted = None
        self._prev_emitted = True
        self._intervals = IntervalStats()
        self.stats: dict = {
            "ticks": 0,
            "frames_in": 0,
            "frames_dropped": 0,
            "held_ticks": 0,
            "gaps": 0,
            "gap_ticks": 0,
            "max_gap_us": 0,
            "out_of_order": 0,
            "jitter_us": 0.0,
            "jittery_intervals": 0,
            "input_fps": 0.0,
        }

    def _pull(self, observation):
        while not self._ended:
            f = self.source.read(observation)
            if f is None:
                self._ended = True
                return None
            last = self._ahead or self._prev
            if last is not None and f.timestamp_us < last.timestamp_us:
                self.stats["out_of_order"] += 1
                continue
            self.stats["frames_in"] += 1
            if last is not None:
                dt = f.timestamp_us - last.timestamp_us
                self._intervals.add(int(dt))
                if dt > self.gap_us:
                    self.stats["gaps"] += 1
                    self.stats["max_gap_us"] = max(self.stats["max_gap_us"], dt)
            return f
        return None

    def next(self, observation=None) -> Tick | None:
        if self._prev is None:
            first = self._pull(observation)
            if first is None:
                return None
            self._prev, self._prev_emitted = first, False
            self._t0 = first.timestamp_us if self._start is None else int(self._start)
        t = self._t0 + self._k * self.period_us
        if t < self._prev.timestamp_us:  # start_us before the first frame: skip the ticks with nothing to show
            self._k += -(-(self._prev.timestamp_us - t) // self.period_us)
            t = self._t0 + self._k * self.period_us
        if self._ahead is None and not self._ended:
            self._ahead = self._pull(observation)
        while self._ahead is not None and self._ahead.timestamp_us <= t:
            if not self._prev_emitted:
                self.stats["frames_dropped"] += 1
            self._prev, self._prev_emitted = self._ahead, False
            self._ahead = self._pull(observation)
        if t > self._prev.timestamp_us and self._ahead is None:
            self._finish_stats()
            return None
        prev, ahead = self._prev, self._ahead
        in_gap = ahead is not None and ahead.timestamp_us - prev.timestamp_us > self.gap_us
        if self.mode is Mode.LINEAR and ahead is not None and not in_gap:
            frame = interpolate(prev, ahead, t)
        else:
            frame = prev
        fresh = not self._prev_emitted
        self._prev_emitted = True
        if not fresh:
            self.stats["held_ticks"] += 1
        self.stats["gap_ticks"] += bool(in_gap and t > prev.timestamp_us)
        self.stats["ticks"] += 1
        tick = Tick(self._k, int(t), frame, fresh, bool(in_gap and t > prev.timestamp_us))
        self._k += 1
        return tick

    def summary(self) -> dict:
        """The stats, with the interval statistics brought up to date."""
        self._finish_stats()
        return dict(self.stats)

    def _finish_stats(self) -> None:
        if self._intervals.n:
            std, off, fps = self._intervals.summary()
            self.stats["jitter_us"] = round(std, 1)
            self.stats["jittery_intervals"] = off
            self.stats["input_fps"] = fps

    def __iter__(self):
        while (tick := self.next()) is not None:
            yield tick
