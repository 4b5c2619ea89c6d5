"""scripts/compare_marks.py: the tables of docs/results.md come from it, so its cells must be the runs' numbers."""

from __future__ import annotations

from pathlib import Path

import pytest

from learner.config import TrainConfig


def fake_run(root: Path, algo: str, seed: int, success: list[float], every: int = 20_000) -> str:
    """A run folder as the trainer leaves it, with only the columns the table reads."""
    run = root / f"{algo}-s{seed}"
    run.mkdir()
    run.joinpath("config.json").write_text(TrainConfig(algo=algo, seed=seed, out=str(run)).to_json())
    lines = ["epoch,env_steps,success_rate,expert_buffer_episodes,disc_expert_acc"]
    lines += [f"{i + 1},{(i + 1) * every},{y},10,0.9" for i, y in enumerate(success)]
    run.joinpath("metrics.csv").write_text("\n".join(lines) + "\n")
    return str(run)


def table(capsys, marks, argv) -> list[list[str]]:
    assert marks.main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines if not line.startswith("|---")]


def test_marks_levels_and_window_mean(tmp_path, capsys, marks):
    a = fake_run(tmp_path, "goal-gail", 0, [0.1, 0.3, 0.2, 0.6, 0.5])
    b = fake_run(tmp_path, "goal-gail", 1, [0.1, 0.1, 0.5, 0.5, 0.7])
    c = fake_run(tmp_path, "ddpg-her", 0, [0.0, 0.1, 0.2])  # stops before the window's end
    rows = table(capsys, marks, [a, b, c, "--every", "40000", "--window", "60000", "100000"])
    head, r_a, r_b, r_c, mean = rows
    wa, wb = (0.2 + 0.6 + 0.5) / 3, (0.5 + 0.5 + 0.7) / 3
    assert head[:6] == ["method", "seed", "env steps", "@40k", "@80k", "mean 60-100k"]
    assert head[6:] == ["first >= 0.2 (twice)", "first >= 0.5 (twice)", "R_E episodes", "D expert acc"]
    assert r_a[:9] == ["Goal-GAIL", "0", "100,000", "0.30", "0.60", f"{wa:.3f}", "40,000", "80,000", "10"]
    assert r_b[5:8] == [f"{wb:.3f}", "60,000", "60,000"]
    assert r_c[:6] == ["DDPG+HER", "0", "60,000", "0.10", "", ""]  # a partial window is blank, not a mean
    assert mean[:2] == ["Goal-GAIL (mean)", "2 seeds"]
    assert mean[5] == f"{(wa + wb) / 2:.3f} ± {abs(wa - wb) / 2:.3f}"
    assert mean[3:5] == [f"{(0.3 + 0.1) / 2:.2f}", f"{(0.6 + 0.5) / 2:.2f}"]


def test_upto_cuts_and_bad_window_refused(tmp_path, capsys, marks):
    a = fake_run(tmp_path, "goal-sagail", 0, [0.1, 0.6, 0.6, 0.9])
    rows = table(capsys, marks, [a, "--every", "20000", "--upto", "40000"])
    assert rows[1][:5] == ["Goal-SAGAIL", "0", "40,000", "0.10", "0.60"] and len(rows[0]) == 9
    with pytest.raises(SystemExit):
        marks.main([a, "--window", "80000", "40000"])
    assert "--window 80000 40000: START must be >= 0 and <= END" in capsys.readouterr().err


def test_window_means_average_each_window_and_leave_out_an_unfinished_one(tmp_path, capsys, window_means):
    run = tmp_path / "ddpg-her-s3"
    run.mkdir()
    run.joinpath("config.json").write_text(TrainConfig(env_id="ToyRotate-v0", seed=3, out=str(run)).to_json())
    rows = [(1, 20_000, 0.0, 0.1), (2, 40_000, 0.2, 0.3), (3, 60_000, 0.4, 0.1), (4, 80_000, 0.6, 0.5),
            (5, 100_000, 1.0, 0.9)]  # fmt: skip
    lines = ["epoch,env_steps,success_rate,train_success_rate"] + [",".join(map(str, r)) for r in rows]
    run.joinpath("metrics.csv").write_text("\n".join(lines) + "\n")
    assert window_means.main([str(run), "--every", "40000"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "| run | 0-40k | 40-80k |"  # 80-120k is not finished
    assert out[2] == "| ToyRotate-v0 ddpg-her s3 | 0.10 / 0.20 | 0.50 / 0.30 |"
