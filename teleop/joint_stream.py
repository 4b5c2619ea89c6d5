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
is bit-exact. The writer is atomic: a temporary file in the same folder, renamed when complete. The readers
go line by line: `scan_joint_stream` validates a file keeping only its episode table and `iter_joint_frames`
yields its frames (the `joints` source uses both, so memory does not grow with the file);
`read_joint_stream` returns it whole as arrays.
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
from teleop.errors import SourceError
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


# Bounds a frame must keep (one line naming the file and line otherwise): a joint range spans less than pi, so a
# value beyond one full turn is not radians (degrees?); timestamps and indices stay exact as doubles.
MAX_ABS_JOINT = 2 * math.pi
MAX_ABS_INT = 2**53


@dataclass
class StreamIndex:
    """What one pass over a joint-stream file learns without keeping its frames: how many, the episode table
    (as `JointStream.episodes`), the layout and the rate. The `joints` source scans once, then reads lazily."""

    path: str
    frames: int
    episodes: list[dict] | None
    joints_in_file: int
    fps: float


def read_joint_stream(path) -> JointStream:
    """Read a `.csv` or `.jsonl` joint stream whole (see the module docstring); SourceError on bad input."""
    parser = _Parser(path)
    ts, vals, eps = [], [], []
    for _, t, v, k in parser:
        ts.append(t)
        vals.append(v)
        eps.append(k)
    n_in = parser.n_in
    positions = _to_joints(np.array(vals, dtype=float).reshape(-1, n_in), n_in)
    episode = np.array(eps, dtype=np.int64) if parser.has_ep else None
    stream = JointStream(str(path), np.array(ts, dtype=np.int64), positions, episode, None, n_in)
    if episode is not None:
        stream.episodes = _episode_table(path, episode, parser.episode_info())
    return stream


def scan_joint_stream(path) -> StreamIndex:
    """Validate a whole joint stream in one pass, in memory bounded by its episode count, not its length."""
    parser = _Parser(path)
    n, first, last = 0, None, None
    runs: list[list[int]] = []  # [episode, start, length]
    for _, t, _, k in parser:
        first = t if first is None else first
        last = t
        if parser.has_ep:
            if runs and runs[-1][0] == k:
                runs[-1][2] += 1
            else:
                runs.append([k, n, 1])
        n += 1
    table = None
    if parser.has_ep:
        by_id = {int(e["episode"]): e for e in parser.episode_info()}
        table = []
        for k, s, length in runs:
            rec = {"episode": k, "start": s, "length": length}
            rec.update({key: v for key, v in by_id.get(k, {}).items() if key != "episode"})
            table.append(rec)
    span = float(last) - float(first)
    fps = (n - 1) * 1e6 / span if n > 1 and span > 0 else 0.0
    return StreamIndex(str(path), n, table, parser.n_in, fps)


def iter_joint_frames(path):
    """The frames of a joint stream one at a time (24 joints each), validated as `read_joint_stream` does."""
    parser = _Parser(path)
    for _, t, v, k in parser:
        yield JointFrame(t, _to_joints(np.asarray(v, dtype=float), parser.n_in), k)


def _episode_table(path, episode: np.ndarray, info: list[dict]) -> list[dict]:
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    ids = episode[starts]
    by_id = {int(e["episode"]): e for e in info}
    ends = np.r_[starts[1:], len(episode)]
    table = []
    for k, s, e in zip(ids.tolist(), starts.tolist(), ends.tolist(), strict=True):
        rec = {"episode": k, "start": s, "length": e - s}
        rec.update({key: v for key, v in by_id.get(k, {}).items() if key != "episode"})
        table.append(rec)
    return table


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class _Parser:
    """One pass over a joint-stream file, line by line (never the whole text in memory): yields
    (line number, timestamp_us, joint values in the file's layout, episode or None), each checked (types,
    finite, bounded, time non-decreasing, episodes contiguous); the layout and the episode records are known
    once a pass has started (`n_in`, `has_ep`) or ended (`episode_info`)."""

    def __init__(self, path) -> None:
        self.path = Path(path)
        self.n_in: int = 0
        self.has_ep = False
        self._info: dict[int, dict] = {}
        self._info_list: list[dict] = []
        self._jsonl = False

    def episode_info(self) -> list[dict]:
        return self._info_list if self._jsonl else [dict(episode=k, **v) for k, v in self._info.items()]

    def __iter__(self):
        path = self.path
        try:
            f = open(path, encoding="utf-8", newline="")
        except FileNotFoundError:
            raise SourceError(f"{path}: no such file") from None
        except OSError as exc:
            raise SourceError(f"{path}: cannot read ({exc})") from None
        with f:
            try:
                first = ""
                while not first:
                    chunk = f.read(4096)
                    if not chunk:
                        break
                    first = chunk.lstrip()[:1]
                f.seek(0)
                self._jsonl = path.suffix.lower() in (".jsonl", ".ndjson", ".json") or first == "{"
                rows = self._jsonl_rows(f) if self._jsonl else self._csv_rows(f)
                yield from self._checked(rows)
            except UnicodeDecodeError as exc:
                raise SourceError(f"{path}: cannot read ({exc})") from None

    def _checked(self, rows):
        path = self.path
        last_t, last_k, seen, n = None, None, set(), 0
        for lineno, t, v, k in rows:
            if not _is_int(t) or abs(t) > MAX_ABS_INT:
                raise SourceError(f"{path}: line {lineno}: timestamp_us {t!r} is not an integer within +-2^53")
            if last_t is not None and t < last_t:
                raise SourceError(f"{path}: line {lineno}: timestamps go back at frame {n} ({t} < {last_t})")
            bad = next((i for i, x in enumerate(v) if not math.isfinite(x) or abs(x) > MAX_ABS_JOINT), None)
            if bad is not None:
                name = (JOINT_NAMES if self.n_in == N_JOINTS else ACTUATOR_NAMES)[bad]
                what = "non-finite joint value" if not math.isfinite(v[bad]) else "joint value beyond one turn"
                raise SourceError(f"{path}: line {lineno}: {what} {name}={v[bad]!r} (radians, |value| <= 2 pi)")
            if k is not None and k != last_k:
                if k in seen:
                    raise SourceError(f"{path}: line {lineno}: the rows of an episode must be contiguous (episode {k})")
                seen.add(k)
            last_t, last_k, n = t, k, n + 1
            yield lineno, t, v, k
        if n == 0:
            raise SourceError(f"{path}: no frames")

    def _csv_rows(self, f):
        path = self.path
        rows = csv.reader(f)
        try:
            try:
                header = [h.strip() for h in next(rows)]
            except StopIteration:
                raise SourceError(f"{path}: empty file") from None
            if "timestamp_us" not in header:
                raise SourceError(f"{path}: no timestamp_us column in the header")
            col = {h: i for i, h in enumerate(header)}
            names, self.n_in = _joint_layout(path, header)
            jcols = [col[n] for n in names]
            self.has_ep = has_ep = "episode" in col
            goal_cols = [c for c in GOAL_COLUMNS if c in col]
            if goal_cols and not has_ep:
                raise SourceError(f"{path}: goal columns ({goal_cols[0]}) need an episode column")
            ti, info = col["timestamp_us"], self._info
            for row in rows:
                lineno = rows.line_num
                if not row or (len(row) == 1 and not row[0].strip()):
                    continue
                if len(row) != len(header):
                    raise SourceError(f"{path}: line {lineno} has {len(row)} fields, the header {len(header)}")
                try:
                    t = int(row[ti])
                    v = [float(row[c]) for c in jcols]
                except ValueError as exc:
                    raise SourceError(f"{path}: line {lineno}: {exc}") from None
                k = None
                if has_ep:
                    try:
                        k = int(row[col["episode"]])
                    except ValueError as exc:
                        raise SourceError(f"{path}: line {lineno}: bad episode index ({exc})") from None
                    if goal_cols:
                        rec = _goal_from_row(path, lineno, row, col, k)
                        if k in info and rec != info[k]:
                            raise SourceError(f"{path}: line {lineno}: goal columns differ within episode {k}")
                        info.setdefault(k, rec)
                yield lineno, t, v, k
        except csv.Error as exc:
            raise SourceError(f"{path}: line {rows.line_num}: not CSV ({exc})") from None

    def _jsonl_rows(self, f):
        path = self.path
        names: list[str] = []
        for lineno, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line, parse_constant=_no_constant)
            except (json.JSONDecodeError, ValueError, RecursionError) as exc:
                col = f" column {exc.colno}" if isinstance(exc, json.JSONDecodeError) else ""
                msg = exc.msg if isinstance(exc, json.JSONDecodeError) else str(exc) or type(exc).__name__
                raise SourceError(f"{path}: invalid JSON at line {lineno}{col}: {msg}") from None
            if not isinstance(rec, dict):
                raise SourceError(f"{path}: line {lineno} is not a JSON object")
            if "episode_info" in rec:
                self._info_list.append(_episode_info(path, lineno, rec["episode_info"]))
                continue
            joints = rec.get("joints")
            if "timestamp_us" not in rec or not isinstance(joints, dict):
                raise SourceError(f"{path}: line {lineno}: a frame needs timestamp_us and a joints object")
            if not names:
                names, self.n_in = _joint_layout(path, joints)
                self.has_ep = "episode" in rec and rec["episode"] is not None
            missing = next((n for n in names if n not in joints), None)
            if missing is not None:
                raise SourceError(f"{path}: line {lineno}: bad or missing joint value ({missing!r} missing)")
            v = [joints[n] for n in names]
            bad = next((n for n, x in zip(names, v, strict=True) if not _is_number(x)), None)
            if bad is not None:
                raise SourceError(f"{path}: line {lineno}: joint {bad} is {joints[bad]!r}, not a number")
            k = rec.get("episode")
            if (k is not None) != self.has_ep:
                raise SourceError(f"{path}: line {lineno}: some frames carry an episode index and some do not")
            if k is not None and (not _is_int(k) or abs(k) > MAX_ABS_INT):
                raise SourceError(f"{path}: line {lineno}: episode {k!r} is not an integer")
            try:
                v = [float(x) for x in v]
            except OverflowError:
                raise SourceError(f"{path}: line {lineno}: a joint value overflows a double") from None
            yield lineno, rec["timestamp_us"], v, k


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def _episode_info(path, lineno: int, e) -> dict:
    """An `episode_info` record, checked: an integer episode, a seed an env can take, unit quaternions."""
    if not isinstance(e, dict) or "episode" not in e:
        raise SourceError(f"{path}: line {lineno}: episode_info needs an 'episode' index")
    if not _is_int(e["episode"]) or abs(e["episode"]) > MAX_ABS_INT:
        raise SourceError(f"{path}: line {lineno}: episode_info episode {e['episode']!r} is not an integer")
    try:
        _check_goal(e)
    except ValueError as exc:
        raise SourceError(f"{path}: line {lineno}: episode {e['episode']}: {exc}") from None
    return e


def _check_goal(rec: dict) -> None:
    seed = rec.get("seed")
    if seed is not None and (not _is_int(seed) or not 0 <= seed < 2**63):
        raise ValueError(f"seed {seed!r} is not an integer in [0, 2^63)")
    for key in QUAT_KEYS:
        q = rec.get(key)
        if q is None:
            continue
        if not isinstance(q, list) or len(q) != 4 or not all(_is_number(x) for x in q):
            raise ValueError(f"{key} needs 4 numbers (w, x, y, z), got {q!r}")
        norm = math.sqrt(sum(float(x) * float(x) for x in q)) if all(math.isfinite(x) for x in q) else math.nan
        if not abs(norm - 1.0) < 1e-2:
            raise ValueError(f"{key} {q} is not a unit quaternion")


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
        _check_goal(rec)
    except ValueError as exc:
        raise SourceError(f"{path}: line {lineno}: episode {k}: {exc}") from None
    return rec
