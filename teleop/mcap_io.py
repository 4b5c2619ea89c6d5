"""Demo files: one MCAP per episode (the layout is documented in docs/demo_format.md).

Why MCAP: one self-describing file per episode that standard tools (the `mcap` CLI, Foxglove, rerun)
open, with JSON messages described by a JSON Schema, zstd chunks and an index. Why this module is
careful about bytes: a recording must be reproducible (log times come from the control step, never the
wall clock; the only varying field is the `created` metadata, settable), files appear under their final
name only when complete (`name.partial`, then an atomic rename), and a reader handed a damaged, foreign or
half-written file names it with the reason and still loads the others.

Channels (all message encoding `json`, schema encoding `jsonschema`):
  /step           one message per control step t = 0..T-1: t, observation (before the action),
                  achieved_goal, desired_goal, action, reward, is_success (info["is_success"] after it)
  /final          one message, t = T: the observation after the last action (so s_0..s_T are stored)
  /joint_targets  t, positions: the 24 joint targets commanded at step t (radians, JOINT_NAMES order)
  /source_frame   t, timestamp_us, frame: the raw source frame in effect at step t, where the source
                  has one (Leap frames, for the replay's skeleton view)
  /tf, /scene, /joint_states   Foxglove's own types, drawn from the states (`teleop.foxglove`; format 2)
Metadata record `episode` (string -> string; non-strings JSON-encoded).
Log times (format 2): the episode's `created` time + t x the control step, so a viewer's clock shows when
it was recorded (format 1 counted from 0); still nothing from the wall clock beyond `created`, settable.
"""

from __future__ import annotations

import json
import os
import struct
import threading
import zlib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import mcap.writer
import numpy as np
import orjson
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Metadata
from mcap.writer import CompressionType, Writer

from shadowhand_env.files import PARTIAL_SUFFIX, partial_path
from shadowhand_env.joints import JOINT_NAMES
from teleop import foxglove
from teleop.episodes import Episode, utc_now
from teleop.hold import hold_stats
from teleop.timing import CONTROL_PERIOD_NS

FORMAT = "goal-sagail-demo/2"
# What the reader accepts: 1 (before the Foxglove channels, times from 0) reads unchanged.
READABLE_FORMATS = ("goal-sagail-demo/1", FORMAT)
METADATA_NAME = "episode"

STEP_TOPIC = "/step"
FINAL_TOPIC = "/final"
JOINT_TARGETS_TOPIC = "/joint_targets"
SOURCE_FRAME_TOPIC = "/source_frame"

# Metadata keys whose values are JSON (numbers, lists, objects, null); every other key is a plain string.
JSON_KEYS = frozenset(
    {
        "seed",
        "initial_quat",
        "goal_quat",
        "length",
        "return",
        "success_steps",
        "max_hold_steps",
        "first_success_step",
        "hold_steps",
        "episode_index",
        "attempt",
        "source_episode",
        "settings",
    }
)

_encode = json.JSONEncoder(separators=(",", ":"), allow_nan=False, ensure_ascii=True).encode
_RECORD_HEAD = struct.Struct("<BQ")
_CHANNEL_ID = struct.Struct("<H")
_JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


class DemoFileError(ValueError):
    """A file that is not a readable goal-sagail demo; the message says why in one line."""


# --------------------------------------------------------------------------------------------- schemas


def _vector(n: int, description: str) -> dict:
    return {
        "type": "array",
        "items": {"type": "number"},
        "minItems": n,
        "maxItems": n,
        "description": description,
    }


def step_schema(obs_dim: int, goal_dim: int, action_dim: int) -> dict:
    """JSON Schema of a /step message; dimensions are the file's own (the learner records other envs)."""
    return {
        "$schema": _JSON_SCHEMA_DIALECT,
        "title": "goal_sagail.Step",
        "description": "One control step: the state before the action, the action, and what followed.",
        "type": "object",
        "properties": {
            "t": {"type": "integer", "minimum": 0, "description": "control step index"},
            "observation": _vector(obs_dim, "s_t, before the action"),
            "achieved_goal": _vector(goal_dim, "achieved goal at s_t (position, quaternion w,x,y,z)"),
            "desired_goal": _vector(goal_dim, "desired goal (position, quaternion w,x,y,z)"),
            "action": _vector(action_dim, "action in [-1, 1], actuator order"),
            "reward": {"type": "number", "description": "env reward for this step"},
            "is_success": {"type": "boolean", "description": "info['is_success'] after the step"},
        },
        "required": ["t", "observation", "achieved_goal", "desired_goal", "action", "reward", "is_success"],
        "additionalProperties": False,
    }


def final_schema(obs_dim: int, goal_dim: int) -> dict:
    return {
        "$schema": _JSON_SCHEMA_DIALECT,
        "title": "goal_sagail.Final",
        "description": "The state after the last action, s_T.",
        "type": "object",
        "properties": {
            "t": {"type": "integer", "minimum": 0, "description": "T, the episode length"},
            "observation": _vector(obs_dim, "s_T"),
            "achieved_goal": _vector(goal_dim, "achieved goal at s_T"),
            "desired_goal": _vector(goal_dim, "desired goal"),
        },
        "required": ["t", "observation", "achieved_goal", "desired_goal"],
        "additionalProperties": False,
    }


def joint_targets_schema() -> dict:
    return {
        "$schema": _JSON_SCHEMA_DIALECT,
        "title": "goal_sagail.JointTargets",
        "description": "The 24 joint targets commanded at step t, radians, channel joint_names order.",
        "type": "object",
        "properties": {
            "t": {"type": "integer", "minimum": 0},
            "positions": _vector(len(JOINT_NAMES), "joint targets, radians"),
        },
        "required": ["t", "positions"],
        "additionalProperties": False,
    }


def source_frame_schema() -> dict:
    return {
        "$schema": _JSON_SCHEMA_DIALECT,
        "title": "goal_sagail.SourceFrame",
        "description": "The raw source frame in effect at step t (a Leap frame as the device sent it).",
        "type": "object",
        "properties": {
            "t": {"type": "integer", "minimum": 0},
            "timestamp_us": {"type": "integer", "description": "the source's own timestamp, microseconds"},
            "frame": {"type": "object", "description": "the raw frame"},
        },
        "required": ["t", "timestamp_us", "frame"],
        "additionalProperties": False,
    }


# -------------------------------------------------------------------------------------------- metadata


def encode_metadata(metadata: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata is string -> string: strings pass, everything else is JSON (lists, numbers, null)."""
    out: dict[str, str] = {}
    for key, value in metadata.items():
        if isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, str) and key not in JSON_KEYS:
            out[str(key)] = value
        else:
            out[str(key)] = _encode(value)
    return out


def decode_metadata(record: Mapping[str, str]) -> dict[str, Any]:
    """Inverse of `encode_metadata`: the JSON keys decoded, the rest left as strings."""
    out: dict[str, Any] = {}
    for key, value in record.items():
        if key in JSON_KEYS:
            try:
                out[key] = json.loads(value)
            except ValueError:
                out[key] = value
        else:
            out[key] = value
    return out


def created_ns(created: Any) -> int:
    """The `created` stamp (UTC, `YYYY-MM-DDTHH:MM:SSZ`) in ns since the Unix epoch: where a file's log times
    start. A stamp that does not parse (a test's placeholder) starts them at 0, as format 1 did."""
    from datetime import datetime, timezone

    try:
        when = datetime.strptime(str(created), "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=timezone.utc)
    except ValueError:
        return 0
    return int(when.timestamp()) * 1_000_000_000


def project_version() -> str:
    try:
        from importlib.metadata import version

        return version("goal-sagail")
    except Exception:  # not installed (a source checkout on sys.path)
        return "0+unknown"


# ---------------------------------------------------------------------------------------------- writer


def _as_list(x) -> list:
    return np.asarray(x, dtype=np.float64).reshape(-1).tolist()


# Full-precision floats compress poorly; zstd level 15 stores an episode in ~17% less space than mcap's
# default level 3 (~87 kB of messages instead of ~105 kB) for ~30 ms more per episode; levels 17-19 are no
# smaller here and twice as slow. (The shipped set was written at 19: same messages, same size.)
ZSTD_LEVEL = 15
FOXGLOVE_ZSTD_LEVEL = 6


class _ThreadLeveledZstd:
    """Stands in for the `zstandard` module inside mcap's writer, which offers no compression level: a chunk is
    compressed at the level its thread set with `_zstd_level`, else as mcap does (zstd's default level). The
    level is per thread, so writers in other threads never take each other's."""

    def __init__(self) -> None:
        self._local = threading.local()

    def compress(self, data: bytes) -> bytes:
        level = getattr(self._local, "level", None)
        if level is None:
            return zstandard.compress(data)
        compressors = self._local.__dict__.setdefault("compressors", {})
        if level not in compressors:  # a ZstdCompressor is not safe to share between threads
            compressors[level] = zstandard.ZstdCompressor(level=level)
        return compressors[level].compress(data)


_ZSTD = _ThreadLeveledZstd()
if getattr(mcap.writer, "zstandard", None) is not None:
    mcap.writer.zstandard = _ZSTD


class _zstd_level:
    """Chunks this thread's mcap writers finish inside the block are compressed at `level`."""

    def __init__(self, level: int) -> None:
        self.level = level

    def __enter__(self) -> None:
        self._saved = getattr(_ZSTD._local, "level", None)
        _ZSTD._local.level = self.level

    def __exit__(self, *exc) -> None:
        _ZSTD._local.level = self._saved


class DemoWriter:
    """Write one episode to `path` (as `path.partial`, renamed by `finish`).

    The `episode` metadata is written first so that a file cut short still says what it was. Use as a
    context manager: leaving it by an exception removes the partial file; leaving it normally finishes.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: Mapping[str, Any],
        *,
        obs_dim: int,
        goal_dim: int = 7,
        action_dim: int = 20,
        period_ns: int = CONTROL_PERIOD_NS,
        chunk_size: int = 1 << 23,
    ) -> None:
        self.path = Path(path)
        self.partial = partial_path(self.path)
        self.period_ns = int(period_ns)
        self.start_ns = created_ns(metadata.get("created"))
        self._dims = (int(obs_dim), int(goal_dim), int(action_dim))
        self._steps = 0
        self._final = False
        self._states: list[tuple[Any, Any, Any]] = []  # (observation, achieved, desired) for the Foxglove channels
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.partial, "wb")  # noqa: SIM115 - closed in finish/abort
        try:
            self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            self._writer.start(profile="", library=f"goal-sagail/{FORMAT}")
            self._channels: dict[str, int] = {}
            self._add_channel(STEP_TOPIC, step_schema(*self._dims), {"format": FORMAT})
            self._add_channel(FINAL_TOPIC, final_schema(obs_dim, goal_dim), {})
            self._add_channel(
                JOINT_TARGETS_TOPIC,
                joint_targets_schema(),
                {"joint_names": _encode(list(JOINT_NAMES)), "unit": "rad"},
            )
            self._add_channel(SOURCE_FRAME_TOPIC, source_frame_schema(), {})
            for topic in foxglove.topics_for(obs_dim, goal_dim):
                name = foxglove.SCHEMAS[topic]
                schema_id = self._writer.register_schema(
                    name=f"foxglove.{name}", encoding="jsonschema", data=foxglove.schema_data(name)
                )
                self._channels[topic] = self._writer.register_channel(
                    topic=topic, message_encoding="json", schema_id=schema_id, metadata={}
                )
            md = {"format": FORMAT, **{k: v for k, v in metadata.items() if k != "format"}}  # this writer's format
            self._writer.add_metadata(METADATA_NAME, encode_metadata(md))
        except BaseException:
            self.abort()
            raise

    def _add_channel(self, topic: str, schema: dict, channel_metadata: dict[str, str]) -> None:
        schema_id = self._writer.register_schema(
            name=schema["title"], encoding="jsonschema", data=_encode(schema).encode()
        )
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_id, metadata=channel_metadata
        )

    def _add(self, topic: str, t: int, payload: str) -> None:
        time_ns = self.start_ns + t * self.period_ns
        self._writer.add_message(self._channels[topic], time_ns, payload.encode(), time_ns, sequence=t)

    def add_step(
        self,
        observation,
        achieved_goal,
        desired_goal,
        action,
        reward: float,
        is_success: bool,
        *,
        joint_targets=None,
        source_frame: dict | None = None,
        source_timestamp_us: int = 0,
    ) -> None:
        """Append step t = (steps written so far); the observation is s_t, before the action."""
        if self._final:
            raise RuntimeError("add_step after add_final")
        t = self._steps
        if source_frame is not None:
            body = {"t": t, "timestamp_us": int(source_timestamp_us), "frame": source_frame}
            self._add(SOURCE_FRAME_TOPIC, t, _encode(body))
        if joint_targets is not None:
            self._add(JOINT_TARGETS_TOPIC, t, _encode({"t": t, "positions": _as_list(joint_targets)}))
        body = {
            "t": t,
            "observation": _as_list(observation),
            "achieved_goal": _as_list(achieved_goal),
            "desired_goal": _as_list(desired_goal),
            "action": _as_list(action),
            "reward": float(reward),
            "is_success": bool(is_success),
        }
        self._add(STEP_TOPIC, t, _encode(body))
        self._states.append((body["observation"], body["achieved_goal"], body["desired_goal"]))
        self._steps += 1

    def add_final(self, observation, achieved_goal, desired_goal) -> None:
        """The observation after the last action, s_T (t = T)."""
        t = self._steps
        body = {
            "t": t,
            "observation": _as_list(observation),
            "achieved_goal": _as_list(achieved_goal),
            "desired_goal": _as_list(desired_goal),
        }
        self._add(FINAL_TOPIC, t, _encode(body))
        self._final = True
        self._states.append((body["observation"], body["achieved_goal"], body["desired_goal"]))
        self._add_foxglove()

    def _add_foxglove(self) -> None:
        """The Foxglove channels for s_0..s_T, in one batch (the kinematics run over the whole episode)."""
        if not any(topic in self._channels for topic in foxglove.SCHEMAS):
            return
        obs, ag, dg = (np.array(col, dtype=np.float64) for col in zip(*self._states, strict=True))
        times = self.start_ns + np.arange(len(obs)) * self.period_ns
        # The demo channels end their chunk here, at the file's zstd level; the Foxglove channels (drawn
        # from them, ~4x their JSON) go in a chunk of their own at FOXGLOVE_ZSTD_LEVEL: on ~740 kB of text
        # level 15 takes ~85 ms, level 6 ~16 ms for 56 kB (level 3: 2 ms, 72 kB). mcap's writer has no
        # public call to end a chunk: its private one is used when present (without it the Foxglove messages
        # share the demo channels' chunk and level: the same file content, written slower).
        finalize_chunk = getattr(self._writer, "_Writer__finalize_chunk", None)
        if finalize_chunk is not None:
            with _zstd_level(ZSTD_LEVEL):
                finalize_chunk()
        for topic, payloads in foxglove.messages(times, obs, ag, dg).items():
            for t, payload in enumerate(payloads):
                self._add(topic, t, payload)

    def finish(self) -> Path:
        """Close the MCAP (summary, index), flush to disk, and move it under its final name."""
        if not self._final:
            self.abort()
            raise RuntimeError(f"{self.path.name}: finish without add_final")
        try:
            if any(topic in self._channels for topic in foxglove.SCHEMAS):
                with _zstd_level(FOXGLOVE_ZSTD_LEVEL):  # the Foxglove chunk (see _add_foxglove)
                    self._writer.finish()
            else:
                with _zstd_level(ZSTD_LEVEL):  # the episode's single chunk is compressed here
                    self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self.partial, self.path)
        except BaseException:  # disk full, read-only: no half-written file left behind
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        """Drop the partial file (an exception or an interrupted episode)."""
        try:
            self._file.close()
        finally:
            self.partial.unlink(missing_ok=True)

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.finish()
        elif not self._file.closed:
            self.abort()


def episode_metadata(
    episode: Episode, metadata: Mapping[str, Any] | None = None, *, episode_id: str | None = None
) -> dict[str, Any]:
    """The `episode` record for an Episode: given values win over the Episode's own, the summary keys
    (length, return, success counts) are always recomputed from the arrays so they cannot disagree."""
    md: dict[str, Any] = {**episode.metadata, **(metadata or {})}
    md.pop("truncated", None)
    stats = hold_stats(episode.successes)
    default_id = episode_id or (Path(episode.path).stem if episode.path else "episode")
    md.setdefault("episode_id", default_id)
    md.setdefault("env_id", "unknown")
    md.setdefault("seed", None)
    md.setdefault("initial_quat", _as_list(episode.achieved_goals[0][3:7]))
    md.setdefault("goal_quat", _as_list(episode.desired_goals[0][3:7]) if len(episode) else None)
    md["length"] = len(episode)
    md["return"] = float(np.sum(episode.rewards))
    md["success_steps"] = stats.success_steps
    md["max_hold_steps"] = stats.max_hold_steps
    md["first_success_step"] = stats.first_success_step
    md.setdefault("source", "unknown")
    md.setdefault("source_file", "")
    md.setdefault("created", utc_now())
    md.setdefault("version", project_version())
    return md


def write_episode(
    path: str | os.PathLike,
    episode: Episode,
    metadata: Mapping[str, Any] | None = None,
    *,
    period_ns: int = CONTROL_PERIOD_NS,
    source_frames: list[dict | None] | None = None,
    final_desired_goal=None,
) -> Path:
    """Write a whole Episode (the learner's `evaluate --record`, the recorder's kept episodes): the one
    step writer of the format. `source_frames[t]` ({"frame", "timestamp_us"}, or None) is the raw frame
    that drove step t; `final_desired_goal` goes with s_T (default the last step's desired goal)."""
    T = len(episode)
    obs = np.asarray(episode.observations, dtype=np.float64)
    ag = np.asarray(episode.achieved_goals, dtype=np.float64)
    dg = np.asarray(episode.desired_goals, dtype=np.float64)
    if obs.shape[0] != T + 1 or ag.shape[0] != T + 1 or dg.shape[0] != T:
        raise ValueError(
            f"episode arrays disagree: {T} actions, {obs.shape[0]} observations (need T+1), "
            f"{ag.shape[0]} achieved goals (need T+1), {dg.shape[0]} desired goals (need T)"
        )
    jt = episode.joint_targets
    md = episode_metadata(episode, metadata, episode_id=Path(path).stem)
    with DemoWriter(
        path,
        md,
        obs_dim=obs.shape[1],
        goal_dim=ag.shape[1],
        action_dim=episode.actions.shape[1],
        period_ns=period_ns,
    ) as w:
        for t in range(T):
            frame = source_frames[t] if source_frames is not None else None
            w.add_step(
                obs[t],
                ag[t],
                dg[t],
                episode.actions[t],
                float(episode.rewards[t]),
                bool(episode.successes[t]),
                joint_targets=None if jt is None else jt[t],
                source_frame=None if frame is None else frame.get("frame"),
                source_timestamp_us=0 if frame is None else int(frame.get("timestamp_us", 0)),
            )
        if final_desired_goal is None:
            final_desired_goal = dg[T - 1] if T else dg.reshape(-1, ag.shape[1])[0]
        w.add_final(obs[T], ag[T], final_desired_goal)
    return Path(path)


# ---------------------------------------------------------------------------------------------- reader


@dataclass
class RawDemo:
    """What a pass over the file found, before it is checked and turned into an Episode."""

    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    topics: dict[int, str] = field(default_factory=dict)
    channel_metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: dict[str, list[bytes]] = field(default_factory=dict)
    complete: bool = False
    stopped: str | None = None  # why the pass ended early (truncation, damage)


def _chunk_records(compression: str, body: bytes, size: int, crc: int, raw: RawDemo) -> None:
    """Decompress one chunk and collect its records.

    mcap's own chunk walker builds a Python object per message through a byte stream; walking the
    decompressed buffer with `struct.unpack_from` is ~3x faster, and the reader's cost is then JSON only.
    """
    if compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(body, max_output_size=size)
    elif compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(body)
    elif compression == "":
        data = body
    else:
        raise DemoFileError(f"unsupported chunk compression {compression!r}")
    if crc != 0 and zlib.crc32(data) != crc:
        raise DemoFileError("chunk CRC mismatch (damaged bytes)")
    pos, n = 0, len(data)
    topics, messages = raw.topics, raw.messages
    while pos < n:
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        pos += 9
        end = pos + length
        if end > n:
            raise DemoFileError("chunk record runs past the chunk (damaged bytes)")
        if opcode == Opcode.MESSAGE:
            topic = topics.get(_CHANNEL_ID.unpack_from(data, pos)[0])
            if topic is not None:
                messages.setdefault(topic, []).append(data[pos + 22 : end])
        elif opcode == Opcode.CHANNEL:
            _add_channel_record(Channel.read(ReadDataStream(BytesIO(data[pos:end]))), raw)
        pos = end


def _add_channel_record(channel: Channel, raw: RawDemo) -> None:
    raw.topics[channel.id] = channel.topic
    raw.channel_metadata[channel.topic] = dict(channel.metadata)


_MAGIC = b"\x89MCAP0\r\n"
_CHUNK_HEAD = struct.Struct("<QQQI")  # message start/end time, uncompressed size, uncompressed crc


def _record(cls, body: bytes):
    return cls.read(ReadDataStream(BytesIO(body)))


def scan(path: str | os.PathLike) -> RawDemo:
    """One sequential pass over the file's records: works on complete and cut-short files alike.

    Like mcap's non-seeking reader it needs no summary, so a file whose writer was killed still gives
    every chunk written before it died; unlike it, it walks the records with `struct` over the bytes in
    memory and skips the index records, which makes the reader's cost JSON decoding alone. Channel and
    metadata records are parsed by mcap's own record classes; chunk CRCs are checked.
    """
    data = Path(path).read_bytes()
    raw = RawDemo()
    if data[:8] != _MAGIC:
        raise DemoFileError("not an MCAP file (bad magic)" if data else "empty file")
    pos, n = 8, len(data)
    try:
        while pos < n:
            if pos + 9 > n:
                raise DemoFileError("file ends inside a record")
            opcode, length = _RECORD_HEAD.unpack_from(data, pos)
            start, end = pos + 9, pos + 9 + length
            if end > n:
                raise DemoFileError("file ends inside a record")
            if opcode == Opcode.CHUNK:
                _, _, size, crc = _CHUNK_HEAD.unpack_from(data, start)
                clen = struct.unpack_from("<I", data, start + 28)[0]
                compression = data[start + 32 : start + 32 + clen].decode()
                rlen = struct.unpack_from("<Q", data, start + 32 + clen)[0]
                body = data[start + 40 + clen : start + 40 + clen + rlen]
                if start + 40 + clen + rlen > end:
                    raise DemoFileError("chunk runs past its record (damaged bytes)")
                _chunk_records(compression, body, size, crc, raw)
            elif opcode == Opcode.MESSAGE:  # unchunked files
                topic = raw.topics.get(_CHANNEL_ID.unpack_from(data, start)[0])
                if topic is not None:
                    raw.messages.setdefault(topic, []).append(data[start + 22 : end])
            elif opcode == Opcode.CHANNEL:
                _add_channel_record(_record(Channel, data[start:end]), raw)
            elif opcode == Opcode.METADATA:
                m = _record(Metadata, data[start:end])
                raw.metadata[m.name] = dict(m.metadata)
            elif opcode == Opcode.FOOTER:
                if data[end : end + 8] != _MAGIC:
                    raise DemoFileError("no closing magic after the footer")
                raw.complete = True
                break
            pos = end
    except DemoFileError as exc:
        raw.stopped = str(exc)
    except Exception as exc:  # struct, zstd and decode errors on damaged bytes
        raw.stopped = f"damaged record ({type(exc).__name__}: {exc})" if str(exc) else type(exc).__name__
    if not raw.complete and raw.stopped is None:
        raw.stopped = "file ends before the MCAP footer"
    if raw.stopped is not None:
        raw.complete = False
    return raw


def _decode(messages: list[bytes], topic: str) -> list[dict]:
    """JSON messages -> dicts. orjson parses the full-precision floats ~2.5x faster than the standard
    library (reading is JSON-bound: `sagail analyze` over 1,000 episodes), to the same float values; the
    writer keeps the standard library's encoder, so the files' bytes do not depend on it."""
    loads = orjson.loads
    try:
        return [loads(m) for m in messages]
    except orjson.JSONDecodeError as exc:
        raise DemoFileError(f"{topic}: message is not JSON ({exc})") from None


def _array(rows: list[dict], key: str, topic: str) -> np.ndarray:
    try:
        arr = np.array([r[key] for r in rows], dtype=np.float64)
    except KeyError:
        raise DemoFileError(f"{topic}: message without {key!r}") from None
    except (ValueError, TypeError):
        raise DemoFileError(f"{topic}: {key!r} has inconsistent lengths or non-numbers") from None
    if arr.ndim != 2:
        raise DemoFileError(f"{topic}: {key!r} is not a list of vectors")
    return arr


def _objects(rows: list, topic: str) -> list[dict]:
    """Every message a JSON object: a list or a number under a demo channel is a damaged file, not a bug."""
    for i, r in enumerate(rows):
        if not isinstance(r, dict):
            raise DemoFileError(f"{topic}: message {i} is a JSON {type(r).__name__}, not an object")
    return rows


QUAT_NORM_TOLERANCE = 1e-3  # a written quaternion is unit to ~1e-12; a foreign one off by more is not one


def _check_step_values(steps: list[dict], arrays: dict[str, np.ndarray]) -> None:
    """The field types a number array cannot tell: `is_success` a JSON boolean (the string "false" is
    truthy), `reward` a number (not a boolean); every value finite; for 7-d goals, w,x,y,z unit
    quaternions. The message names the step, so one damaged file is reported and skipped."""
    for t, s in enumerate(steps):
        if not isinstance(s["is_success"], bool):
            raise DemoFileError(f"{STEP_TOPIC}: step {t}: is_success is {s['is_success']!r}, not true or false")
        if isinstance(s["reward"], bool) or not isinstance(s["reward"], (int, float)):
            raise DemoFileError(f"{STEP_TOPIC}: step {t}: reward is {s['reward']!r}, not a number")
    for key, arr in arrays.items():
        bad = np.flatnonzero(~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1))
        if bad.size:
            raise DemoFileError(f"{STEP_TOPIC}: step {int(bad[0])}: {key} is not finite")
    for key in ("achieved_goal", "desired_goal"):
        arr = arrays[key]
        if arr.shape[1] == 7:
            off = np.flatnonzero(np.abs(np.linalg.norm(arr[:, 3:7], axis=1) - 1.0) > QUAT_NORM_TOLERANCE)
            if off.size:
                t = int(off[0])
                norm = float(np.linalg.norm(arr[t, 3:7]))
                raise DemoFileError(f"{STEP_TOPIC}: step {t}: {key} quaternion has norm {norm:.4g}, not 1")


def _check_sequence(rows: list[dict], topic: str) -> None:
    for i, r in enumerate(rows):
        if r.get("t") != i:
            raise DemoFileError(f"{topic}: message {i} has t={r.get('t')!r}, expected {i}")


def read_episode(path: str | os.PathLike, *, allow_partial: bool = False) -> Episode:
    """Read one demo file into an Episode; raise DemoFileError (one line, why) if it is not one.

    A file cut short (its writer killed before `finish`) is an error unless `allow_partial`: then the
    steps read up to its last complete chunk come back, the last one read serving as s_T, with
    metadata["truncated"] = True.
    """
    path = Path(path)
    raw = scan(path)
    if METADATA_NAME not in raw.metadata and STEP_TOPIC not in raw.topics.values():
        if raw.stopped and not raw.complete:
            raise DemoFileError(f"damaged or cut short before any demo record ({raw.stopped})")
        raise DemoFileError("MCAP file but not a goal-sagail demo (no 'episode' metadata, no /step channel)")
    if METADATA_NAME not in raw.metadata:
        raise DemoFileError("no 'episode' metadata record")
    metadata = decode_metadata(raw.metadata[METADATA_NAME])
    fmt = metadata.get("format")
    if isinstance(fmt, str) and fmt.startswith("goal-sagail-demo/") and fmt not in READABLE_FORMATS:
        raise DemoFileError(f"format {fmt!r} is newer than this reader ({', '.join(READABLE_FORMATS)}); upgrade")
    steps = _objects(_decode(raw.messages.get(STEP_TOPIC, []), STEP_TOPIC), STEP_TOPIC)
    finals = _objects(_decode(raw.messages.get(FINAL_TOPIC, []), FINAL_TOPIC), FINAL_TOPIC)
    _check_sequence(steps, STEP_TOPIC)
    truncated = not raw.complete
    if truncated:
        if not allow_partial:
            raise DemoFileError(f"cut short after {len(steps)} readable steps ({raw.stopped})")
        if not finals:
            if len(steps) < 2:
                raise DemoFileError(f"cut short with {len(steps)} readable steps ({raw.stopped})")
            last = steps.pop()  # its observation becomes s_T of the shortened episode
            finals = [last]
        metadata["truncated"] = True
    if not steps:
        raise DemoFileError("no /step messages")
    if len(finals) != 1:
        raise DemoFileError(f"expected one {FINAL_TOPIC} message, found {len(finals)}")
    T = len(steps)
    final = finals[0]
    if not truncated and final.get("t") != T:
        raise DemoFileError(f"{FINAL_TOPIC} has t={final.get('t')!r}, expected {T}")
    obs = _array([*steps, final], "observation", STEP_TOPIC)
    ag = _array([*steps, final], "achieved_goal", STEP_TOPIC)
    dg = _array(steps, "desired_goal", STEP_TOPIC)
    actions = _array(steps, "action", STEP_TOPIC)
    try:
        rewards = np.array([s["reward"] for s in steps], dtype=np.float64)
        successes = np.array([s["is_success"] for s in steps], dtype=bool)
    except (KeyError, TypeError, ValueError):
        raise DemoFileError(f"{STEP_TOPIC}: message without a numeric reward or is_success") from None
    _check_step_values(steps, {"observation": obs, "achieved_goal": ag, "desired_goal": dg, "action": actions,
                               "reward": rewards})  # fmt: skip
    if not truncated and metadata.get("length") not in (None, T):
        raise DemoFileError(f"metadata length {metadata.get('length')} but {T} /step messages")

    joint_targets = None
    jt_rows = _decode(raw.messages.get(JOINT_TARGETS_TOPIC, []), JOINT_TARGETS_TOPIC)
    if jt_rows:
        jt_rows = jt_rows[:T]
        _check_sequence(jt_rows, JOINT_TARGETS_TOPIC)
        joint_targets = _array(jt_rows, "positions", JOINT_TARGETS_TOPIC)
        if len(joint_targets) != T:
            raise DemoFileError(f"{JOINT_TARGETS_TOPIC}: {len(joint_targets)} messages for {T} steps")
        names = raw.channel_metadata.get(JOINT_TARGETS_TOPIC, {}).get("joint_names")
        if names is not None and json.loads(names) != list(JOINT_NAMES):
            raise DemoFileError(f"{JOINT_TARGETS_TOPIC}: joint order differs from JOINT_NAMES")
    return Episode(
        observations=obs,
        achieved_goals=ag,
        desired_goals=dg,
        actions=actions,
        rewards=rewards,
        successes=successes,
        metadata=metadata,
        joint_targets=joint_targets,
        path=str(path),
    )


def read_messages(path: str | os.PathLike, topic: str) -> list[dict]:
    """Decoded messages of one channel in file order (e.g. /source_frame for the replay's skeleton)."""
    raw = scan(path)
    return _decode(raw.messages.get(topic, []), topic)


@dataclass
class EpisodeSet:
    """Episodes that loaded, and (path, reason) for every file that did not."""

    episodes: list[Episode] = field(default_factory=list)
    errors: list[tuple[str, str]] = field(default_factory=list)

    def __iter__(self) -> Iterator[Episode]:
        return iter(self.episodes)

    def __len__(self) -> int:
        return len(self.episodes)

    def require(self, where, error=ValueError) -> list[Episode]:
        """The episodes, or `error` naming `where` (and the first file's reason) when none loaded."""
        if not self.episodes:
            why = f" ({self.errors[0][1]})" if self.errors else ""
            raise error(f"{where}: no readable demo files{why}")
        return list(self.episodes)

    def __getitem__(self, i):
        return self.episodes[i]

    def error_lines(self) -> list[str]:
        return [f"{p}: {why}" for p, why in self.errors]


def demo_paths(target: str | os.PathLike | Iterable[str | os.PathLike]) -> list[Path]:
    """Files named by a path, a directory (its *.mcap and leftover *.mcap.partial, sorted) or a list."""
    if isinstance(target, (str, os.PathLike)):
        targets = [target]
    else:
        targets = list(target)
    out: list[Path] = []
    for t in targets:
        p = Path(t)
        if p.is_dir():
            out.extend(sorted(p.glob("*.mcap")) + sorted(p.glob("*.mcap" + PARTIAL_SUFFIX)))
        else:
            out.append(p)
    return out


def load_episodes(
    target: str | os.PathLike | Iterable[str | os.PathLike], *, allow_partial: bool = False
) -> EpisodeSet:
    """Load every demo under `target`; a bad file is recorded in `.errors` and the rest still load.

    `*.partial` files in a directory are writes that never finished (a killed recorder): reported, and
    with `allow_partial` read up to their last complete chunk.
    """
    result = EpisodeSet()
    for path in demo_paths(target):
        if not path.exists():
            result.errors.append((str(path), "no such file"))
            continue
        if path.name.endswith(PARTIAL_SUFFIX) and not allow_partial:
            result.errors.append((str(path), "unfinished write (.partial), skipped"))
            continue
        try:
            result.episodes.append(read_episode(path, allow_partial=allow_partial))
        except DemoFileError as exc:
            result.errors.append((str(path), str(exc)))
        except OSError as exc:
            result.errors.append((str(path), f"cannot read: {exc.strerror or exc}"))
    return result
