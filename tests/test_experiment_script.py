"""scripts/experiment.py runs many trainings unattended, so a failed one must say why in its one report line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_a_failed_run_reports_its_error_line_and_log(tmp_path):
    out = tmp_path / "exp"
    argv = [sys.executable, str(ROOT / "scripts" / "experiment.py"), "--epochs", "1", "--seeds", "0",
            "--algos", "goal-gail", "--demos", str(tmp_path / "missing"), "--out", str(out)]  # fmt: skip
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 1, proc.stderr
    report, verdict = proc.stdout.strip().splitlines()
    log = out / "goal-gail-s0.log"
    assert report.startswith("goal-gail-s0: FAILED (exit 2) in ")
    assert report.endswith(f": sagail train: error: demo folder {tmp_path / 'missing'} does not exist (log: {log})")
    assert verdict == f"no run in {out} has logged an epoch yet: nothing to compare"
    assert "Traceback" not in proc.stderr and log.exists()
