"""Making any gymnasium goal env by id, and reading its goal family from the env itself.

The learner never hard-codes an env id: `make_env` imports the package that registers an id family on
demand (toy ids here, `shadowhand_env` for ShadowHand*, `gymnasium_robotics` for Fetch*/HandManipulate*),
and `goal_family` takes the distance / success rule from the env: its own `goal_spec` when it has one,
otherwise the goal's shape (7-dim position + w,x,y,z quaternion -> rotation, 3-dim -> position) with the
threshold the env declares (`rotation_threshold` / `distance_threshold`). HER rewards are always the env's
own batched `compute_reward`, so relabelled rewards equal what the env would have paid.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from shadowhand_env.goals import GoalSpec

# C_comb of the paper, by goal family: 0.02 for Fetch (position) tasks, 0.25 for hand rotation tasks.
C_COMB_DEFAULT = {"position": 0.02, "rotation": 0.25}

_ID_PACKAGES: tuple[tuple[str, str, str], ...] = (
    ("PointReach", "learner.toy_env", ""),
    ("ToyRotate", "learner.toy_env", ""),
    ("ShadowHand", "shadowhand_env", ""),
    ("Fetch", "gymnasium_robotics", "pip install 'goal-sagail[gymrobotics]'"),
    ("HandManipulate", "gymnasium_robotics", "pip install 'goal-sagail[gymrobotics]'"),
    ("HandReach", "gymnasium_robotics", "pip install 'goal-sagail[gymrobotics]'"),
)


def _ensure_registered(env_id: str) -> None:
    if env_id in gym.registry:
        return
    for prefix, package, hint in _ID_PACKAGES:
        if env_id.startswith(prefix):
            try:
                module = importlib.import_module(package)
            except ImportError as exc:
                extra = f"; install it with: {hint}" if hint else ""
                raise ValueError(f"env {env_id!r} needs the package {package!r} ({exc}){extra}") from exc
            if env_id not in gym.registry and hasattr(module, "register_robotics_envs"):
                module.register_robotics_envs()  # older gymnasium-robotics register on request
            break
    if env_id not in gym.registry:
        raise ValueError(f"unknown env id {env_id!r}")


def make_env(env_id: str) -> gym.Env:
    _ensure_registered(env_id)
    return gym.make(env_id)


@dataclass(frozen=True)
class GoalFamily:
    """Distance / success of a goal family plus the env's batched sparse reward for HER."""

    spec: GoalSpec
    reward_fn: Callable[[np.ndarray, np.ndarray], np.ndarray]

    @property
    def kind(self) -> str:
        return self.spec.kind

    def distance(self, a, b) -> np.ndarray:
        return self.spec.distance(a, b)

    def success(self, ag, g) -> np.ndarray:
        return self.spec.success(ag, g)

    def reward(self, ag, g) -> np.ndarray:
        return np.asarray(self.reward_fn(ag, g), dtype=np.float64)


def goal_spec_from_env(env: gym.Env) -> GoalSpec:
    u = env.unwrapped
    spec = getattr(u, "goal_spec", None)
    if isinstance(spec, GoalSpec):
        return spec
    goal_dim = env.observation_space["desired_goal"].shape[0]
    if goal_dim == 7:  # position + quaternion (w, x, y, z): the hand block/egg/pen tasks
        ignore = getattr(u, "target_position", "ignore") == "ignore"
        return GoalSpec(kind="rotation", threshold=float(getattr(u, "rotation_threshold", 0.1)),
                        ignore_position=ignore)  # fmt: skip
    if goal_dim == 3:  # a position (Fetch, reach tasks)
        return GoalSpec(kind="position", threshold=float(getattr(u, "distance_threshold", 0.05)))
    raise ValueError(f"cannot tell the goal family of a {goal_dim}-dim goal; give the env a `goal_spec`")


def goal_family(env: gym.Env) -> GoalFamily:
    u = env.unwrapped
    spec = goal_spec_from_env(env)
    if hasattr(u, "compute_reward"):
        reward_fn = lambda ag, g: u.compute_reward(ag, g, {})  # noqa: E731
    else:
        reward_fn = spec.reward
    return GoalFamily(spec=spec, reward_fn=reward_fn)


@dataclass(frozen=True)
class EnvInfo:
    """Sizes the learner needs: dims, episode length T, action bound, and the goal family."""

    env_id: str
    obs_dim: int
    goal_dim: int
    act_dim: int
    horizon: int
    max_u: float
    family: GoalFamily


def env_info(env: gym.Env, env_id: str) -> EnvInfo:
    space = env.observation_space
    if not isinstance(space, gym.spaces.Dict) or not {"observation", "achieved_goal", "desired_goal"} <= set(
        space.spaces
    ):
        raise ValueError(f"env {env_id!r} is not a goal env (Dict observation/achieved_goal/desired_goal)")
    horizon = env.spec.max_episode_steps if env.spec is not None else None
    horizon = horizon or getattr(env.unwrapped, "horizon", None) or getattr(env.unwrapped, "max_episode_steps", None)
    if not horizon:
        raise ValueError(f"env {env_id!r} has no fixed episode length (max_episode_steps)")
    high = np.asarray(env.action_space.high, dtype=np.float64)
    if not np.allclose(high, high.flat[0]) or not np.allclose(env.action_space.low, -high):
        raise ValueError(f"env {env_id!r}: the learner needs a symmetric action box [-u, u]")
    return EnvInfo(
        env_id=env_id,
        obs_dim=int(space["observation"].shape[0]),
        goal_dim=int(space["desired_goal"].shape[0]),
        act_dim=int(env.action_space.shape[0]),
        horizon=int(horizon),
        max_u=float(high.flat[0]),
        family=goal_family(env),
    )
