"""Joint-stream files: Shadow joint targets over time, optionally cut into episodes with their goals.

A joint-stream file skips the retargeter: it already holds Shadow joint targets (radians, by joint name).
Two encodings, chosen by the file suffix; docs/joint_stream_format.md is the full specification.

CSV (`.csv`): a header row, then one row a frame.
    timestamp_us[,episode],<joint columns>[,seed,initial_quat_w..z,goal_quat_w..z]
  - `timestamp_us`: integer microseconds, non-decreasing.
  - joint columns: all 24 `JOINT_NAMES`, or the 20 `ACTUATOR_NAMES` (then each coupled J0 = its J1), in
    any order: columns are matched by name.
  - `episode`: optional integer; the rows of one episode are contiguous.
  - goal columns (need `episode`): `seed` and the quaternions w,x,y,z, repeated on every row of the episode
    (a slice of the file stays self-describing; the reader checks they agree), empty where unknown.
JSON lines (`.jsonl`, `.ndjson`): one object a line, either a frame
    {"timestamp_us": 0, "episode": 0, "joints": {"WRJ1": 0.0, ...}}
  or an episode record (anywhere in the file; any extra keys are kept)
    {"episode_info": {"episode": 0, "seed": 3, "initial_quat": [w, x, y, z], "goal_quat": [w, x, y, z]}}

Floats are written with `repr` (the shortest text that reads back to the same double), so a file read back
is bit-exact. The writer is atomic: a temporary file in the same folder, renamed when complete.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shadowhand_env.files import atomic_write
from shadowhand_env.joints import ACTUATOR_NAMES, JOINT_NAMES, N_JOINTS, actuators_to_joints
from teleop.errors import SourceError, read_text_file
from teleop.frames import JointFrame

QUAT_KEYS = ("initial_quat", "goal_quat")
GOAL_COLUMNS = ("seed",) + tuple(f"{k}_{c}" for k in QUAT_KEYS for c in "wxyz")
_EPISODE_KEYS_CSV = {"episode", "seed", "initial_quat", "goal_quat", "start", "length"}


@dataclass
class JointStream:
    path: str
    timestamp_us: np.ndarray  # (N,) int64
    positions: np.ndarray  # (N, 24) radians, JOINT_NAMES order
    episode: np.ndarray | None  # (N,) int64 where the file has an `episode` column
    episodes: list[dict] | None  # per episode: episode, start, length, and the goals the file carries
    joints_in_file: int  # 24 or 20

    def frames(self) -> list[JointFrame]:
        ep = self.episode
        return [
            JointFrame(int(t), self.positions[i], None if ep is None else int(ep[i]))
            for i, t in enumerate(self.timestamp_us)
        ]


# ------------------------------------------------------------------------------------------------ write
def _r(x) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"joint stream values must be finite, got {x!r}")
    return repr(x)


def _check_episodes(episodes: list[dict] | None) -> dict[int, dict]:
    out: dict[int, dict] = {}
    for e in episodes or ():
        if "episode" not in e:
            raise ValueError(f"episode record without an 'episode' index: {e}")
        out[int(e["episode"])] = e
    return out


def write_joint_stream(path, frames, episodes: list[dict] | None = None) -> Path:
    """Write JointFrames (24 joints each) to a `.csv` or `.jsonl` joint-stream file, atomically.

    `episodes`: one dict per episode index the frames carry (`episode`, and `seed`, `initial_quat`,
    `goal_quat` as w,x,y,z where known). CSV stores only those keys; JSON lines keeps any others too.
    """
    path = Path(path)
    frames = list(frames)
    eps = _check_episodes(episodes)
    has_ep = [f.episode is not None for f in frames]
    if any(has_ep) and not all(has_ep):
        raise ValueError("either every frame carries an episode index or none does")
    if eps and not all(has_ep):
        raise ValueError("episode records given but the frames carry no episode index")
    for f in frames:
        if np.shape(f.positions) != (N_JOINTS,):
            raise ValueError(f"a joint frame needs {N_JOINTS} positions, got shape {np.shape(f.positions)}")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        text = _csv_text(frames, eps, bool(frames) and all(has_ep))
    elif suffix in (".jsonl", ".ndjson"):
        text = _jsonl_text(frames, eps)
    else:
        raise ValueError(f"{path}: joint-stream files end in .csv or .jsonl, not {suffix or 'nothing'!r}")
    atomic_write(path, text)
    return path


def _csv_text(frames, eps: dict[int, dict], with_episode: bool) -> str:
    for e in eps.values():
        extra = set(e) - _EPISODE_KEYS_CSV
        if extra:
            raise ValueError(f"CSV joint streams carry only seed and quaternions; use .jsonl for {sorted(extra)}")
    with_goals = with_episode and any(k in e for e in eps.values() for k in ("seed",) + QUAT_KEYS)
    header = ["timestamp_us"] + (["episode"] if with_episode else []) + list(JOINT_NAMES)
    header += list(GOAL_COLUMNS) if with_goals else []
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    goal_cells: dict[int, list[str]] = {}
    for k, e in eps.items():
        cells = ["" if e.get("seed") is None else str(int(e["seed"]))]
        for key in QUAT_KEYS:
            q = e.get(key)
            if q is None:
                cells += [""] * 4
            elif len(q) != 4:
                raise ValueError(f"episode {k}: {key} needs 4 numbers (w, x, y, z), got {len(q)}")
            else:
                cells += [_r(v) for v in q]
        goal_cells[k] = cells
    blank = [""] * len(GOAL_COLUMNS)
    for f in frames:
        row = [str(int(f.timestamp_us))]
        if with_episode:
            row.append(str(int(f.episode)))
        row += [_r(v) for v in f.positions]
        if with_goals:
            row += goal_cells.get(int(f.episode), blank)
        w.writerow(row)
    return buf.getvalue()


def _jsonl_text(frames, eps: dict[int, dict]) -> str:
    lines = []
    for k in sorted(eps):
        info = {key: v for key, v in eps[k].items() if key not in ("start", "length")}
        for key in QUAT_KEYS:
            if info.get(key) is not None:
                info[key] = [float(v) for v in info[key]]
        lines.append(json.dumps({"episode_info": info}, allow_nan=False))
    for f in frames:
        rec: dict = {"timestamp_us": int(f.timestamp_us)}
        if f.episode is not None:
            rec["episode"] = int(f.episode)
        rec["joints"] = {n: float(v) for n, v in zip(JOINT_NAMES, f.positions, strict=True)}
        lines.append(json.dumps(rec, allow_nan=False))
    return "\n".join(lines) + ("\n" if lines else "")


# ------------------------------------------------------------------------------------------------- read
def _joint_layout(path, names) -> tuple[list[str], int]:
    names = set(names)
    if names >= set(JOINT_NAMES):
        return list(JOINT_NAMES), N_JOINTS
    if names >= set(ACTUATOR_NAMES):
        return list(ACTUATOR_NAMES), len(ACTUATOR_NAMES)
    missing = [n for n in ACTUATOR_NAMES if n not in names]
    more = " ..." if len(missing) > 6 else ""
    need = "need the 24 joints or the 20 actuators"
    raise SourceError(f"{path}: joint columns incomplete: missing {', '.join(missing[:6])}{more} ({need})")


def _to_joints(values: np.ndarray, n_in_file: int) -> np.ndarray:
    return values if n_in_file == N_JOINTS else actuators_to_joints(values)


def read_joint_stream(path) -> JointStream:
    """Read a `.csv` or `.jsonl` joint stream (see the module docstring); SourceError on bad input."""
    path = Path(path)
    text = read_text_file(path)
    first = text.lstrip()[:1]
    if path.suffix.lower() in (".jsonl", ".ndjson", ".json") or first == "{":
        stream = _read_jsonl(path, text)
    else:
        stream = _read_csv(path, text)
    ts = stream.timestamp_us
    if len(ts) == 0:
        raise SourceError(f"{path}: no frames")
    bad = np.flatnonzero(np.diff(ts) < 0)
    if bad.size:
        raise SourceError(f"{path}: timestamps go back at frame {int(bad[0]) + 1}")
    if stream.episode is not None:
        stream.episodes = _episode_table(path, stream.episode, stream.episodes or [])
    return stream


def _episode_table(path, episode: np.ndarray, info: list[dict]) -> list[dict]:
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    ids = episode[starts]
    if len(set(ids.tolist())) != len(ids):
        raise SourceError(f"{path}: the rows of an episode must be contiguous (episode {_first_dup(ids)})")
    by_id = {int(e["episode"]): e for e in info}
    ends = np.r_[starts[1:], len(episode)]
    table = []
    for k, s, e in zip(ids.tolist(), starts.tolist(), ends.tolist(), strict=True):
        rec = {"episode": k, "start": s, "length": e - s}
        rec.update({key: v for key, v in by_id.get(k, {}).items() if key != "episode"})
        table.append(rec)
    return table


def _first_dup(ids) -> int:
    seen = set()
    for i in ids.tolist():
        if i in seen:
            return i
        seen.add(i)
    return -1


def _read_csv(path, text: str) -> JointStream:
    rows = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(rows)]
    except StopIteration:
        raise SourceError(f"{path}: empty file") from None
    if "timestamp_us" not in header:
        raise SourceError(f"{path}: no timestamp_us column in the header")
    col = {h: i for i, h in enumerate(header)}
    names, n_in = _joint_layout(path, header)
    jcols = [col[n] for n in names]
    has_ep = "episode" in col
    goal_cols = [c for c in GOAL_COLUMNS if c in col]
    if goal_cols and not has_ep:
        raise SourceError(f"{path}: goal columns ({goal_cols[0]}) need an episode column")
    ts, vals, eps = [], [], []
    info: dict[int, dict] = {}
    ti = col["timestamp_us"]
    for lineno, row in enumerate(rows, 2):
        if not row or (len(row) == 1 and not row[0].strip()):
            continue
        if len(row) != len(header):
            raise SourceError(f"{path}: line {lineno} has {len(row)} fields, the header {len(header)}")
        try:
            ts.append(int(row[ti]))
            v = [float(row[c]) for c in jcols]
        except ValueError as exc:
            raise SourceError(f"{path}: line {lineno}: {exc}") from None
        if not all(math.isfinite(x) for x in v):
            raise SourceError(f"{path}: line {lineno}: non-finite joint value")
        vals.append(v)
        if has_ep:
            try:
                k = int(row[col["episode"]])
            except ValueError as exc:
                raise SourceError(f"{path}: line {lineno}: bad episode index ({exc})") from None
            eps.append(k)
            if goal_cols:
                rec = _goal_from_row(path, lineno, row, col, k)
                if k in info and rec != info[k]:
                    raise SourceError(f"{path}: line {lineno}: goal columns differ within episode {k}")
                info.setdefault(k, rec)
    positions = _to_joints(np.array(vals, dtype=float).reshape(-1, n_in), n_in)
    return JointStream(
        str(path),
        np.array(ts, dtype=np.int64),
        positions,
        np.array(eps, dtype=np.int64) if has_ep else None,
        [dict(episode=k, **v) for k, v in info.items()] if has_ep else None,
        n_in,
    )


def _goal_from_row(path, lineno, row, col, k) -> dict:
    rec: dict = {}
    try:
        if "seed" in col and row[col["seed"]].strip():
            rec["seed"] = int(row[col["seed"]])
        for key in QUAT_KEYS:
            cells = [row[col[f"{key}_{c}"]].strip() if f"{key}_{c}" in col else "" for c in "wxyz"]
            if all(cells):
                rec[key] = [float(c) for c in cells]
            elif any(cells):
                raise ValueError(f"{key} needs all of w, x, y, z")
    except ValueError as exc:
        raise SourceError(f"{path}: line {lineno}: episode {k}: {exc}") from None
    return rec


def _read_jsonl(path, text: str) -> JointStream:
    ts, vals, eps, info = [], [], [], []
    n_in = None
    names: list[str] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            raise SourceError(f"{path}: invalid JSON at line {lineno} column {exc.colno}: {exc.msg}") from None
        if not isinstance(rec, dict):
            raise SourceError(f"{path}: line {lineno} is not a JSON object")
        if "episode_info" in rec:
            e = rec["episode_info"]
            if not isinstance(e, dict) or "episode" not in e:
                raise SourceError(f"{path}: line {lineno}: episode_info needs an 'episode' index")
            info.append(e)
            continue
        joints = rec.get("joints")
        if "timestamp_us" not in rec or not isinstance(joints, dict):
            raise SourceError(f"{path}: line {lineno}: a frame needs timestamp_us and a joints object")
        if n_in is None:
            names, n_in = _joint_layout(path, joints)
        try:
            v = [float(joints[n]) for n in names]
            ts.append(int(rec["timestamp_us"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise SourceError(f"{path}: line {lineno}: bad or missing joint value ({exc})") from None
        if not all(math.isfinite(x) for x in v):
            raise SourceError(f"{path}: line {lineno}: non-finite joint value")
        vals.append(v)
        eps.append(rec.get("episode"))
    has_ep = any(e is not None for e in eps)
    if has_ep and not all(e is not None for e in eps):
        raise SourceError(f"{path}: some frames carry an episode index and some do not")
    if n_in is None:
        raise SourceError(f"{path}: no frames")
    return JointStream(
        str(path),
        np.array(ts, dtype=np.int64),
        _to_joints(np.array(vals, dtype=float).reshape(-1, n_in), n_in),
        np.array(eps, dtype=np.int64) if has_ep else None,
        info if has_ep else None,
        n_in,
    )
