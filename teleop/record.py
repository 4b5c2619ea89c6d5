"""The recording loop: a hand source drives the env, the hold filter keeps the demos, MCAP stores them.

The parts, one job each: `teleop.record_config` (the settings), `teleop.feed` (frames to joint targets on
control ticks), `teleop.session` (session.json), and this loop, which runs an episode into a `Rollout`
(or learns that the stream ended inside it) and writes the kept ones with `teleop.mcap_io.write_episode`.

    source --frame--> (retargeter) --24 joint targets--> joints_to_action --> env.step --> episode
                 one frame per 25 Hz control tick                        hold filter --> episode_*.mcap

Why it is shaped like this:
- Reproducible: every episode's reset seed comes from the run seed through `SeedSequence(seed,
  spawn_key=(attempt,))`, so attempt k has the same seed whether the run was interrupted or not, and a
  recording of an open-loop source (a file, an open-loop generator) resumed after a kill writes the same
  files an uninterrupted one would; the closed-loop teleoperator gets the same goals but, its state being
  the process's, its own trajectories after the resume point (README, "Recording demos"). Message times come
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

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shadowhand_env.files import FolderLock
from shadowhand_env.joints import joints_to_action
from teleop.episodes import Episode, utc_now
from teleop.errors import RecordError
from teleop.export import export_joint_stream
from teleop.feed import TickFeed, make_retargeter
from teleop.hold import hold_stats
from teleop.live import AttemptInfo, LiveLoop, Terminal
from teleop.mcap_io import project_version, write_episode
from teleop.record_config import RecordConfig, input_file, load_sources, source_file
from teleop.rollout import Rollout, RolloutBuilder, StreamEnded
from teleop.session import (
    SESSION_FILE,
    Attempt,
    Session,
    account,
    clear_unfinished,
    end_run,
    episode_filename,
    goals_done,
    load_session,
    next_number,
    start_run,
)
from teleop.sources.base import SourceError, make_source
from teleop.timing import CONTROL_PERIOD_S, CONTROL_RATE_HZ

DEFAULT_LIVE_RESET_S = 2.0  # the countdown between attempts of a live source (--reset-s)


@dataclass
class RecordResult:
    out_dir: Path
    attempted: int
    kept: int
    rejected: int
    paths: list[Path]  # the files kept in this run
    rejection_reasons: dict[str, int]
    stream_ended: bool
    session: dict[str, Any]  # session.json as written (`teleop.session.Session.to_dict`)
    steps_per_second: float  # control steps recorded per wall-clock second in this run (MCAP writes included)
    live: dict | None = None  # a steered run: frame arrival -> step logged, p50/p99/max ms (`LiveLoop.latency`)


def episode_seed(run_seed: int, attempt: int) -> int:
    """The reset seed of attempt k: its own child of the run's SeedSequence (random access for resume)."""
    return int(np.random.SeedSequence(int(run_seed), spawn_key=(int(attempt),)).generate_state(1)[0])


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


def record(config: RecordConfig) -> RecordResult:
    """Record `config.episodes` attempted episodes (in total over the session) into `config.out_dir`."""
    cfg = config
    out = _check_config(cfg)
    lock = FolderLock(out)
    source, env, live = _open(cfg, lock)  # bad input fails here, before anything is created under --out
    try:
        _check_hold(cfg, env)
        lock.acquire()  # one writer per folder; the clean-up below is safe only under the lock
        session = load_session(cfg, out)
        clear_unfinished(out)
        run_info = start_run(session, cfg.resume)
        session.write(out / SESSION_FILE)
    except BaseException:
        if live is not None:
            live.close(keep_view=False)
        source.close()
        env.close()
        lock.release()
        raise

    period_ns = int(round(float(getattr(env.unwrapped, "dt", CONTROL_PERIOD_S)) * 1e9))
    length_default = cfg.episode_length or (env.spec.max_episode_steps if env.spec else None) or 100
    plan = source.episodes()
    plan = None if plan is None else list(plan)
    retarget_fn = make_retargeter(cfg.hand) if source.produces == "hand" else None
    feed = TickFeed(source, period_ns // 1000, retarget_fn)
    total = len(plan) if plan is not None else cfg.episodes
    if cfg.episodes is not None and total is not None:
        total = min(total, cfg.episodes)
    kept_paths: list[Path] = []
    number = next_number(out)
    steps_done, t_start = 0, time.perf_counter()
    status = "interrupted"
    say = live.say if live is not None else _stderr
    stop_error: RecordError | None = None
    ended_as = None  # quit, device disconnected, stream stalled
    try:
        attempt = first_attempt = session.attempted
        if plan is None and attempt > 0 and not source.closed_loop and not source.realtime:
            _skip_ticks(feed, attempt * length_default)  # resume an open-loop stream where it was cut
        while total is None or attempt < total:
            if cfg.keep is not None and session.kept >= cfg.keep:
                break
            goal = goals_done(session)  # = attempt, unless the operator redid goals
            ep_plan, seed, length, stream_episode = _attempt_plan(cfg, plan, attempt, goal, length_default)
            obs, initial_quat, goal_quat = _reset(env, seed, ep_plan)
            if not feed.begin_episode(obs, stream_episode):
                session.stream_ended = True
                break
            action = "none"
            if live is None:
                run = _run_episode(env, feed, obs, length)
            else:
                info = AttemptInfo(attempt, total, session.kept, session.attempted, np.asarray(goal_quat),
                                   _goal_angle(env, obs))  # fmt: skip
                run, action = live.attempt(feed, obs, length, info)
            if isinstance(run, StreamEnded):
                lost = _lost_device(source)
                if lost is None:  # the stream ran out: incomplete, not attempted
                    session.stream_ended = True
                    session.incomplete_steps_at_end = run.steps
                    break
                outcome = Attempt(attempt=attempt, seed=seed, length=run.steps, kept=False, reason=lost,
                                  source_episode=stream_episode)  # fmt: skip
                attempt += 1
                account(session, run_info, outcome, source, feed)
                session.write(out / SESSION_FILE)
                session.stream_ended = True
                ended_as = lost
                if lost == "stream stalled":
                    stop_error = RecordError(
                        f"{cfg.source}: stream stalled (frame timestamps did not advance for "
                        f"{getattr(source, 'stall_s', '?')} s); the session is saved, --resume continues it"
                    )
                else:
                    say(f"record: {lost}; the session is saved, --resume continues it")
                break
            steps_done += len(run.episode)
            outcome = _judge(run.episode, attempt, seed, stream_episode, cfg.hold_steps, env)
            outcome.operator_action = action
            if action in ("redo", "quit"):  # discarded, not judged; a redone goal comes back next
                outcome.kept, outcome.reason = False, action
            elif live is not None and live.wait_for_hand and live.tracked_steps <= cfg.hold_steps:
                outcome.kept = False
                outcome.reason = f"no usable hand frames (the hand was tracked in {live.tracked_steps} of " \
                                 f"{outcome.length} steps)"  # fmt: skip
            if outcome.kept:
                name = episode_filename(number)
                metadata = _metadata(cfg, outcome, Path(name).stem, initial_quat, goal_quat)
                _write(out / name, metadata, run, period_ns)
                outcome.file = name
                kept_paths.append(out / name)
                number += 1
            attempt += 1
            account(session, run_info, outcome, source, feed)
            session.write(out / SESSION_FILE)
            if live is not None:
                live.verdict = "kept" if outcome.kept else f"rejected: {outcome.reason}"
            if cfg.progress:
                _progress(outcome, session, total, steps_done, time.perf_counter() - t_start, say,
                          attempt - first_attempt)  # fmt: skip
            if action == "quit":
                ended_as = "quit"
                break
        status = ended_as or ("stream ended" if session.stream_ended else "complete")
    except OSError as exc:  # a failed write (disk full, read-only): say so in the session
        status = "failed"
        run_info["error"] = f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}"
        raise
    finally:
        end_run(session, run_info, status, source, feed)
        try:
            session.write(out / SESSION_FILE)
        except OSError:
            if status in ("complete", "stream ended"):
                raise
            # the error already on its way is the one to report; session.json keeps its last good write
        finally:
            try:
                if live is not None:
                    live.close()
            finally:
                source.close()
                env.close()
                lock.release()
    if stop_error is not None:
        raise stop_error
    result = _result(cfg, out, session, kept_paths, steps_done, time.perf_counter() - t_start)
    result.live = live.latency() if live is not None else None
    return result


def _attempt_plan(cfg: RecordConfig, plan: list[dict] | None, attempt: int, goal: int, length_default: int):
    """(the stream's plan for attempt k or None, its reset seed, its length, its stream episode id): a stream
    that carries its own episodes gives them (it cannot rewind: a redo there moves on); else seeded from the
    run seed by goal index (a redone goal keeps its seed), `length_default` steps."""
    ep_plan = plan[attempt] if plan is not None else None
    no_seed = ep_plan is None or ep_plan.get("seed") is None
    seed = episode_seed(cfg.seed, goal if plan is None else attempt) if no_seed else int(ep_plan["seed"])
    length = int((ep_plan or {}).get("length") or length_default)
    stream_episode = None if ep_plan is None else int(ep_plan.get("episode", attempt))
    return ep_plan, seed, length, stream_episode


def _result(cfg: RecordConfig, out: Path, session: Session, kept_paths: list[Path], steps: int, elapsed: float):
    if cfg.progress and session.stream_ended:
        cut = session.incomplete_steps_at_end
        tail = f", {cut} steps into the next one (dropped)" if cut else ""
        print(f"record: the source ended after {session.attempted} episodes{tail}", file=sys.stderr)
    return RecordResult(
        out_dir=out,
        attempted=session.attempted,
        kept=session.kept,
        rejected=session.rejected,
        paths=kept_paths,
        rejection_reasons=dict(session.rejection_reasons),
        stream_ended=bool(session.stream_ended),
        session=session.to_dict(),
        steps_per_second=steps / elapsed if elapsed > 0 else 0.0,
    )


def _check_config(cfg: RecordConfig) -> Path:
    if cfg.episodes is not None and cfg.episodes < 0:
        raise RecordError(f"--episodes must be >= 0, got {cfg.episodes}")
    if cfg.hold_steps < 0:
        raise RecordError(f"--hold-steps must be >= 0, got {cfg.hold_steps}")
    if cfg.keep is not None and cfg.keep < 1:
        raise RecordError(f"--keep must be >= 1, got {cfg.keep}")
    if cfg.hand not in ("right", "left"):
        raise RecordError(f"--hand must be right or left, got {cfg.hand!r}")
    if cfg.episode_length is not None and cfg.episode_length < 1:
        raise RecordError(f"episode length must be >= 1, got {cfg.episode_length}")
    p = input_file(cfg)
    if p and not Path(p).exists():
        raise RecordError(f"input file not found: {p}")
    out = Path(cfg.out_dir)
    if out.exists() and not out.is_dir():
        raise RecordError(f"--out {out} exists and is not a directory")
    if not cfg.resume and (out / SESSION_FILE).exists():
        load_session(cfg, out)  # refuses before anything is opened
    return out


def _check_hold(cfg: RecordConfig, env) -> None:
    """An episode of T steps holds the goal at most T steps: K longer than the episode is a mistyped flag.
    (K = T is kept valid: a session recorded only for its saved stream, which keeps nothing, uses it.)"""
    length = cfg.episode_length or (env.spec.max_episode_steps if env.spec else None)
    if length is not None and cfg.hold_steps > length:
        raise RecordError(f"--hold-steps {cfg.hold_steps} is longer than the episodes ({length} steps)")


def _open(cfg: RecordConfig, lock: FolderLock):
    """The source (opened: a file source parses its file here), the env and, for a steered session, the
    operator's loop. A live source connects last, once everything slow (the env, a viewer) is up, so its
    first frames are not a backlog the session starts behind; it takes the folder's lock first, since it
    starts writing the stream it receives into the folder as soon as it connects."""
    load_sources()
    source = make_source(cfg.source, **cfg.source_kwargs)  # SourceError: unknown name, bad kwargs
    env = live = None
    created = not lock.folder.exists()
    try:
        if not source.realtime:
            source.open()
        env = _make_env(cfg)
        if _steered(cfg, source):
            live = _open_live(cfg, source, env)
        if source.realtime:
            lock.acquire()
            source.open()
    except BaseException:
        if live is not None:
            live.close(keep_view=False)
        if env is not None:
            env.close()
        source.close()
        if lock.held:
            lock.release()
            if created:
                _remove_if_empty(lock.folder)
        raise
    return source, env, live


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:  # something else was written there: keep it
        pass


def _judge(ep: Episode, attempt: int, seed: int, stream_episode: int | None, hold_steps: int, env=None) -> Attempt:
    """The hold filter's verdict on a finished episode (and a guard against a blown-up simulation)."""
    stats = hold_stats(ep.successes)
    reason = stats.reason(hold_steps)
    finite = np.all(np.isfinite(ep.observations)) and np.all(np.isfinite(ep.achieved_goals))
    if reason is None and not finite:
        reason = "non-finite observation (the simulation blew up)"
    return Attempt(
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


def _metadata(cfg: RecordConfig, o: Attempt, episode_id: str, initial_quat, goal_quat) -> dict:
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
        "source_file": source_file(cfg),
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


def _run_episode(env, feed: TickFeed, obs, length: int) -> Rollout | StreamEnded:
    """Step the env for up to `length` ticks."""
    built = RolloutBuilder(obs)
    for _ in range(length):
        due = feed.next(obs)
        if due is None:
            return StreamEnded(built.steps)
        frame, q = due
        obs, done, _ = built.step(env, obs, frame, q, joints_to_action(q))
        if done:
            break
    return built.rollout(obs)


def _write(path: Path, metadata: dict, rollout: Rollout, period_ns: int) -> None:
    write_episode(path, rollout.episode, metadata, period_ns=period_ns, source_frames=rollout.source_frames,
                  final_desired_goal=rollout.final_desired_goal)  # fmt: skip


def eta_text(done: int, left: int | None, elapsed: float) -> str:
    """'ETA 1m05s' from this run's pace (attempts done in `elapsed` s); '' when unknown."""
    if not done or left is None or elapsed <= 0:
        return ""
    s = int(round(elapsed / done * max(left, 0)))
    return f"; ETA {s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else f"; ETA {s // 60}m{s % 60:02d}s"


def _progress(o: Attempt, session: Session, total: int | None, steps: int, elapsed: float, say, done: int = 0) -> None:
    verdict = f"kept -> {o.file}" if o.kept else f"rejected ({o.reason})"
    rate = steps / elapsed if elapsed > 0 else 0.0
    eta = eta_text(done, None if total is None else total - (o.attempt + 1), elapsed)
    say(
        f"record: episode {o.attempt + 1}/{total or '?'} {verdict}; kept {session.kept}, "
        f"rejected {session.rejected}; {rate:.0f} steps/s ({rate / CONTROL_RATE_HZ:.1f}x real time){eta}"
    )


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _steered(cfg: RecordConfig, source) -> bool:
    """Whether the operator's loop runs the attempts: a live source, a view, controls or a reset period.
    Otherwise the plain loop does, and the files are what an unsteered recording always wrote."""
    return bool(source.realtime or cfg.display != "none" or cfg.controls or cfg.keyboard or (cfg.reset_s or 0) > 0)


def _open_live(cfg: RecordConfig, source, env) -> LiveLoop:
    from teleop.controls import Controls
    from teleop.view import Display, open_live_view

    terminal = Terminal()
    display = Display.parse(cfg.display)
    reset_s = cfg.reset_s if cfg.reset_s is not None else (DEFAULT_LIVE_RESET_S if source.realtime else 0.0)
    controls = Controls(cfg.controls, tty=cfg.keyboard) if (cfg.controls or cfg.keyboard) else None
    try:
        view = open_live_view(display, announce=terminal.event)
    except BaseException:
        if controls is not None:
            controls.close()
        raise
    if controls is not None and controls.keyboard:
        terminal.event("record: keys: n/-> next, r/<- redo, space pause/resume, q/Esc quit")
    return LiveLoop(source, env, hold_steps=cfg.hold_steps, reset_s=reset_s, wait_for_hand=source.realtime,
                    view=view, controls=controls, terminal=terminal)  # fmt: skip


def _lost_device(source) -> str | None:
    """Why a live stream ended inside an attempt, as the attempt's reason (None: it simply ran out)."""
    if not source.realtime:
        return None
    why = source.stats.get("end_reason")
    if why == "stalled":
        return "stream stalled"
    if why in ("closed", "timeout"):
        return "device disconnected"
    return None


def _goal_angle(env, obs) -> float | None:
    spec = getattr(env.unwrapped, "goal_spec", None)
    return None if spec is None else float(spec.distance(obs["achieved_goal"], obs["desired_goal"]))


__all__ = [
    "RecordConfig",
    "RecordError",
    "RecordResult",
    "Attempt",
    "SourceError",
    "TickFeed",
    "episode_seed",
    "export_joint_stream",
    "load_sources",
    "record",
]
