"""What `--resume` after `kill -9` promises, source by source (README, "Recording demos"): every attempt gets the
same reset seed, and what was kept before the kill stays byte for byte; open-loop sources then continue exactly
(tests/test_record.py), while the closed-loop teleoperator's later trajectories are its own (its state lives in
the process: see `teleop.sources.teleoperator`)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from teleop.record import RecordConfig, record

ROOT = Path(__file__).resolve().parents[1]
KW = {"generator": "teleoperator", "seed": 5, "duration_s": 3 * 2.0, "options": {"env_id": "ShadowHandBlockRotateZ-v0"}}


def _cfg(out, episodes: int, resume: bool = False) -> RecordConfig:
    return RecordConfig(source="synthetic", out_dir=out, source_kwargs=KW, episodes=episodes, seed=5, hold_steps=0,
                        episode_length=50, resume=resume, progress=False, created="2025-01-01T00:00:00Z")  # fmt: skip


def _killed_after_first_attempt(out: Path) -> dict:
    """Record in a subprocess and SIGKILL it once session.json lists an attempt (no chance to clean up)."""
    code = (f"from tests.test_hardening_resume import _cfg; from teleop.record import record; "
            f"record(_cfg({str(out)!r}, 1000))")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            path = out / "session.json"
            if path.exists() and json.loads(path.read_text())["attempted"] >= 1:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    return json.loads((out / "session.json").read_text())


def test_teleoperator_resumed_after_kill_keeps_seeds_and_the_files_before_the_kill(tmp_path):
    whole = record(_cfg(tmp_path / "whole", 3))
    cut = _killed_after_first_attempt(tmp_path / "cut")
    done = cut["attempted"]
    resumed = record(_cfg(tmp_path / "cut", 3, resume=True))
    assert [e["seed"] for e in resumed.session["episodes"]] == [e["seed"] for e in whole.session["episodes"]]
    assert [e["attempt"] for e in resumed.session["episodes"]] == [0, 1, 2]
    before = [e for e in whole.session["episodes"] if e["attempt"] < done]
    assert resumed.session["episodes"][:done] == before  # the attempts before the kill, as they were
    for e in before:
        if e["file"]:
            assert (tmp_path / "cut" / e["file"]).read_bytes() == (tmp_path / "whole" / e["file"]).read_bytes()
    assert not list((tmp_path / "cut").glob("*.partial"))
