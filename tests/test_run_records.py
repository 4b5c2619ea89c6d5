"""docs/results/runs: the shipped run records the tables and figures of docs/results.md (1.1, section 2) are made from.

A record must stay readable by this code (a renamed config field would break every table made from it), agree
with its own metrics, and group with the other records into the lines the tables name: a record whose config
differed in one learning setting would silently become a line of its own.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from learner.compare import variant_labels
from learner.runs import read_config, read_metrics
from learner.schedules import Schedule

ROOT = Path(__file__).resolve().parents[1]
HERE = ROOT / "docs" / "results" / "runs"
RECORDS = sorted(p.parent for p in HERE.rglob("config.json"))


def horizon(env_id: str) -> int:
    return 100 if env_id.startswith(("HandManipulate", "ShadowHand")) else 50  # the hand tasks' 100 steps


def test_there_are_records():
    assert len(RECORDS) >= 35


@pytest.mark.parametrize("record", RECORDS, ids=[str(p.relative_to(HERE)) for p in RECORDS])
def test_record_loads_and_agrees_with_its_metrics(record):
    cfg = read_config(record).validate()
    rows = read_metrics(record)
    assert rows and len(rows) <= cfg.epochs
    assert record.relative_to(ROOT / "docs" / "results") == Path(cfg.out)  # the path the run folder had
    per_epoch = cfg.n_cycles * cfg.episodes_per_cycle * horizon(cfg.env_id)
    assert [int(r["epoch"]) for r in rows] == list(range(1, len(rows) + 1))
    assert [int(r["env_steps"]) for r in rows] == [per_epoch * (i + 1) for i in range(len(rows))]
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in rows)
    if cfg.algo in ("goal-gail", "goal-sagail"):  # the logged δ is the config's schedule
        delta = Schedule(cfg.delta_schedule, cfg.delta_start, cfg.delta_end, cfg.anneal_epochs or cfg.epochs)
        last = [0.0] + [float(r["success_rate"]) for r in rows]
        for i, r in enumerate(rows[:3]):
            assert float(r["gail_weight"]) == pytest.approx(delta.value(i, last[i]))


LINES = {
    "FetchPush-v4": {
        "ddpg-her (precision=bf16)", "ddpg-her (precision=fp32)",
        "ddpgfd-her (ddpgfd_mode=bc, precision=bf16, q_filter_precision=None)",
        "ddpgfd-her (ddpgfd_mode=bc, precision=bf16, q_filter_precision=fp32)",
        "ddpgfd-her (ddpgfd_mode=bc, precision=fp32, q_filter_precision=None)",
        "ddpgfd-her (ddpgfd_mode=preload, precision=bf16, q_filter_precision=None)",
        "goal-gail (precision=bf16)", "goal-gail (precision=fp32)",
        "goal-sagail (precision=bf16, trivial_return=-2.0)", "goal-sagail (precision=bf16, trivial_return=None)",
        "goal-sagail (precision=fp32, trivial_return=-2.0)", "goal-sagail (precision=fp32, trivial_return=None)",
    },
    "FetchPickAndPlace-v4": {
        "ddpg-her", "ddpgfd-her", "goal-gail",
        "goal-sagail (trivial_return=-2.0)", "goal-sagail (trivial_return=None)",
    },
    "HandManipulateEggRotate-v1": {
        "ddpg-her (precision=bf16)", "ddpg-her (precision=fp32)",
        "ddpgfd-her (precision=bf16)", "ddpgfd-her (precision=fp32)",
        "goal-gail (precision=bf16)", "goal-gail (precision=fp32)",
        "goal-sagail (precision=bf16)", "goal-sagail (precision=fp32)",
    },
    "HandManipulateBlockRotateXYZ-v1": {"ddpg-her", "ddpgfd-her", "goal-gail", "goal-sagail"},
    "HandManipulateBlockRotateZ-v1": {"ddpg-her"},  # section 1.1: the learnability check
    "ShadowHandBlockRotateZ-v0": {  # 1.1, and the four methods of 1.2 (the records reached so far)
        "ddpg-her", "ddpgfd-her", "goal-gail", "goal-sagail (trivial_return=-4.0)", "goal-sagail (trivial_return=None)",
    },
    "ShadowHandBlockRotateZEarlierPhysics-v0": {"ddpg-her"},
}  # fmt: skip


@pytest.mark.parametrize("env_id", sorted(LINES))
def test_records_group_into_the_tables_lines(env_id):
    configs = [c for c in map(read_config, RECORDS) if c.env_id == env_id]
    assert set(variant_labels(configs)) == LINES[env_id]


def test_compare_marks_reads_the_records(capsys, marks):
    runs = [str(p) for p in RECORDS if "FetchPickAndPlace-v4-compare" in str(p)]
    assert marks.main([*runs, "--every", "100000", "--upto", "800000", "--window", "720000", "800000"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if "(mean)" in line]
    assert len(rows) == 5 and all("±" in line for line in rows)  # every method has seeds through 800k
