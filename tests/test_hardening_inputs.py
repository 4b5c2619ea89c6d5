"""Bad input of every kind ends in one line naming the file and the line or frame, and long inputs do not
grow memory: Leap replay frames, joint-stream rows, a dead env worker, a viewer that cannot start, and
property-based fuzzing (hypothesis, bounded and derandomised) of the Leap parser, the joint-stream reader,
the MCAP episode reader and `TrainConfig.from_dict`: any input is the project's own error or a valid result."""

from __future__ import annotations

import json
import math
import os
import signal
import time
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_hardening import ENV, one_line, run_cli

from shadowhand_env.joints import ACTUATOR_NAMES, JOINT_NAMES
from teleop.errors import SourceError
from teleop.frames import JointFrame
from teleop.joint_stream import read_joint_stream, scan_joint_stream, write_joint_stream

# Bounded for the default suite (~10 s in all); SAGAIL_FUZZ_EXAMPLES=2000 searches harder.
FUZZ = settings(
    max_examples=int(os.environ.get("SAGAIL_FUZZ_EXAMPLES", 60)),
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


# ----------------------------------------------------------------------------------------- leap frames
def _leap_frame() -> dict:
    """A valid protocol-6 frame with one right hand (the fixture generator's pose)."""
    from shadowhand_env.block_env import rest_joint_positions
    from teleop.frames import HandFrame
    from teleop.leap import frame_to_dict
    from teleop.retarget import robot_to_human
    from teleop.sources.synthetic import pose_hand

    h = pose_hand(robot_to_human(rest_joint_positions()), "right", np.array([0.0, 200.0, 0.0]), arm=True)
    return frame_to_dict(HandFrame(timestamp_us=1000, hands=(h,), frame_id=1))


def _leap_error(tmp_path, frames, stream: bool) -> str:
    from teleop.leap import load_recording

    p = tmp_path / ("s.jsonl" if stream else "p.json")
    if stream:
        p.write_text("\n".join(json.dumps(f) for f in frames) + "\n")
    else:
        p.write_text(json.dumps({"metadata": {"formatVersion": 1}, "frames": frames}))
    with pytest.raises(SourceError) as e:
        load_recording(p)
    msg = str(e.value)
    assert str(p) in msg and "\n" not in msg
    return msg


@pytest.mark.parametrize("stream", [False, True])
@pytest.mark.parametrize(
    ("edit", "why"),
    [
        (lambda f: {**f, "hands": {"0": f["hands"][0]}}, "'hands' is a dict, not a list"),
        (lambda f: {**f, "hands": [3]}, "hands[0] is a int, not an object"),
        (lambda f: {**f, "hands": [{**f["hands"][0], "id": None}]}, "hands[0].id is None"),
        (lambda f: {**f, "hands": [{**f["hands"][0], "id": "a"}]}, "hands[0].id is 'a'"),
        (
            lambda f: {**f, "pointables": [{**p, "type": None, "id": None} for p in f["pointables"]]},
            "pointables[0].id is None",
        ),  # fmt: skip
        (lambda f: {**f, "pointables": [{**p, "handId": [1]} for p in f["pointables"]]}, "handId is [1]"),
        (lambda f: {**f, "timestamp": 1e300}, "timestamp 1e+300 is not a number"),
        (lambda f: {**f, "timestamp": 2**70}, "within +-2^53"),
        (lambda f: {**f, "timestamp": float("nan")}, "timestamp nan"),
        (lambda f: {**f, "id": "x"}, "frame id 'x'"),
        (lambda f: {**f, "hands": [{**f["hands"][0], "confidence": "high"}]}, "confidence is 'high'"),
    ],
)
def test_malformed_leap_frame_names_file_and_frame(tmp_path, edit, why, stream):
    good = _leap_frame()
    msg = _leap_error(tmp_path, [good, edit(good)], stream)
    assert why in msg and ("frame 1" in msg if not stream else "line 2 (frame 1)" in msg)


def test_nan_leap_positions_are_skipped_and_counted_not_an_error(tmp_path):
    from teleop.leap import load_recording

    good = _leap_frame()
    bad = json.loads(json.dumps(good))
    bad["hands"][0]["palmPosition"] = [float("nan")] * 3
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"metadata": {"formatVersion": 1}, "frames": [good, bad, good]}))
    rec = load_recording(p)
    assert len(rec.frames) == 3 and rec.nan_frames == 1 and rec.nan_hands == 1


def test_leap_playback_metadata_not_an_object(tmp_path):
    from teleop.leap import load_recording

    p = tmp_path / "p.json"
    p.write_text(json.dumps({"metadata": [1], "frames": [_leap_frame()]}))
    with pytest.raises(SourceError, match="'metadata' is a list"):
        load_recording(p)


# ------------------------------------------------------------------------------------------ joint rows
NAMES = ",".join(ACTUATOR_NAMES)
ROW = ",".join(["0.1"] * 20)


def _js_error(tmp_path, text, suffix=".csv") -> str:
    p = tmp_path / f"bad{suffix}"
    p.write_text(text)
    for reader in (read_joint_stream, scan_joint_stream):
        with pytest.raises(SourceError) as e:
            reader(p)
        assert str(p) in str(e.value) and "\n" not in str(e.value)
    return str(e.value)


def _jl(**rec) -> str:
    base = {"timestamp_us": 0, "joints": dict.fromkeys(ACTUATOR_NAMES, 0.0)}
    return json.dumps({**base, **rec})


@pytest.mark.parametrize(
    ("text", "suffix", "why"),
    [
        (f"timestamp_us,{NAMES}\n0,{ROW}\n1.5,{ROW}\n", ".csv", "line 3: invalid literal for int()"),
        (f"timestamp_us,{NAMES}\n{2**70},{ROW}\n", ".csv", "line 2: timestamp_us 1180591620717411303424 is not"),
        (f"timestamp_us,{NAMES}\n0,{ROW.replace('0.1', '1e400', 1)}\n", ".csv", "line 2: non-finite joint value WRJ1"),
        (f"timestamp_us,{NAMES}\n0,{ROW.replace('0.1', '90', 1)}\n", ".csv", "line 2: joint value beyond one turn"),
        (f"timestamp_us,{NAMES}\n0,{ROW}\n40,{ROW}\n20,{ROW}\n", ".csv", "line 4: timestamps go back at frame 2"),
        (f"timestamp_us,episode,{NAMES},seed\n0,0,{ROW},-1\n", ".csv", "line 2: episode 0: seed -1 is not"),
        (f"timestamp_us,{NAMES}\n0,{ROW}\n1,{'1' * 200_000},{ROW}\n", ".csv", "line 3: not CSV (field larger"),
        (_jl(timestamp_us=1.5), ".jsonl", "line 1: timestamp_us 1.5 is not an integer"),
        (_jl(timestamp_us=True), ".jsonl", "line 1: timestamp_us True is not an integer"),
        (_jl(timestamp_us=10**30), ".jsonl", "within +-2^53"),
        (_jl(joints={**dict.fromkeys(ACTUATOR_NAMES, 0.0), "WRJ1": "0.5"}), ".jsonl", "joint WRJ1 is '0.5'"),
        (_jl(joints={**dict.fromkeys(ACTUATOR_NAMES, 0.0), "WRJ1": True}), ".jsonl", "joint WRJ1 is True"),
        (_jl(joints={**dict.fromkeys(ACTUATOR_NAMES, 0.0), "WRJ1": 10**400}), ".jsonl", "overflows a double"),
        (_jl().replace("0.0", "NaN", 1), ".jsonl", "line 1: NaN is not a number JSON allows"),
        (_jl(episode="0"), ".jsonl", "line 1: episode '0' is not an integer"),
        (_jl(episode=0) + "\n" + _jl(), ".jsonl", "line 2: some frames carry an episode index"),
        (
            json.dumps({"episode_info": {"episode": 0, "seed": -3}}) + "\n" + _jl(episode=0),
            ".jsonl",
            "line 1: episode 0: seed -3",
        ),  # fmt: skip
        (
            json.dumps({"episode_info": {"episode": 0, "goal_quat": [2, 0, 0, 0]}}) + "\n" + _jl(episode=0),
            ".jsonl",
            "goal_quat [2, 0, 0, 0] is not a unit quaternion",
        ),  # fmt: skip
        (json.dumps({"episode_info": {"episode": [0]}}), ".jsonl", "episode_info episode [0] is not an integer"),
        ("[" * 100_000, ".jsonl", "line 1"),
    ],
)
def test_bad_joint_stream_rows_name_file_and_line(tmp_path, text, suffix, why):
    assert why in _js_error(tmp_path, text, suffix)


def test_a_joint_stream_source_reads_in_bounded_memory(tmp_path):
    """The `joints` source keeps the episode table, not the frames: reading a few episodes of a long file
    allocates about what those episodes need (the whole file as Python floats: ~4x the bound)."""
    from teleop.sources.base import make_source

    rng = np.random.default_rng(0)
    n = 10_000
    frames = [JointFrame(40_000 * i, rng.uniform(-0.1, 0.1, 24), i // 100) for i in range(n)]
    path = write_joint_stream(tmp_path / "long.csv", frames, [{"episode": k, "seed": k} for k in range(n // 100)])
    del frames
    tracemalloc.start()
    try:
        with make_source("joints", path=path) as src:
            table = src.episodes()
            got = [src.read() for _ in range(200)]
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(table) == 100 and got[-1].episode == 1 and table[-1] == {"episode": 99, "start": 9_900,
                                                                         "length": 100, "seed": 99}  # fmt: skip
    assert peak < 2 * 2**20, peak  # the whole stream as Python floats: ~ 10,000 x 24 x 32 B = 7.7 MB


def test_resampler_interval_stats_are_bounded_and_exact_when_few():
    from teleop.timing import IntervalStats

    rng = np.random.default_rng(1)
    iv = rng.choice([9_000, 10_000, 11_000, 25_000], 5_000)
    stats = IntervalStats()
    for d in iv:
        stats.add(int(d))
    std, off, fps = stats.summary()
    med = np.median(iv)
    assert math.isclose(std, float(iv.std()), rel_tol=1e-12) and off == int((np.abs(iv - med) > 0.5 * med).sum())
    assert fps == round(iv.size * 1e6 / iv.sum(), 2)
    wide = IntervalStats(max_bins=64)
    for d in rng.integers(0, 10**7, 50_000):
        wide.add(int(d))
    assert len(wide.counts) <= 64 and wide.n == 50_000


# -------------------------------------------------------------------------------------------- runtime
def test_a_dead_env_worker_is_one_error_not_a_hang():
    from learner.envpool import EnvPool, EnvWorkerError

    pool = EnvPool(ENV, 2, 2)
    try:
        pool.reset_batch([1, 2])
        os.kill(pool.procs[1].pid, signal.SIGKILL)
        t0 = time.monotonic()
        with pytest.raises(EnvWorkerError, match=r"env worker 1 \(PointReach-v0\) died while step \(killed by signal"):
            pool.step_batch(np.zeros((2, pool.first.action_space.shape[0])))
        assert time.monotonic() - t0 < 10
    finally:
        pool.close()


def test_replay_without_a_viewer_is_one_line(tmp_path, monkeypatch):
    from test_mcap_io import META, make_episode

    from teleop.mcap_io import write_episode

    write_episode(tmp_path / "d.mcap", make_episode(), META)
    monkeypatch.setenv("PATH", str(tmp_path))  # no rerun viewer binary to spawn
    rc, err = run_cli("replay", tmp_path / "d.mcap")
    assert rc == 2 and "the rerun viewer" in one_line(err) and "--save" in err


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="this machine has CUDA")
def test_train_device_cuda_without_cuda_is_one_line(tmp_path):
    rc, err = run_cli("train", "--algo", "ddpg-her", "--env", ENV, "--preset", "smoke", "--out", tmp_path / "r",
                      "--set", "device=cuda", "--quiet")  # fmt: skip
    assert rc == 2 and "device=cuda but torch sees no CUDA device" in one_line(err)


# ------------------------------------------------------------------------------------------------- fuzz
JSON_LEAF = st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=4)


def _json(keys):
    def grow(c):
        return st.lists(c, max_size=3) | st.dictionaries(st.sampled_from(keys), c, max_size=4)

    return st.recursive(JSON_LEAF, grow, max_leaves=12)


LEAP_KEYS = ["id", "timestamp", "hands", "pointables", "type", "handId", "palmPosition", "palmNormal", "direction",
             "tipPosition", "dipPosition", "pipPosition", "mcpPosition", "carpPosition", "bases", "armBasis",
             "wrist", "elbow", "confidence", "tool", "version", "frames", "metadata", "formatVersion"]  # fmt: skip


def _set_path(obj, path, value):
    """obj with the element at `path` (indices into nested dicts/lists, taken modulo) replaced by value."""
    if not path or not isinstance(obj, (dict, list)) or not obj:
        return value
    keys = list(obj) if isinstance(obj, dict) else list(range(len(obj)))
    k = keys[path[0] % len(keys)]
    out = dict(obj) if isinstance(obj, dict) else list(obj)
    out[k] = _set_path(obj[k], path[1:], value)
    return out


@FUZZ
@given(st.data())
def test_fuzz_leap_parser(tmp_path, data):
    from teleop.leap import LeapRecording, load_recording

    good = _leap_frame()
    frame = _set_path(good, data.draw(st.lists(st.integers(0, 50), max_size=5)), data.draw(_json(LEAP_KEYS)))
    other = data.draw(_json(LEAP_KEYS))
    stream = data.draw(st.booleans())
    p = tmp_path / ("f.jsonl" if stream else "f.json")
    frames = [good, frame, other] if data.draw(st.booleans()) else [frame]
    if stream:
        p.write_text("\n".join(json.dumps(f) for f in frames))
    else:
        p.write_text(json.dumps({"metadata": {"formatVersion": data.draw(st.sampled_from([1, 0.1, 2, "x"]))},
                                 "frames": frames}))  # fmt: skip
    try:
        rec = load_recording(p)
    except SourceError as exc:
        assert "\n" not in str(exc) and str(p) in str(exc)
    else:
        assert isinstance(rec, LeapRecording) and rec.frames
        assert all(abs(f.timestamp_us) <= 2**53 for f in rec.frames)


CELL = (st.sampled_from(["", "nan", "inf", "-0", "1e400", "0.1", "7", "-1", "x", "1.5", "9" * 30, " ", '"'])
        | st.floats().map(repr) | st.integers(-(2**64), 2**64).map(str))  # fmt: skip


@FUZZ
@given(st.data())
def test_fuzz_joint_stream_reader(tmp_path, data):
    if data.draw(st.booleans()):  # CSV: a header of real and stray columns, rows of odd cells
        cols = ["timestamp_us"] + data.draw(st.sampled_from([list(JOINT_NAMES), list(ACTUATOR_NAMES)]))
        cols += data.draw(st.lists(st.sampled_from(["episode", "seed", "goal_quat_w", "initial_quat_x", "zz"]),
                                   max_size=3, unique=True))  # fmt: skip
        rows = data.draw(st.lists(st.lists(CELL, min_size=len(cols) - 1, max_size=len(cols) + 1), max_size=4))
        text = ",".join(cols) + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
        p = tmp_path / "f.csv"
    else:
        base = {"timestamp_us": 0, "episode": 0, "joints": dict.fromkeys(ACTUATOR_NAMES, 0.0)}
        keys = ["timestamp_us", "episode", "joints", "episode_info", "seed", "goal_quat", "initial_quat", "WRJ1"]
        lines = []
        for _ in range(data.draw(st.integers(1, 3))):
            where = data.draw(st.lists(st.integers(0, 30), max_size=3))
            lines.append(json.dumps(_set_path(base, where, data.draw(_json(keys)))))
        text = "\n".join(lines)
        p = tmp_path / "f.jsonl"
    p.write_text(text)
    for reader in (read_joint_stream, scan_joint_stream):
        try:
            s = reader(p)
        except SourceError as exc:
            assert "\n" not in str(exc) and str(p) in str(exc)
        else:
            if reader is read_joint_stream:
                assert np.isfinite(s.positions).all() and (np.diff(s.timestamp_us) >= 0).all()


@pytest.fixture(scope="module")
def mcap_bytes(tmp_path_factory):
    from test_mcap_io import META, make_episode

    from teleop.mcap_io import write_episode

    p = tmp_path_factory.mktemp("fuzz") / "good.mcap"
    write_episode(p, make_episode(T=5), META)
    return p.read_bytes()


@FUZZ
@given(st.data())
def test_fuzz_mcap_episode_reader(tmp_path, mcap_bytes, data):
    from teleop.mcap_io import load_episodes

    blob = bytearray(mcap_bytes)
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(blob) - 1))
        blob[at : at + data.draw(st.integers(1, 8))] = data.draw(st.binary(min_size=1, max_size=8))
    if data.draw(st.booleans()):
        blob = blob[: data.draw(st.integers(0, len(blob)))]
    p = tmp_path / "f.mcap"
    p.write_bytes(bytes(blob))
    result = load_episodes(p)  # never raises: a bad file is an entry in .errors
    assert len(result.episodes) + len(result.errors) == 1
    for path, reason in result.errors:
        assert path.endswith("f.mcap") and "\n" not in reason
    for ep in result.episodes:
        assert np.isfinite(ep.observations).all()


CONFIG_KEYS = ["gamma", "seed", "epochs", "hidden", "layers", "algo", "env_id", "device", "extra", "out",
               "env_workers", "num_envs", "progress", "precision", "replay_k", "anneal_epochs", "bogus"]  # fmt: skip


@FUZZ
@given(st.dictionaries(st.sampled_from(CONFIG_KEYS), JSON_LEAF | st.lists(JSON_LEAF, max_size=2)
                       | st.dictionaries(st.text(max_size=3), JSON_LEAF, max_size=2), max_size=5)
       | JSON_LEAF)  # fmt: skip
def test_fuzz_train_config_from_dict(d):
    from learner.config import TrainConfig

    try:
        cfg = TrainConfig.from_dict(d)
    except ValueError as exc:
        assert "\n" not in str(exc)
    else:
        assert cfg.validate() is cfg and TrainConfig.from_dict(json.loads(cfg.to_json())) == cfg
