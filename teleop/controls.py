"""Operator controls of a recording session: the terminal's keys and a command file, one queue.

Commands, one word each: `next` (end this attempt now and judge it), `redo` (discard it, same goal
again), `pause`, `resume`, `quit` (discard the attempt in progress, close the session). Keys of the
terminal that runs `sagail record`: n or Right = next, r or Left = redo, space = pause/resume, q or Esc =
quit. `--controls PATH` takes the same words one a line from a file (read once) or a FIFO (reopened after
each writer, so `echo next > fifo` works as often as needed): scripted sessions and tests.

The session loop polls one command per control tick, so a script of commands written at once plays out in
order, one tick apart. The terminal is put in cbreak mode (not raw: Ctrl-C still interrupts) only when
stdin is a TTY, and its settings are restored on close, also when the session dies.
"""

from __future__ import annotations

import os
import queue
import select
import stat
import sys
import threading
from pathlib import Path

from teleop.errors import RecordError

COMMANDS = ("next", "redo", "pause", "resume", "quit")
TOGGLE = "toggle"  # the space bar: pause or resume, whichever applies
KEYS = {"n": "next", "r": "redo", " ": TOGGLE, "q": "quit", "\x1b[C": "next", "\x1b[D": "redo", "\x1b": "quit"}
_POLL_S = 0.1


def parse_command(line: str) -> str | None:
    """A line of a controls file -> its command; blank lines and `#` comments give None."""
    word = line.split("#", 1)[0].strip().lower()
    if not word:
        return None
    if word not in COMMANDS:
        raise RecordError(f"unknown control {word!r}; commands: {', '.join(COMMANDS)}")
    return word


class Controls:
    """Commands from the keyboard (`tty=True` and stdin a TTY) and/or a controls file or FIFO, in arrival
    order. `poll()` never blocks; `close()` stops the readers and restores the terminal."""

    def __init__(self, path: str | os.PathLike | None = None, tty: bool = False) -> None:
        self._queue: queue.Queue[str] = queue.Queue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._tty_state = None
        self.errors: list[str] = []  # bad lines of the controls file (skipped, reported by the loop)
        self.paused = False
        if path is not None:
            p = Path(path)
            if not p.exists():
                raise RecordError(f"--controls {p}: no such file or FIFO")
            fifo = stat.S_ISFIFO(p.stat().st_mode)
            self._start(self._read_fifo if fifo else self._read_file, p)
        if tty and sys.stdin is not None and sys.stdin.isatty():
            self._start_tty()

    @property
    def keyboard(self) -> bool:
        return self._tty_state is not None

    def _start(self, target, *args) -> None:
        t = threading.Thread(target=target, args=args, name="controls", daemon=True)
        t.start()
        self._threads.append(t)

    def put(self, command: str) -> None:
        self._queue.put(command)

    def _line(self, line: str) -> None:
        try:
            cmd = parse_command(line)
        except RecordError as exc:
            self.errors.append(str(exc))
            return
        if cmd is not None:
            self._queue.put(cmd)

    def _read_file(self, path: Path) -> None:
        for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
            self._line(line)

    def _read_fifo(self, path: Path) -> None:
        """Non-blocking opens and select(), so `close()` ends the thread; EOF means the writer left: wait
        for the next one."""
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        buf = b""
        try:
            while not self._stop.is_set():
                ready, _, _ = select.select([fd], [], [], _POLL_S)
                if not ready:
                    continue
                chunk = os.read(fd, 4096)
                if not chunk:  # no writer now: reopen so select() blocks again instead of spinning on EOF
                    os.close(fd)
                    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
                    self._stop.wait(_POLL_S)
                    continue
                buf += chunk
                *lines, buf = buf.split(b"\n")
                for line in lines:
                    self._line(line.decode("utf-8", "replace"))
        finally:
            os.close(fd)

    def _start_tty(self) -> None:
        import termios
        import tty

        fd = sys.stdin.fileno()
        self._tty_state = (fd, termios.tcgetattr(fd))
        tty.setcbreak(fd)
        self._start(self._read_keys, fd)

    def _read_keys(self, fd: int) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], _POLL_S)
            if not ready:
                continue
            key = os.read(fd, 1).decode("utf-8", "replace")
            if key == "\x1b":  # Esc alone, or the start of an arrow key's sequence
                more, _, _ = select.select([fd], [], [], 0.05)
                if more:
                    key += os.read(fd, 2).decode("utf-8", "replace")
            cmd = KEYS.get(key.lower() if len(key) == 1 else key)
            if cmd is not None:
                self._queue.put(cmd)

    def poll(self) -> str | None:
        """The next command, or None; the space bar's toggle comes out as pause or resume."""
        try:
            cmd = self._queue.get_nowait()
        except queue.Empty:
            return None
        if cmd == TOGGLE:
            cmd = "resume" if self.paused else "pause"
        if cmd in ("pause", "resume"):
            self.paused = cmd == "pause"
        return cmd

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        if self._tty_state is not None:
            import termios

            fd, state = self._tty_state
            termios.tcsetattr(fd, termios.TCSADRAIN, state)
            self._tty_state = None

    def __enter__(self) -> Controls:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
