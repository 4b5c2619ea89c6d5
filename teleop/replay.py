"""Replay stored demos in rerun, and re-simulate them to check they reproduce.

The drawing (hand from the kinematic table, block, target, Leap skeleton, series; timelines `step` and
`time`) is `teleop.view`'s, shared with the live view of `sagail record`; this module loads the episodes,
chooses the sink and re-simulates. Big folders stay light: `--episode` picks one, and a viewer gets one
recording per episode (its recording list is the episode selector) rather than one store of them all.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shadowhand_env import joints as J
from teleop.episodes import Episode
from teleop.view import (  # noqa: F401  (re-exported: the drawing's names were this module's)
    APP_ID,
    BLOCK_HALF_SIZE,
    DEFAULT_JOINTS,
    LEAP_OFFSET,
    LEAP_TO_WORLD,
    TARGET_OFFSET,
    Display,
    ReplayEpisode,
    Sink,
    blueprint,
    forward_kinematics,
    hold_counter,
    leap_skeleton,
    log_episode,
)

# -------------------------------------------------------------------------------------------- loading


def load_replay(path: str | os.PathLike, episode: str | int | None = None) -> list[ReplayEpisode]:
    """Episodes under `path` (a demo file or a folder of them); `episode` picks one by index or id.

    Bad files are reported on stderr and skipped; raises ValueError when nothing is left to replay.
    """
    import sys

    from teleop.mcap_io import SOURCE_FRAME_TOPIC, DemoFileError, load_episodes, read_messages

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    loaded = load_episodes(p)
    for file, why in loaded.errors:
        print(f"replay: skipped {file}: {why}", file=sys.stderr)
    eps = list(loaded.episodes)
    if not eps:
        why = f" ({loaded.errors[0][1]})" if len(loaded.errors) == 1 else ""
        raise ValueError(f"{p}: no readable demo files{why}")
    if episode is not None:
        eps = [_pick(eps, episode, p)]
    out, used = [], set()
    for i, ep in enumerate(eps):
        name = _entity_name(str(ep.metadata.get("episode_id") or Path(ep.path or f"episode_{i}").stem))
        while name in used:
            name += "_"
        used.add(name)
        frames = None
        if ep.path:
            try:
                frames = read_messages(ep.path, SOURCE_FRAME_TOPIC) or None
            except DemoFileError:
                frames = None
        out.append(ReplayEpisode(ep, name, frames))
    return out


def _pick(eps: list[Episode], key: str | int, path: Path) -> Episode:
    s = str(key)
    for ep in eps:
        if s in (str(ep.metadata.get("episode_id")), Path(ep.path or "").stem, Path(ep.path or "").name):
            return ep
    if s.lstrip("-").isdigit():
        k = int(s)
        if 0 <= k < len(eps):
            return eps[k]
        raise ValueError(f"--episode {k}: {path} holds {len(eps)} readable episodes (0..{len(eps) - 1})")
    raise ValueError(f"--episode {s!r}: no episode with that index or id in {path}")


def _entity_name(s: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in s) or "episode"


def parse_joints(spec: str | Sequence[str] | None) -> tuple[str, ...]:
    """'FFJ2,THJ4' or 'all' -> joint names; unknown names are an error that lists the known ones."""
    if spec is None:
        return DEFAULT_JOINTS
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    if names == ["all"]:
        return J.JOINT_NAMES
    bad = [n for n in names if n not in J.JOINT_INDEX]
    if bad:
        raise ValueError(f"unknown joint {bad[0]!r}; joints: {', '.join(J.JOINT_NAMES)} or 'all'")
    return tuple(names)


@dataclass
class ReplayResult:
    episodes: list[str]  # entity roots
    path: Path | None  # the .rrd written, None when a viewer was spawned
    seconds: float


def replay(
    path: str | os.PathLike,
    *,
    episode: str | int | None = None,
    save: str | os.PathLike | None = None,
    joints: Sequence[str] | str | None = None,
    camera: bool = False,
    camera_size: tuple[int, int] = (256, 256),
    spawn: bool = True,
) -> ReplayResult:
    """Log the demos under `path` to rerun: to `save` (one .rrd, written as .partial then renamed) or a
    viewer (one recording per episode, so a big folder is browsed episode by episode)."""
    t0 = time.perf_counter()
    names = parse_joints(joints)
    items = load_replay(path, episode)
    out = Path(save) if save is not None else None
    if out is not None:
        groups = [items]
        display = Display("rrd", out)
    else:
        groups = [[it] for it in items]
        display = Display("spawn" if spawn else "none")
    roots: list[str] = []
    for group in groups:
        rid = f"replay-{Path(path).name}" if out is not None else f"replay-{group[0].name}"
        sink = None
        ok = False
        try:
            sink = Sink(display, APP_ID, rid, blueprint([it.name for it in group], camera))
            roots += [log_episode(sink.rec, it, joints=names, camera=camera, camera_size=camera_size) for it in group]
            ok = True
        except (RuntimeError, OSError) as exc:
            if display.mode == "spawn":  # no display, no viewer binary: say what to do instead
                msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise ValueError(f"cannot reach the rerun viewer ({msg}); use --save FILE.rrd") from None
            raise
        finally:
            if sink is not None:
                sink.close(keep=ok)
    return ReplayResult(roots, out, time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------------- resim


@dataclass
class ResimResult:
    """Largest deviation of a re-simulated trajectory from the file (0.0 = bit-identical)."""

    name: str
    max_observation_deviation: float
    max_achieved_goal_deviation: float
    worst_step: int  # state index t of the largest observation deviation
    worst_component: int  # observation index there
    reset_with_options: bool

    @property
    def max_deviation(self) -> float:
        return max(self.max_observation_deviation, self.max_achieved_goal_deviation)


def resimulate(ep: Episode, name: str = "episode") -> ResimResult:
    """Replay the recorded actions in a fresh env reset like the recorder did, and compare states.

    The recorder resets with the seed alone when that yields the stored initial and goal orientations
    (options would re-normalise them, which can move the last bit); so do we, else we pass them. A file
    whose first state the seed alone reproduces exactly (a policy's rollout stores the settled orientation
    at t = 0 as its initial one, not the spawn orientation) is re-simulated from that reset too.
    """
    import gymnasium as gym

    import shadowhand_env  # noqa: F401  (registers the ids)

    md = ep.metadata
    env_id, seed = md.get("env_id"), md.get("seed")
    if seed is None:
        raise ValueError(f"{name}: no seed in the metadata; cannot re-simulate")
    if env_id not in gym.registry:
        raise ValueError(f"{name}: env {env_id!r} is not registered; cannot re-simulate")
    env = gym.make(env_id, max_episode_steps=max(len(ep), 1))
    try:
        obs, _ = env.reset(seed=int(seed))
        init = np.asarray(env.unwrapped.initial_quat).tolist() if hasattr(env.unwrapped, "initial_quat") else None
        want_i, want_g = md.get("initial_quat"), md.get("goal_quat")
        options = None
        same_start = len(ep.desired_goals) > 0 and all(
            np.array_equal(np.asarray(a, np.float64), np.asarray(b, np.float64))
            for a, b in ((obs["observation"], ep.observations[0]), (obs["achieved_goal"], ep.achieved_goals[0]),
                         (obs["desired_goal"], ep.desired_goals[0]))
        )  # fmt: skip
        if not same_start and (
            (want_i is not None and list(want_i) != init)
            or (want_g is not None and list(want_g) != np.asarray(obs["desired_goal"][3:7]).tolist())
        ):
            options = {k: [float(x) for x in v] for k, v in (("initial_quat", want_i), ("goal_quat", want_g)) if v}
            obs, _ = env.reset(seed=int(seed), options=options)
        sim_obs, sim_ag = [obs["observation"]], [obs["achieved_goal"]]
        for a in np.asarray(ep.actions, dtype=np.float64):
            obs, *_ = env.step(a)
            sim_obs.append(obs["observation"])
            sim_ag.append(obs["achieved_goal"])
    finally:
        env.close()
    d_obs = np.abs(np.asarray(sim_obs) - ep.observations)
    d_ag = np.abs(np.asarray(sim_ag) - ep.achieved_goals)
    worst = np.unravel_index(int(np.argmax(d_obs)), d_obs.shape)
    return ResimResult(
        name=name,
        max_observation_deviation=float(d_obs.max()),
        max_achieved_goal_deviation=float(d_ag.max()),
        worst_step=int(worst[0]),
        worst_component=int(worst[1]),
        reset_with_options=options is not None,
    )


def resimulate_path(path: str | os.PathLike, episode: str | int | None = None) -> list[ResimResult]:
    return [resimulate(it.episode, it.name) for it in load_replay(path, episode)]


__all__ = [
    "DEFAULT_JOINTS",
    "ReplayEpisode",
    "ReplayResult",
    "ResimResult",
    "blueprint",
    "forward_kinematics",
    "hold_counter",
    "leap_skeleton",
    "load_replay",
    "log_episode",
    "parse_joints",
    "replay",
    "resimulate",
    "resimulate_path",
]
