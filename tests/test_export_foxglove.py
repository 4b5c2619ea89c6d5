"""Exports other tools load: the Minari dataset (minari.load_dataset, recover_environment, arrays equal to
the files) and the Foxglove-native channels of new demo files (valid against the published JSON schemas,
times from the episode's creation, the link frames matching the replay's kinematics)."""

import json
import shutil
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from teleop import foxglove
from teleop.mcap_io import FORMAT, created_ns, load_episodes, read_episode, write_episode

SHIPPED = Path(__file__).resolve().parents[1] / "recordings" / "teleop-z-200"
CREATED = "2025-03-04T05:06:07Z"


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    """Three shipped episodes (format 1, written before the Foxglove channels)."""
    d = tmp_path_factory.mktemp("demos")
    for f in sorted(SHIPPED.glob("*.mcap"))[:3]:
        shutil.copy(f, d)
    return d


def test_minari_export_loads_with_minari(demo_dir, tmp_path, monkeypatch):
    minari = pytest.importorskip("minari")
    from teleop.minari_export import export_minari

    root = tmp_path / "datasets"
    result = export_minari(demo_dir, "goal-sagail/z3", datasets_dir=root)
    assert result.dataset_id == "goal-sagail/z3-v0" and result.episodes == 3 and result.path.is_dir()
    assert not list(root.glob(".*partial"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    ds = minari.load_dataset("goal-sagail/z3-v0")
    assert ds.total_episodes == 3 and ds.total_steps == 300
    stored = load_episodes(demo_dir).episodes
    for ep_data, ep in zip(ds.iterate_episodes(), stored, strict=True):
        assert np.array_equal(ep_data.observations["observation"], ep.observations)
        assert np.array_equal(ep_data.observations["achieved_goal"], ep.achieved_goals)
        assert np.array_equal(ep_data.observations["desired_goal"][:-1], ep.desired_goals)
        assert np.array_equal(ep_data.actions, ep.actions) and np.array_equal(ep_data.rewards, ep.rewards)
        assert not ep_data.terminations.any() and ep_data.truncations[-1] and not ep_data.truncations[:-1].any()
    meta = list(ds.storage.get_episode_metadata([0]))[0]
    assert meta["seed"] == stored[0].metadata["seed"]
    assert meta["goal_sagail"]["episode_id"] == "episode_000000"
    assert meta["options"]["goal_quat"] == stored[0].metadata["goal_quat"]
    env = ds.recover_environment()
    try:
        obs, _ = env.reset(seed=meta["seed"])
        assert obs["observation"].shape == (61,) and env.spec.max_episode_steps == 100
    finally:
        env.close()
    with pytest.raises(ValueError, match="exists already"):
        export_minari(demo_dir, "goal-sagail/z3-v0", datasets_dir=root)


def test_export_cli_and_lerobot_refusal(demo_dir, tmp_path, capsys):
    pytest.importorskip("minari")
    from sagail.cli import main

    assert main(["export", str(demo_dir), "--out", "z", "--datasets-dir", str(tmp_path)]) == 0
    assert (tmp_path / "z-v0" / "data").is_dir()
    assert main(["export", str(demo_dir), "--format", "lerobot", "--out", "z"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "lerobot is not offered" in err and "minari" in err


def _channels(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        out = {}
        for schema, channel, message in reader.iter_messages():
            out.setdefault(channel.topic, []).append((schema, message))
    return out


def test_foxglove_channels_validate_against_the_published_schemas(demo_dir, tmp_path):
    ep = read_episode(sorted(demo_dir.glob("*.mcap"))[0])
    assert ep.metadata["format"] == "goal-sagail-demo/1"  # the shipped file reads as it was
    path = write_episode(tmp_path / "episode_000000.mcap", ep, {"created": CREATED})
    assert read_episode(path).metadata["format"] == FORMAT
    chans = _channels(path)
    start = created_ns(CREATED)
    assert start > 1_700_000_000 * 10**9  # 2025, not 1970
    T = len(ep)
    for topic, name in foxglove.SCHEMAS.items():
        rows = chans[topic]
        assert len(rows) == T + 1
        schema, _ = rows[0]
        assert schema.name == f"foxglove.{name}" and schema.encoding == "jsonschema"
        published = json.loads((foxglove.SCHEMA_DIR / f"{name}.json").read_text())
        assert json.loads(schema.data) == published
        validator = jsonschema.Draft202012Validator(published)
        for t, (_, message) in enumerate(rows):
            assert message.log_time == start + t * 40_000_000
            body = json.loads(message.data)
            validator.validate(body)
            stamp = body["transforms"][0]["timestamp"] if topic == foxglove.TF_TOPIC else body["timestamp"] if (
                topic == foxglove.JOINT_STATES_TOPIC) else body["entities"][0]["timestamp"]  # fmt: skip
            assert stamp["sec"] * 10**9 + stamp["nsec"] == message.log_time
    for _, message in chans["/step"]:
        assert message.log_time >= start
    joints = json.loads(chans[foxglove.JOINT_STATES_TOPIC][7][1].data)["joints"]
    assert [j["name"] for j in joints][:3] == ["WRJ1", "WRJ0", "FFJ3"]
    assert joints[0]["position"] == pytest.approx(ep.observations[7, 0], abs=1e-6)
    with pytest.raises(jsonschema.ValidationError):  # the validator does check
        jsonschema.Draft202012Validator(published).validate({"transforms": [{"translation": "x"}]})


def test_the_tf_tree_gives_the_replay_link_poses(demo_dir):
    from shadowhand_env.rotations import multiply, rotate
    from teleop.replay import forward_kinematics

    ep = read_episode(sorted(demo_dir.glob("*.mcap"))[1])
    q = ep.observations[[0, 50], :24]
    world = {"world": (np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))}
    for parent, child, tr, rot in foxglove.link_transforms(q):
        pp, pq = world[parent]
        world[child] = (pp + rotate(pq, np.tile(tr, (2, 1))), multiply(pq, np.asarray(rot)))
    for link, (pos, quat) in forward_kinematics(q).items():
        assert np.allclose(world[link][0], pos, atol=1e-5), link
        assert np.allclose(np.abs(np.sum(world[link][1] * quat, axis=1)), 1.0, atol=1e-5), link


def test_other_goal_envs_get_the_scene_only(tmp_path):
    from teleop.episodes import Episode

    rng = np.random.default_rng(0)
    T = 4
    ep = Episode(observations=rng.normal(size=(T + 1, 25)), achieved_goals=rng.normal(size=(T + 1, 3)),
                 desired_goals=rng.normal(size=(T, 3)), actions=rng.normal(size=(T, 4)), rewards=np.zeros(T),
                 successes=np.ones(T, dtype=bool))  # fmt: skip
    chans = _channels(write_episode(tmp_path / "fetch.mcap", ep, {"env_id": "FetchPush-v4", "created": CREATED}))
    assert foxglove.SCENE_TOPIC in chans and foxglove.TF_TOPIC not in chans
    validator = jsonschema.Draft202012Validator(foxglove.schema("SceneUpdate"))
    for _, message in chans[foxglove.SCENE_TOPIC]:
        validator.validate(json.loads(message.data))


def test_replay_video_decodes_with_one_frame_per_state(demo_dir, tmp_path):
    cv2 = pytest.importorskip("cv2")
    from sagail.cli import main

    out = tmp_path / "v" / "demo.mp4"
    src = sorted(demo_dir.glob("*.mcap"))[0]
    assert main(["replay", str(src), "--video", str(out), "--video-size", "96x96"]) == 0
    assert out.exists() and not list(out.parent.glob("*partial*"))
    cap = cv2.VideoCapture(str(out))
    try:
        assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(25)
        frames = 0
        while True:
            ok, img = cap.read()
            if not ok:
                break
            frames += 1
            assert img.shape == (96, 96, 3)
    finally:
        cap.release()
    assert frames == len(read_episode(src)) + 1
