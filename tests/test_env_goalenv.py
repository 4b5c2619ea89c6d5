"""The env's GoalEnv surface beyond reward (termination, truncation, vector envs) and its render modes: the
target cube drawn in frames is visual only, so rendering never changes a trajectory."""

import gymnasium as gym
import numpy as np
import pytest

import shadowhand_env  # noqa: F401  (registers the ids)
from shadowhand_env.physics import DisplayError, HandPhysics, gui_available

Z = "ShadowHandBlockRotateZ-v0"


def _trajectory(render_mode, steps=20):
    env = gym.make(Z, render_mode=render_mode, render_size=(32, 32))
    obs, _ = env.reset(seed=5)
    rows = [obs["observation"]]
    rng = np.random.default_rng(1)
    for t in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, 20).astype(np.float32))
        rows.append(obs["observation"])
        if render_mode and t % 7 == 0:
            env.render()
    env.close()
    return np.asarray(rows)


def test_rendering_with_the_target_leaves_the_trajectory_bit_identical():
    assert np.array_equal(_trajectory(None), _trajectory("rgb_array"))


def test_the_target_is_visual_only_and_follows_the_goal():
    env = gym.make(Z, render_mode="rgb_array", render_size=(64, 64)).unwrapped
    env.reset(seed=0)
    ph = env.physics
    assert ph.target is not None
    import pybullet as pb

    assert pb.getCollisionShapeData(ph.target, -1, physicsClientId=ph.client) == ()
    assert pb.getDynamicsInfo(ph.target, -1, physicsClientId=ph.client)[0] == 0.0  # mass 0: never moves
    _, orn = pb.getBasePositionAndOrientation(ph.target, physicsClientId=ph.client)
    q = np.array([orn[3], *orn[:3]])
    assert min(np.abs(q - env.goal[3:]).max(), np.abs(q + env.goal[3:]).max()) < 1e-6
    assert env.render().shape == (64, 64, 3)
    env.close()
    assert gym.make(Z).unwrapped.physics.target is None  # no rendering asked: no extra body


def test_terminated_and_truncated_as_goalenv_defines_them():
    env = gym.make(Z)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    assert u.compute_terminated(obs["achieved_goal"], obs["desired_goal"], {}) is False
    assert u.compute_truncated(obs["achieved_goal"], obs["desired_goal"], {}) is False
    truncated = False
    for t in range(100):
        _, _, terminated, truncated, _ = env.step(u.rest_action)
        assert not terminated
        assert truncated == (t == 99)  # the TimeLimit wrapper, from max_episode_steps
    env.close()


def test_make_vec():
    envs = gym.make_vec(Z, num_envs=2)
    obs, _ = envs.reset(seed=0)
    assert obs["observation"].shape == (2, 61) and obs["desired_goal"].shape == (2, 7)
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert reward.shape == (2,) and not terminated.any() and not truncated.any()
    envs.close()


def test_human_mode_without_a_display_is_a_one_line_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    if gui_available():  # not Linux: pybullet opens a window there without an X display
        pytest.skip("a GUI can open on this platform")
    with pytest.raises(DisplayError, match=r"needs a display.*rgb_array") as exc:
        gym.make(Z, render_mode="human")
    assert "\n" not in str(exc.value)


def test_human_mode_selects_the_gui_connection(monkeypatch):
    import shadowhand_env.physics as physics

    seen = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(physics.pb, "connect", lambda mode: seen.append(mode) or -1)
    with pytest.raises(DisplayError, match="could not open"):
        HandPhysics(gui=True)
    assert seen == [physics.pb.GUI]
    assert "human" in shadowhand_env.ShadowHandBlockEnv.metadata["render_modes"]
