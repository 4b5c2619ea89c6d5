"""Sweep physics settings: speed (random actions with resets) against the physical checks.

For each setting: control steps/s, the block-on-palm rate after 100 rest steps (Z and XYZ), the goal =
initial orientation success rate, and the worst joint-tracking error after 10 steps without the block.
Usage: python benchmarks/physics_sweep.py [--seeds 20]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import shadowhand_env  # noqa: F401
from shadowhand_env import joints as J
from shadowhand_env.physics import HandPhysics, PhysicsConfig

SETTINGS = {
    "10 x 4 ms, 15 it (default)": {},
    "20 x 2 ms, 30 it": {"substeps": 20, "timestep": 0.002, "solver_iterations": 30},
    "20 x 2 ms, 10 it": {"substeps": 20, "timestep": 0.002, "solver_iterations": 10},
    "10 x 4 ms, 30 it": {"solver_iterations": 30},
    "8 x 5 ms, 15 it": {"substeps": 8, "timestep": 0.005},
    "6 x 6.7 ms, 15 it": {"substeps": 6, "timestep": 0.04 / 6},
    "5 x 8 ms, 15 it": {"substeps": 5, "timestep": 0.008},
    "5 x 8 ms, 50 it, servo 18/s": {"substeps": 5, "timestep": 0.008, "solver_iterations": 50, "servo_rate": 18.0},
    "10 x 4 ms, no finger contacts": {"finger_contacts": False},
}


def speed(cfg: PhysicsConfig, episodes: int = 4) -> float:
    env = gym.make("ShadowHandBlockRotateZ-v0", physics=cfg).unwrapped
    env.action_space.seed(0)
    env.reset(seed=0)
    t = time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=ep)
        for _ in range(100):
            env.step(env.action_space.sample())
    rate = episodes * 100 / (time.perf_counter() - t)
    env.close()
    return rate


def holding(cfg: PhysicsConfig, env_id: str, seeds: int) -> tuple[float, float]:
    env = gym.make(env_id, physics=cfg).unwrapped
    held = reached = 0
    for s in range(seeds):
        obs, _ = env.reset(seed=s)
        env.reset(seed=s, options={"goal_quat": obs["achieved_goal"][3:]})
        for _ in range(100):
            obs, _, _, _, info = env.step(env.rest_action)
        held += info["block_on_palm"]
        reached += info["is_success"]
    env.close()
    return held / seeds, reached / seeds


def tracking(cfg: PhysicsConfig, trials: int = 10) -> float:
    ph = HandPhysics(cfg)
    ph.hide_block()
    rng = np.random.default_rng(0)
    worst = 0.0
    for k in range(trials):
        a0, a1 = (-np.ones(20), np.ones(20)) if k == 0 else (rng.uniform(-1, 1, 20), rng.uniform(-1, 1, 20))
        ph.set_joint_positions(J.actuators_to_joints(J.action_to_targets(a0)))
        target = J.actuators_to_joints(J.action_to_targets(a1))
        for _ in range(10):
            ph.command(target)
            ph.step()
        worst = max(worst, float(np.abs(ph.joint_state()[0] - target).max()))
    ph.close()
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    print(f"{'setting':28s} {'steps/s':>8s} {'held Z':>7s} {'goal Z':>7s} {'held XYZ':>8s} {'goal XYZ':>8s} "
          f"{'track err':>9s}")  # fmt: skip
    for name, kw in SETTINGS.items():
        cfg = PhysicsConfig(**kw)
        sp = speed(cfg)
        hz, gz = holding(cfg, "ShadowHandBlockRotateZ-v0", args.seeds)
        hx, gx = holding(cfg, "ShadowHandBlockRotateXYZ-v0", args.seeds)
        print(f"{name:28s} {sp:8.0f} {hz:7.2f} {gz:7.2f} {hx:8.2f} {gx:8.2f} {tracking(cfg):9.3f}", flush=True)


if __name__ == "__main__":
    main()
