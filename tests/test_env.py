"""The block-rotation env: API contract, determinism and the physical checks the learner relies on."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import shadowhand_env
from shadowhand_env import joints as J
from shadowhand_env.physics import HandPhysics, PhysicsConfig
from shadowhand_env.rotations import yaw

IDS = list(shadowhand_env.ENV_IDS)


def make(env_id="ShadowHandBlockRotateZ-v0", **kw):
    return gym.make(env_id, **kw).unwrapped


def with_joints(env, **targets) -> np.ndarray:
    q = env.rest_joints.copy()
    for name, v in targets.items():
        q[J.JOINT_INDEX[name]] = v
    return J.joints_to_action(q)


@pytest.mark.parametrize("env_id", IDS)
def test_check_env(env_id):
    env = make(env_id)
    check_env(env, skip_render_check=True)
    env.close()


def test_spaces_and_contract():
    env = gym.make("ShadowHandBlockRotateZ-v0")
    assert env.spec.max_episode_steps == 100
    u = env.unwrapped
    assert u.observation_space["observation"].shape == (61,)
    assert u.observation_space["desired_goal"].shape == (7,)
    assert u.action_space.shape == (20,)
    assert u.rest_action.shape == (20,) and np.all(np.abs(u.rest_action) <= 1)
    obs, info = env.reset(seed=3)
    assert set(info) >= {"is_success", "block_on_palm"}
    assert np.isclose(np.linalg.norm(obs["achieved_goal"][3:]), 1.0)
    assert np.array_equal(obs["observation"][-7:], obs["achieved_goal"])
    steps = 0
    while True:
        obs, reward, term, trunc, info = env.step(u.rest_action)
        steps += 1
        assert reward == u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert not term
        if trunc:
            break
    assert steps == 100
    env.close()


def test_compute_reward_is_batched():
    env = make()
    obs, _ = env.reset(seed=0)
    ag = np.stack([obs["achieved_goal"]] * 4)
    g = np.stack([obs["desired_goal"], obs["achieved_goal"], obs["achieved_goal"], obs["desired_goal"]])
    ag[2, :3] += 0.2  # block far from the palm: never a success
    r = env.compute_reward(ag, g, None)
    assert r.shape == (4,)
    assert list(r[1:3]) == [0.0, -1.0]


def _rollout(env, seed, actions, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    out = [obs["observation"]]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs["observation"])
    return np.array(out)


def test_determinism_bit_for_bit():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (40, 20))
    a, b = make(), make()
    _rollout(b, 99, actions[:10])  # b has run another episode before: history must not matter
    for seed in (7, 11, 29):  # seeds whose episodes once depended on PyBullet's stale contact caches
        assert np.array_equal(_rollout(a, seed, actions), _rollout(b, seed, actions)), seed
    a.close(), b.close()


def test_reset_options_reproduce_the_episode():
    """reset(seed) always reproduces; passing what the seed sampled as options does too, unless that
    reset had to draw a new orientation (the block rolled off a few times: a recorder then uses the seed)."""
    from shadowhand_env.block_env import RESAMPLE_AFTER

    env = make("ShadowHandBlockRotateXYZ-v0")
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (20, 20))
    checked = 0
    for seed in range(8):
        first = _rollout(env, seed, actions)
        assert np.array_equal(first, _rollout(env, seed, actions))
        if env.reset_tries <= RESAMPLE_AFTER:
            opts = {"initial_quat": env.initial_quat.tolist(), "goal_quat": env.goal[3:].tolist()}
            assert np.array_equal(first, _rollout(env, seed, actions, options=opts)), seed
            checked += 1
    assert checked >= 6
    env.close()


def _hold_rates(env_id, seeds):
    env = make(env_id)
    held = reached = 0
    for s in seeds:
        obs, _ = env.reset(seed=s)
        # Goal = the initial orientation (the settled one: an XYZ block may tip onto a face).
        env.reset(seed=s, options={"goal_quat": obs["achieved_goal"][3:]})
        for _ in range(100):
            _, _, _, _, info = env.step(env.rest_action)
        held += info["block_on_palm"]
        reached += info["is_success"]
    env.close()
    return held / len(seeds), reached / len(seeds)


@pytest.mark.parametrize("env_id", ["ShadowHandBlockRotateZ-v0", "ShadowHandBlockRotateXYZ-v0"])
def test_rest_action_holds_the_block_and_the_initial_goal_is_reachable(env_id):
    held, reached = _hold_rates(env_id, range(20))
    assert held >= 0.95 and reached >= 0.95


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["ShadowHandBlockRotateZ-v0", "ShadowHandBlockRotateXYZ-v0"])
def test_holding_over_200_resets(env_id):
    held, reached = _hold_rates(env_id, range(200))
    assert held >= 0.95 and reached >= 0.95


def test_joint_tracking_across_the_range_without_the_block():
    ph = HandPhysics()
    ph.hide_block()
    rng = np.random.default_rng(0)
    starts = [-np.ones(20), np.ones(20), *rng.uniform(-1, 1, (6, 20))]
    goals = [np.ones(20), -np.ones(20), *rng.uniform(-1, 1, (6, 20))]
    for a0, a1 in zip(starts, goals, strict=True):
        ph.set_joint_positions(J.actuators_to_joints(J.action_to_targets(a0)))
        target = J.actuators_to_joints(J.action_to_targets(a1))
        # The servo's time constant is 0.1 s, the MuJoCo hand's: a full-range command settles within
        # 15 control steps (0.6 s) and then stays there (no oscillation).
        for _ in range(15):
            ph.command(target)
            ph.step()
        err = np.abs(ph.joint_state()[0] - target)
        assert err.max() < 0.05, f"{J.JOINT_NAMES[int(err.argmax())]} off by {err.max():.3f} rad"
        for _ in range(10):
            ph.command(target)
            ph.step()
        later = np.abs(ph.joint_state()[0] - target)
        assert later.max() <= err.max() + 1e-3, f"{J.JOINT_NAMES[int(later.argmax())]} moved away from its target"
    ph.close()


@pytest.mark.parametrize("learnable", [True, False], ids=["default", "stiff"])
def test_exploration_keeps_the_block_on_the_hand_and_flat(learnability_probe, learnable):
    """What made DDPG+HER learn the Z task (docs/results.md): under DDPG's initial exploration (actions
    around the range centres) the MuJoCo hand keeps the block on the hand and within ~25 deg of flat. A
    servo much stiffer than MuJoCo's (25/s: the earlier setting) shakes it off and tumbles it."""
    cfg = PhysicsConfig() if learnable else learnability_probe.EARLIER_PHYSICS
    r = learnability_probe.probe("ShadowHandBlockRotateZ-v0", "ddpg", 12, physics=cfg)
    calm = r["on_palm_end"] == 1.0 and r["tilt_deg"] < 40.0
    assert calm == learnable, r


def test_the_block_can_be_turned_about_the_vertical_axis():
    env = make()
    obs, _ = env.reset(seed=0, options={"initial_quat": [1.0, 0, 0, 0]})
    y0 = yaw(obs["achieved_goal"][3:])
    # Swing the wrist about the palm normal: the block rides along on the palm.
    for target in np.linspace(0.0, -0.45, 10):
        for _ in range(2):
            obs, _, _, _, info = env.step(with_joints(env, WRJ1=target))
    turned = abs(np.angle(np.exp(1j * (yaw(obs["achieved_goal"][3:]) - y0))))
    assert turned >= 0.3 and info["block_on_palm"]
    env.close()


def test_fingers_push_the_block_round():
    env = make()
    obs, _ = env.reset(seed=0, options={"initial_quat": [1.0, 0, 0, 0]})
    y0 = yaw(obs["achieved_goal"][3:])
    curl = with_joints(env, MFJ2=1.57, MFJ1=1.3)  # the middle finger pushes one half of the face
    for _ in range(10):
        obs, _, _, _, info = env.step(curl)
    turned = abs(np.angle(np.exp(1j * (yaw(obs["achieved_goal"][3:]) - y0))))
    assert turned > 0.05 and info["block_on_palm"]
    env.close()


def test_bad_actions():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(19))
    bad = np.zeros(20)
    bad[4] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(bad)
    with pytest.raises(ValueError, match="goal_quat"):
        env.reset(seed=0, options={"goal_quat": [0, 0, 0, 0]})
    env.close()


def test_actions_outside_the_box_are_clipped():
    big = np.full(20, 3.0)
    a, b = make(), make()
    a.reset(seed=1)
    b.reset(seed=1)
    oa, *_ = a.step(big)
    ob, *_ = b.step(np.ones(20))
    assert np.array_equal(oa["observation"], ob["observation"])


def test_render_rgb_array():
    env = make(render_mode="rgb_array", render_size=(64, 48))
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.std() > 0
    env.close()


def test_a_planning_copy_mirrors_the_scene_and_rewinds():
    env, sim = make(), make()
    obs, _ = env.reset(seed=3)
    sim.reset(seed=0)
    sim.mirror(obs, env.rest_joints)
    assert np.array_equal(sim.observe()["desired_goal"], obs["desired_goal"])
    assert np.allclose(sim.observe()["observation"], obs["observation"], atol=1e-9)
    runs = []
    with sim.checkpoint() as rewind:
        for _ in range(2):
            rewind()
            for _ in range(5):
                sim.step_joints(env.rest_joints)
            runs.append(sim.observe())
    first, after = runs
    assert np.array_equal(after["observation"], first["observation"])  # the same start, the same rollout
    assert sim.block_on_palm() and sim.block_on_palm(after["achieved_goal"][:3])
    env.close()
    sim.close()
