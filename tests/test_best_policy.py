"""scripts/best_policy.py: candidates ranked by smoothed logged success, the best chosen by a fresh evaluation."""

from __future__ import annotations

import numpy as np

from learner.config import make_config
from learner.evaluate import evaluate_run
from learner.trainer import train


def test_candidates_are_the_best_smoothed_saved_epochs(best_policy):
    epochs = np.arange(1, 11)
    success = np.array([0.0, 0.1, 0.9, 0.1, 0.2, 0.5, 0.6, 0.5, 0.6, 0.0])
    # 3-epoch means: .05 .33 .37 .40 .27 .43 .53 .57 .37 .30 -> 8, 7, 6, 4 (the lone 0.9 is not first)
    assert best_policy.candidate_epochs(epochs, success, 3, 3, set(range(1, 11))) == [8, 7, 6]
    assert best_policy.candidate_epochs(epochs, success, 3, 3, {2, 3, 7}) == [7, 3, 2]  # only saved ones


def test_the_chosen_epoch_is_the_best_fresh_evaluation(tmp_path, capsys, best_policy):
    run = tmp_path / "run"
    train(make_config("smoke", env_id="ToyRotate-v0", out=str(run), epochs=3))
    assert best_policy.main([str(run), "--candidates", "3", "--episodes", "6", "--seed", "7"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    rows = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[2:-1]]
    assert sorted(int(r[0]) for r in rows) == [1, 2, 3]
    fresh = {e: evaluate_run(run, episodes=6, seed=7, epoch=e).success_rate for e in (1, 2, 3)}
    assert {int(r[0]): float(r[3]) for r in rows} == {e: round(v, 2) for e, v in fresh.items()}
    best = max(fresh.values())
    chosen = int(lines[-1].split()[2])
    assert fresh[chosen] == best and lines[-1].startswith(f"best epoch {chosen} (success {best:.2f} on 6 episodes")
