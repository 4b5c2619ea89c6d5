"""PyBullet Shadow Hand block-rotation environments; importing registers the gymnasium ids."""

from gymnasium.envs.registration import register, registry

from shadowhand_env.block_env import EPISODE_STEPS, ShadowHandBlockEnv

ENV_IDS = {
    "ShadowHandBlockRotateZ-v0": "z",
    "ShadowHandBlockRotateParallel-v0": "parallel",
    "ShadowHandBlockRotateXYZ-v0": "xyz",
}

for _id, _mode in ENV_IDS.items():
    if _id not in registry:
        register(
            id=_id,
            entry_point="shadowhand_env.block_env:ShadowHandBlockEnv",
            kwargs={"rotation_mode": _mode},
            max_episode_steps=EPISODE_STEPS,
        )

__all__ = ["ENV_IDS", "EPISODE_STEPS", "ShadowHandBlockEnv"]
