"""The operator's keys through a real pseudo-terminal: the key map, cbreak mode, and the terminal restored."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

pty = pytest.importorskip("pty")

CHILD = r"""
import json, sys, termios, time
from teleop.controls import Controls
before = termios.tcgetattr(0)
got = []
with Controls(tty=True) as c:
    print("ready", c.keyboard, flush=True)
    cbreak = not (termios.tcgetattr(0)[3] & termios.ICANON)
    t0 = time.monotonic()
    while len(got) < 6 and time.monotonic() - t0 < 20:
        cmd = c.poll()
        if cmd is None:
            time.sleep(0.01)
        else:
            got.append(cmd)
print(json.dumps({"got": got, "cbreak": cbreak, "restored": termios.tcgetattr(0) == before}), flush=True)
"""


def test_keys_map_to_commands_and_the_terminal_is_restored():
    master, slave = pty.openpty()
    env = {**os.environ, "PYTHONPATH": os.getcwd() + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-c", CHILD], stdin=slave, stdout=subprocess.PIPE, text=True, env=env)
    os.close(slave)
    try:
        assert proc.stdout.readline().split() == ["ready", "True"]
        for key in (b"n", b"\x1b[D", b" ", b" ", b"R", b"q"):  # next, redo (Left), pause, resume, redo, quit
            os.write(master, key)
            time.sleep(0.15)  # one key at a time: Esc alone and an arrow's sequence are told apart by timing
        out = json.loads(proc.stdout.readline())
        assert proc.wait(timeout=20) == 0
    finally:
        proc.kill()
        os.close(master)
    assert out["got"] == ["next", "redo", "pause", "resume", "redo", "quit"]
    assert out["cbreak"] and out["restored"]
