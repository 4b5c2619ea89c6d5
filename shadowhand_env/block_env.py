"""The block-rotation task on the PyBullet Shadow Hand (mirrors Gymnasium-Robotics HandManipulateBlockRotate*).

Physics (hand, block, stepping) lives in `physics`; this module is the task: goal sampling, reset
procedure, observation layout, reward. Variants are registration arguments (`rotation_mode`).

Observation (61): 24 joint positions, 24 joint velocities, block linear and angular velocity (6), block
position (3), block quaternion w,x,y,z (4). Goals (7): block position + quaternion. Action (20): absolute
joint targets in [-1, 1] (see `joints.action_to_targets`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from enum import Enum
from itertools import permutations, product

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from shadowhand_env import joints as J
from shadowhand_env.goals import BLOCK_ROTATION
from shadowhand_env.physics import BLOCK_REST_XY, PALM_SURFACE_Z, HandPhysics, PhysicsConfig
from shadowhand_env.rotations import canonical, from_axis_angle, from_matrix, multiply, rotate

OBS_DIM = 61
GOAL_DIM = 7
EPISODE_STEPS = 100
SETTLE_STEPS = 10
MAX_RESET_TRIES = 20
MAX_EXTRA_SETTLE_STEPS = 40
RESAMPLE_AFTER = 3
REST_LINEAR_SPEED = 0.02  # m/s: below this (and the angular bound) a settled block counts as resting
REST_ANGULAR_SPEED = 0.3  # rad/s

# The start pose: fingers gently curled and the thumb folded beside the palm, so that the block rests
# in a shallow cradle. Joints not named are 0.
REST_POSE = {"FFJ2": 0.15, "MFJ2": 0.15, "RFJ2": 0.15, "LFJ2": 0.15,
             "FFJ1": 0.2, "MFJ1": 0.2, "RFJ1": 0.2, "LFJ1": 0.2}  # fmt: skip


class RotationMode(str, Enum):
    Z = "z"
    PARALLEL = "parallel"
    XYZ = "xyz"


def _parallel_quats() -> np.ndarray:
    """The 24 rotations that map the cube's faces onto axis-aligned faces."""
    mats = []
    for perm in permutations(range(3)):
        for signs in product((-1.0, 1.0), repeat=3):
            m = np.zeros((3, 3))
            m[range(3), perm] = signs
            if np.linalg.det(m) > 0:
                mats.append(m)
    return from_matrix(np.array(mats))


PARALLEL_QUATS = _parallel_quats()


def sample_rotation(mode: RotationMode, rng: np.random.Generator) -> np.ndarray:
    """A block orientation (w,x,y,z) for the mode, as Gymnasium-Robotics samples initial states and goals."""
    z = from_axis_angle([0.0, 0.0, 1.0], rng.uniform(-np.pi, np.pi))
    if mode is RotationMode.Z:
        return canonical(z)
    if mode is RotationMode.PARALLEL:
        return canonical(multiply(z, PARALLEL_QUATS[rng.integers(len(PARALLEL_QUATS))]))
    axis = rng.uniform(-1.0, 1.0, 3)
    return canonical(from_axis_angle(axis, rng.uniform(-np.pi, np.pi)))


def rest_joint_positions() -> np.ndarray:
    q = np.zeros(J.N_JOINTS)
    for name, v in REST_POSE.items():
        q[J.JOINT_INDEX[name]] = v
    for follower, leader in J.COUPLED.items():
        q[J.JOINT_INDEX[follower]] = q[J.JOINT_INDEX[leader]]
    return q


class ShadowHandBlockEnv(gym.Env):
    """Goal-conditioned, sparse-reward block rotation with a 25 Hz absolute-position-controlled hand."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 25}

    def __init__(
        self,
        rotation_mode: str = "z",
        render_mode: str | None = None,
        physics: PhysicsConfig | None = None,
        render_size: tuple[int, int] = (256, 256),
    ) -> None:
        self.rotation_mode = RotationMode(rotation_mode)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.render_size = render_size
        self.goal_spec = BLOCK_ROTATION
        # The target cube exists only where frames are drawn; "human" is PyBullet's own GUI window.
        self.physics = HandPhysics(physics, gui=render_mode == "human", show_target=render_mode is not None)
        self.dt = self.physics.config.control_dt
        self.rest_joints = rest_joint_positions()
        self.rest_action = J.joints_to_action(self.rest_joints).astype(np.float32)
        # Where a resting block sits: the goal's position part (rotation tasks score orientation only,
        # plus the on-palm tolerance in `goals.BLOCK_ROTATION`).
        self.rest_block_position = np.array([BLOCK_REST_XY[0], BLOCK_REST_XY[1],
                                             PALM_SURFACE_Z + self.physics.config.block_half_size])  # fmt: skip
        box = spaces.Box(-np.inf, np.inf, shape=(GOAL_DIM,), dtype=np.float64)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64),
                "achieved_goal": box,
                "desired_goal": box,
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(J.N_ACTUATORS,), dtype=np.float32)
        self.goal = np.concatenate([self.rest_block_position, [1.0, 0.0, 0.0, 0.0]])
        self.initial_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.reset_tries = 0

    # -- gymnasium API ---------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        rng = self.np_random
        # Draw both samples whatever the options say, so that the placement noise after them is the same:
        # reset(seed=s, options=<what seed s sampled>) reproduces reset(seed=s) exactly.
        initial, goal = sample_rotation(self.rotation_mode, rng), sample_rotation(self.rotation_mode, rng)
        if options.get("initial_quat") is not None:
            initial = _quat_option(options["initial_quat"], "initial_quat")
        if options.get("goal_quat") is not None:
            goal = _quat_option(options["goal_quat"], "goal_quat")
        self.goal = np.concatenate([self.rest_block_position, goal])
        self.physics.set_target_pose(self.goal[:3], self.goal[3:7])
        for tries in range(1, MAX_RESET_TRIES + 1):
            self._place(initial, rng)
            if self._block_at_rest():
                break
            # A few orientations (a block landing on an edge near the palm's rim) roll off whatever the
            # position noise: after a few tries draw a new orientation, unless the caller fixed it.
            if tries % RESAMPLE_AFTER == 0:
                fresh = sample_rotation(self.rotation_mode, rng)  # drawn either way: same stream
                if options.get("initial_quat") is None:
                    initial = fresh
        else:
            raise RuntimeError(f"reset: block did not settle on the palm in {MAX_RESET_TRIES} tries")
        self.initial_quat = initial
        self.reset_tries = tries
        obs = self.observe()
        return obs, {**self._info(obs), "reset_tries": tries}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (J.N_ACTUATORS,):
            raise ValueError(f"action must have shape ({J.N_ACTUATORS},), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or inf at index {int(np.flatnonzero(~np.isfinite(action))[0])}")
        targets = J.actuators_to_joints(J.action_to_targets(action))  # clips to [-1, 1]
        self.physics.command(targets)
        self.physics.step()
        obs = self.observe()
        at_goal = bool(self.goal_spec.success(obs["achieved_goal"], obs["desired_goal"]))
        info = self._info(obs, at_goal)
        reward = at_goal - 1.0  # = compute_reward(ag, g, info): the same goal test, computed once
        ag, g = obs["achieved_goal"], obs["desired_goal"]
        return obs, reward, self.compute_terminated(ag, g, info), self.compute_truncated(ag, g, info), info

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        """Sparse reward, batched over leading axes: 0 at the goal, -1 elsewhere."""
        return self.goal_spec.reward(achieved_goal, desired_goal)

    def compute_terminated(self, achieved_goal, desired_goal, info=None):
        """GoalEnv's termination: these are continuing tasks (hold the goal), never terminated early, as in
        Gymnasium-Robotics' hand envs."""
        return False

    def compute_truncated(self, achieved_goal, desired_goal, info=None):
        """GoalEnv's truncation: only the time limit ends an episode, and gymnasium's TimeLimit wrapper
        (max_episode_steps at registration) applies it."""
        return False

    def render(self):
        if self.render_mode == "rgb_array":
            return self.physics.render(*self.render_size)
        return None  # "human": PyBullet's window draws itself

    def close(self) -> None:
        self.physics.close()

    # -- the task's state, for callers that look or plan ahead -----------------------------------------
    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the current state, as `step` returns it."""
        q, dq = self.physics.joint_state()
        pos, quat, lin, ang = self.physics.block_state()
        quat = canonical(quat)
        achieved = np.concatenate([pos, quat])
        obs = np.concatenate([q, dq, lin, ang, pos, quat])
        return {"observation": obs, "achieved_goal": achieved, "desired_goal": self.goal.copy()}

    def block_on_palm(self, block_pos: np.ndarray | None = None) -> bool:
        """Whether the block (at `block_pos`, default where it is now) lies on the palm."""
        if block_pos is None:
            block_pos = self.physics.block_state()[0]
        # Block centre in the palm frame: local y is the palm normal (negative = above the palm face),
        # local x across the palm, local z toward the fingers.
        local = self.physics.in_palm_frame(block_pos)
        height = -local[1]
        return bool(0.0 < height < 0.09 and -0.07 < local[0] < 0.09 and -0.04 < local[2] < 0.14)

    def mirror(self, obs: dict, joint_targets: np.ndarray | None = None) -> None:
        """Put this env in the state an observation describes (joints, block, goal) with the hand
        commanded to `joint_targets`: a planning copy mirrors another env's scene this way."""
        self.goal = np.array(obs["desired_goal"], dtype=np.float64)
        self.physics.set_target_pose(self.goal[:3], self.goal[3:7])
        self.physics.set_state(obs["observation"], joint_targets)

    @contextmanager
    def checkpoint(self) -> Iterator[Callable[[], None]]:
        """Saves the world now; yields a function that puts it back. The saved state is freed at exit."""
        state = self.physics.save()
        try:
            yield lambda: self.physics.restore(state)
        finally:
            self.physics.remove_state(state)

    def step_joints(self, joint_targets: np.ndarray) -> None:
        """One control tick toward joint targets (radians, all 24 joints), without the action mapping."""
        self.physics.command(joint_targets)
        self.physics.step()

    # -- internals -------------------------------------------------------------------------------------
    def _place(self, quat: np.ndarray, rng: np.random.Generator) -> None:
        """Block above the palm with the sampled orientation, hand at rest, then settle."""
        ph = self.physics
        ph.reset_world()
        ph.set_joint_positions(self.rest_joints)
        ph.command(self.rest_joints)
        # Lift the block so its lowest corner clears the palm whatever its orientation.
        h = ph.config.block_half_size
        corners = rotate(quat, np.array(list(product((-h, h), repeat=3))))
        lift = -corners[:, 2].min() + 0.002
        xy = np.asarray(BLOCK_REST_XY) + rng.normal(0.0, 0.005, 2)
        ph.set_block_pose([xy[0], xy[1], PALM_SURFACE_Z + lift], quat)
        for _ in range(SETTLE_STEPS):
            ph.command(self.rest_joints)
            ph.step()
        # A block dropped on an edge may still be rocking: give it a little longer while it is on the palm.
        for _ in range(MAX_EXTRA_SETTLE_STEPS):
            if self._block_at_rest() or not self.block_on_palm():
                break
            ph.step()

    def _block_at_rest(self) -> bool:
        pos, _, lin, ang = self.physics.block_state()
        slow = np.linalg.norm(lin) < REST_LINEAR_SPEED and np.linalg.norm(ang) < REST_ANGULAR_SPEED
        return bool(slow) and self.block_on_palm(pos)

    def _info(self, obs, at_goal: bool | None = None) -> dict:
        on_palm = self.block_on_palm(obs["achieved_goal"][:3])
        if at_goal is None:
            at_goal = bool(self.goal_spec.success(obs["achieved_goal"], obs["desired_goal"]))
        return {"is_success": at_goal and on_palm, "block_on_palm": on_palm}


def _quat_option(q, name: str) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-6:
        raise ValueError(f"options[{name!r}] must be a finite non-zero quaternion [w, x, y, z], got {q.tolist()}")
    # A stored unit quaternion is used as it is: renormalising it would change its last bits, and the
    # contact dynamics would amplify that into a different episode.
    if abs(float(np.linalg.norm(q)) - 1.0) < 1e-9:
        return -q if q[0] < 0 else q
    return canonical(q)
