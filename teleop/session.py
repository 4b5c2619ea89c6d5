"""The session record, `session.json` beside a recording's episode files: every attempt (kept or why
not), the counts, the runs that made it, the source's and the feed's statistics. Written atomically
after every attempt, so a killed recorder loses at most the episode in progress; read back to resume."""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shadowhand_env.files import PARTIAL_SUFFIX, atomic_write, partial_path
from teleop.episodes import utc_now
from teleop.errors import RecordError
from teleop.sources.base import Source

if TYPE_CHECKING:  # annotations only: the session record needs neither module at run time
    from teleop.feed import TickFeed
    from teleop.record_config import RecordConfig

SESSION_FILE = "session.json"
SESSION_FORMAT = "goal-sagail-session/1"
EPISODE_GLOB = "episode_*.mcap"

# The keys an attempt's entry holds, in file order, by who wrote it: the recorder; the recorder adopting
# a file on resume (from the file's metadata, which has no goal distance); `sagail evaluate --record`.
RECORDED_KEYS = ("attempt", "seed", "length", "kept", "reason", "operator_action", "file", "success_steps",
                 "max_hold_steps", "first_success_step", "episode_return", "source_episode",
                 "goal_distance")  # fmt: skip
ADOPTED_KEYS = tuple(k for k in RECORDED_KEYS if k != "goal_distance") + ("adopted_on_resume",)
EVALUATED_KEYS = ("attempt", "seed", "length", "kept", "reason", "operator_action", "file", "success_steps",
                  "episode_return", "goal_distance")  # fmt: skip
# What the operator did to end an attempt (`teleop.controls`): nothing (it ran its length or the stream
# ended it), next, redo, quit.
OPERATOR_ACTIONS = ("none", "next", "redo", "quit")
# Attempts whose goal is tried again by the next attempt (also after a resume): redone by the operator,
# or cut short by the session ending (quit, a device lost or stalled) before they could be judged.
RETRY_REASONS = frozenset({"redo", "quit", "device disconnected", "stream stalled"})


@dataclass
class Attempt:
    """One attempted episode: kept (and its file) or why not. `keys` are the entries it writes, in order."""

    attempt: int = 0
    seed: int | None = None
    length: int | None = None
    kept: bool = False
    reason: str | None = None
    file: str | None = None
    success_steps: int | None = None
    max_hold_steps: int | None = None
    first_success_step: int | None = None
    episode_return: float | None = None
    source_episode: int | None = None
    goal_distance: float | None = None  # d(g_init, g_d), rad or m: for the kept rate per distance bin
    operator_action: str = "none"  # OPERATOR_ACTIONS
    adopted_on_resume: bool = False
    keys: tuple[str, ...] = field(default=RECORDED_KEYS, compare=False, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.keys}

    @classmethod
    def from_dict(cls, d: dict) -> Attempt:
        """Missing entries take the defaults; entries the schema does not know are dropped."""
        known = [k for k in d if k in _ATTEMPT_FIELDS]
        return cls(**{k: d[k] for k in known}, keys=tuple(known))


_ATTEMPT_FIELDS = frozenset(f.name for f in fields(Attempt)) - {"keys"}

# Session keys in file order; the optional ones (None) are left out: an evaluated set has no runs,
# statistics or version, and `incomplete_steps_at_end` appears once a stream ends mid-episode.
_SESSION_KEYS = ("format", "version", "settings", "episodes_requested", "attempted", "kept", "rejected",
                 "rejection_reasons", "stream_ended", "status", "input", "source_stats", "feed_stats", "runs",
                 "episodes", "incomplete_steps_at_end")  # fmt: skip
_OPTIONAL = frozenset({"version", "stream_ended", "input", "source_stats", "feed_stats", "runs",
                       "incomplete_steps_at_end"})  # fmt: skip
# The JSON type of each session entry a resume relies on (a hand-edited or foreign file fails in one line).
_SESSION_TYPES = {"settings": dict, "episodes": list, "attempted": int, "kept": int, "rejected": int,
                  "rejection_reasons": dict, "runs": list, "status": str, "input": dict}  # fmt: skip


@dataclass
class Session:
    """session.json: the settings, every attempt, the counts; for a recording also the runs that made it
    and the source's and the feed's statistics."""

    settings: dict[str, Any] = field(default_factory=dict)
    episodes_requested: int | None = None
    attempted: int = 0
    kept: int = 0
    rejected: int = 0
    rejection_reasons: dict[str, int] = field(default_factory=dict)
    status: str = "recording"
    episodes: list[Attempt] = field(default_factory=list)
    format: str = SESSION_FORMAT
    # the recorder's
    version: str | None = None
    stream_ended: bool | None = None
    source_stats: dict | None = None
    feed_stats: dict | None = None
    runs: list[dict] | None = None
    incomplete_steps_at_end: int | None = None
    input: dict | None = None  # {"file", "sha256"} of a file source's input: a resume refuses a changed file

    def add(self, attempt: Attempt, reason_key: str | None = None) -> None:
        """Count an attempt in; a rejected one under `reason_key` (default its reason)."""
        self.attempted += 1
        if attempt.kept:
            self.kept += 1
        else:
            self.rejected += 1
            key = reason_key or attempt.reason
            self.rejection_reasons[key] = self.rejection_reasons.get(key, 0) + 1
        self.episodes.append(attempt)

    def to_dict(self) -> dict[str, Any]:
        out = {}
        for k in _SESSION_KEYS:
            v = getattr(self, k)
            if v is None and k in _OPTIONAL:
                continue
            out[k] = [a.to_dict() for a in v] if k == "episodes" else v
        return out

    @classmethod
    def from_dict(cls, d: dict) -> Session:
        """Read leniently (hand-made files too): entries that are not objects are skipped, and missing
        counts are those of the listed attempts."""
        attempts = [Attempt.from_dict(e) for e in d.get("episodes", []) if isinstance(e, dict)]
        values = {f.name: d[f.name] for f in fields(cls) if f.name in d and f.name != "episodes"}
        values.setdefault("attempted", len(attempts))
        values.setdefault("kept", sum(bool(a.kept) for a in attempts))
        values.setdefault("rejected", values["attempted"] - values["kept"])
        return cls(**values, episodes=attempts)

    def write(self, path: Path, indent: int = 2) -> None:
        """Atomically; the recorder's files are indented by 2, `evaluate --record`'s by 1."""
        atomic_write(path, json.dumps(self.to_dict(), indent=indent) + "\n")


def clear_unfinished(out: Path) -> None:
    """Remove the writes a killed run never finished: episode files and session.json's temporary (not a
    live stream's capture; `.session.json.*.partial` is how recorders before `shadowhand_env.files` named
    that temporary)."""
    stale = (f"episode_*{PARTIAL_SUFFIX}", partial_path(SESSION_FILE).name, f".{SESSION_FILE}.*{PARTIAL_SUFFIX}")
    for path in [p for pattern in stale for p in out.glob(pattern)]:
        path.unlink()


def start_run(session: Session, resumed: bool) -> dict:
    """Open a run in the session (its own counts and times); the session is recording again."""
    run_info = {"started": utc_now(), "resumed": bool(resumed), "attempted": 0, "kept": 0}
    session.runs.append(run_info)
    session.status = "recording"
    return run_info


def end_run(session: Session, run_info: dict, status: str, source: Source, feed: TickFeed) -> None:
    """Close the run: how it ended, and the source's and the feed's statistics as they stand."""
    session.status = status
    session.source_stats = jsonable_stats(getattr(source, "stats", {}))
    session.feed_stats = jsonable_stats(feed.stats)
    run_info["finished"] = utc_now()


def episode_filename(number: int) -> str:
    return f"episode_{number:06d}.mcap"


def _episode_number(path: Path) -> int | None:
    stem = path.name[len("episode_") : -len(".mcap")]
    return int(stem) if stem.isdigit() else None


def file_sha256(path) -> str:
    """sha256 of a file, read in chunks (an input file may be far larger than memory should hold)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _input_record(cfg: RecordConfig) -> dict | None:
    from teleop.record_config import input_file

    path = input_file(cfg)
    if not path or not Path(path).is_file():
        return None
    return {"file": os.fspath(path), "sha256": file_sha256(path)}


def new_session(cfg: RecordConfig) -> Session:
    from teleop.mcap_io import project_version

    return Session(settings=cfg.recording_settings(), episodes_requested=cfg.episodes, version=project_version(),
                   stream_ended=False, source_stats={}, feed_stats={}, runs=[], input=_input_record(cfg))  # fmt: skip


def check_structure(path: Path, stored, need_format: bool = True) -> None:
    """A session file a resume (or the analysis) can use: the recorder's format, entries of the right JSON
    types; RecordError in one line otherwise. The analysis also takes hand-made files without `format`."""
    if not isinstance(stored, dict) or (need_format and stored.get("format") != SESSION_FORMAT):
        raise RecordError(f"{path}: not a recording session file (`sagail record --repair` rebuilds one)")
    for key, kind in _SESSION_TYPES.items():
        value = stored.get(key)
        if key in stored and (not isinstance(value, kind) or isinstance(value, bool)):
            raise RecordError(f"{path}: {key} is a {type(value).__name__}, not a {kind.__name__} (damaged? "
                              f"`sagail record --repair` rebuilds it)")  # fmt: skip
    for i, e in enumerate(stored.get("episodes", [])):
        if not isinstance(e, dict):
            raise RecordError(f"{path}: episodes[{i}] is a {type(e).__name__}, not an object")
        for key in ("attempt", "length", "seed", "success_steps", "max_hold_steps", "first_success_step"):
            v = e.get(key)
            if v is not None and (not isinstance(v, int) or isinstance(v, bool)):
                raise RecordError(f"{path}: episodes[{i}].{key} is {v!r}, not an integer")
        if e.get("file") is not None and not isinstance(e["file"], str):
            raise RecordError(f"{path}: episodes[{i}].file is {e['file']!r}, not a file name")
        for key in ("goal_distance", "episode_return"):
            v = e.get(key)
            if v is not None and (not isinstance(v, (int, float)) or isinstance(v, bool)):
                raise RecordError(f"{path}: episodes[{i}].{key} is {v!r}, not a number")
        if "kept" in e and not isinstance(e["kept"], bool):
            raise RecordError(f"{path}: episodes[{i}].kept is {e['kept']!r}, not true or false")
    if isinstance(stored.get("rejection_reasons"), dict):
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in stored["rejection_reasons"].values()):
            raise RecordError(f"{path}: rejection_reasons holds a count that is not an integer")


def load_session(cfg: RecordConfig, out: Path) -> Session:
    path = out / SESSION_FILE
    existing = sorted(out.glob(EPISODE_GLOB))
    if not cfg.resume:
        if path.exists() or existing:
            raise RecordError(f"{out} already holds a recording; pass --resume to continue it or pick a new --out")
        return new_session(cfg)
    if not path.exists():
        if existing:
            raise RecordError(
                f"{out} has episode files but no {SESSION_FILE}; `sagail record --repair {out}` rebuilds it"
            )
        return new_session(cfg)
    try:
        stored = json.loads(path.read_text())
    except (ValueError, RecursionError) as exc:
        why = str(exc) or type(exc).__name__
        raise RecordError(f"{path}: not readable JSON ({why}; `sagail record --repair` rebuilds it)") from None
    check_structure(path, stored)
    session = Session.from_dict(stored)
    want = json.loads(json.dumps(cfg.recording_settings()))
    for key, value in want.items():
        if session.settings.get(key) != value:
            raise RecordError(
                f"resume: {key} is {value!r} but the session in {out} was recorded with {session.settings.get(key)!r}"
            )
    _check_input(cfg, session)
    _reconcile(session, out, existing)
    session.episodes_requested = cfg.episodes
    return session


def _check_input(cfg: RecordConfig, session: Session) -> None:
    """The input file a session was recorded from must be the one resumed from (its sha256); a session from
    before the hash, or rebuilt by --repair, gets it now."""
    now = _input_record(cfg)
    stored = session.input
    if now is not None and isinstance(stored, dict) and stored.get("sha256") not in (None, now["sha256"]):
        raise RecordError(f"resume: {now['file']} has changed since the session was recorded (its sha256 differs)")
    if now is not None:
        session.input = now


def _reconcile(session: Session, out: Path, existing: list[Path]) -> None:
    """Kept files the session does not list (killed between the file's rename and session.json's):
    adopt them from their own metadata, so they are neither lost nor recorded twice."""
    from teleop.mcap_io import load_episodes

    listed = {a.file for a in session.episodes if a.file}
    for path in existing:
        if path.name in listed:
            continue
        loaded = load_episodes(path)
        if not loaded.episodes:
            raise RecordError(f"resume: {path} is not a readable demo ({loaded.errors[0][1]})")
        md = loaded.episodes[0].metadata
        attempt = int(md.get("attempt", session.attempted))
        session.episodes.append(
            Attempt(
                attempt=attempt, seed=md.get("seed"), length=md.get("length"), kept=True, file=path.name,
                success_steps=md.get("success_steps"), max_hold_steps=md.get("max_hold_steps"),
                first_success_step=md.get("first_success_step"), episode_return=md.get("return"),
                source_episode=md.get("source_episode"), adopted_on_resume=True, keys=ADOPTED_KEYS,
            )
        )  # fmt: skip
        session.kept += 1
        session.attempted = max(session.attempted, attempt + 1)


def goals_done(session: Session) -> int:
    """The goal index of the next attempt: the attempts so far, less those whose goal is tried again
    (`RETRY_REASONS`). Equal to the attempt count in a session nobody steered, so seeds are unchanged."""
    return session.attempted - sum(1 for a in session.episodes if not a.kept and a.reason in RETRY_REASONS)


def next_number(out: Path) -> int:
    numbers = [n for n in (_episode_number(p) for p in out.glob(EPISODE_GLOB)) if n is not None]
    return max(numbers) + 1 if numbers else 0


def account(session: Session, run_info: dict, o: Attempt, source: Source, feed: TickFeed) -> None:
    run_info["attempted"] += 1
    run_info["kept"] += o.kept
    session.add(o, None if o.kept else _reason_key(o.reason))
    session.source_stats = jsonable_stats(getattr(source, "stats", {}))
    session.feed_stats = feed.stats


def _reason_key(reason: str | None) -> str:
    """Group reasons for the counts: 'goal held 3 steps, need more than 5' -> 'goal not held long enough'."""
    if reason and reason.startswith("goal held"):
        return "goal not held long enough"
    return reason or "unknown"


def jsonable_stats(stats: dict) -> dict:
    return json.loads(json.dumps(stats, default=lambda v: v.item() if isinstance(v, np.generic) else str(v)))


REPAIRED_REASON = "not known (session.json rebuilt from the kept files by --repair)"


def repair_session(out) -> Session:
    """`sagail record --repair DIR`: rebuild a missing or damaged session.json from the kept files' own
    metadata (each carries its attempt, seed, counts and the recording settings), so `--resume` can go on.
    The attempts without a file were rejected; their reasons are in no file and are counted as not known. A
    damaged session.json is kept beside the new one as `session.json.damaged`."""
    from teleop.mcap_io import load_episodes, project_version

    out = Path(out)
    if not out.is_dir():
        raise RecordError(f"--repair {out}: not a directory")
    path = out / SESSION_FILE
    if path.exists():
        try:
            check_structure(path, json.loads(path.read_text()))
        except (RecordError, ValueError, RecursionError):
            pass  # damaged: rebuilt below
        else:
            raise RecordError(f"{path} is intact; nothing to repair (--resume continues it)")
    files = sorted(out.glob(EPISODE_GLOB))
    if not files:
        raise RecordError(f"--repair {out}: no episode files to rebuild {SESSION_FILE} from")
    loaded = load_episodes(files)
    if loaded.errors:
        bad, why = loaded.errors[0]
        raise RecordError(f"--repair: {bad} is not a readable demo ({why}); move it aside and repair again")
    settings = [ep.metadata.get("settings") for ep in loaded.episodes]
    if not all(isinstance(s, dict) for s in settings):
        raise RecordError(f"--repair {out}: its files carry no recording settings (not a recorder's set)")
    if any(s != settings[0] for s in settings):
        raise RecordError(f"--repair {out}: its files were recorded with different settings")
    adopted = Session(settings=settings[0])
    _reconcile(adopted, out, files)
    by_attempt = {a.attempt: a for a in adopted.episodes}
    session = Session(settings=settings[0], version=project_version(), stream_ended=False, source_stats={},
                      feed_stats={}, runs=[], status="repaired")  # fmt: skip
    for k in range(max(by_attempt) + 1):
        a = by_attempt.get(k) or Attempt(attempt=k, kept=False, reason=REPAIRED_REASON, keys=("attempt", "kept",
                                                                                            "reason"))  # fmt: skip
        session.add(a)
    if path.exists():
        damaged = path.with_name(SESSION_FILE + ".damaged")
        n = 1
        while damaged.exists():
            n += 1
            damaged = path.with_name(f"{SESSION_FILE}.damaged-{n}")
        os.replace(path, damaged)
    session.write(path)
    return session
