"""scripts/ship_records.py: a run folder becomes a record that says where it lives, never a shorter one."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from learner.runs import read_config, read_metrics

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "docs" / "results" / "runs" / "learnability" / "ShadowHandBlockRotateZEarlierPhysics-v0" / "ddpg-her-s0"


def test_a_run_ships_with_its_own_path_and_is_never_shortened(tmp_path, monkeypatch, ship_records):
    run = tmp_path / "runs" / "ddpg-her-s0"
    shutil.copytree(SOURCE, run)
    (run / "checkpoint.pt").write_bytes(b"not shipped")
    results = tmp_path / "docs" / "results"
    monkeypatch.setattr(ship_records, "RESULTS", results)
    dest, n = ship_records.ship(run, results / "runs" / "grid")
    assert n == len(read_metrics(run)) == 75
    assert sorted(p.name for p in dest.iterdir()) == ["config.json", "metrics.csv"]
    assert read_config(dest).out == "runs/grid/ddpg-her-s0" and read_metrics(dest) == read_metrics(run)
    config = json.loads((run / "config.json").read_text())
    assert json.loads((dest / "config.json").read_text()) == {**config, "out": "runs/grid/ddpg-her-s0"}

    lines = (run / "metrics.csv").read_text().splitlines(keepends=True)
    (run / "metrics.csv").write_text("".join(lines[:-5]))  # a run with fewer epochs than the record
    with pytest.raises(ValueError, match="holds 75 epochs"):
        ship_records.ship(run, results / "runs" / "grid")
    assert len(read_metrics(dest)) == 75
