"""Which episode returns count as "trivially solved" on the hand task: the figures behind `trivial_return`.

The authors' Goal-SAGAIL code keeps episodes with return >= -2 out of the expert buffer R_E on 50-step Fetch
episodes: the goal was met from the first steps, so the episode shows nothing worth imitating. For the
100-step hand episodes this prints what separates such episodes from the rest:

- a policy that only holds the block (every actuator at the rest pose the env resets to), over reset seeds:
  the share of resets whose goal is already met, and the returns with and without that;
- the shipped demos: how many have a return at or above each candidate threshold, and when they first meet
  their goal.

Usage: python benchmarks/trivial_threshold.py [--episodes 300] [--demos recordings/teleop-z-200]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import shadowhand_env  # noqa: F401  (registers the env ids)
from learner.demos import load_demo_dir

THRESHOLDS = (-1, -2, -4, -8, -16, -50)


def hold_policy_returns(env_id: str, episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Return of each episode under the hold-still policy, and whether its goal was met at reset."""
    env = gym.make(env_id)
    hold = env.unwrapped.rest_action
    returns, met_at_reset = np.zeros(episodes), np.zeros(episodes, dtype=bool)
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        met_at_reset[k] = env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], None) == 0
        done = False
        while not done:
            obs, r, terminated, truncated, _ = env.step(hold)
            returns[k] += r
            done = terminated or truncated
    env.close()
    return returns, met_at_reset


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="ShadowHandBlockRotateZ-v0")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--demos", default="recordings/teleop-z-200")
    args = p.parse_args()

    returns, met = hold_policy_returns(args.env, args.episodes, args.seed)
    print(f"hold-still policy, {args.episodes} resets of {args.env}:")
    print(f"  goal met at reset: {met.mean():.3f}; their returns: min {returns[met].min() if met.any() else '-'}")
    print(f"  other resets: max return {returns[~met].max():.0f}, median {np.median(returns[~met]):.0f}")

    demos = load_demo_dir(args.demos)
    demo_returns = np.array([float(ep.rewards.sum()) for ep in demos])
    first = np.array([int(np.argmax(ep.successes)) if ep.successes.any() else len(ep) for ep in demos])
    print(f"demos {args.demos}: {len(demos)}, median return {np.median(demo_returns):.1f}")
    print("  threshold | hold policy >= | demos >= | demos' first success step (max among them)")
    for th in THRESHOLDS:
        sel = demo_returns >= th
        worst_first = int(first[sel].max()) if sel.any() else "-"
        print(f"  {th:9d} | {np.mean(returns >= th):14.3f} | {int(sel.sum()):8d} | {worst_first}")


if __name__ == "__main__":
    main()
