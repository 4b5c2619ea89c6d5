"""Sources: one contract for the whole registry, then what each source adds."""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from shadowhand_env.joints import ACTUATOR_NAMES, JOINT_HIGH, JOINT_INDEX, JOINT_LOW, N_JOINTS
from teleop.frames import HandFrame, JointFrame
from teleop.joint_stream import read_joint_stream, write_joint_stream
from teleop.leap import frame_to_dict, load_recording, pack_hands, write_stream
from teleop.sources import SourceError, available, make_source, sources
from teleop.sources.synthetic import available_generators

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "leap"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "leap"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data/leap/ is absent")


# --------------------------------------------------------------------------- loopback Leap service
@contextmanager
def leap_server(lines: list[str], speed: float = 1.0, header=None, interval_s: float | None = None):
    """A Leap service on 127.0.0.1 (a free port): sends the protocol header, then `lines` paced by their
    timestamps / speed (or one every `interval_s`), then closes. Bounded: the handler ends when the lines do."""
    from websockets.sync.server import serve

    def handler(ws):
        from websockets.exceptions import ConnectionClosed

        try:
            serve_lines(ws)
        except ConnectionClosed:  # the client left first (a session that quit)
            pass

    def serve_lines(ws):
        ws.send(json.dumps({"version": 6}) if header is None else header)
        t_prev = None
        for line in lines:
            if interval_s is not None:
                time.sleep(interval_s)
                ws.send(line)
                continue
            t = json.loads(line).get("timestamp")
            if t_prev is not None and t is not None and speed:
                time.sleep(max(0.0, (t - t_prev) / 1e6 / speed))
            t_prev = t if t is not None else t_prev
            ws.send(line)
        ws.close()

    server = serve(handler, "127.0.0.1", 0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"ws://127.0.0.1:{server.socket.getsockname()[1]}/v6.json"
    finally:
        server.shutdown()
        thread.join(timeout=5)


def fixture_lines(path: Path, n: int | None = None) -> list[str]:
    return [json.dumps(frame_to_dict(f)) for f in load_recording(path).frames[:n]]


# ---------------------------------------------------------------------------------- the contract
@pytest.fixture
def joints_file(tmp_path):
    rng = np.random.default_rng(0)
    frames = [JointFrame(40_000 * i, rng.uniform(JOINT_LOW, JOINT_HIGH)) for i in range(30)]
    return write_joint_stream(tmp_path / "j.csv", frames)


FACTORIES = {
    "leap-replay": lambda ctx: ({"path": FIXTURES / "grasp-0.1.json.lz"}, None),
    "leap-live": lambda ctx: (
        {"url": ctx.enter_context(leap_server(ctx.lines, speed=20.0)), "save": ctx.tmp / "live.jsonl"},
        None,
    ),  # fmt: skip
    "joints": lambda ctx: ({"path": ctx.joints_file}, None),
    "synthetic": lambda ctx: ({"generator": "grasp", "seed": 1, "frames": 40}, None),
}


class Ctx:
    def __init__(self, tmp, joints_file):
        from contextlib import ExitStack

        self.tmp, self.joints_file, self.stack = tmp, joints_file, ExitStack()
        self.lines = fixture_lines(FIXTURES / "grasp-0.1.json.lz", 40)

    def enter_context(self, cm):
        return self.stack.enter_context(cm)


def test_every_registered_source_has_a_contract_entry():
    assert set(available()) == set(FACTORIES)


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_source_settings_are_a_frozen_dataclass(name):
    """What the command line builds a source from: a frozen Config whose flag metadata names a record flag."""
    config = sources()[name].Config
    assert dataclasses.is_dataclass(config) and config.__dataclass_params__.frozen
    flags = [f.metadata["flag"] for f in dataclasses.fields(config) if "flag" in f.metadata]
    assert set(flags) <= {"input", "generator", "url"} and len(flags) == len(set(flags))


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_source_contract(name, tmp_path, joints_file):
    ctx = Ctx(tmp_path, joints_file)
    with ctx.stack:
        kwargs, _ = FACTORIES[name](ctx)
        src = make_source(name, **kwargs)
        assert src.name == name and src.produces in ("hand", "joints")
        with src as s:
            assert s is src
            frames = list(iter(s.read, None))
            assert s.read() is None  # stays ended
        kind = HandFrame if src.produces == "hand" else JointFrame
        assert frames and all(isinstance(f, kind) for f in frames)
        ts = np.array([f.timestamp_us for f in frames])
        assert (np.diff(ts) >= 0).all()
        assert src.stats["frames"] == len(frames)
        assert isinstance(src.episodes(), (list, type(None)))


def test_unknown_source_lists_the_available_ones():
    with pytest.raises(SourceError) as e:
        make_source("leap-magic")
    msg = str(e.value)
    assert "unknown source 'leap-magic'" in msg and all(n in msg for n in available())


# ----------------------------------------------------------------------------------- leap-replay
def test_replay_holds_the_last_pose_where_the_hand_is_missing(tmp_path):
    frames = load_recording(FIXTURES / "grasp-0.1.json.lz").frames[:20]
    frames = [HandFrame(f.timestamp_us, () if 5 <= i < 9 else f.hands, f.frame_id) for i, f in enumerate(frames)]
    p = write_stream(tmp_path / "gap.jsonl", frames)
    with make_source("leap-replay", path=p) as src:
        out = list(iter(src.read, None))
    assert src.stats["missing_hand"] == 4 and src.stats["frames"] == 20
    assert all(out[i].hand("right") is out[4].hand("right") for i in range(5, 9))
    assert [f.timestamp_us for f in out] == [f.timestamp_us for f in frames]
    assert src.stats["fps"] > 90


def test_replay_counts_nan_frames(tmp_path):
    frames = load_recording(FIXTURES / "grasp-0.1.json.lz").frames[:10]
    lines = [json.dumps({"version": 6})] + [json.dumps(frame_to_dict(f)) for f in frames]
    d = json.loads(lines[4])
    d["hands"][0]["palmPosition"] = [None, 1.0, 2.0]
    lines[4] = json.dumps(d)
    p = tmp_path / "nan.jsonl"
    p.write_text("\n".join(lines) + "\n")
    with make_source("leap-replay", path=p) as src:
        out = list(iter(src.read, None))
    assert src.stats["nan_frames"] == 1 and src.stats["missing_hand"] == 1 and len(out) == 10
    assert out[3].hand("right") is out[2].hand("right")


def test_replay_two_hands_and_the_wrong_side():
    with make_source("leap-replay", path=FIXTURES / "claps-stream.jsonl", hand="left") as src:
        out = list(iter(src.read, None))
    assert all(f.hands[0].side == "left" and len(f.hands) == 2 for f in out)
    with pytest.raises(SourceError) as e:
        make_source("leap-replay", path=FIXTURES / "grasp-0.1.json.lz", hand="left").open()
    assert "no left hand" in str(e.value)
    with pytest.raises(SourceError):
        make_source("leap-replay", path=FIXTURES / "grasp-0.1.json.lz", hand="middle")


def test_a_long_capture_replays_a_line_at_a_time(tmp_path):
    """A WebSocket capture is checked in one pass and then read a line at a time: the frames equal those the
    whole-file parser gives, and the memory held does not grow with the capture's length."""
    import tracemalloc

    header, frames = json.dumps({"version": 6}), fixture_lines(FIXTURES / "claps-stream.jsonl")

    def capture(name, repeats):
        lines = [header]
        for k in range(repeats):
            for line in frames:
                d = json.loads(line)
                d["timestamp"] += k * 1_000_000
                d["id"] += k * 10_000
                lines.append(json.dumps(d))
        path = tmp_path / name
        path.write_text("\n".join(lines) + "\n")
        return path

    def replay_peak(path):
        tracemalloc.start()
        with make_source("leap-replay", path=path, hand="left") as src:
            n = sum(1 for _ in iter(src.read, None))
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return n, peak, src.stats

    short, long = capture("short.jsonl", 2), capture("long.jsonl", 40)
    replay_peak(long)  # first-use allocations (parsers, caches) out of the way
    n_short, peak_short, _ = replay_peak(short)
    n_long, peak_long, stats = replay_peak(long)
    assert n_long == 20 * n_short and stats["frames"] == n_long and stats["format"] == "stream"
    assert peak_long < 2 * peak_short, (peak_short, peak_long)  # 20x the frames, not 20x the memory
    whole = load_recording(long)
    with make_source("leap-replay", path=long, hand="left") as src:
        got = list(iter(src.read, None))
    assert [f.timestamp_us for f in got] == [f.timestamp_us for f in whole.frames]
    for a, b in zip(got, whole.frames, strict=True):
        assert np.array_equal(a.hand("left").palm_position, b.hand("left").palm_position)
        digits = zip(a.hand("left").digits, b.hand("left").digits, strict=True)
        assert all(np.array_equal(x.joints, y.joints, equal_nan=True) for x, y in digits)
    assert stats["fps"] == round(whole.fps, 2)
    bad = long.read_text().splitlines()
    bad[500] = bad[500][:-3]
    long.write_text("\n".join(bad) + "\n")
    with pytest.raises(SourceError, match="line 501 column"):  # found before the first frame is handed out
        make_source("leap-replay", path=long, hand="left").open()


@needs_shared
def test_replay_real_two_hand_recording():
    for side in ("left", "right"):
        with make_source("leap-replay", path=SHARED / "three-claps.json.lz", hand=side) as src:
            n = sum(1 for _ in iter(src.read, None))
        assert n == 403 and src.stats["missing_hand"] == 0 and 100 < src.stats["fps"] < 115


# ------------------------------------------------------------------------------------- leap-live
def _live_roundtrip(lines, tmp_path, speed):
    save = tmp_path / "session.jsonl"
    with leap_server(lines, speed=speed) as url:
        with make_source("leap-live", url=url, save=save, frame_timeout_s=3.0) as src:
            assert src.realtime
            got = list(iter(src.read, None))
    return src, got, save


def test_live_against_a_loopback_server_with_the_fixture(tmp_path):
    lines = fixture_lines(FIXTURES / "claps-stream.jsonl")
    lines.insert(3, json.dumps({"event": {"type": "deviceEvent"}}))
    src, got, save = _live_roundtrip(lines, tmp_path, speed=5.0)
    assert len(got) == 30 and src.stats["end_reason"] == "closed" and src.stats["saved"] == str(save)
    assert not save.with_name(save.name + ".partial").exists()
    with make_source("leap-replay", path=save, hand="right") as replay:
        again = list(iter(replay.read, None))
    assert [f.timestamp_us for f in again] == [f.timestamp_us for f in got]
    np.testing.assert_array_equal(pack_hands(again).joints, pack_hands(got).joints)


@needs_shared
def test_live_replays_a_real_recording_in_real_time(tmp_path):
    rec = load_recording(SHARED / "pinch-57fps.json.lz")  # format 2: saved back as plain frames
    lines = [json.dumps(f.raw) for f in rec.frames[:60]]  # ~1 s of device time
    t0 = time.monotonic()
    src, got, save = _live_roundtrip(lines, tmp_path, speed=1.0)
    assert time.monotonic() - t0 > 0.8  # paced by the server, not read ahead
    assert len(got) == 60 and 50 < src.stats["fps"] < 62
    np.testing.assert_array_equal(pack_hands(got).joints, pack_hands(rec.frames[:60]).joints)
    replay = load_recording(save)
    assert len(replay.frames) == 60


def test_live_errors_are_one_line(tmp_path):
    with pytest.raises(SourceError) as e:
        make_source("leap-live", url="ws://127.0.0.1:9/v6.json", connect_timeout_s=1.0).open()
    assert "cannot connect" in str(e.value) and "\n" not in str(e.value)
    with leap_server([], header=json.dumps({"version": 7})) as url:
        with pytest.raises(SourceError) as e:
            make_source("leap-live", url=url).open()
    assert "protocol version 7" in str(e.value)


def test_live_stops_after_max_frames(tmp_path):
    lines = fixture_lines(FIXTURES / "grasp-0.1.json.lz")
    with leap_server(lines, speed=50.0) as url:
        with make_source("leap-live", url=url, max_frames=10) as src:
            got = list(iter(src.read, None))
    assert len(got) == 10 and src.stats["end_reason"] == "max_frames"


# ----------------------------------------------------------------------------------------- joints
def _episodes_frames(rng, n_eps=3, n=7):
    frames, eps = [], []
    for k in range(n_eps):
        q = rng.normal(size=4)
        eps.append({"episode": k, "seed": 100 + k, "initial_quat": list(q / np.linalg.norm(q)),
                    "goal_quat": [1.0, 0.0, 0.0, 0.0]})  # fmt: skip
        frames += [JointFrame(40_000 * (k * n + i), rng.uniform(JOINT_LOW, JOINT_HIGH), k) for i in range(n)]
    return frames, eps


@pytest.mark.parametrize("suffix", [".csv", ".jsonl"])
def test_joint_stream_round_trip_is_bit_exact(tmp_path, suffix):
    rng = np.random.default_rng(7)
    frames, eps = _episodes_frames(rng)
    frames[0] = JointFrame(0, frames[0].positions * 1e-300 + np.nextafter(0.1, 1.0), 0)  # awkward floats
    p = write_joint_stream(tmp_path / f"s{suffix}", frames, eps)
    with make_source("joints", path=p) as src:
        back = list(iter(src.read, None))
        table = src.episodes()
    assert src.produces == "joints" and src.stats["episodes"] == 3
    for a, b in zip(frames, back, strict=True):
        assert a.timestamp_us == b.timestamp_us and a.episode == b.episode
        assert a.positions.tobytes() == b.positions.tobytes()
    assert [e["episode"] for e in table] == [0, 1, 2] and [e["length"] for e in table] == [7, 7, 7]
    assert [e["start"] for e in table] == [0, 7, 14] and table[1]["seed"] == 101
    assert np.array(table[2]["initial_quat"]).tobytes() == np.array(eps[2]["initial_quat"]).tobytes()
    assert table[0]["goal_quat"] == [1.0, 0.0, 0.0, 0.0]


def test_joint_stream_of_actuators_expands_the_coupling(tmp_path):
    rng = np.random.default_rng(8)
    vals = rng.uniform(0, 1, (5, len(ACTUATOR_NAMES)))
    p = tmp_path / "act.csv"
    rows = ["timestamp_us," + ",".join(reversed(ACTUATOR_NAMES))]  # columns by name, any order
    rows += [f"{i * 10},{','.join(repr(float(v)) for v in reversed(r))}" for i, r in enumerate(vals)]
    p.write_text("\n".join(rows) + "\n")
    s = read_joint_stream(p)
    assert s.joints_in_file == 20 and s.positions.shape == (5, N_JOINTS) and s.episodes is None
    for f in ("FF", "MF", "RF", "LF"):
        np.testing.assert_array_equal(s.positions[:, JOINT_INDEX[f + "J0"]], s.positions[:, JOINT_INDEX[f + "J1"]])
    np.testing.assert_array_equal(s.positions[:, JOINT_INDEX["THJ0"]], vals[:, ACTUATOR_NAMES.index("THJ0")])


def test_joint_stream_bad_input(tmp_path):
    def err(text, suffix=".csv"):
        p = tmp_path / f"bad{suffix}"
        p.write_text(text)
        with pytest.raises(SourceError) as e:
            read_joint_stream(p)
        assert str(p) in str(e.value) and "\n" not in str(e.value)
        return str(e.value)

    names = ",".join(ACTUATOR_NAMES)
    row = ",".join(["0.1"] * 20)
    assert "missing THJ0" in err("timestamp_us," + names.replace(",THJ0", "") + "\n")
    assert "timestamps go back" in err(f"timestamp_us,{names}\n10,{row}\n5,{row}\n")
    assert "contiguous" in err(f"timestamp_us,episode,{names}\n0,0,{row}\n1,1,{row}\n2,0,{row}\n")
    assert "non-finite" in err(f"timestamp_us,{names}\n0,{row.replace('0.1', 'nan', 1)}\n")
    good = json.dumps({"timestamp_us": 0, "joints": dict.fromkeys(ACTUATOR_NAMES, 0.0)})
    assert "invalid JSON at line 2" in err(good + "\n{oops\n", ".jsonl")


def test_joint_stream_writer_is_atomic(tmp_path):
    p = tmp_path / "s.csv"
    write_joint_stream(p, [JointFrame(0, np.zeros(N_JOINTS))])
    before = p.read_bytes()
    with pytest.raises(ValueError):
        write_joint_stream(p, [JointFrame(0, np.zeros(N_JOINTS)), JointFrame(1, np.full(N_JOINTS, np.nan))])
    assert p.read_bytes() == before and [x.name for x in tmp_path.iterdir()] == ["s.csv"]


# -------------------------------------------------------------------------------------- synthetic
@pytest.fixture(scope="module")
def block_observation():
    import gymnasium as gym

    import shadowhand_env  # noqa: F401

    env = gym.make("ShadowHandBlockRotateZ-v0").unwrapped
    obs, _ = env.reset(seed=0, options={"initial_quat": [1.0, 0, 0, 0], "goal_quat": [0.0, 0, 0, 1.0]})
    env.close()
    return obs


@pytest.mark.parametrize("gen", available_generators())
def test_synthetic_generators_are_seeded_and_inside_the_limits(gen, block_observation):
    def run(seed):
        with make_source("synthetic", generator=gen, seed=seed, duration_s=3.0) as src:
            # the teleoperator needs to see the scene: show it one (a real env observation)
            obs = block_observation if gen == "teleoperator" else None  # servo also runs without one
            return src, list(iter(lambda: src.read(obs), None))

    src, a = run(3)
    _, b = run(3)
    _, c = run(4)
    assert len(a) == round(3 * src.fps) and src.stats["generator"] == gen

    def arr(frames):
        if src.produces == "joints":
            return np.array([f.positions for f in frames])
        from teleop.retarget import retarget_batch

        return retarget_batch(frames)

    qa, qb, qc = arr(a), arr(b), arr(c)
    np.testing.assert_array_equal(qa, qb)
    assert not np.array_equal(qa, qc)
    assert np.isfinite(qa).all() and (qa >= JOINT_LOW - 1e-12).all() and (qa <= JOINT_HIGH + 1e-12).all()
    assert np.ptp(qa, axis=0).max() > 0.2  # it moves


def test_synthetic_closed_loop_generator_reads_the_observation():
    src = make_source("synthetic", generator="servo", seed=0, frames=5)
    assert src.closed_loop and not make_source("synthetic", generator="grasp").closed_loop
    obs = {"observation": np.concatenate([np.full(N_JOINTS, 0.2), np.zeros(37)])}
    with src:
        f = src.read(obs)
    assert np.abs(f.positions - np.clip(np.full(N_JOINTS, 0.2), JOINT_LOW, JOINT_HIGH)).max() <= 0.08 + 1e-12


def test_synthetic_unknown_generator_lists_them():
    with pytest.raises(SourceError) as e:
        make_source("synthetic", generator="juggle")
    assert all(g in str(e.value) for g in ("grasp", "wave", "finger-gait"))
