"""Demo files: layout readable by the plain `mcap` reader, schemas that validate, exact round trip, and a
reader that names bad files and still loads the rest."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader

from shadowhand_env.joints import JOINT_NAMES
from teleop.episodes import Episode
from teleop.mcap_io import (
    FINAL_TOPIC,
    JOINT_TARGETS_TOPIC,
    SOURCE_FRAME_TOPIC,
    STEP_TOPIC,
    DemoFileError,
    DemoWriter,
    created_ns,
    load_episodes,
    read_episode,
    read_messages,
    write_episode,
)

REQUIRED_METADATA = (
    "episode_id env_id seed initial_quat goal_quat length return success_steps max_hold_steps "
    "source source_file created"
).split()


# ---------------------------------------------------------------- a validator for the JSON Schema subset


def validate(instance, schema: dict, where: str = "$") -> None:
    """Raise AssertionError if `instance` breaks `schema` (type, properties, required,
    additionalProperties, items, minItems, maxItems, minimum: the subset the demo schemas use)."""
    kinds = {
        "object": lambda v: isinstance(v, dict),
        "array": lambda v: isinstance(v, list),
        "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
        "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
        "boolean": lambda v: isinstance(v, bool),
        "string": lambda v: isinstance(v, str),
    }
    known = {"$schema", "title", "description", "type", "properties", "required", "additionalProperties"}
    known |= {"items", "minItems", "maxItems", "minimum"}
    assert set(schema) <= known, f"validator does not know {set(schema) - known}"
    if "type" in schema:
        assert kinds[schema["type"]](instance), f"{where}: {instance!r:.60} is not {schema['type']}"
    if "minimum" in schema:
        assert instance >= schema["minimum"], f"{where}: below minimum"
    if isinstance(instance, dict):
        for key in schema.get("required", []):
            assert key in instance, f"{where}: missing {key!r}"
        props = schema.get("properties", {})
        if schema.get("additionalProperties", True) is False:
            assert set(instance) <= set(props), f"{where}: extra keys {set(instance) - set(props)}"
        for key, sub in props.items():
            if key in instance:
                validate(instance[key], sub, f"{where}.{key}")
    if isinstance(instance, list):
        assert len(instance) >= schema.get("minItems", 0), f"{where}: too short"
        assert len(instance) <= schema.get("maxItems", len(instance)), f"{where}: too long"
        if "items" in schema:
            for i, item in enumerate(instance):
                validate(item, schema["items"], f"{where}[{i}]")


def plain_read(path) -> tuple[dict, dict[str, list[dict]], dict[str, object]]:
    """Metadata, decoded messages by topic and channels, with the `mcap` package alone."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        start = created_ns(meta["episode"].get("created"))
        by_topic: dict[str, list[dict]] = {}
        channels = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert channel.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            body = json.loads(message.data)
            if schema.name.startswith("foxglove."):  # the published schemas: a full validator
                jsonschema.Draft202012Validator(json.loads(schema.data)).validate(body)
            else:
                validate(body, json.loads(schema.data))
                assert message.sequence == body["t"]
            # deterministic: the episode's created stamp + t, not the clock
            assert message.log_time == start + message.sequence * 40_000_000
            by_topic.setdefault(channel.topic, []).append(body)
            channels[channel.topic] = channel
    return meta, by_topic, channels


def make_episode(T: int = 30, seed: int = 0, joints: bool = True) -> Episode:
    rng = np.random.default_rng(seed)
    goal = rng.normal(size=7)
    goal[3:] /= np.linalg.norm(goal[3:])  # goals are position + unit quaternion (the reader checks)
    successes = np.zeros(T, dtype=bool)
    successes[10:18] = True
    achieved = rng.normal(size=(T + 1, 7))
    achieved[:, 3:] /= np.linalg.norm(achieved[:, 3:], axis=1, keepdims=True)
    return Episode(
        observations=rng.normal(size=(T + 1, 61)),
        achieved_goals=achieved,
        desired_goals=np.tile(goal, (T, 1)),
        actions=rng.uniform(-1, 1, size=(T, 20)),
        rewards=successes - 1.0,
        successes=successes,
        joint_targets=rng.normal(size=(T, 24)) if joints else None,
    )


META = {"env_id": "ShadowHandBlockRotateZ-v0", "seed": 7, "source": "test", "created": "2024-01-01T00:00:00Z"}


def test_plain_mcap_reader_and_schemas(tmp_path):
    ep = make_episode()
    frames = [{"timestamp_us": 1000 * t, "frame": {"id": t, "hands": []}} for t in range(len(ep))]
    path = write_episode(tmp_path / "episode_000000.mcap", ep, META, source_frames=frames)
    assert path.exists() and not list(tmp_path.glob("*.partial"))
    meta, by_topic, channels = plain_read(path)
    md = meta["episode"]
    assert all(isinstance(v, str) for v in md.values())
    assert set(REQUIRED_METADATA) <= set(md)
    assert md["episode_id"] == "episode_000000" and md["seed"] == "7" and md["length"] == "30"
    assert json.loads(md["initial_quat"]) == ep.achieved_goals[0, 3:7].tolist()
    assert json.loads(md["goal_quat"]) == ep.desired_goals[0, 3:7].tolist()
    assert (md["success_steps"], md["max_hold_steps"], float(md["return"])) == ("8", "8", -22.0)
    steps = by_topic[STEP_TOPIC]
    assert [s["t"] for s in steps] == list(range(30))
    assert steps[3]["observation"] == ep.observations[3].tolist()
    assert steps[3]["action"] == ep.actions[3].tolist()
    assert [s["is_success"] for s in steps] == ep.successes.tolist()
    assert by_topic[FINAL_TOPIC] == [
        {
            "t": 30,
            "observation": ep.observations[30].tolist(),
            "achieved_goal": ep.achieved_goals[30].tolist(),
            "desired_goal": ep.desired_goals[29].tolist(),
        }
    ]
    assert [m["positions"] for m in by_topic[JOINT_TARGETS_TOPIC]] == ep.joint_targets.tolist()
    assert json.loads(channels[JOINT_TARGETS_TOPIC].metadata["joint_names"]) == list(JOINT_NAMES)
    assert by_topic[SOURCE_FRAME_TOPIC][5] == {"t": 5, "timestamp_us": 5000, "frame": {"id": 5, "hands": []}}
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert summary.statistics.message_count == 30 * 3 + 1 + 3 * 31  # + /tf, /scene, /joint_states


def test_schema_validator_rejects_bad_messages(tmp_path):
    path = write_episode(tmp_path / "e.mcap", make_episode(T=3), META)
    with open(path, "rb") as f:
        schema, _, message = next(iter(make_reader(f).iter_messages(topics=[STEP_TOPIC])))
    body, sch = json.loads(message.data), json.loads(schema.data)
    with pytest.raises(AssertionError):
        validate({**body, "observation": body["observation"][:60]}, sch)
    with pytest.raises(AssertionError):
        validate({**body, "is_success": 1}, sch)
    with pytest.raises(AssertionError):
        validate({**body, "extra": 0}, sch)


def test_round_trip_exact(tmp_path):
    ep = make_episode()
    path = write_episode(tmp_path / "a.mcap", ep, META)
    back = read_episode(path)
    for name in ("observations", "achieved_goals", "desired_goals", "actions", "rewards", "successes"):
        a, b = getattr(ep, name), getattr(back, name)
        assert a.shape == b.shape and np.array_equal(a, b), name
    assert np.array_equal(back.joint_targets, ep.joint_targets)
    assert back.metadata["seed"] == 7 and back.metadata["initial_quat"] == ep.achieved_goals[0, 3:7].tolist()
    assert back.path == str(path)
    # writing what was read gives the same bytes (metadata included: nothing comes from the clock)
    again = write_episode(tmp_path / "a2.mcap", back, {"episode_id": "a"})
    assert Path(again).read_bytes() == Path(path).read_bytes()


def test_no_joint_targets_and_other_dims(tmp_path):
    """The learner records other goal envs (Fetch: 25-d observation, 3-d goals, 4-d actions)."""
    rng = np.random.default_rng(1)
    T = 5
    ep = Episode(
        observations=rng.normal(size=(T + 1, 25)),
        achieved_goals=rng.normal(size=(T + 1, 3)),
        desired_goals=rng.normal(size=(T, 3)),
        actions=rng.normal(size=(T, 4)),
        rewards=np.zeros(T),
        successes=np.ones(T, dtype=bool),
    )
    path = write_episode(tmp_path / "fetch.mcap", ep, {"env_id": "FetchPush-v4"})
    plain_read(path)
    back = read_episode(path)
    assert back.joint_targets is None and np.array_equal(back.observations, ep.observations)


def test_same_content_same_bytes(tmp_path):
    a = write_episode(tmp_path / "x" / "e.mcap", make_episode(), META)
    b = write_episode(tmp_path / "y" / "e.mcap", make_episode(), META)
    assert a.read_bytes() == b.read_bytes()


def test_writers_in_threads_keep_their_own_compression_level():
    """The level lives in a thread-local stand-in for mcap's zstandard: another thread entering and leaving its
    own level while this one is compressing a chunk does not change this one's, and outside any level the
    writer compresses as mcap does."""
    import threading

    import mcap.writer
    import zstandard

    from teleop.mcap_io import _zstd_level

    data = np.random.default_rng(0).normal(size=20_000).tobytes()
    entered, leave, left = threading.Event(), threading.Event(), threading.Event()

    def other_level():
        with _zstd_level(1):
            entered.set()
            leave.wait(30)
        left.set()

    t = threading.Thread(target=other_level)
    t.start()
    assert entered.wait(30)
    with _zstd_level(15):
        leave.set()  # the other thread leaves its level while this one holds 15
        assert left.wait(30)
        chunk = mcap.writer.zstandard.compress(data)
    t.join()
    assert chunk == zstandard.ZstdCompressor(level=15).compress(data)
    assert mcap.writer.zstandard.compress(data) == zstandard.compress(data)


def test_bad_files_are_named_and_the_rest_load(tmp_path):
    for i in range(3):
        write_episode(tmp_path / f"episode_{i:06d}.mcap", make_episode(seed=i), META)
    good = (tmp_path / "episode_000001.mcap").read_bytes()
    (tmp_path / "notmcap.mcap").write_text("hello, not an mcap file\n")
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "truncated.mcap").write_bytes(good[: len(good) // 2])
    damaged = bytearray(good)
    damaged[len(damaged) // 3] ^= 0xFF  # inside the compressed chunk
    (tmp_path / "damaged.mcap").write_bytes(bytes(damaged))
    from mcap.writer import Writer

    with open(tmp_path / "foreign.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/other", "json", sid)
        w.add_message(cid, 0, b"{}", 0)
        w.finish()
    (tmp_path / "readme.txt").write_text("not a demo, not globbed")

    result = load_episodes(tmp_path)
    assert len(result) == 3 and [Path(e.path).name for e in result] == [f"episode_{i:06d}.mcap" for i in range(3)]
    reasons = {Path(p).name: why for p, why in result.errors}
    assert set(reasons) == {"notmcap.mcap", "empty.mcap", "truncated.mcap", "damaged.mcap", "foreign.mcap"}
    assert "not an MCAP file" in reasons["notmcap.mcap"]
    assert "not a goal-sagail demo" in reasons["foreign.mcap"]
    assert "cut short" in reasons["truncated.mcap"]
    assert all("\n" not in why for why in reasons.values())
    # a list of paths works the same, missing paths named
    more = load_episodes([tmp_path / "episode_000000.mcap", tmp_path / "missing.mcap"])
    assert len(more) == 1 and more.errors == [(str(tmp_path / "missing.mcap"), "no such file")]
    assert len(list(iter(result))) == 3 and result[0].metadata["length"] == 30


def test_killed_writer_is_readable_up_to_its_last_chunk(tmp_path):
    """A writer that died before finish() leaves `name.partial`; the plain non-seeking reader and ours
    (with allow_partial) read it up to the last chunk written, and by default it is reported."""
    ep = make_episode(T=41)
    target = tmp_path / "episode_000000.mcap"
    w = DemoWriter(target, META, obs_dim=61, chunk_size=4096)  # small chunks: flushed as it goes
    for t in range(41):  # ~2 KB a step: a chunk closes every second step, the last one is left open
        w.add_step(ep.observations[t], ep.achieved_goals[t], ep.desired_goals[t], ep.actions[t], -1.0, False)
    w._file.flush()  # the process dies here: no finish(), no rename
    partial = tmp_path / "episode_000000.mcap.partial"
    assert partial.exists() and not target.exists()
    killed = tmp_path / "killed.partial"
    shutil.copy(partial, killed)
    w.abort()

    n_plain = 0
    with open(killed, "rb") as f:
        try:
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                n_plain += 1
        except EndOfFile:  # the plain reader stops with EndOfFile where the file was cut
            pass
    assert 0 < n_plain < 41

    with pytest.raises(DemoFileError, match="cut short"):
        read_episode(killed)
    part = read_episode(killed, allow_partial=True)
    assert part.metadata["truncated"] is True and part.metadata["seed"] == 7
    assert len(part) == n_plain - 1  # the last step read serves as s_T
    assert np.array_equal(part.observations, ep.observations[:n_plain])
    assert np.array_equal(part.actions, ep.actions[: n_plain - 1])

    shutil.copy(killed, tmp_path / "episode_000001.mcap.partial")
    write_episode(tmp_path / "episode_000002.mcap", make_episode(), META)
    result = load_episodes(tmp_path)
    assert len(result) == 1
    assert any("unfinished write" in why for _, why in result.errors)
    assert len(load_episodes(tmp_path, allow_partial=True)) == 2


def test_writer_refuses_nan_and_leaves_no_file(tmp_path):
    ep = make_episode(T=3)
    ep.observations[1, 0] = np.nan
    with pytest.raises(ValueError):
        write_episode(tmp_path / "nan.mcap", ep, META)
    assert list(tmp_path.iterdir()) == []


def test_read_messages(tmp_path):
    path = write_episode(tmp_path / "e.mcap", make_episode(T=4), META)
    assert [m["t"] for m in read_messages(path, JOINT_TARGETS_TOPIC)] == [0, 1, 2, 3]
    assert read_messages(path, SOURCE_FRAME_TOPIC) == []
