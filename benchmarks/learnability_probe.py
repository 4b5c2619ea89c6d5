"""What an untrained DDPG+HER agent sees: block statistics under exploration, PyBullet env vs MuJoCo's.

HER learns only from what exploration achieves. Before any learning the actor outputs ~0 (the centre of
every actuator's range), and DDPG explores around it: with probability `random_eps` a uniform action,
otherwise the actor's action plus N(0, noise_eps). This plays that behaviour (and pure random actions) in
each env and reports, over the same number of episodes:

- on palm at the end: share of episodes whose block is still on the hand after 100 steps;
- |yaw turned|: median over episodes of the largest yaw change from the start (degrees);
- tilt: median of the largest tilt of the block's axes from their start (degrees; a Z goal needs it flat);
- HER signal: share of (t, future t') pairs that are *not* already solved (d(ag_t, ag_t') >= 0.1 rad)
  while the block stays on the hand: relabelled goals that need an action to reach;
- success: share of episodes that touch the sampled goal at any step.

Usage: python benchmarks/learnability_probe.py [--episodes 30] [--envs ShadowHandBlockRotateZ-v0 ...]
       [--physics servo_rate=25 substeps=10 timestep=0.004]   (PhysicsConfig fields for the PyBullet env)
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

from shadowhand_env.physics import PhysicsConfig
from shadowhand_env.rotations import angle_between, rotate

# The physics DDPG+HER did not learn the Z task with (servo 25/s, 10 x 4 ms): the comparison's other side.
EARLIER_PHYSICS = PhysicsConfig(servo_rate=25.0, substeps=10, timestep=0.004)


def make(env_id: str, **kwargs):
    if env_id.startswith("ShadowHand"):
        import shadowhand_env  # noqa: F401
    else:
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
    return gym.make(env_id, **kwargs).unwrapped


def on_hand(env, env_id: str, obs) -> bool:
    if env_id.startswith("ShadowHand"):
        return bool(env.block_on_palm(obs["achieved_goal"][:3]))
    return bool(obs["achieved_goal"][2] > 0.04)  # Gymnasium-Robotics' own on-palm test at reset


def policy(kind: str, rng: np.random.Generator, dim: int, noise: float, random_eps: float) -> np.ndarray:
    if kind == "zero":
        return np.zeros(dim)
    if kind == "random":
        return rng.uniform(-1, 1, dim)
    a = np.clip(rng.normal(0.0, noise, dim), -1, 1)  # DDPG exploration around an actor output of ~0
    return rng.uniform(-1, 1, dim) if rng.random() < random_eps else a


def probe(
    env_id: str,
    kind: str,
    episodes: int,
    seed: int = 0,
    noise: float = 0.2,
    random_eps: float = 0.3,
    explore: np.ndarray | None = None,
    **env_kwargs,
) -> dict:
    """`explore`: a mask of the actuators that explore (the others stay at the centre action); None: all."""
    env = make(env_id, **env_kwargs)
    rng = np.random.default_rng(seed)
    on_end, yaw, tilt, signal, success, touched = [], [], [], [], [], []
    t0 = time.perf_counter()
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        ags, ons = [obs["achieved_goal"].copy()], [on_hand(env, env_id, obs)]
        hit = False
        for _ in range(100):
            a = policy(kind, rng, env.action_space.shape[0], noise, random_eps)
            obs, _, _, _, info = env.step(a if explore is None else np.where(explore, a, 0.0))
            ags.append(obs["achieved_goal"].copy())
            ons.append(on_hand(env, env_id, obs))
            hit |= bool(info["is_success"])
        ags, ons = np.array(ags), np.array(ons)
        q = ags[:, 3:]
        z0 = rotate(q[0], np.array([0.0, 0.0, 1.0]))
        zs = rotate(q, np.broadcast_to([0.0, 0.0, 1.0], (len(q), 3)))
        tilt.append(np.degrees(np.arccos(np.clip(zs @ z0, -1, 1)).max()))
        fwd = rotate(q, np.broadcast_to([1.0, 0.0, 0.0], (len(q), 3)))
        yaws = np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))
        yaw.append(np.degrees(np.abs(yaws - yaws[0]).max()))
        on_end.append(ons[-1])
        i, j = np.triu_indices(len(q), 1)
        d = angle_between(q[i], q[j])
        signal.append(float(np.mean((d >= 0.1) & ons[j])))
        success.append(hit)
        touched.append(float(np.mean(ons)))
    env.close()
    return {
        "env": env_id, "policy": kind, "episodes": episodes,
        "on_palm_end": float(np.mean(on_end)), "on_palm_steps": float(np.mean(touched)),
        "yaw_deg": float(np.median(yaw)), "tilt_deg": float(np.median(tilt)),
        "her_signal": float(np.mean(signal)), "success": float(np.mean(success)),
        "s": time.perf_counter() - t0,
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--envs", nargs="+", default=["ShadowHandBlockRotateZ-v0", "HandManipulateBlockRotateZ-v1"])
    ap.add_argument("--policies", nargs="+", default=["zero", "ddpg", "random"])
    ap.add_argument("--noise", type=float, default=0.2)
    ap.add_argument("--random-eps", type=float, default=0.3)
    ap.add_argument("--actuators", nargs="*", type=int, default=None, metavar="K",
                    help="only these actuators explore (action indices; e.g. 0 1 = the wrist)")  # fmt: skip
    ap.add_argument("--physics", nargs="*", default=[], metavar="FIELD=VALUE", help="PhysicsConfig overrides")
    args = ap.parse_args()
    physics = PhysicsConfig(
        **{k: type(getattr(PhysicsConfig(), k))(v) for k, v in (a.split("=", 1) for a in args.physics)}
    )
    print(f"{'env':32s} {'policy':7s} {'on palm end':>11s} {'on palm':>8s} {'|yaw| deg':>9s} {'tilt deg':>8s} "
          f"{'HER signal':>10s} {'success':>7s}")  # fmt: skip
    for env_id in args.envs:
        for kind in args.policies:
            kw = {"physics": physics} if env_id.startswith("ShadowHand") else {}
            mask = None if args.actuators is None else np.isin(np.arange(20), args.actuators)
            r = probe(env_id, kind, args.episodes, args.seed, args.noise, args.random_eps, mask, **kw)
            print(f"{env_id:32s} {kind:7s} {r['on_palm_end']:11.2f} {r['on_palm_steps']:8.2f} {r['yaw_deg']:9.1f} "
                  f"{r['tilt_deg']:8.1f} {r['her_signal']:10.3f} {r['success']:7.2f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
