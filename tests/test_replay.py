"""Replay in rerun: the .rrd read back with rerun's own reader holds every link transform, the block and
target poses and the series at every step; FK agrees with PyBullet; re-simulation reproduces the file."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from sagail.cli import main
from shadowhand_env import joints as J
from shadowhand_env.goals import rotation_distance
from shadowhand_env.kinematics import BODIES
from teleop.episodes import Episode
from teleop.mcap_io import read_episode, write_episode
from teleop.replay import (
    DEFAULT_JOINTS,
    TARGET_OFFSET,
    forward_kinematics,
    hold_counter,
    leap_skeleton,
    replay,
    resimulate,
)

ENV_ID = "ShadowHandBlockRotateZ-v0"
LEAP_FIXTURE = "tests/fixtures/leap/grasp-2.json.lz"


def run_env(seed: int, T: int) -> Episode:
    """A real episode: the rest pose plus seeded noise, with the metadata the recorder writes."""
    import gymnasium as gym

    import shadowhand_env  # noqa: F401

    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=seed)
    u = env.unwrapped
    rng = np.random.default_rng(seed)
    O, AG, DG, A, R, S = [obs["observation"]], [obs["achieved_goal"]], [], [], [], []
    for _ in range(T):
        a = np.clip(u.rest_action + rng.normal(0.0, 0.05, 20), -1.0, 1.0).astype(np.float64)
        DG.append(obs["desired_goal"])
        obs, r, _, _, info = env.step(a)
        O.append(obs["observation"])
        AG.append(obs["achieved_goal"])
        A.append(a)
        R.append(r)
        S.append(info["is_success"])
    md = {
        "env_id": ENV_ID,
        "seed": seed,
        "initial_quat": np.asarray(u.initial_quat).tolist(),
        "goal_quat": np.asarray(DG[0][3:7]).tolist(),
        "source": "test",
        "created": "2025-01-01T00:00:00Z",
    }
    env.close()
    jt = J.actuators_to_joints(J.action_to_targets(np.array(A))) + 0.01  # stands in for retargeted targets
    return Episode(np.array(O), np.array(AG), np.array(DG), np.array(A), np.array(R), np.array(S, bool), md, jt)


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    """Two episodes: 100 steps with Leap frames, 12 steps without."""
    from teleop.leap import load_recording

    d = tmp_path_factory.mktemp("demos")
    frames = [f.raw for f in load_recording(LEAP_FIXTURE).frames]
    sf = [{"frame": frames[t % len(frames)], "timestamp_us": 5_000 + 40_000 * t} for t in range(100)]
    write_episode(d / "episode_0000.mcap", run_env(3, 100), source_frames=sf)
    write_episode(d / "episode_0001.mcap", run_env(4, 12))
    return d


def read_rrd(path) -> dict[str, dict]:
    """{entity: {"static": {component: value}, "step": [...], component: [rows...], timeline: [...]}}
    with rerun's own reader, rows of all chunks of an entity merged in step order."""
    from rerun.chunk import RrdReader

    out: dict[str, dict] = defaultdict(lambda: {"static": {}})
    for chunk in RrdReader(path).stream().to_chunks():
        rb = chunk.to_record_batch()
        cols = {n: rb.column(n).to_pylist() for n in rb.schema.names if n != "rerun.controls.RowId"}
        e = out[chunk.entity_path]
        if chunk.is_static:
            e["static"].update({k: v[-1] for k, v in cols.items()})
            continue
        for k, v in cols.items():
            e.setdefault(k, []).extend(v)
    for e in out.values():
        if "step" in e:
            order = np.argsort(e["step"], kind="stable")
            for k in list(e):
                if k != "static":
                    e[k] = [e[k][i] for i in order]
    return dict(out)


def first(rows) -> np.ndarray:
    """Per-row single instance (rerun stores every row as a list of instances)."""
    return np.array([r[0] for r in rows], dtype=np.float64)


@pytest.fixture(scope="module")
def saved(demo_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("rrd") / "demo.rrd"
    result = replay(demo_dir, save=out)
    return result, read_rrd(out)


def test_fk_matches_pybullet_link_poses():
    from shadowhand_env.physics import HandPhysics
    from shadowhand_env.rotations import angle_between, rotate

    rng = np.random.default_rng(0)
    qs = rng.uniform(J.JOINT_LOW, J.JOINT_HIGH, (5, J.N_JOINTS))
    fk = forward_kinematics(qs)
    assert set(fk) == {b.name for b in BODIES}
    ph = HandPhysics()
    try:
        for i, q in enumerate(qs):
            ph.set_joint_positions(q)
            for link, (pos, quat) in ph.link_poses().items():
                want = fk[link][0][i]
                if link == "forearm":  # pybullet gives the base's inertial frame: the box centre (URDF com)
                    want = want + rotate(fk[link][1][i], np.asarray(BODIES[0].shapes[0].pos))
                np.testing.assert_allclose(want, pos, atol=1e-6, err_msg=link)
                assert angle_between(fk[link][1][i], quat) < 1e-5, link
    finally:
        ph.close()


def test_rrd_holds_hand_block_target_and_series(demo_dir, saved):
    result, rrd = saved
    assert [r.lstrip("/") for r in result.episodes] == ["episode_0000", "episode_0001"]
    for name, path in (("episode_0000", "episode_0000.mcap"), ("episode_0001", "episode_0001.mcap")):
        ep = read_episode(demo_dir / path)
        T = len(ep)
        root = f"/{name}"
        states, after = list(range(T + 1)), list(range(1, T + 1))
        fk = forward_kinematics(ep.observations[:, :24])
        for b in BODIES:
            e = rrd[f"{root}/hand/{b.name}"]
            assert e["step"] == states, b.name
            np.testing.assert_allclose(first(e["Transform3D:translation"]), fk[b.name][0], atol=1e-6)
            xyzw = first(e["Transform3D:quaternion"])
            np.testing.assert_allclose(xyzw[:, [3, 0, 1, 2]], fk[b.name][1], atol=1e-6)
            if b.shapes:
                geom = rrd.get(f"{root}/hand/{b.name}/capsules") or rrd.get(f"{root}/hand/{b.name}/boxes")
                assert geom is not None and geom["static"], b.name
        assert rrd[f"{root}/hand/ffproximal/capsules"]["static"]["Capsules3D:radii"] == pytest.approx([0.01])
        block = rrd[f"{root}/block"]
        assert block["step"] == states
        np.testing.assert_allclose(first(block["Transform3D:translation"]), ep.observations[:, -7:-4], atol=1e-6)
        np.testing.assert_allclose(
            first(block["Transform3D:quaternion"])[:, [3, 0, 1, 2]], ep.observations[:, -4:], atol=1e-6
        )
        target = rrd[f"{root}/target"]
        assert target["step"] == states
        dg = np.concatenate([ep.desired_goals, ep.desired_goals[-1:]])
        np.testing.assert_allclose(first(target["Transform3D:translation"]), dg[:, :3] + TARGET_OFFSET, atol=1e-6)
        np.testing.assert_allclose(first(target["Transform3D:quaternion"])[:, [3, 0, 1, 2]], dg[:, 3:], atol=1e-6)
        assert rrd[f"{root}/target/cube"]["static"]["Boxes3D:colors"][0] & 0xFF < 255  # translucent
        series = {k.rsplit("/", 1)[1]: v for k, v in rrd.items() if k.startswith(f"{root}/series/")}
        assert series["goal_distance"]["step"] == states
        np.testing.assert_allclose(
            first(series["goal_distance"]["Scalars:scalars"]), rotation_distance(ep.achieved_goals, dg)
        )
        for key, want in (
            ("success", ep.successes.astype(float)),
            ("reward", ep.rewards),
            ("hold_steps", hold_counter(ep.successes)),
        ):
            assert series[key]["step"] == after, key
            np.testing.assert_array_equal(first(series[key]["Scalars:scalars"]), want)
        commanded = J.actuators_to_joints(J.action_to_targets(ep.actions))
        for j in DEFAULT_JOINTS:
            k = J.JOINT_INDEX[j]
            actual = rrd[f"{root}/joints/{j}/actual"]
            assert actual["step"] == states
            np.testing.assert_array_equal(first(actual["Scalars:scalars"]), ep.observations[:, k])
            cmd = rrd[f"{root}/joints/{j}/commanded"]
            assert cmd["step"] == after
            np.testing.assert_array_equal(first(cmd["Scalars:scalars"]), commanded[:, k])
            np.testing.assert_array_equal(
                first(rrd[f"{root}/joints/{j}/retargeted"]["Scalars:scalars"]), ep.joint_targets[:, k]
            )
        assert "episode_id" in rrd[f"{root}/info"]["static"]["TextDocument:text"][0]


def test_leap_skeleton_with_source_time(saved):
    from teleop.leap import load_recording

    _, rrd = saved
    pts, bones = rrd["/episode_0000/leap/points"], rrd["/episode_0000/leap/bones"]
    assert pts["step"] == list(range(100)) and bones["step"] == list(range(100))
    np.testing.assert_allclose(
        np.array(pts["source_time"], dtype="timedelta64[ns]").astype(np.int64), np.arange(100) * 40_000_000
    )
    frames = [f.raw for f in load_recording(LEAP_FIXTURE).frames]
    want_pts, want_bones = leap_skeleton(frames[:1])
    np.testing.assert_allclose(np.array(pts["Points3D:positions"][0]), want_pts[0], atol=1e-6)
    assert len(bones["LineStrips3D:strips"][0]) == len(want_bones[0]) >= 6  # five digits + knuckles
    assert len(want_pts[0]) >= 21  # palm + 5 x (mcp, pip, dip, tip) at least
    assert "/episode_0001/leap/points" not in rrd  # no source frames in that file


def test_leap_units_and_axes():
    """mm -> m, Leap y (up) -> world z: a point 100 mm above the device is 0.1 m above its offset."""
    from teleop.replay import LEAP_OFFSET

    frame = {
        "hands": [
            {
                "id": 1,
                "type": "right",
                "palmPosition": [0, 100, 0],
                "palmNormal": [0, -1, 0],
                "direction": [0, 0, -1],
            }
        ],
        "pointables": [],
    }
    pts, bones = leap_skeleton([frame, None])
    np.testing.assert_allclose(pts[0][0], LEAP_OFFSET + [0.0, 0.0, 0.1])
    assert pts[1].shape == (0, 3) and bones[1] == []


def test_one_episode_by_index_or_id(demo_dir, tmp_path):
    r = replay(demo_dir, episode=1, save=tmp_path / "one.rrd")
    assert r.episodes == ["/episode_0001"]
    r = replay(demo_dir, episode="episode_0000", save=tmp_path / "two.rrd", joints="all")
    assert r.episodes == ["/episode_0000"]
    rrd = read_rrd(tmp_path / "two.rrd")
    assert all(f"/episode_0000/joints/{j}/actual" in rrd for j in J.JOINT_NAMES)
    assert not [k for k in rrd if k.startswith("/episode_0001")]
    assert not list(tmp_path.glob("*.partial"))


def test_replay_of_100_steps_is_fast(saved):
    result, _ = saved
    assert result.seconds < 2.0


def test_camera_frames_are_jpeg(demo_dir, tmp_path):
    import cv2

    out = tmp_path / "cam.rrd"
    replay(demo_dir / "episode_0001.mcap", save=out, camera=True, camera_size=(48, 32))
    cam = read_rrd(out)["/episode_0001/camera"]
    assert cam["step"] == list(range(13))
    blob = np.array(cam["EncodedImage:blob"][5][0], dtype=np.uint8)
    img = cv2.imdecode(blob, cv2.IMREAD_COLOR)
    assert img.shape == (32, 48, 3) and img.std() > 1.0
    assert cam["EncodedImage:media_type"][0] == ["image/jpeg"]


def test_resim_reproduces_the_file_and_detects_a_change(demo_dir, tmp_path):
    ep = read_episode(demo_dir / "episode_0001.mcap")
    r = resimulate(ep)
    assert r.max_deviation == 0.0 and not r.reset_with_options
    obs = ep.observations.copy()
    obs[7, 3] += 1e-3
    write_episode(
        tmp_path / "tampered.mcap",
        Episode(obs, ep.achieved_goals, ep.desired_goals, ep.actions, ep.rewards, ep.successes, ep.metadata),
    )
    r = resimulate(read_episode(tmp_path / "tampered.mcap"))
    assert r.max_observation_deviation == pytest.approx(1e-3) and (r.worst_step, r.worst_component) == (7, 3)


def test_resim_of_a_policy_rollout_resets_from_its_seed(tmp_path):
    """A policy's rollout (`sagail evaluate --record`) stores the orientation at t = 0 as its initial one, not
    the spawn orientation; its seed alone reproduces the first state, so that is the reset re-simulated."""
    ep = run_env(5, 30)
    meta = dict(ep.metadata, initial_quat=ep.achieved_goals[0, 3:7].tolist())  # as learner.rollout writes it
    path = write_episode(tmp_path / "policy.mcap", Episode(ep.observations, ep.achieved_goals, ep.desired_goals,
                                                           ep.actions, ep.rewards, ep.successes, meta))  # fmt: skip
    r = resimulate(read_episode(path))
    assert r.max_deviation == 0.0 and not r.reset_with_options


def test_cli_save_and_resim(demo_dir, tmp_path, capsys):
    out = tmp_path / "cli.rrd"
    assert main(["replay", str(demo_dir), "--episode", "1", "--save", str(out)]) == 0
    assert out.is_file() and "1 episode(s)" in capsys.readouterr().out
    assert main(["replay", str(demo_dir / "episode_0001.mcap"), "--resim"]) == 0
    assert "largest deviation 0" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--joints", "FFJ9"], "unknown joint 'FFJ9'"),
        (["--episode", "7"], "holds 2 readable episodes"),
        (["--episode", "nope"], "no episode with that index or id"),
    ],
)
def test_cli_bad_arguments_one_line(demo_dir, tmp_path, capsys, args, message):
    assert main(["replay", str(demo_dir), "--save", str(tmp_path / "x.rrd"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "x.rrd").exists()


def test_bad_inputs_one_line(tmp_path, demo_dir, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["replay", str(tmp_path / "empty"), "--save", str(tmp_path / "a.rrd")]) == 2
    assert "no readable demo files" in capsys.readouterr().err
    junk = tmp_path / "junk.mcap"
    junk.write_text("not mcap")
    assert main(["replay", str(junk), "--save", str(tmp_path / "b.rrd")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "not an MCAP file" in err[-1] and err[-1].startswith("sagail replay: error:")
    # a damaged file among good ones: named, the good ones still replayed
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "episode_0000.mcap").write_bytes((demo_dir / "episode_0001.mcap").read_bytes())
    (mixed / "episode_0001.mcap").write_bytes((demo_dir / "episode_0001.mcap").read_bytes()[:300])
    assert main(["replay", str(mixed), "--save", str(tmp_path / "c.rrd")]) == 0
    captured = capsys.readouterr()
    assert "skipped" in captured.err and "episode_0001.mcap" in captured.err
    assert "1 episode(s)" in captured.out


def test_hold_counter():
    s = np.array([0, 1, 1, 0, 1, 1, 1, 0], bool)
    assert hold_counter(s).tolist() == [0, 1, 2, 0, 1, 2, 3, 0]
    assert hold_counter(np.zeros(0, bool)).tolist() == []


def test_live_view_fk_and_primitives_agree_with_the_replay_drawing():
    """The live view's one-configuration FK and world primitives are the replay's, to rounding."""
    from shadowhand_env.rotations import rotate
    from teleop.view import link_shapes, pose_one, world_primitives

    q = np.random.default_rng(3).uniform(-0.5, 0.5, J.N_JOINTS)
    fast, batched = pose_one(q), forward_kinematics(q[None])
    for link, (pos, quat) in batched.items():
        np.testing.assert_allclose(fast[link][0], pos[0], atol=1e-12)
        np.testing.assert_allclose(fast[link][1], quat[0], atol=1e-12)
    w = world_primitives(q)
    sh = next(s for s in link_shapes() if len(s.capsule_radii))
    pos, quat = batched[sh.link]
    np.testing.assert_allclose(w["capsule_starts"][0], pos[0] + rotate(quat[0], sh.capsule_starts[0]), atol=1e-12)
    assert len(w["capsule_radii"]) == sum(len(s.capsule_radii) for s in link_shapes())
