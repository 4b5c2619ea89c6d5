"""`sagail` with the Z task under the env's earlier physics registered as `ShadowHandBlockRotateZEarlierPhysics-v0`.

The earlier physics (servo 25/s, 10 substeps of 4 ms) is the setting DDPG+HER did not learn the Z task with;
docs/results.md 1.1 trains it beside the current physics and MuJoCo's task:

    python scripts/train_earlier_physics.py train --algo ddpg-her --env ShadowHandBlockRotateZEarlierPhysics-v0 \\
        --preset cpu --epochs 375 --seed 0 --threads 1 \\
        --out runs/learnability/ShadowHandBlockRotateZEarlierPhysics-v0/ddpg-her-s0

Every argument goes to the `sagail` command line unchanged.
"""

from __future__ import annotations

import sys

import gymnasium as gym

from sagail.cli import main
from shadowhand_env.physics import PhysicsConfig

EARLIER = PhysicsConfig(servo_rate=25.0, substeps=10, timestep=0.004)

if __name__ == "__main__":
    gym.register("ShadowHandBlockRotateZEarlierPhysics-v0", entry_point="shadowhand_env.block_env:ShadowHandBlockEnv",
                 max_episode_steps=100, kwargs={"rotation_mode": "z", "physics": EARLIER})  # fmt: skip
    sys.exit(main(sys.argv[1:]))
