"""`leap-live`: frames from the Leap service's WebSocket (protocol 6), in real time.

A background thread receives every message, appends its raw text to the save file (one JSON a line, the
`{"version": 6}` header first: exactly what `leap-replay` reads back, so a session can be recorded again
later) and queues the parsed frame; `read()` hands frames out in order. The save file is written as
`NAME.partial` and renamed on `close()`, so a crash never leaves a half-written file under the final name.

What a live stream may throw at it, and what happens (nothing kills the reader thread):
- a message over `max_message_bytes` (1 MB; a frame is ~5-20 kB): skipped, counted in
  `oversized_messages`, neither saved nor parsed; over 16 MB the socket itself refuses it (a disconnect);
- not JSON, not an object, a wrong protocol version: `bad_messages`;
- frame-shaped but unusable (`hands`/`pointables` not lists, null or non-integer ids, a NaN, negative,
  huge or far-jumping timestamp): `malformed_frames`. Only messages that parse are saved, so the save
  file always reads back with `leap-replay`;
- timestamps that do not advance for `stall_s` while messages keep coming: the stream ends with
  `end_reason` "stalled" (the recorder ends the attempt and the session: "stream stalled");
- a silent service for `frame_timeout_s`, or a closed socket: `end_reason` "timeout" / "closed".
Each frame handed out carries `tracked` (the chosen hand was in it, not held from an earlier frame), and
`last_arrival_s` is when the newest frame read arrived (perf_counter): the live view's latency clock.
"""

from __future__ import annotations

import json
import math
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from shadowhand_env.files import partial_path
from teleop import leap
from teleop.frames import HandFrame
from teleop.sources.base import Source, SourceError, register
from teleop.sources.hands import HandHold, check_side

DEFAULT_URL = "ws://127.0.0.1:6437/v6.json"
_END = object()
MAX_MESSAGE_BYTES = 1 << 20  # skip (and count) larger messages
SOCKET_MAX_BYTES = 16 << 20  # the socket refuses larger ones outright (memory bound)
MAX_TIMESTAMP_US = 1 << 53  # beyond exact float range: not a device clock
MAX_JUMP_US = 600_000_000  # a jump of more than 10 min is a corrupt timestamp, not a pause


@dataclass(frozen=True)
class LeapLiveConfig:
    url: str = field(default=DEFAULT_URL, metadata={"flag": "url"})
    hand: str = "right"  # "right" | "left"
    save: str | None = None  # path of the raw stream file
    connect_timeout_s: float = 5.0
    frame_timeout_s: float = 2.0  # the stream ends when the service is silent that long
    max_frames: int | None = None  # end after that many frames ...
    duration_s: float | None = None  # ... or that much device time
    stall_s: float = 5.0  # end when the frame timestamps do not advance for that long
    max_message_bytes: int = MAX_MESSAGE_BYTES


@register
class LeapLive(Source):
    """Settings: `LeapLiveConfig`.

    stats: frames, missing_hand, nan_frames, fps (device timestamps), messages, bad_messages,
    malformed_frames, oversized_messages, saved, end_reason ("closed", "timeout", "stalled", "max_frames",
    "duration").
    """

    name = "leap-live"
    realtime = True
    Config = LeapLiveConfig

    def __init__(self, config: LeapLiveConfig):
        super().__init__()
        self.url = config.url
        self.hand = check_side(config.hand)
        self.save = Path(config.save) if config.save is not None else None
        self.connect_timeout_s, self.frame_timeout_s = config.connect_timeout_s, config.frame_timeout_s
        self.max_frames, self.duration_s = config.max_frames, config.duration_s
        self.stall_s, self.max_message_bytes = float(config.stall_s), int(config.max_message_bytes)
        self.last_arrival_s: float | None = None
        self._t_advanced_s: float | None = None  # monotonic time of the last timestamp advance
        self._t_recv: int | None = None  # the receiver's last accepted timestamp (for the jump check)
        self._hold = HandHold(config.hand)
        self._queue: queue.Queue = queue.Queue()
        self._ws = None
        self._thread: threading.Thread | None = None
        self._file = None
        self._partial: Path | None = None
        self._t_first: int | None = None
        self._t_last: int | None = None
        self._done = False
        self.stats.update(missing_hand=0, nan_frames=0, fps=0.0, messages=0, bad_messages=0, malformed_frames=0,
                          oversized_messages=0, saved=None)  # fmt: skip

    # -------------------------------------------------------------------------------------- lifecycle
    def open(self) -> None:
        if self._ws is not None:
            return
        from websockets.sync.client import connect

        try:  # entered as a context manager: websockets >= 17.1 deprecates the bare connection
            self._ws = connect(self.url, open_timeout=self.connect_timeout_s, max_size=SOCKET_MAX_BYTES).__enter__()
        except Exception as exc:  # refused, DNS, handshake: all one-line user errors
            raise SourceError(f"cannot connect to the Leap service at {self.url}: {exc}") from None
        try:
            header = self._ws.recv(timeout=self.connect_timeout_s)
            msg = json.loads(header)
        except TimeoutError:
            self._ws.close()
            raise SourceError(f"{self.url}: no protocol header within {self.connect_timeout_s} s") from None
        except Exception as exc:
            self._ws.close()
            raise SourceError(f"{self.url}: bad protocol header ({exc})") from None
        if not isinstance(msg, dict) or msg.get("version") != leap.PROTOCOL_VERSION:
            self._ws.close()
            got = msg.get("version") if isinstance(msg, dict) else msg
            raise SourceError(f"{self.url}: Leap protocol version {got!r}, need {leap.PROTOCOL_VERSION}")
        from websockets.exceptions import ConnectionClosed

        try:
            for req in ({"background": True}, {"focused": True}, {"enableGestures": False}):
                self._ws.send(json.dumps(req))
        except ConnectionClosed:  # a service that already said all it had: the reader drains it
            pass
        if self.save is not None:
            self.save.parent.mkdir(parents=True, exist_ok=True)
            self._partial = partial_path(self.save)
            self._file = open(self._partial, "w", encoding="utf-8")
            self._file.write(header.strip() + "\n")
        self._thread = threading.Thread(target=self._receive, name="leap-live", daemon=True)
        self._thread.start()
        super().open()

    def _receive(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            for text in self._ws:
                try:
                    self._take(text)
                except Exception:  # anything a message can do to the parser: skip it, keep reading
                    self.stats["malformed_frames"] += 1
        except (ConnectionClosed, OSError):
            pass
        finally:
            self._queue.put(_END)

    def _take(self, text: str | bytes) -> None:
        self.stats["messages"] += 1
        if len(text) > self.max_message_bytes:  # before decoding or copying
            self.stats["oversized_messages"] += 1
            return
        if isinstance(text, bytes):
            text = text.decode("utf-8", "replace")
        try:
            d = leap.parse_stream_message(text)
        except ValueError:  # includes JSONDecodeError: a live stream skips a bad message
            self.stats["bad_messages"] += 1
            return
        if d is not None:
            why = self._malformed(d)
            if why is not None:
                self.stats["malformed_frames"] += 1
                return
            item = leap.frame_from_dict(d, keep_raw=False)
            self._t_recv = item[0].timestamp_us
        if self._file is not None:
            self._file.write(text.strip() + "\n")
        if d is not None:
            self._queue.put((*item, time.perf_counter()))

    def _malformed(self, d: dict) -> str | None:
        """Why a frame dict is unusable, or None (checked here so the parser never sees it)."""
        t = d.get("timestamp")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            return "timestamp"
        if not 0 <= t < MAX_TIMESTAMP_US or (self._t_recv is not None and t - self._t_recv > MAX_JUMP_US):
            return "timestamp"
        if not _is_id(d.get("id", 0)):
            return "id"
        hands, pointables = d.get("hands", []), d.get("pointables", [])
        if not isinstance(hands, list) or not isinstance(pointables, list):
            return "hands"
        if not all(isinstance(h, dict) and _is_id(h.get("id")) for h in hands):
            return "hand id"
        if not all(isinstance(p, dict) and _is_id(p.get("handId")) for p in pointables):
            return "pointable"
        return None

    def read(self, observation=None) -> HandFrame | None:
        if self._ws is None:
            self.open()
        if self._done:
            return None
        if self.max_frames is not None and self.stats["frames"] >= self.max_frames:
            return self._end("max_frames")
        try:
            item = self._queue.get(timeout=self.frame_timeout_s)
        except queue.Empty:
            return self._end("timeout")
        if item is _END:
            return self._end("closed")
        frame, dropped, self.last_arrival_s = item
        t = frame.timestamp_us
        now = time.monotonic()
        if self._t_first is None:
            self._t_first, self._t_advanced_s = t, now
        if self.duration_s is not None and t - self._t_first > self.duration_s * 1e6:
            return self._end("duration")
        if self._t_last is not None and t <= self._t_last:
            if now - self._t_advanced_s > self.stall_s:
                return self._end("stalled")
        else:
            self._t_advanced_s = now
        self._t_last = t if self._t_last is None else max(t, self._t_last)
        self.stats["frames"] += 1
        self.stats["nan_frames"] += dropped > 0
        out = self._hold(frame)
        self.stats["missing_hand"] = self._hold.missing
        n = self.stats["frames"]
        if n > 1 and t > self._t_first:
            self.stats["fps"] = round((n - 1) * 1e6 / (t - self._t_first), 2)
        return out

    def _end(self, reason: str) -> None:
        self._done = True
        self.stats.setdefault("end_reason", reason)
        return None

    def close(self) -> None:
        if self._ws is not None:
            try:
                self._ws.close()
            except Exception:
                pass
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._file is not None:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self._partial, self.save)
            self.stats["saved"] = str(self.save)
            self._file = None
        self._ws = None
        super().close()


def _is_id(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)
