"""Tiny goal-conditioned envs for tests and for checking the learner without a simulator.

Both follow the GoalEnv contract the real envs follow (Dict observation with observation / achieved_goal /
desired_goal, sparse reward success - 1, batched `compute_reward`, `info["is_success"]`, fixed length,
truncation only), and both measure goals with `shadowhand_env.goals.GoalSpec`, so the learner sees the
same two goal families it sees on Fetch (position, 3-dim) and on the hand (rotation, 7-dim w,x,y,z).

- `PointReach-v0`: a point in the unit cube moves by at most `step` per axis a step; reach a 3-d goal
  within 0.05. Solved by DDPG+HER in a few CPU minutes.
- `ToyRotate-v0`: an orientation turned by an angular-velocity action; reach a goal quaternion within
  0.1 rad (the block task's rule, without physics). Goal 7-dim: position zeros + quaternion.

`scripted_expert(env_id)` returns a batched expert policy for each, used to make demo Episodes.
Importing this module registers both ids.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from shadowhand_env import rotations
from shadowhand_env.goals import GoalSpec

POINT_REACH = GoalSpec(kind="position", threshold=0.05)
TOY_ROTATE = GoalSpec(kind="rotation", threshold=0.1)


class PointReachEnv(gym.Env):
    """Kinematic point in [-1, 1]^3; start and goal uniform in [-range, range]^3."""

    metadata = {"render_modes": []}
    goal_spec = POINT_REACH

    def __init__(self, horizon: int = 20, step: float = 0.1, goal_range: float = 0.5):
        self.horizon, self.step_size, self.goal_range = horizon, step, goal_range
        self.distance_threshold = POINT_REACH.threshold
        box = lambda n, lim: spaces.Box(-lim, lim, (n,), dtype=np.float64)  # noqa: E731
        self.observation_space = spaces.Dict(
            {"observation": box(3, 1.0), "achieved_goal": box(3, 1.0), "desired_goal": box(3, 1.0)}
        )
        self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self._p = np.zeros(3)
        self._g = np.zeros(3)

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        return POINT_REACH.reward(achieved_goal, desired_goal)

    def _obs(self):
        return {
            "observation": self._p.copy(),
            "achieved_goal": self._p.copy(),
            "desired_goal": self._g.copy(),
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        r = self.goal_range
        self._p = self.np_random.uniform(-r, r, 3)
        self._g = self.np_random.uniform(-r, r, 3)
        return self._obs(), {"is_success": bool(POINT_REACH.success(self._p, self._g))}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self._p = np.clip(self._p + self.step_size * a, -1.0, 1.0)
        obs = self._obs()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"]))
        return obs, reward, False, False, {"is_success": reward == 0.0}


class ToyRotateEnv(gym.Env):
    """Orientation q (w,x,y,z) turned by an angular velocity action of at most `max_angle` rad a step."""

    metadata = {"render_modes": []}
    goal_spec = TOY_ROTATE

    def __init__(self, horizon: int = 20, max_angle: float = 0.25):
        self.horizon, self.max_angle = horizon, max_angle
        self.rotation_threshold = TOY_ROTATE.threshold
        box = lambda n: spaces.Box(-1.0, 1.0, (n,), dtype=np.float64)  # noqa: E731
        self.observation_space = spaces.Dict({"observation": box(4), "achieved_goal": box(7), "desired_goal": box(7)})
        self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self._q = np.array([1.0, 0, 0, 0])
        self._qg = np.array([1.0, 0, 0, 0])

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        return TOY_ROTATE.reward(achieved_goal, desired_goal)

    def _obs(self):
        ag = np.concatenate([np.zeros(3), self._q])
        g = np.concatenate([np.zeros(3), self._qg])
        return {"observation": self._q.copy(), "achieved_goal": ag, "desired_goal": g}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._q = rotations.random_uniform(self.np_random)
        self._qg = rotations.random_uniform(self.np_random)
        obs = self._obs()
        return obs, {"is_success": bool(TOY_ROTATE.success(obs["achieved_goal"], obs["desired_goal"]))}

    def step(self, action):
        w = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) * self.max_angle
        angle = np.linalg.norm(w)
        if angle > 1e-12:
            self._q = rotations.canonical(rotations.multiply(rotations.from_axis_angle(w, angle), self._q))
        obs = self._obs()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"]))
        return obs, reward, False, False, {"is_success": reward == 0.0}


def scripted_expert(env_id: str, noise: float = 0.0, rng: np.random.Generator | None = None):
    """A batched expert for a toy env: policy(obs, ag, g) -> actions (n, 3) in [-1, 1]."""
    rng = rng if rng is not None else np.random.default_rng(0)

    def noisy(a):
        if noise > 0:
            a = a + noise * rng.standard_normal(a.shape)
        return np.clip(a, -1.0, 1.0)

    if env_id.startswith("PointReach"):
        step = gym.spec(env_id).kwargs.get("step", 0.1)
        return lambda obs, ag, g: noisy((g - ag) / step)
    if env_id.startswith("ToyRotate"):
        max_angle = gym.spec(env_id).kwargs.get("max_angle", 0.25)

        def rotate(obs, ag, g):
            dq = rotations.canonical(rotations.multiply(g[:, 3:7], rotations.conjugate(ag[:, 3:7])))
            angle = 2.0 * np.arccos(np.clip(dq[:, 0], -1.0, 1.0))
            s = np.sin(angle / 2)
            axis = np.where(s[:, None] > 1e-9, dq[:, 1:] / np.maximum(s, 1e-9)[:, None], 0.0)
            return noisy(axis * np.minimum(angle, max_angle)[:, None] / max_angle)

        return rotate
    raise ValueError(f"no scripted expert for {env_id!r}; toy ids: PointReach-v0, ToyRotate-v0")


TOY_ENV_IDS = ("PointReach-v0", "ToyRotate-v0")


def _register() -> None:
    for env_id, entry in zip(TOY_ENV_IDS, (PointReachEnv, ToyRotateEnv), strict=True):
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=entry, max_episode_steps=20, kwargs={"horizon": 20})


_register()
