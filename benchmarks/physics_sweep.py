"""Sweep physics settings: speed (random actions with resets) against the physical checks.

For each setting: control steps/s, the block-on-palm rate after 100 rest steps (Z and XYZ), the goal =
initial orientation success rate, the worst joint-tracking error 15 control steps after a command without
the block (tests/test_env.py's rule; "osc" where the error then grows: the servo oscillates), and what
DDPG+HER's exploration does to the block (benchmarks/learnability_probe.py: block on the hand after 100
steps, median largest yaw and tilt; MuJoCo's HandManipulateBlockRotateZ-v1 gives 1.00 / 15 / 24 deg).
Usage: python benchmarks/physics_sweep.py [--seeds 20] [--probe-episodes 20]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
from learnability_probe import probe  # beside this script

import shadowhand_env  # noqa: F401
from shadowhand_env import joints as J
from shadowhand_env.physics import HandPhysics, PhysicsConfig

SETTINGS = {
    "4 x 10 ms, 15 it, servo 10/s (default)": {},
    "10 x 4 ms, 15 it, servo 25/s (earlier)": {"substeps": 10, "timestep": 0.004, "servo_rate": 25.0},
    "20 x 2 ms, 30 it, servo 10/s": {"substeps": 20, "timestep": 0.002, "solver_iterations": 30},
    "10 x 4 ms, 15 it, servo 10/s": {"substeps": 10, "timestep": 0.004},
    "5 x 8 ms, 15 it, servo 10/s": {"substeps": 5, "timestep": 0.008},
    "4 x 10 ms, 10 it, servo 10/s": {"solver_iterations": 10},
    "4 x 10 ms, 15 it, servo 25/s": {"servo_rate": 25.0},
    "3 x 13.3 ms, 15 it, servo 10/s": {"substeps": 3, "timestep": 0.04 / 3},
    "4 x 10 ms, no finger contacts": {"finger_contacts": False},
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


def tracking(cfg: PhysicsConfig, trials: int = 10) -> tuple[float, bool]:
    """Worst error 15 control steps after a command (full range first, then random), and whether any joint
    then moved away from its target again over the next 10 steps (an oscillating servo)."""
    ph = HandPhysics(cfg)
    ph.hide_block()
    rng = np.random.default_rng(0)
    worst, oscillates = 0.0, False
    for k in range(trials):
        a0, a1 = (-np.ones(20), np.ones(20)) if k == 0 else (rng.uniform(-1, 1, 20), rng.uniform(-1, 1, 20))
        ph.set_joint_positions(J.actuators_to_joints(J.action_to_targets(a0)))
        target = J.actuators_to_joints(J.action_to_targets(a1))
        errors = []
        for _ in range(25):
            ph.command(target)
            ph.step()
            errors.append(float(np.abs(ph.joint_state()[0] - target).max()))
        worst = max(worst, errors[14])
        oscillates |= max(errors[15:]) > errors[14] + 1e-3
    ph.close()
    return worst, oscillates


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--probe-episodes", type=int, default=20)
    args = ap.parse_args()
    print(f"{'setting':40s} {'steps/s':>8s} {'held Z':>7s} {'goal Z':>7s} {'held XYZ':>8s} {'goal XYZ':>8s} "
          f"{'track err':>9s} {'explore: on hand':>16s} {'yaw':>5s} {'tilt':>5s}")  # fmt: skip
    for name, kw in SETTINGS.items():
        cfg = PhysicsConfig(**kw)
        sp = speed(cfg)
        hz, gz = holding(cfg, "ShadowHandBlockRotateZ-v0", args.seeds)
        hx, gx = holding(cfg, "ShadowHandBlockRotateXYZ-v0", args.seeds)
        err, osc = tracking(cfg)
        track = f"{err:.3f}" + (" osc" if osc else "")
        r = probe("ShadowHandBlockRotateZ-v0", "ddpg", args.probe_episodes, physics=cfg)
        print(f"{name:40s} {sp:8.0f} {hz:7.2f} {gz:7.2f} {hx:8.2f} {gx:8.2f} {track:>9s} {r['on_palm_end']:16.2f} "
              f"{r['yaw_deg']:5.0f} {r['tilt_deg']:5.0f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
