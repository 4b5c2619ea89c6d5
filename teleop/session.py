"""The session record, `session.json` beside a recording's episode files: every attempt (kept or why
not), the counts, the runs that made it, the source's and the feed's statistics. Written atomically
after every attempt, so a killed recorder loses at most the episode in progress; read back to resume."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shadowhand_env.files import PARTIAL_SUFFIX, atomic_write, partial_path
from teleop.episodes import utc_now
from teleop.errors import RecordError
from teleop.mcap_io import load_episodes, project_version
from teleop.sources.base import Source

if TYPE_CHECKING:  # annotations only: the session record needs neither module at run time
    from teleop.feed import TickFeed
    from teleop.record_config import RecordConfig

SESSION_FILE = "session.json"
SESSION_FORMAT = "goal-sagail-session/1"
EPISODE_GLOB = "episode_*.mcap"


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


def clear_unfinished(out: Path) -> None:
    """Remove the writes a killed run never finished: episode files and session.json's temporary (not a
    live stream's capture; `.session.json.*.partial` is how recorders before `shadowhand_env.files` named
    that temporary)."""
    stale = (f"episode_*{PARTIAL_SUFFIX}", partial_path(SESSION_FILE).name, f".{SESSION_FILE}.*{PARTIAL_SUFFIX}")
    for path in [p for pattern in stale for p in out.glob(pattern)]:
        path.unlink()


def start_run(session: dict, resumed: bool) -> dict:
    """Open a run in the session (its own counts and times); the session is recording again."""
    run_info = {"started": utc_now(), "resumed": bool(resumed), "attempted": 0, "kept": 0}
    session["runs"].append(run_info)
    session["status"] = "recording"
    return run_info


def end_run(session: dict, run_info: dict, status: str, source: Source, feed: TickFeed) -> None:
    """Close the run: how it ended, and the source's and the feed's statistics as they stand."""
    session["status"] = status
    session["source_stats"] = jsonable_stats(getattr(source, "stats", {}))
    session["feed_stats"] = jsonable_stats(feed.stats)
    run_info["finished"] = utc_now()


def episode_filename(number: int) -> str:
    return f"episode_{number:06d}.mcap"


def _episode_number(path: Path) -> int | None:
    stem = path.name[len("episode_") : -len(".mcap")]
    return int(stem) if stem.isdigit() else None


def write_json_atomic(path: Path, data: dict) -> None:
    atomic_write(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


def new_session(cfg: RecordConfig) -> dict[str, Any]:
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


def load_session(cfg: RecordConfig, out: Path) -> dict[str, Any]:
    path = out / SESSION_FILE
    existing = sorted(out.glob(EPISODE_GLOB))
    if not cfg.resume:
        if path.exists() or existing:
            raise RecordError(f"{out} already holds a recording; pass --resume to continue it or pick a new --out")
        return new_session(cfg)
    if not path.exists():
        if existing:
            raise RecordError(f"{out} has episode files but no {SESSION_FILE}; cannot resume it")
        return new_session(cfg)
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


def next_number(out: Path) -> int:
    numbers = [n for n in (_episode_number(p) for p in out.glob(EPISODE_GLOB)) if n is not None]
    return max(numbers) + 1 if numbers else 0


def account(session: dict, run_info: dict, o: EpisodeOutcome, source: Source, feed: TickFeed) -> None:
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
    session["source_stats"] = jsonable_stats(getattr(source, "stats", {}))
    session["feed_stats"] = feed.stats


def _reason_key(reason: str | None) -> str:
    """Group reasons for the counts: 'goal held 3 steps, need more than 5' -> 'goal not held long enough'."""
    if reason and reason.startswith("goal held"):
        return "goal not held long enough"
    return reason or "unknown"


def jsonable_stats(stats: dict) -> dict:
    return json.loads(json.dumps(stats, default=lambda v: v.item() if isinstance(v, np.generic) else str(v)))
