"""Leap Motion data -> `HandFrame`s, and the one place where frames are packed into arrays.

Inputs, recognised by content (not by file name):
- leapjs-playback recordings: `{"metadata", "frames"}` JSON, either plain (`.json`) or as lz-string
  `compressToBase64` text (`.json.lz`). Format 0.1 and 1 hold plain frame dicts; format 2 holds a packing
  key structure in frames[0] and positional arrays after it (finger type = id % 10 where `type` is absent).
- WebSocket captures: one protocol-6 JSON message a line, the first may be the `{"version": 6}` header;
  `{"event": ...}` messages are skipped. `leap-live` writes this format, `leap-replay` reads it back.

Frame counts come from the frames themselves: `metadata.frames` is stale in some files. A hand with a
non-finite (NaN, null) palm or joint position is dropped from its frame and the frame is counted in
`nan_frames`, so consumers see a missing hand and hold their last pose. Every input problem is a one-line
`SourceError` naming the file and the reason.

Units stay the device's: mm, µs, right-handed axes with y up and +z toward the user.
"""

from __future__ import annotations

import json
import math
from array import array
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from shadowhand_env.files import atomic_write
from teleop.errors import SourceError, read_text_file
from teleop.frames import Digit, Hand, HandFrame

KNOWN_FORMATS = (0.1, 1, 2)
PROTOCOL_VERSION = 6
_B64 = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/="


# --------------------------------------------------------------------------------------------- lz-string
class LZDecodeError(ValueError):
    pass


def lz_decompress_base64(text: str) -> str:
    """lz-string `decompressFromBase64`, about 10x faster than PyPI `lzstring` and identical to it.

    Why it is identical: the state machine below is lzstring's `_decompress` line for line (same dictionary,
    `enlargeIn`/`numBits` schedule and entry rules); only its bit reader changes. lzstring reads a token of
    n bits one bit at a time, LSB first, from the 6-bit values of the characters taken MSB first. Here every
    bit position p gets a precomputed 32-bit window holding bits p..p+31 in that order (numpy, once), so a
    token is `window[p] & (2**n - 1)`. Bits past the end read as 0, where lzstring raises IndexError or
    returns "" (its `index > length` check): both cases are errors here (truncated input), and so is
    lzstring's `None` (a bad back-reference). tests/test_leap.py compares the two on random texts.
    """
    if not text:
        raise LZDecodeError("empty lz-string data")
    lut = np.full(128, 255, np.uint8)
    lut[np.frombuffer(_B64.encode(), np.uint8)] = np.arange(65, dtype=np.uint8) & 63  # "=" reads as 0
    try:
        codes = lut[np.frombuffer(text.encode("ascii"), np.uint8)]
    except (UnicodeEncodeError, IndexError):
        codes = np.array([255], np.uint8)
    if (codes == 255).any():
        raise LZDecodeError("not lz-string base64 text (a character outside the base64 alphabet)")
    n_bits = 6 * len(codes)
    bits = ((codes[:, None] >> np.arange(5, -1, -1, dtype=np.uint8)) & 1).reshape(-1).astype(np.uint32)
    pad = 64  # a token starting inside the data may read past its end: those bits are 0
    bits = np.concatenate([bits, np.zeros(pad + 32, np.uint32)])
    win = np.zeros(n_bits + pad, np.uint32)
    for k in range(32):
        win |= bits[k : k + n_bits + pad] << np.uint32(k)
    window = array("I", win.tobytes())

    def truncated() -> LZDecodeError:
        return LZDecodeError(f"truncated lz-string data (no end marker in {len(text)} characters)")

    p = 2
    first = window[0] & 3
    if first == 0:
        c = chr((window[p]) & 0xFF)
        p += 8
    elif first == 1:
        c = chr(window[p] & 0xFFFF)
        p += 16
    else:
        return ""
    if p > n_bits:
        raise truncated()
    dictionary: list[Any] = [0, 1, 2, c]
    w = c
    result = [c]
    enlarge_in, num_bits = 4, 3
    while True:
        if p >= n_bits:  # lzstring: data.index > length (or an IndexError just before it)
            raise truncated()
        code = window[p] & ((1 << num_bits) - 1)
        p += num_bits
        if code == 0:
            dictionary.append(chr(window[p] & 0xFF))
            p += 8
            code = len(dictionary) - 1
            enlarge_in -= 1
        elif code == 1:
            dictionary.append(chr(window[p] & 0xFFFF))
            p += 16
            code = len(dictionary) - 1
            enlarge_in -= 1
        elif code == 2:
            if p > n_bits:
                raise truncated()
            return "".join(result)
        if p > n_bits:
            raise truncated()
        if enlarge_in == 0:
            enlarge_in = 1 << num_bits
            num_bits += 1
        if code < len(dictionary):
            entry = dictionary[code]
        elif code == len(dictionary):
            entry = w + w[0]
        else:
            raise LZDecodeError("corrupt lz-string data (a reference past the dictionary)")
        result.append(entry)
        dictionary.append(w + entry[0])
        enlarge_in -= 1
        w = entry
        if enlarge_in == 0:
            enlarge_in = 1 << num_bits
            num_bits += 1
            if num_bits > 31:
                raise LZDecodeError("lz-string dictionary too large")


# ----------------------------------------------------------------------------------------- frame parsing
def _vec(value, n: int = 3) -> np.ndarray | None:
    """A JSON number list -> float array; None where absent; NaN entries where null/NaN."""
    if value is None:
        return None
    try:
        out = np.array([np.nan if v is None else v for v in value], dtype=float)
    except (TypeError, ValueError):
        return None
    return out if out.shape == (n,) else None


_NAN3 = np.full(3, np.nan)


def _digit(p: dict) -> Digit:
    ftype = p.get("type")
    if ftype is None:
        ftype = int(p.get("id", 0)) % 10
    pts = [p.get("carpPosition"), p.get("mcpPosition"), p.get("pipPosition"), p.get("dipPosition")]
    pts.append(p.get("tipPosition"))
    rows = []
    for q in pts:
        v = _vec(q)
        rows.append(_NAN3 if v is None else v)
    bases = None
    if p.get("bases") is not None:
        try:
            b = np.array(p["bases"], dtype=float)
            bases = b if b.shape == (4, 3, 3) else None
        except (TypeError, ValueError):
            bases = None
    return Digit(type=int(ftype), joints=np.array(rows), bases=bases)


def _hand(h: dict, pointables: list[dict]) -> Hand | None:
    """One hand; None if its palm or any joint position is non-finite (counted by the caller)."""
    palm, normal, direction = _vec(h.get("palmPosition")), _vec(h.get("palmNormal")), _vec(h.get("direction"))
    if palm is None or normal is None or direction is None:
        return None
    by_type: dict[int, Digit] = {}
    for p in pointables:
        if p.get("tool"):
            continue
        d = _digit(p)
        if 0 <= d.type <= 4:
            by_type[d.type] = d
    digits = []
    for t in range(5):
        d = by_type.get(t)
        digits.append(d if d is not None else Digit(type=t, joints=np.full((5, 3), np.nan)))
    core = np.concatenate([palm, normal, direction] + [d.joints[1:].ravel() for d in by_type.values()])
    if not np.isfinite(core).all():
        return None
    arm = h.get("armBasis")
    arm_basis = None
    if arm is not None:
        try:
            a = np.array(arm, dtype=float)
            arm_basis = a if a.shape == (3, 3) and np.isfinite(a).all() else None
        except (TypeError, ValueError):
            arm_basis = None
    wrist, elbow = _vec(h.get("wrist")), _vec(h.get("elbow"))
    return Hand(
        side="left" if h.get("type") == "left" else "right",
        palm_position=palm,
        palm_normal=normal,
        direction=direction,
        digits=tuple(digits),
        wrist=wrist if wrist is not None and np.isfinite(wrist).all() else None,
        elbow=elbow if elbow is not None and np.isfinite(elbow).all() else None,
        arm_basis=arm_basis,
        confidence=float(h.get("confidence", 1.0) or 0.0),
        hand_id=int(h.get("id", 0)),
    )


MAX_ABS_TIMESTAMP_US = 2**53  # beyond it a microsecond count is no longer exact as a double (and int64 is near)


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _bounded(v) -> bool:
    """A finite number within +-2^53 (read with int(): a fractional timestamp is truncated, as it always was)."""
    return _num(v) and math.isfinite(v) and abs(v) <= MAX_ABS_TIMESTAMP_US


def frame_problem(d: dict) -> str | None:
    """Why a frame dict cannot be parsed (a field of the wrong type: `hands` not a list, a null or text id,
    a timestamp that is NaN or beyond 2^53 us), or None. NaN positions are not a problem here: such a hand
    is dropped and counted, as documented. Called by the file parsers, which name the file and frame."""
    ts = d.get("timestamp")
    if ts is not None and not _bounded(ts):
        return f"timestamp {ts!r} is not a number of microseconds within +-2^53"
    if d.get("id") is not None and not _bounded(d["id"]):
        return f"frame id {d['id']!r} is not an integer"
    for key in ("hands", "pointables"):
        items = d.get(key)
        if items is None:
            continue
        if not isinstance(items, list):
            return f"'{key}' is a {type(items).__name__}, not a list"
        for j, item in enumerate(items):
            if not isinstance(item, dict):
                return f"{key}[{j}] is a {type(item).__name__}, not an object"
            # the ids the parser reads with int(): a hand's, a pointable's type, and its id when it has no type
            needed = ["id"] if key == "hands" else ["type"] if item.get("type") is not None else ["id"]
            for k in needed:
                if k in item and not _bounded(item[k]):  # absent: 0, as the parser reads it
                    return f"{key}[{j}].{k} is {item[k]!r}, not an integer"
            hand_id = item.get("handId")
            if key == "pointables" and hand_id is not None and not _bounded(hand_id):
                return f"{key}[{j}].handId is {hand_id!r}, not an integer"
            if key == "hands" and "confidence" in item and item["confidence"] is not None:
                if not _num(item["confidence"]):
                    return f"{key}[{j}].confidence is {item['confidence']!r}, not a number"
    return None


def frame_from_dict(d: dict, keep_raw: bool = True) -> tuple[HandFrame, int]:
    """A protocol-6 frame dict -> (HandFrame, number of hands dropped for non-finite positions)."""
    pointables: dict[Any, list[dict]] = {}
    for p in d.get("pointables") or ():
        pointables.setdefault(p.get("handId"), []).append(p)
    hands, dropped = [], 0
    for h in d.get("hands") or ():
        hand = _hand(h, pointables.get(h.get("id"), []))
        if hand is None:
            dropped += 1
        else:
            hands.append(hand)
    ts = d.get("timestamp", 0)
    ts = int(ts) if isinstance(ts, (int, float)) and math.isfinite(ts) else 0
    frame = HandFrame(
        timestamp_us=ts, hands=tuple(hands), frame_id=int(d.get("id", 0) or 0), raw=d if keep_raw else None
    )
    return frame, dropped


def frame_to_dict(frame: HandFrame, decimals: int | None = None) -> dict:
    """A HandFrame -> a protocol-6 frame dict (`frame_from_dict` reads it back): for synthetic Leap files
    and streams. Non-finite numbers become null, as JSON.stringify writes NaN; `decimals` rounds (the
    device itself reports about 6 significant digits)."""

    def _list(v) -> list | None:
        if v is None:
            return None
        return [None if not math.isfinite(x) else (round(float(x), decimals) if decimals is not None
                else float(x)) for x in np.ravel(v)]  # fmt: skip

    hands, pointables = [], []
    for h in frame.hands:
        hd = {
            "id": h.hand_id,
            "type": h.side,
            "palmPosition": _list(h.palm_position),
            "palmNormal": _list(h.palm_normal),
            "direction": _list(h.direction),
            "confidence": h.confidence,
        }
        if h.arm_basis is not None:
            hd["armBasis"] = np.reshape(_list(h.arm_basis), (3, 3)).tolist()
        for key, v in (("wrist", h.wrist), ("elbow", h.elbow)):
            if v is not None:
                hd[key] = _list(v)
        hands.append(hd)
        for d in h.digits:
            j = d.joints
            p = {"id": h.hand_id * 10 + d.type, "handId": h.hand_id, "type": d.type, "tool": False}
            if np.isfinite(j[0]).all():
                p["carpPosition"] = _list(j[0])
            for key, row in zip(("mcpPosition", "pipPosition", "dipPosition", "tipPosition"), j[1:], strict=True):
                p[key] = _list(row)
            if d.bases is not None:
                p["bases"] = np.reshape(_list(d.bases), (4, 3, 3)).tolist()
            pointables.append(p)
    return {
        "id": frame.frame_id,
        "timestamp": int(frame.timestamp_us),
        "hands": hands,
        "pointables": pointables,
    }


def _unpack(values: list, keys: list) -> dict:
    """Format 2: positional arrays + the key structure of frames[0] -> a frame dict (recursively)."""
    out: dict[str, Any] = {}
    for key, val in zip(keys, values, strict=False):
        if isinstance(key, str):
            out[key] = val
        elif isinstance(key, dict) and len(key) == 1:
            ((name, sub),) = key.items()
            if isinstance(sub, list) and len(sub) == 1 and isinstance(sub[0], list):
                out[name] = [_unpack(v, sub[0]) for v in (val or ())]
            else:
                out[name] = _unpack(val or [], sub)
    return out


# --------------------------------------------------------------------------------------------- files
@dataclass
class LeapRecording:
    path: str
    frames: list[HandFrame]
    kind: str  # "playback" or "stream"
    format_version: float | None = None
    metadata: dict = field(default_factory=dict)
    nan_frames: int = 0
    nan_hands: int = 0
    dropped: list[int] = field(default_factory=list)  # per frame: hands dropped for NaN positions

    @property
    def fps(self) -> float:
        return frame_rate([f.timestamp_us for f in self.frames])

    def sides(self) -> set[str]:
        return {h.side for f in self.frames for h in f.hands}


def frame_rate(timestamps_us) -> float:
    """Mean rate from the frames' own timestamps (0.0 for fewer than two frames)."""
    if len(timestamps_us) < 2:
        return 0.0
    return _rate(len(timestamps_us), timestamps_us[0], timestamps_us[-1])


def _rate(n: int, first_us, last_us) -> float:
    """n frames from first_us to last_us: their mean rate per second (0.0 without a span)."""
    span = float(last_us) - float(first_us)
    return (n - 1) * 1e6 / span if n > 1 and span > 0 else 0.0


def read_text(path: str | Path) -> str:
    """The file's JSON text, lz-string-decoded when it is base64 (a base64 text never starts with '{')."""
    path = Path(path)
    stripped = read_text_file(path).strip()
    if not stripped:
        raise SourceError(f"{path}: empty file")
    if stripped[0] in "{[":
        return stripped
    try:
        return lz_decompress_base64(stripped)
    except LZDecodeError as exc:
        raise SourceError(f"{path}: {exc}") from None


def _json_error(path, exc: json.JSONDecodeError, line_offset: int = 0) -> SourceError:
    return SourceError(f"{path}: invalid JSON at line {exc.lineno + line_offset} column {exc.colno}: {exc.msg}")


def load_recording(path: str | Path, keep_raw: bool = True) -> LeapRecording:
    """Parse any supported Leap file (see the module docstring) into HandFrames."""
    text = read_text(path)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        if exc.msg != "Extra data":
            raise _json_error(path, exc) from None
        return _parse_stream(path, text, keep_raw)
    except RecursionError:
        raise SourceError(f"{path}: JSON nested too deeply to be a Leap recording") from None
    if isinstance(doc, dict) and "frames" in doc:
        return _parse_playback(path, doc, keep_raw)
    if _stream_shaped(doc):
        return _parse_stream(path, text, keep_raw)
    raise SourceError(f"{path}: not a Leap recording (no 'frames' and not a protocol-{PROTOCOL_VERSION} stream)")


def _finish(rec: LeapRecording) -> LeapRecording:
    _check_hands(rec.path, len(rec.frames), any(f.hands for f in rec.frames), rec.nan_hands)
    return rec


def _check_hands(path, frames: int, any_hand: bool, nan_hands: int) -> None:
    """A recording must hold frames, and a usable hand in one of them."""
    if not frames:
        raise SourceError(f"{path}: no frames")
    if not any_hand and nan_hands == 0:
        raise SourceError(f"{path}: no hands in any of the {frames} frames")
    if not any_hand:
        raise SourceError(f"{path}: no usable hands: every hand of the {frames} frames has NaN positions")


def _parse_frame(path, where: str, d: dict, keep_raw: bool) -> tuple[HandFrame, int]:
    """`frame_from_dict` of a file's frame; a malformed one is a SourceError naming the file and the frame."""
    why = frame_problem(d)
    if why is None:
        try:
            return frame_from_dict(d, keep_raw)
        except (TypeError, ValueError, AttributeError, OverflowError) as exc:  # a field frame_problem missed
            why = f"malformed ({type(exc).__name__}: {(str(exc).splitlines() or [''])[0][:120]})"
    raise SourceError(f"{path}: {where}: {why}")


def _add_frame(rec: LeapRecording, where: str, d: dict, keep_raw: bool) -> None:
    frame, dropped = _parse_frame(rec.path, where, d, keep_raw)
    rec.frames.append(frame)
    rec.dropped.append(dropped)
    rec.nan_hands += dropped
    rec.nan_frames += dropped > 0


def _parse_playback(path, doc: dict, keep_raw: bool) -> LeapRecording:
    meta = doc.get("metadata") or {}
    if not isinstance(meta, dict):
        raise SourceError(f"{path}: 'metadata' is a {type(meta).__name__}, not an object")
    frames_in = doc.get("frames")
    if not isinstance(frames_in, list):
        raise SourceError(f"{path}: 'frames' is not a list")
    version = meta.get("formatVersion")
    if version is None:  # no metadata: a packed file starts with its key structure
        version = 2 if frames_in and isinstance(frames_in[0], list) else 1
    try:
        version_num = float(version)
    except (TypeError, ValueError):
        version_num = None
    if version_num not in KNOWN_FORMATS:
        known = ", ".join(str(v) for v in KNOWN_FORMATS)
        raise SourceError(f"{path}: unknown leapjs-playback format version {version!r} (known: {known})")
    if version_num == 2:
        if not frames_in or not isinstance(frames_in[0], list):
            raise SourceError(f"{path}: format 2 without its packing key structure in frames[0]")
        keys = frames_in[0]
        try:
            dicts = [_unpack(f, keys) for f in frames_in[1:]]
        except (TypeError, ValueError, AttributeError, RecursionError) as exc:
            raise SourceError(f"{path}: format 2 frame does not match its key structure ({exc})") from None
    else:
        dicts = frames_in
    rec = LeapRecording(str(path), [], "playback", version_num, meta)
    for i, d in enumerate(dicts):
        if not isinstance(d, dict):
            raise SourceError(f"{path}: frame {i} is not an object")
        _add_frame(rec, f"frame {i}", d, keep_raw)
    return _finish(rec)


def parse_stream_message(text: str) -> dict | None:
    """One WebSocket message -> a frame dict, or None for the header and events. Raises on bad JSON or an
    unsupported protocol version (json.JSONDecodeError / ValueError)."""
    msg = json.loads(text)
    if not isinstance(msg, dict):
        raise ValueError("message is not a JSON object")
    if "version" in msg and "hands" not in msg:
        if msg["version"] != PROTOCOL_VERSION:
            raise ValueError(f"unsupported Leap protocol version {msg['version']!r} (need {PROTOCOL_VERSION})")
        return None
    if "event" in msg or ("hands" not in msg and "timestamp" not in msg):
        return None
    return msg


def _stream_dicts(path, lines: Iterable[str]) -> Iterator[tuple[str, dict]]:
    """(where, frame dict) for each frame of a WebSocket capture's lines; bad lines are SourceErrors."""
    n = 0
    for lineno, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            d = parse_stream_message(line)
        except json.JSONDecodeError as exc:
            raise _json_error(path, exc, lineno - 1) from None
        except (ValueError, RecursionError) as exc:
            raise SourceError(f"{path}: line {lineno}: {exc or type(exc).__name__}") from None
        if d is None:
            continue
        yield f"line {lineno} (frame {n})", d
        n += 1


def _parse_stream(path, text: str, keep_raw: bool) -> LeapRecording:
    rec = LeapRecording(str(path), [], "stream", None, {"protocolVersion": PROTOCOL_VERSION})
    for where, d in _stream_dicts(path, text.splitlines()):
        _add_frame(rec, where, d, keep_raw)
    return _finish(rec)


def _file_lines(path: Path) -> Iterator[str]:
    try:
        with open(path, encoding="utf-8") as f:
            for line in f:
                yield line.rstrip("\r\n")  # as str.splitlines gives them, so errors name the same line
    except FileNotFoundError:
        raise SourceError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SourceError(f"{path}: cannot read ({exc})") from None


def is_stream_file(path: str | Path) -> bool:
    """A WebSocket capture (a JSON object a line, the first a header or a frame), which can be read line by
    line; anything else (a playback file, lz-compressed or not) is parsed whole."""
    for line in _file_lines(Path(path)):
        if not line.strip():
            continue
        try:
            first = json.loads(line)
        except (json.JSONDecodeError, RecursionError):
            return False  # a multi-line (pretty-printed) document, or base64
        return _stream_shaped(first)
    return False


def _stream_shaped(doc) -> bool:
    """A WebSocket message (a header or a frame), not a playback document."""
    return isinstance(doc, dict) and "frames" not in doc and ("version" in doc or "hands" in doc or "timestamp" in doc)


def stream_frames(path: str | Path, keep_raw: bool = True) -> Iterator[tuple[HandFrame, int]]:
    """(frame, hands dropped for NaN positions) of a WebSocket capture, read a line at a time: memory does
    not grow with the capture's length. `check_stream` first, so no error surfaces half-way."""
    path = Path(path)
    for where, d in _stream_dicts(path, _file_lines(path)):
        yield _parse_frame(path, where, d, keep_raw)


@dataclass
class StreamSummary:
    """What `check_stream` learns of a capture in one pass, keeping no frame."""

    frames: int
    sides: set[str]
    first_us: int
    last_us: int
    nan_frames: int
    nan_hands: int

    @property
    def fps(self) -> float:
        return _rate(self.frames, self.first_us, self.last_us)


def check_stream(path: str | Path) -> StreamSummary:
    """Validate every line of a WebSocket capture (the errors `load_recording` gives) and summarise it."""
    path = Path(path)
    n = nan_frames = nan_hands = 0
    sides: set[str] = set()
    first = last = 0
    any_hand = False
    for frame, dropped in stream_frames(path, keep_raw=False):
        first = frame.timestamp_us if n == 0 else first
        last, n = frame.timestamp_us, n + 1
        nan_hands += dropped
        nan_frames += dropped > 0
        any_hand = any_hand or bool(frame.hands)
        sides.update(h.side for h in frame.hands)
    _check_hands(path, n, any_hand, nan_hands)
    return StreamSummary(n, sides, first, last, nan_frames, nan_hands)


# ------------------------------------------------------------------------------------------- packing
class HandArrays(NamedTuple):
    """One hand side over N frames, as arrays (the retargeter's input). Absent data is NaN.

    present (N,) bool; palm_position, palm_normal, direction (N, 3); joints (N, 5, 5, 3) digit x
    (carp, mcp, pip, dip, tip) mm; bases (N, 5, 4, 3, 3) bone bases (rows x, y, z); arm_basis (N, 3, 3);
    wrist, elbow (N, 3); timestamp_us (N,) int64.
    """

    side: str
    timestamp_us: np.ndarray
    present: np.ndarray
    palm_position: np.ndarray
    palm_normal: np.ndarray
    direction: np.ndarray
    joints: np.ndarray
    bases: np.ndarray
    arm_basis: np.ndarray
    wrist: np.ndarray
    elbow: np.ndarray

    @property
    def n_frames(self) -> int:  # (not __len__: a NamedTuple's length is its field count)
        return len(self.timestamp_us)


def empty_arrays(n: int, side: str = "right") -> HandArrays:
    nan = np.nan
    return HandArrays(
        side,
        np.zeros(n, np.int64),
        np.zeros(n, bool),
        np.full((n, 3), nan),
        np.full((n, 3), nan),
        np.full((n, 3), nan),
        np.full((n, 5, 5, 3), nan),
        np.full((n, 5, 4, 3, 3), nan),
        np.full((n, 3, 3), nan),
        np.full((n, 3), nan),
        np.full((n, 3), nan),
    )


def pack_hands(frames, side: str = "right") -> HandArrays:
    """HandFrames (or Hands / None) -> HandArrays for one side; frames without that hand are not present."""
    frames = list(frames)
    out = empty_arrays(len(frames), side)
    for i, f in enumerate(frames):
        if isinstance(f, HandFrame):
            out.timestamp_us[i] = f.timestamp_us
            h = f.hand(side)
        else:
            h = f
        if h is None:
            continue
        out.present[i] = True
        out.palm_position[i] = h.palm_position
        out.palm_normal[i] = h.palm_normal
        out.direction[i] = h.direction
        for j, d in enumerate(h.digits):
            out.joints[i, j] = d.joints
            if d.bases is not None:
                out.bases[i, j] = d.bases
        if h.arm_basis is not None:
            out.arm_basis[i] = h.arm_basis
        if h.wrist is not None:
            out.wrist[i] = h.wrist
        if h.elbow is not None:
            out.elbow[i] = h.elbow
    return out


# ------------------------------------------------------------------------------------------- writing
_PACK_HAND_KEYS = ["id", "type", "direction", "palmNormal", "palmPosition", "confidence"]
_PACK_POINTABLE_KEYS = ["id", "handId", "tool", "carpPosition", "mcpPosition", "pipPosition", "dipPosition",
                        "tipPosition", "bases"]  # fmt: skip


def _pack(d: dict, keys: list) -> list:
    out = []
    for key in keys:
        if isinstance(key, str):
            out.append(d.get(key))
        else:
            ((name, sub),) = key.items()
            out.append([_pack(x, sub[0]) for x in d.get(name, [])])
    return out


def write_playback(
    path,
    frames,
    format_version: float = 0.1,
    compress: bool = True,
    metadata=None,
    decimals: int | None = None,
) -> Path:
    """HandFrames -> a leapjs-playback recording (format 0.1/1 plain dicts, or 2 packed; lz-string base64
    when `compress`), written atomically. For fixtures and synthetic sessions the browser player can show."""
    from lzstring import LZString

    if format_version not in KNOWN_FORMATS:
        raise ValueError(f"format_version must be one of {KNOWN_FORMATS}")
    dicts = [frame_to_dict(f, decimals) for f in frames]
    if format_version == 2:
        keys = ["id", "timestamp", {"hands": [_PACK_HAND_KEYS]}, {"pointables": [_PACK_POINTABLE_KEYS]}]
        for d in dicts:
            for p in d["pointables"]:
                del p["type"]  # format 2 leaves it to id % 10
        body = [keys] + [_pack(d, keys) for d in dicts]
    else:
        body = dicts
    ts = [f.timestamp_us for f in frames]
    meta = {"formatVersion": format_version, "generatedBy": "goal-sagail teleop.leap", "frames": len(dicts),
            "protocolVersion": PROTOCOL_VERSION, "frameRate": round(frame_rate(ts), 1)}  # fmt: skip
    meta.update(metadata or {})
    text = json.dumps({"metadata": meta, "frames": body}, separators=(",", ":"))
    if compress:
        text = LZString.compressToBase64(text)
    path = Path(path)
    atomic_write(path, text)
    return path


def write_stream(path, frames, decimals: int | None = None) -> Path:
    """HandFrames -> a WebSocket capture (the `{"version": 6}` header, then a frame a line), atomically."""
    lines = [json.dumps({"version": PROTOCOL_VERSION})]
    lines += [json.dumps(frame_to_dict(f, decimals), separators=(",", ":")) for f in frames]
    path = Path(path)
    atomic_write(path, "\n".join(lines) + "\n")
    return path
