"""The recording loop: a hand source drives the env, the hold filter keeps the demos, MCAP stores them.

    source --frame--> (retargeter) --24 joint targets--> joints_to_action --> env.step --> episode
                 one frame per 25 Hz control tick                        hold filter --> episode_*.mcap

Why it is shaped like this:
- Reproducible: every episode's reset seed comes from the run seed through `SeedSequence(seed,
  spawn_key=(attempt,))`, so attempt k has the same seed whether the run was interrupted or not, and a
  recording resumed after a kill writes the same files an uninterrupted one would. Message times come
  from the control step, and the settings stored in each file leave out the run-control options.
- Nothing half-done survives a crash: each kept episode is written whole as `name.partial` and renamed;
  `session.json` is rewritten atomically after every episode, so Ctrl-C or a killed process loses only
  the episode in progress, and `resume` picks up the numbering and the attempt count.
- A replay stream is cut into consecutive episodes of `episode_length` ticks with seeded goals, unless
  the stream carries its own episodes (`Source.episodes()`: a joint-stream file exported from a demo set),
  whose seeds and goals are reproduced: the env is reset with the seed alone when that yields the
  stream's goals (a re-recording of a seeded episode, bit-exact), else with the goals as options.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shadowhand_env.files import PARTIAL_SUFFIX, atomic_write, partial_path
from shadowhand_env.joints import JOINT_NAMES, N_JOINTS, joints_to_action
from teleop.episodes import Episode, utc_now
from teleop.export import export_joint_stream
from teleop.frames import HandFrame, JointFrame
from teleop.hold import DEFAULT_HOLD_STEPS, hold_stats
from teleop.mcap_io import load_episodes, project_version, write_episode
from teleop.sources.base import Source, SourceError, available, flag_field, make_source
from teleop.timing import CONTROL_PERIOD_S, CONTROL_RATE_HZ

SESSION_FILE = "session.json"
SESSION_FORMAT = "goal-sagail-session/1"
EPISODE_GLOB = "episode_*.mcap"
DEFAULT_ENV = "ShadowHandBlockRotateZ-v0"
# Source kwargs that only set how long a generated stream runs (the CLI sizes them to --episodes): they
# change no frame of it, so they are not recording settings and a resume may extend them.
STREAM_LENGTH = ("duration_s", "frames")


class RecordError(ValueError):
    """A recording that cannot go on (bad settings, bad source data); one line, says what and where."""


@dataclass
class RecordConfig:
    """Everything a recording needs; the CLI fills it from its flags, tests build it directly."""

    source: str
    out_dir: str | os.PathLike
    source_kwargs: dict[str, Any] = field(default_factory=dict)
    env_id: str = DEFAULT_ENV
    episodes: int | None = 10  # attempted, in total over the session; None: all the stream holds
    seed: int = 0
    hold_steps: int = DEFAULT_HOLD_STEPS
    hand: str = "right"
    resume: bool = False
    episode_length: int | None = None  # None: the env's own limit (100 for the hand tasks)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    created: str | None = None  # the files' `created` stamp; None = now (set it for byte-equal files)
    progress: bool = True  # a line per episode on stderr
    keep: int | None = None  # stop once the session has kept this many (None: run all attempts)

    def recording_settings(self) -> dict[str, Any]:
        """What determines the episodes' content (stored in every file, checked on resume); the
        run-control options (episode count, resume, output dir, progress, created) are not in it."""
        return {
            "source": self.source,
            "source_kwargs": {k: _jsonable(v) for k, v in sorted(self.source_kwargs.items()) if k not in STREAM_LENGTH},
            "env_id": self.env_id,
            "env_kwargs": {k: _jsonable(v) for k, v in sorted(self.env_kwargs.items())},
            "seed": int(self.seed),
            "hold_steps": int(self.hold_steps),
            "hand": self.hand,
            "episode_length": self.episode_length,
        }


@dataclass
class EpisodeOutcome:
    attempt: int
    seed: int | None
    length: int
    kept: bool
    reason: str | None
    file: str | None
    success_steps: int
    max_hold_steps: int
    first_success_step: int | None
    episode_return: float
    source_episode: int | None = None
    goal_distance: float | None = None  # d(g_init, g_d), rad: for the kept rate per distance bin


@dataclass
class RecordResult:
    out_dir: Path
    attempted: int
    kept: int
    rejected: int
    paths: list[Path]  # the files kept in this run
    rejection_reasons: dict[str, int]
    stream_ended: bool
    session: dict[str, Any]
    steps_per_second: float  # control steps recorded per wall-clock second in this run (MCAP writes included)


def load_sources() -> list[str]:
    """Import every module of `teleop.sources` so each registers its sources; returns the names.
    A module whose optional dependency is missing is skipped (its source is then not offered)."""
    import importlib
    import pkgutil

    import teleop.sources as pkg
    from teleop.sources.base import available

    for mod in pkgutil.iter_modules(pkg.__path__):
        try:
            importlib.import_module(f"{pkg.__name__}.{mod.name}")
        except ImportError:
            continue
    return available()


def _jsonable(v):
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    if isinstance(v, np.generic):
        return v.item()
    return v


def episode_seed(run_seed: int, attempt: int) -> int:
    """The reset seed of attempt k: its own child of the run's SeedSequence (random access for resume)."""
    return int(np.random.SeedSequence(int(run_seed), spawn_key=(int(attempt),)).generate_state(1)[0])


def episode_filename(number: int) -> str:
    return f"episode_{number:06d}.mcap"


def _episode_number(path: Path) -> int | None:
    stem = path.name[len("episode_") : -len(".mcap")]
    return int(stem) if stem.isdigit() else None


def write_json_atomic(path: Path, data: dict) -> None:
    atomic_write(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


# ------------------------------------------------------------------------------------------ the feed


@dataclass(frozen=True)
class _Targets(JointFrame):
    """A frame converted to joint targets, carrying the frame it came from (for /source_frame)."""

    source_frame: Any = field(default=None, compare=False, repr=False)


class _Converter:
    """Reads the source and converts every frame as it arrives: HandFrames go through the per-frame
    retargeter here, before resampling, so its low-pass filter runs at the device's rate exactly as
    `sagail retarget` runs it over a whole file; bad targets (NaN, wrong shape) stop the recording."""

    def __init__(self, source: Source, retarget_fn) -> None:
        self.source, self.retarget_fn, self.frames = source, retarget_fn, 0

    def read(self, observation=None) -> _Targets | None:
        frame = self.source.read(observation)
        if frame is None:
            return None
        q = _joint_targets(frame, self.retarget_fn, self.frames)
        self.frames += 1
        return _Targets(int(frame.timestamp_us), q, getattr(frame, "episode", None), source_frame=frame)


class _EpisodeView:
    """The frames of one episode of a stream that carries its own (JointFrame.episode): ends where the
    next episode's first frame arrives, which is kept back for that episode."""

    def __init__(self, feed: TickFeed, episode: int) -> None:
        self.feed, self.episode = feed, episode

    def read(self, observation=None):
        f = self.feed._take(observation)
        if f is not None and f.episode != self.episode:
            self.feed._pending = f
            return None
        return f


class TickFeed:
    """A source as joint targets on control ticks: `teleop.timing.Resampler` in `latest` mode (the
    newest frame at or before each tick; a frame on a tick passes unchanged, so an exported joint
    stream replays bit-exactly) over the converted frames.

    A stream cut into consecutive episodes runs on one clock (tick k at t0 + k * period for the whole
    stream); a stream with its own episodes gets one clock per episode, from its first frame.
    Closed-loop sources get the observation with every read. The resampler reads one frame ahead (to
    know that a frame is the latest at its tick), so a closed-loop frame for tick k is made from the
    observation of tick k-1: one control period (40 ms) of latency, deterministic, which the synthetic
    teleoperator counts as part of its reaction lag.
    """

    def __init__(self, source: Source, period_us: int, retarget_fn=None) -> None:
        self.period_us = int(period_us)
        self._conv = _Converter(source, retarget_fn)
        self._pending: _Targets | None = None
        self._resampler = None
        self._continuous = None
        self._stats: list[dict] = []
        self.frames_skipped = 0

    def _take(self, observation):
        if self._pending is not None:
            f, self._pending = self._pending, None
            return f
        return self._conv.read(observation)

    def begin_episode(self, observation, episode: int | None = None) -> bool:
        """Get ready for the next episode; False when the stream has nothing left for it. With an
        `episode` id, frames of other episodes before it are skipped (a resumed session)."""
        from teleop.timing import Mode, Resampler

        if episode is None:
            if self._continuous is None:
                self._continuous = Resampler(self, self.period_us, Mode.LATEST)
            self._resampler = self._continuous
            return True
        while True:
            f = self._take(observation)
            if f is None:
                return False
            if f.episode == episode:
                self._pending = f
                break
            self.frames_skipped += 1
        if self._resampler is not None and self._resampler is not self._continuous:
            self._stats.append(self._resampler.summary())
        self._resampler = Resampler(_EpisodeView(self, episode), self.period_us, Mode.LATEST)
        return True

    def read(self, observation=None):  # the continuous clock reads the converted stream directly
        return self._take(observation)

    def next(self, observation) -> tuple[Any, np.ndarray] | None:
        """(source frame, joint targets) at the next tick, or None when the stream (or its episode)
        has ended: an episode is not padded with a frozen pose past the end of its frames."""
        tick = self._resampler.next(observation)
        if tick is None:
            return None
        return tick.frame.source_frame, tick.frame.positions

    @property
    def stats(self) -> dict:
        """The resampler's counters (input rate, gaps, jitter, dropped and held frames), over the run."""
        parts = self._stats + ([self._resampler.summary()] if self._resampler is not None else [])
        if self._continuous is not None and self._continuous is not self._resampler:
            parts.append(self._continuous.summary())
        out: dict[str, Any] = {"frames_converted": self._conv.frames, "frames_skipped": self.frames_skipped}
        for part in parts:
            for key, value in part.items():
                if key == "max_gap_us":
                    out[key] = max(out.get(key, 0), value)
                elif isinstance(value, float):
                    out.setdefault(key + "_per_episode", []).append(value)
                else:
                    out[key] = out.get(key, 0) + value
        for key in [k for k in out if k.endswith("_per_episode")]:
            values = out.pop(key)
            out[key[: -len("_per_episode")]] = round(float(np.mean(values)), 2)
        return out


# ---------------------------------------------------------------------------------------- retargeting


def _make_retargeter(hand: str):
    """The per-frame HandFrame -> 24 joint targets path of teleop.retarget (filter state inside)."""
    from teleop.retarget import Retargeter

    return Retargeter(side=hand)


def _joint_targets(frame, retarget_fn, index: int) -> np.ndarray:
    if isinstance(frame, JointFrame):
        q = np.asarray(frame.positions, dtype=np.float64)
    elif isinstance(frame, HandFrame):
        if retarget_fn is None:
            raise RecordError(f"frame {index}: a HandFrame from a source that declared joint frames")
        q = np.asarray(retarget_fn(frame), dtype=np.float64)
    else:
        raise RecordError(f"frame {index}: a {type(frame).__name__}, not a HandFrame or JointFrame")
    if q.shape != (N_JOINTS,):
        raise RecordError(f"frame {index}: {q.shape} joint targets, expected ({N_JOINTS},)")
    if not np.all(np.isfinite(q)):
        bad = JOINT_NAMES[int(np.flatnonzero(~np.isfinite(q))[0])]
        raise RecordError(f"frame {index} (t={frame.timestamp_us} us): non-finite joint target {bad}")
    return q


# ---------------------------------------------------------------------------------------------- env


def _make_env(cfg: RecordConfig):
    import gymnasium as gym

    import shadowhand_env  # noqa: F401  (registers the ids)

    if cfg.env_id not in gym.registry:
        hand_ids = sorted(k for k in gym.registry if k.startswith("ShadowHand"))
        raise RecordError(f"unknown env {cfg.env_id!r}; available: {', '.join(hand_ids)}")
    kwargs = dict(cfg.env_kwargs)
    if cfg.episode_length is not None:
        kwargs["max_episode_steps"] = int(cfg.episode_length)
    return gym.make(cfg.env_id, **kwargs)


def _reset(env, seed: int | None, plan: dict | None):
    """Reset for one episode -> (obs, initial_quat, goal_quat), the quaternions to store.

    A planned episode with its own seed is first reset with the seed alone: when that reproduces its
    goals (it was recorded from that seed) the trajectory is the original's. Goals the seed does not give are
    passed as options, and then the values passed are what is stored (not the env's normalised copy),
    so a re-recording passes the very same numbers and gets the very same episode.
    """
    if plan is None:
        obs, _ = env.reset(seed=seed)
        return (obs, *_episode_quats(env, obs))
    want_init, want_goal = plan.get("initial_quat"), plan.get("goal_quat")
    if plan.get("seed") is not None:  # the stream's own seed: it may be where its goals came from
        obs, _ = env.reset(seed=seed)
        init, goal = _episode_quats(env, obs)
        if (want_init is None or list(want_init) == init) and (want_goal is None or list(want_goal) == goal):
            return obs, init, goal
    pairs = (("initial_quat", want_init), ("goal_quat", want_goal))
    options = {k: [float(x) for x in v] for k, v in pairs if v is not None}
    obs, _ = env.reset(seed=seed, options=options or None)
    init, goal = _episode_quats(env, obs)
    return obs, options.get("initial_quat", init), options.get("goal_quat", goal)


def _episode_quats(env, obs) -> tuple[list[float], list[float]]:
    """(initial_quat, goal_quat) w,x,y,z: the spawn orientation where the env exposes it, else the
    achieved goal at t=0; the goal from the desired goal."""
    init = getattr(env.unwrapped, "initial_quat", None)
    if init is None:
        init = obs["achieved_goal"][3:7]
    return np.asarray(init, dtype=np.float64).tolist(), np.asarray(obs["desired_goal"][3:7]).tolist()


# --------------------------------------------------------------------------------------------- session


def _input_file(cfg: RecordConfig):
    """The source's input file, as given (None for a generated or live stream): the setting its Config
    marks as `--input`'s; a source without a Config (a test's) calls it `path`."""
    key = flag_field(cfg.source, "input") if cfg.source in available() else None
    return cfg.source_kwargs.get(key or "path")


def _source_file(cfg: RecordConfig) -> str:
    path = _input_file(cfg)
    return os.fspath(path) if path else ""


def _new_session(cfg: RecordConfig) -> dict[str, Any]:
    return {
        "format": SESSION_FORMAT,
        "version": project_version(),
        "settings": cfg.recording_settings(),
        "episodes_requested": cfg.episodes,
        "attempted": 0,
        "kept": 0,
        "rejected": 0,
        "rejection_reasons": {},
        "stream_ended": False,
        "status": "recording",
        "source_stats": {},
        "feed_stats": {},
        "runs": [],
        "episodes": [],
    }


def _load_session(cfg: RecordConfig, out: Path) -> dict[str, Any]:
    path = out / SESSION_FILE
    existing = sorted(out.glob(EPISODE_GLOB))
    if not cfg.resume:
        if path.exists() or existing:
            raise RecordError(f"{out} already holds a recording; pass --resume to continue it or pick a new --out")
        return _new_session(cfg)
    if not path.exists():
        if existing:
            raise RecordError(f"{out} has episode files but no {SESSION_FILE}; cannot resume it")
        return _new_session(cfg)
    try:
        session = json.loads(path.read_text())
    except ValueError as exc:
        raise RecordError(f"{path}: not readable JSON ({exc})") from None
    if session.get("format") != SESSION_FORMAT:
        raise RecordError(f"{path}: not a recording session file")
    want = json.loads(json.dumps(cfg.recording_settings()))
    for key, value in want.items():
        if session["settings"].get(key) != value:
            raise RecordError(
                f"resume: {key} is {value!r} but the session in {out} was recorded with "
                f"{session['settings'].get(key)!r}"
            )
    _reconcile(session, out, existing)
    session["episodes_requested"] = cfg.episodes
    return session


def _reconcile(session: dict, out: Path, existing: list[Path]) -> None:
    """Kept files the session does not list (killed between the file's rename and session.json's):
    adopt them from their own metadata, so they are neither lost nor recorded twice."""
    listed = {e["file"] for e in session["episodes"] if e.get("file")}
    for path in existing:
        if path.name in listed:
            continue
        loaded = load_episodes(path)
        if not loaded.episodes:
            raise RecordError(f"resume: {path} is not a readable demo ({loaded.errors[0][1]})")
        md = loaded.episodes[0].metadata
        attempt = int(md.get("attempt", session["attempted"]))
        session["episodes"].append(
            {
                "attempt": attempt,
                "seed": md.get("seed"),
                "length": md.get("length"),
                "kept": True,
                "reason": None,
                "file": path.name,
                "success_steps": md.get("success_steps"),
                "max_hold_steps": md.get("max_hold_steps"),
                "first_success_step": md.get("first_success_step"),
                "episode_return": md.get("return"),
                "source_episode": md.get("source_episode"),
                "adopted_on_resume": True,
            }
        )
        session["kept"] += 1
        session["attempted"] = max(session["attempted"], attempt + 1)


def _next_number(out: Path) -> int:
    numbers = [n for n in (_episode_number(p) for p in out.glob(EPISODE_GLOB)) if n is not None]
    return max(numbers) + 1 if numbers else 0


# ----------------------------------------------------------------------------------------------- loop


def record(config: RecordConfig) -> RecordResult:
    """Record `config.episodes` attempted episodes (in total over the session) into `config.out_dir`."""
    cfg = config
    out = _check_config(cfg)
    source, env = _open(cfg)  # bad input fails here, before anything is created under --out
    try:
        out.mkdir(parents=True, exist_ok=True)
        session = _load_session(cfg, out)
    except BaseException:
        source.close()
        env.close()
        raise
    # writes a killed run never finished: episode files and session.json's temporary (not a live stream's;
    # `.session.json.*.partial` is how recorders before `shadowhand_env.files` named that temporary)
    stale = (f"episode_*{PARTIAL_SUFFIX}", partial_path(SESSION_FILE).name, f".{SESSION_FILE}.*{PARTIAL_SUFFIX}")
    for path in [p for pattern in stale for p in out.glob(pattern)]:
        path.unlink()
    run_info = {"started": utc_now(), "resumed": bool(cfg.resume), "attempted": 0, "kept": 0}
    session["runs"].append(run_info)
    session["status"] = "recording"
    write_json_atomic(out / SESSION_FILE, session)

    period_ns = int(round(float(getattr(env.unwrapped, "dt", CONTROL_PERIOD_S)) * 1e9))
    length_default = cfg.episode_length or (env.spec.max_episode_steps if env.spec else None) or 100
    plan = source.episodes()
    plan = None if plan is None else list(plan)
    retarget_fn = _make_retargeter(cfg.hand) if source.produces == "hand" else None
    feed = TickFeed(source, period_ns // 1000, retarget_fn)
    total = len(plan) if plan is not None else cfg.episodes
    if cfg.episodes is not None and total is not None:
        total = min(total, cfg.episodes)
    kept_paths: list[Path] = []
    number = _next_number(out)
    steps_done, t_start = 0, time.perf_counter()
    status = "interrupted"
    try:
        attempt = session["attempted"]
        if plan is None and attempt > 0 and not source.closed_loop:
            _skip_ticks(feed, attempt * length_default)  # resume an open-loop stream where it was cut
        while total is None or attempt < total:
            if cfg.keep is not None and session["kept"] >= cfg.keep:
                break
            ep_plan = plan[attempt] if plan is not None else None
            no_seed = ep_plan is None or ep_plan.get("seed") is None
            seed = episode_seed(cfg.seed, attempt) if no_seed else int(ep_plan["seed"])
            length = int((ep_plan or {}).get("length") or length_default)
            obs, initial_quat, goal_quat = _reset(env, seed, ep_plan)
            stream_episode = None if ep_plan is None else int(ep_plan.get("episode", attempt))
            if not feed.begin_episode(obs, stream_episode):
                session["stream_ended"] = True
                break
            run = _run_episode(env, feed, obs, length)
            if isinstance(run, StreamEnded):  # incomplete, not attempted
                session["stream_ended"] = True
                session["incomplete_steps_at_end"] = run.steps
                break
            steps_done += len(run.episode)
            outcome = _judge(run.episode, attempt, seed, stream_episode, cfg.hold_steps, env)
            if outcome.kept:
                name = episode_filename(number)
                metadata = _metadata(cfg, outcome, Path(name).stem, initial_quat, goal_quat)
                _write(out / name, metadata, run, period_ns)
                outcome.file = name
                kept_paths.append(out / name)
                number += 1
            attempt += 1
            _account(session, run_info, outcome, source, feed)
            write_json_atomic(out / SESSION_FILE, session)
            if cfg.progress:
                _progress(outcome, session, total, steps_done, time.perf_counter() - t_start)
        status = "stream ended" if session["stream_ended"] else "complete"
    finally:
        session["status"] = status
        session["source_stats"] = _jsonable_stats(getattr(source, "stats", {}))
        session["feed_stats"] = _jsonable_stats(feed.stats)
        run_info["finished"] = utc_now()
        write_json_atomic(out / SESSION_FILE, session)
        source.close()
        env.close()
    elapsed = time.perf_counter() - t_start
    if cfg.progress and session["stream_ended"]:
        cut = session.get("incomplete_steps_at_end")
        tail = f", {cut} steps into the next one (dropped)" if cut else ""
        print(f"record: the source ended after {session['attempted']} episodes{tail}", file=sys.stderr)
    return RecordResult(
        out_dir=out,
        attempted=session["attempted"],
        kept=session["kept"],
        rejected=session["rejected"],
        paths=kept_paths,
        rejection_reasons=dict(session["rejection_reasons"]),
        stream_ended=bool(session["stream_ended"]),
        session=session,
        steps_per_second=steps_done / elapsed if elapsed > 0 else 0.0,
    )


def _check_config(cfg: RecordConfig) -> Path:
    if cfg.episodes is not None and cfg.episodes < 0:
        raise RecordError(f"--episodes must be >= 0, got {cfg.episodes}")
    if cfg.hold_steps < 0:
        raise RecordError(f"--hold-steps must be >= 0, got {cfg.hold_steps}")
    if cfg.hand not in ("right", "left"):
        raise RecordError(f"--hand must be right or left, got {cfg.hand!r}")
    if cfg.episode_length is not None and cfg.episode_length < 1:
        raise RecordError(f"episode length must be >= 1, got {cfg.episode_length}")
    p = _input_file(cfg)
    if p and not Path(p).exists():
        raise RecordError(f"input file not found: {p}")
    out = Path(cfg.out_dir)
    if out.exists() and not out.is_dir():
        raise RecordError(f"--out {out} exists and is not a directory")
    if not cfg.resume and (out / SESSION_FILE).exists():
        _load_session(cfg, out)  # refuses before anything is opened
    return out


def _open(cfg: RecordConfig):
    """The source (opened: a file source parses its file here) and the env."""
    load_sources()
    source = make_source(cfg.source, **cfg.source_kwargs)  # SourceError: unknown name, bad kwargs
    source.open()
    try:
        env = _make_env(cfg)
    except BaseException:
        source.close()
        raise
    return source, env


def _judge(
    ep: Episode, attempt: int, seed: int, stream_episode: int | None, hold_steps: int, env=None
) -> EpisodeOutcome:
    """The hold filter's verdict on a finished episode (and a guard against a blown-up simulation)."""
    stats = hold_stats(ep.successes)
    reason = stats.reason(hold_steps)
    finite = np.all(np.isfinite(ep.observations)) and np.all(np.isfinite(ep.achieved_goals))
    if reason is None and not finite:
        reason = "non-finite observation (the simulation blew up)"
    return EpisodeOutcome(
        attempt=attempt,
        seed=seed,
        length=len(ep),
        kept=reason is None,
        reason=reason,
        file=None,
        success_steps=stats.success_steps,
        max_hold_steps=stats.max_hold_steps,
        first_success_step=stats.first_success_step,
        episode_return=float(np.sum(ep.rewards)),
        source_episode=stream_episode,
        goal_distance=_goal_distance(env, ep),
    )


def _metadata(cfg: RecordConfig, o: EpisodeOutcome, episode_id: str, initial_quat, goal_quat) -> dict:
    return {
        "episode_id": episode_id,
        "env_id": cfg.env_id,
        "seed": o.seed,
        "initial_quat": initial_quat,
        "goal_quat": goal_quat,
        "length": o.length,
        "return": o.episode_return,
        "success_steps": o.success_steps,
        "max_hold_steps": o.max_hold_steps,
        "first_success_step": o.first_success_step,
        "hold_steps": cfg.hold_steps,
        "attempt": o.attempt,
        "source_episode": o.source_episode,
        "source": cfg.source,
        "source_file": _source_file(cfg),
        "created": cfg.created or utc_now(),
        "version": project_version(),
        "settings": cfg.recording_settings(),
    }


def _skip_ticks(feed: TickFeed, ticks: int) -> None:
    """Advance an open-loop stream past the ticks a killed run already recorded (a resumed replay): the
    stream runs on one clock, so the resumed episodes are cut where the uninterrupted run cut them."""
    feed.begin_episode(None)
    for _ in range(ticks):
        if feed.next(None) is None:
            return


def _goal_distance(env, ep: Episode) -> float | None:
    """d(g_init, g_d) with the env family's distance (the analysis bins kept rates by it)."""
    spec = getattr(getattr(env, "unwrapped", env), "goal_spec", None)
    if spec is None or not len(ep.desired_goals):
        return None
    return float(spec.distance(ep.achieved_goals[0], ep.desired_goals[0]))


@dataclass(frozen=True)
class Rollout:
    """An episode as it ran: its arrays (with the joint targets), the raw source frame behind each step
    ({"frame", "timestamp_us"}, or None), and the desired goal that goes with the final observation."""

    episode: Episode
    source_frames: list[dict | None]
    final_desired_goal: np.ndarray


@dataclass(frozen=True)
class StreamEnded:
    """The stream ended inside an episode after `steps` steps: the episode is incomplete and dropped."""

    steps: int


def _run_episode(env, feed: TickFeed, obs, length: int) -> Rollout | StreamEnded:
    """Step the env for up to `length` ticks."""
    rows: dict[str, list] = {k: [] for k in ("observations", "achieved_goals", "desired_goals", "actions")}
    rows.update({"rewards": [], "successes": [], "joint_targets": []})
    frames: list[dict | None] = []
    rows["observations"].append(obs["observation"])
    rows["achieved_goals"].append(obs["achieved_goal"])
    for _ in range(length):
        due = feed.next(obs)
        if due is None:
            return StreamEnded(len(rows["actions"]))
        frame, q = due
        action = joints_to_action(q)
        rows["desired_goals"].append(obs["desired_goal"])
        obs, reward, terminated, truncated, info = env.step(action)
        rows["actions"].append(action)
        rows["joint_targets"].append(q)
        rows["rewards"].append(float(reward))
        rows["successes"].append(bool(info.get("is_success", False)))
        raw = getattr(frame, "raw", None)
        frames.append({"frame": raw, "timestamp_us": int(frame.timestamp_us)} if raw is not None else None)
        rows["observations"].append(obs["observation"])
        rows["achieved_goals"].append(obs["achieved_goal"])
        if terminated or truncated:
            break
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in rows.items() if k != "successes"}
    episode = Episode(**arrays, successes=np.asarray(rows["successes"], dtype=bool))
    return Rollout(episode, frames, np.asarray(obs["desired_goal"], dtype=np.float64))


def _write(path: Path, metadata: dict, rollout: Rollout, period_ns: int) -> None:
    write_episode(path, rollout.episode, metadata, period_ns=period_ns, source_frames=rollout.source_frames,
                  final_desired_goal=rollout.final_desired_goal)  # fmt: skip


def _account(session: dict, run_info: dict, o: EpisodeOutcome, source: Source, feed: TickFeed) -> None:
    session["attempted"] += 1
    run_info["attempted"] += 1
    if o.kept:
        session["kept"] += 1
        run_info["kept"] += 1
    else:
        session["rejected"] += 1
        reasons = session["rejection_reasons"]
        key = "goal never reached" if o.reason == "goal never reached" else _reason_key(o.reason)
        reasons[key] = reasons.get(key, 0) + 1
    entry = asdict(o)
    session["episodes"].append(entry)
    session["source_stats"] = _jsonable_stats(getattr(source, "stats", {}))
    session["feed_stats"] = feed.stats


def _reason_key(reason: str | None) -> str:
    """Group reasons for the counts: 'goal held 3 steps, need more than 5' -> 'goal not held long enough'."""
    if reason and reason.startswith("goal held"):
        return "goal not held long enough"
    return reason or "unknown"


def _jsonable_stats(stats: dict) -> dict:
    return json.loads(json.dumps(stats, default=lambda v: v.item() if isinstance(v, np.generic) else str(v)))


def _progress(o: EpisodeOutcome, session: dict, total: int | None, steps: int, elapsed: float) -> None:
    verdict = f"kept -> {o.file}" if o.kept else f"rejected ({o.reason})"
    rate = steps / elapsed if elapsed > 0 else 0.0
    print(
        f"record: episode {o.attempt + 1}/{total or '?'} {verdict}; kept {session['kept']}, "
        f"rejected {session['rejected']}; {rate:.0f} steps/s ({rate / CONTROL_RATE_HZ:.1f}x real time)",
        file=sys.stderr,
        flush=True,
    )


__all__ = [
    "RecordConfig",
    "RecordError",
    "RecordResult",
    "EpisodeOutcome",
    "SourceError",
    "TickFeed",
    "episode_seed",
    "export_joint_stream",
    "load_sources",
    "record",
]
