"""Demonstrations in and out: checking a demo set against the env, loading MCAP sets, generating demos.

Demos are `teleop.episodes.Episode`s; the learner relies on observations (T+1, obs), achieved_goals
(T+1, goal), desired_goals (T, goal), actions (T, act), rewards (T,), successes (T,) and
metadata["env_id"]. A set is refused, with the reason, when it was recorded on another env id or its
sizes differ from the env's: silently training on the wrong task's demos is worse than stopping.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from learner.runs import build_policy
from teleop.episodes import Episode


def validate_demos(episodes: list[Episode], env_id: str, obs_dim: int, goal_dim: int, act_dim: int,
                   max_len: int | None = None) -> None:  # fmt: skip
    """Raise ValueError naming the first demo that does not fit the env, and why."""
    for k, ep in enumerate(episodes):
        name = ep.path or f"demo {k}"
        rec_id = (ep.metadata or {}).get("env_id")
        if rec_id != env_id:
            raise ValueError(f"{name} was recorded on env {rec_id!r}, not {env_id!r}")
        t = len(ep.actions)
        if t < 1:
            raise ValueError(f"{name} is empty (0 steps)")
        want = {
            "observations": (t + 1, obs_dim), "achieved_goals": (t + 1, goal_dim),
            "desired_goals": (t, goal_dim), "actions": (t, act_dim),
        }  # fmt: skip
        for field, shape in want.items():
            got = np.shape(getattr(ep, field))
            if got != shape:
                raise ValueError(f"{name}: {field} has shape {got}, the env {env_id} needs {shape}")
        if np.shape(ep.rewards) != (t,):
            raise ValueError(f"{name}: rewards has shape {np.shape(ep.rewards)}, needs ({t},)")
        if max_len is not None and t > max_len:
            raise ValueError(f"{name} has {t} steps, more than the {max_len} the buffer holds")
        for field in ("observations", "achieved_goals", "desired_goals", "actions", "rewards"):
            if not np.all(np.isfinite(getattr(ep, field))):
                raise ValueError(f"{name}: {field} holds NaN or inf")


def load_demo_dir(path: str | Path) -> list[Episode]:
    """Read an MCAP demo set with the recorder's reader; damaged files are reported and skipped."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"demo folder {path} does not exist")
    try:
        from teleop.mcap_io import load_episodes  # lazy: the reader pulls in mcap
    except ImportError as exc:
        raise ValueError(f"cannot read MCAP demos: teleop.mcap_io.load_episodes is unavailable ({exc})") from exc
    result = load_episodes(path)
    episodes = list(getattr(result, "episodes", result))
    for err in getattr(result, "errors", []) or []:
        where, why = err if isinstance(err, tuple) and len(err) == 2 else (err, "unreadable")
        print(f"warning: skipped demo {where}: {why}", file=sys.stderr)
    return episodes


def generate_demos(
    env_id: str,
    policy,
    n_episodes: int,
    seed: int = 0,
    max_attempts: int | None = None,
    source: str = "policy",
    num_envs: int = 4,
    min_hold_steps: int = 0,
) -> list[Episode]:
    """Run `policy(obs, ag, g) -> actions` (batched over `num_envs` envs) and keep the successful episodes
    (success at the last step, and the goal held for more than `min_hold_steps` steps; the recorder's hold
    rule is 5) as Episodes, until `n_episodes` are kept or `max_attempts` episodes have run. The metadata
    carries what the MCAP writer needs (env_id, seed, length, return, source, ...)."""
    from learner.envs import env_info, make_env
    from learner.rollout import longest_run, seeded_episodes

    envs = [make_env(env_id) for _ in range(max(1, min(num_envs, n_episodes)))]
    info = env_info(envs[0], env_id)
    rng = np.random.default_rng(seed)
    kept: list[Episode] = []
    max_attempts = max_attempts if max_attempts is not None else 10 * n_episodes
    try:
        for batch, i, ep_seed in seeded_episodes(envs, info.horizon, policy, rng, max_attempts, info.family.success):
            if len(kept) >= n_episodes:
                break
            if batch.successes[i, -1] and longest_run(batch.successes[i]) > min_hold_steps:
                kept.append(batch.to_episode(i, env_id, ep_seed, source, f"{len(kept):06d}"))
    finally:
        for env in envs:
            env.close()
    return kept


def generate_demos_from_run(run_dir, n_episodes: int, seed: int = 0, **kwargs) -> list[Episode]:
    """Demos from a trained run's deterministic policy (for a stronger expert set than the humans')."""
    cfg, _info, agent = build_policy(run_dir)
    return generate_demos(cfg.env_id, lambda o, ag, g: agent.act(o, g), n_episodes, seed,
                          source=f"policy:{cfg.algo}:{run_dir}", **kwargs)  # fmt: skip
