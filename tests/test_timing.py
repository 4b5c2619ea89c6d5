"""Resampling onto 25 Hz control ticks: exactness on tick-aligned streams, jitter, gaps, interpolation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shadowhand_env.joints import JOINT_HIGH, JOINT_LOW, N_JOINTS
from teleop.frames import JointFrame
from teleop.joint_stream import write_joint_stream
from teleop.leap import load_recording
from teleop.sources import make_source
from teleop.sources.base import Source
from teleop.timing import Resampler, interpolate, tick_indices

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "leap"


class ListSource(Source):
    """Frames from a list; records the observations it was handed."""

    name = "list"
    produces = "joints"

    def __init__(self, frames):
        super().__init__()
        self.frames, self.i, self.seen = list(frames), 0, []

    def read(self, observation=None):
        self.seen.append(observation)
        if self.i >= len(self.frames):
            return None
        self.i += 1
        return self.frames[self.i - 1]


def jframes(ts, rng=None):
    rng = rng or np.random.default_rng(0)
    return [JointFrame(int(t), rng.uniform(JOINT_LOW, JOINT_HIGH)) for t in ts]


@pytest.mark.parametrize("mode", ["latest", "linear"])
def test_tick_aligned_joint_stream_passes_through_bit_for_bit(tmp_path, mode):
    frames = jframes(40_000 * np.arange(50))
    p = write_joint_stream(tmp_path / "aligned.csv", frames)
    with make_source("joints", path=p) as src:
        ticks = list(Resampler(src, mode=mode))
    assert [t.index for t in ticks] == list(range(50))
    for k, t in enumerate(ticks):
        assert t.time_us == 40_000 * k and t.frame.timestamp_us == 40_000 * k and t.fresh
        assert t.frame.positions.tobytes() == frames[k].positions.tobytes()
    ticks = list(Resampler(ListSource(frames), mode=mode))
    assert all(t.frame is frames[k] for k, t in enumerate(ticks))  # the same objects


@pytest.mark.parametrize("fps", [13, 25, 57, 120])
def test_latest_frame_on_jittery_streams(fps):
    rng = np.random.default_rng(fps)
    dt = 1e6 / fps
    ts = np.cumsum(np.r_[0, rng.uniform(0.6 * dt, 1.4 * dt, 200)]).astype(np.int64) + 123_456
    frames = jframes(ts, rng)
    r = Resampler(ListSource(frames))
    ticks = list(r)
    times, idx = tick_indices(ts)
    assert [t.time_us for t in ticks] == times.tolist()
    assert [t.frame is frames[i] for t, i in zip(ticks, idx, strict=True)] == [True] * len(idx)
    assert len(ticks) == (ts[-1] - ts[0]) // 40_000 + 1
    s = r.summary()
    assert s["ticks"] == len(ticks) and s["frames_in"] == len(frames)
    assert abs(s["input_fps"] - fps) / fps < 0.1 and s["jitter_us"] > 0
    if fps > 25:
        assert s["frames_dropped"] > 0 and s["held_ticks"] == 0
    if fps < 25:
        assert s["held_ticks"] > 0 and s["frames_dropped"] == 0


def test_gaps_are_counted_and_held_not_interpolated():
    ts = np.r_[np.arange(0, 200_001, 10_000), np.arange(700_000, 800_001, 10_000)]  # a 0.5 s gap
    frames = jframes(ts)
    r = Resampler(ListSource(frames), mode="linear", gap_us=100_000)
    ticks = list(r)
    s = r.summary()
    assert s["gaps"] == 1 and s["max_gap_us"] == 500_000
    in_gap = [t for t in ticks if t.in_gap]
    assert len(in_gap) == s["gap_ticks"] == 12  # ticks at 240 .. 680 ms
    assert all(t.frame is frames[20] for t in in_gap)
    assert not ticks[0].in_gap and ticks[-1].time_us == 800_000


def test_linear_interpolation_is_exact_on_a_ramp():
    ts = np.array([0, 33_000, 70_000, 95_000, 130_000, 171_000])
    frames = [JointFrame(int(t), np.full(N_JOINTS, t * 1e-6)) for t in ts]
    ticks = list(Resampler(ListSource(frames), mode="linear"))
    for t in ticks:
        np.testing.assert_allclose(t.frame.positions, t.time_us * 1e-6, rtol=0, atol=1e-15)
        assert t.frame.timestamp_us == t.time_us


def test_hand_frames_interpolate_halfway():
    rec = load_recording(FIXTURES / "grasp-0.1.json.lz")
    a, b = rec.frames[10], rec.frames[11]
    mid = interpolate(a, b, (a.timestamp_us + b.timestamp_us) // 2)
    ja, jb, jm = (f.hands[0].digits[1].joints[1:] for f in (a, b, mid))
    w = ((a.timestamp_us + b.timestamp_us) // 2 - a.timestamp_us) / (b.timestamp_us - a.timestamp_us)
    np.testing.assert_allclose(jm, ja + w * (jb - ja))
    assert np.linalg.norm(mid.hands[0].palm_normal) == pytest.approx(1.0)


def test_observation_reaches_a_closed_loop_source():
    src = ListSource(jframes(np.arange(0, 400_001, 20_000)))
    r = Resampler(src)
    obs = {"observation": np.zeros(61)}
    assert r.next(obs) is not None
    assert src.seen and all(o is obs for o in src.seen)


def test_start_time_before_the_stream_and_empty_source():
    frames = jframes(np.arange(100_000, 300_001, 10_000))
    ticks = list(Resampler(ListSource(frames), start_us=0))
    assert ticks[0].time_us == 120_000 and ticks[0].index == 3
    assert Resampler(ListSource([])).next() is None
    with pytest.raises(ValueError):
        Resampler(ListSource([]), period_us=0)


def test_out_of_order_frames_are_dropped_and_counted():
    frames = jframes([0, 10_000, 5_000, 20_000, 40_000, 80_000])
    r = Resampler(ListSource(frames))
    ticks = list(r)
    assert r.stats["out_of_order"] == 1 and [t.time_us for t in ticks] == [0, 40_000, 80_000]
