"""scripts/trivial_check.py: whether the "trivially solved" rule would have acted on a run, from its buffers."""

from __future__ import annotations

import numpy as np
import pytest

from learner.config import make_config
from learner.demos import generate_demos
from learner.runs import read_checkpoint
from learner.toy_env import scripted_expert
from learner.trainer import train

ENV = "PointReach-v0"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same Goal-SAGAIL run without the rule and with a rule above every return: the same numbers."""
    from teleop.mcap_io import write_episode

    root = tmp_path_factory.mktemp("trivial")
    demos = root / "demos"
    demos.mkdir()
    for k, ep in enumerate(generate_demos(ENV, scripted_expert(ENV), 3, seed=1)):
        write_episode(demos / f"episode_{k:06d}.mcap", ep)
    out = {}
    for name, rule in (("paper", None), ("rule", 1.0)):
        cfg = make_config("smoke", algo="goal-sagail", env_id=ENV, out=str(root / name), epochs=2, demos=str(demos),
                          trivial_return=rule)  # fmt: skip
        train(cfg)
        out[name] = root / name
    return out


def test_the_table_counts_every_stored_training_episode(runs, trivial_check, capsys):
    state = read_checkpoint(runs["paper"])
    returns, lengths, trained, oldest, _ = trivial_check.agent_returns(state, 3)
    assert trained == len(returns) == len(lengths) == 2 * 2 * 2 and oldest == 0  # epochs x cycles x episodes
    assert trivial_check.main([str(runs["paper"]), "--threshold", "-4"]) == 0
    row = [c.strip() for c in capsys.readouterr().out.strip().splitlines()[-1].split("|")]
    assert row[2:8] == ["2", f"{8 * 20:,}", "8", "all 8", f"{returns.max():.0f}",
                        str(int(trivial_check.rule_hits(returns, lengths, -4).sum()))]  # fmt: skip


def test_the_hits_are_what_the_selection_routes_out_as_trivial(trivial_check):
    """The check's count against the learner's own rule, on random candidates: the same episodes."""
    from learner.selection import Route, select_for_expert

    rng = np.random.default_rng(0)
    n = 400
    lengths = rng.choice([50, 100], n)
    returns = -rng.integers(0, lengths + 1).astype(float)  # -length: never at the goal
    success = returns > -lengths
    gp = rng.normal(size=(n, 2, 3))
    sel = select_for_expert(gp, returns, success, success, rng.normal(size=(5, 2, 3)), -rng.integers(0, 50, 5),
                            lambda a, b: np.linalg.norm(a - b, axis=-1), 0.5, trivial_return=-4.0)  # fmt: skip
    hits = trivial_check.rule_hits(returns, lengths, -4.0)
    assert hits.any() and np.array_equal(hits, sel.route == Route.TRIVIAL)


def test_none_at_the_threshold_means_the_two_lines_are_one_run(runs):
    """What the check's "0" stands for: a rule no episode reached leaves every metric as it was."""
    from learner.runs import read_metrics

    keys = ("success_rate", "mean_return", "expert_buffer_episodes", "critic_loss", "disc_loss")
    a, b = (read_metrics(runs[k]) for k in ("paper", "rule"))
    assert [[r[k] for k in keys] for r in a] == [[r[k] for k in keys] for r in b]
