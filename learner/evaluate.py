"""Evaluating a trained run, and recording its rollouts as MCAP demo files.

The policy runs without exploration noise on `episodes` fresh episodes (seeded, so two evaluations with
the same seed see the same start states and goals). Success is judged at the last step, as during
training. `record` writes each rollout with the recorder's writer `teleop.mcap_io.write_episode`,
imported only when asked for, so evaluation works without the MCAP side.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from learner.envs import make_env
from learner.rollout import seeded_episodes
from learner.runs import build_policy
from shadowhand_env.files import FolderLock


@dataclass
class EvalResult:
    episodes: int
    success_rate: float
    mean_return: float
    recorded: list[Path]


def _writer():
    try:
        from teleop.mcap_io import write_episode
    except ImportError as exc:
        raise ValueError(f"--record needs teleop.mcap_io.write_episode, which is unavailable ({exc})") from exc
    return write_episode


def evaluate_run(run_dir, episodes: int = 100, record: str | Path | None = None, seed: int = 12345,
                 only_successful: bool = False, num_envs: int | None = None, epoch: int | None = None,
                 keep: int | None = None, created: str | None = None,
                 env_id: str | None = None) -> EvalResult:  # fmt: skip
    """Run the policy (the latest, or the snapshot after `epoch`) on `episodes` episodes. With `keep`, stop
    once that many episodes have been recorded (a demo set of a fixed size from a policy that succeeds
    only sometimes); `episodes` is then the most that are attempted. A recorded set gets a session.json
    with the recorder's keys (every attempt, its goal distance, kept or why not), so `sagail analyze`
    reports its kept rate as it does for human sets. `created` fixes the files' time stamp (byte-equal
    sets from equal runs). `env_id` runs the policy on another env of the same sizes (`build_policy`)."""
    if keep is not None and (record is None or keep < 1):
        raise ValueError("keep needs record and must be at least 1")
    cfg, info, agent = build_policy(run_dir, epoch, env_id)
    write_episode = _writer() if record is not None else None
    rng = np.random.default_rng(seed)
    successes, returns, recorded, attempts = [], [], [], []
    source = f"policy:{cfg.algo}:{Path(run_dir).name}" + (f":epoch-{epoch}" if epoch is not None else "")
    source += f":trained-on-{cfg.env_id}" if info.env_id != cfg.env_id else ""
    out = Path(record) if record is not None else None
    settings = {"source": source, "env_id": info.env_id, "seed": seed}
    lock = FolderLock(out) if out is not None else None
    if out is not None:
        if out.exists() and not out.is_dir():
            raise ValueError(f"--record {out} exists and is not a directory")
        lock.acquire()  # one writer per folder (creates it)
        try:
            have = _own_output(out, settings)  # refuses a folder holding anything else before any env runs
        except BaseException:
            lock.release()
            raise
    n_envs = max(1, min(episodes, num_envs or cfg.num_envs))
    try:
        envs = [make_env(info.env_id) for _ in range(n_envs)]
    except BaseException:
        if lock is not None:
            lock.release()
        raise
    try:
        for batch, i, ep_seed in seeded_episodes(envs, info.horizon, lambda o, ag, g: agent.act(o, g), rng,
                                                 episodes, info.family.success):  # fmt: skip
            if keep is not None and len(recorded) >= keep:
                break  # episodes run past a full set are not part of it (nor of its kept rate)
            k = len(attempts)
            ok = bool(batch.successes[i, -1])
            successes.append(ok)
            returns.append(float(batch.returns[i]))
            take = write_episode is not None and (ok or not only_successful)
            path = out / f"episode_{k:06d}.mcap" if take else None
            if take and path.name not in have:  # a resumed evaluation keeps the files it already wrote
                write_episode(path, batch.to_episode(i, info.env_id, ep_seed, source, f"{k:06d}", created))
            if take:
                recorded.append(path)
            attempts.append(dict(
                attempt=k, seed=ep_seed, length=info.horizon, kept=take,
                reason=None if take else "not successful at the last step",
                file=path.name if take else None, success_steps=int(batch.successes[i].sum()),
                episode_return=float(batch.returns[i]),
                goal_distance=float(info.family.distance(batch.ag[i, 0], batch.g[i, 0])),
            ))  # fmt: skip
        if out is not None:
            _write_session(out, attempts, settings, episodes)
    finally:
        for env in envs:
            env.close()
        if lock is not None:
            lock.release()
    return EvalResult(len(attempts), float(np.mean(successes)), float(np.mean(returns)), recorded)


def _own_output(out: Path, settings: dict) -> set[str]:
    """The episode files already in `out` when it is this very evaluation's earlier output (same policy
    source, env and seed: the rollouts are seeded, so the files it holds are the ones it would write);
    any other content is stored demos, and recording over them is refused."""
    from teleop.mcap_io import read_episode
    from teleop.session import EPISODE_GLOB, SESSION_FILE

    if out.exists() and not out.is_dir():
        raise ValueError(f"--record {out} exists and is not a directory")
    session_path, files = out / SESSION_FILE, sorted(out.glob(EPISODE_GLOB)) if out.is_dir() else []
    if not files and not session_path.exists():
        return set()
    refuse = ValueError(f"--record {out} already holds demos not written by this evaluation; pick a new folder")
    if session_path.exists():
        try:
            stored = json.loads(session_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise refuse from None
        if not isinstance(stored, dict) or stored.get("settings") != settings:
            raise refuse
    else:  # killed before its session.json: each file says which policy wrote it
        for path in files:
            try:
                if read_episode(path).metadata.get("source") != settings["source"]:
                    raise refuse
            except ValueError:
                raise refuse from None
    return {p.name for p in files}


def _write_session(out: Path, attempts: list[dict], settings: dict, requested: int) -> None:
    """The recorder's session schema with an evaluation's own entries (no runs, statistics or version)."""
    from teleop.session import EVALUATED_KEYS, SESSION_FILE, Attempt, Session

    session = Session(settings=dict(settings), episodes_requested=requested)
    for a in attempts:
        session.add(Attempt(**a, keys=EVALUATED_KEYS))
    session.status = "complete"
    session.write(out / SESSION_FILE, indent=1)
