"""Learning tests (slow, deselected by default: `pytest -m slow tests/test_learner_slow.py`)."""

from __future__ import annotations

import pytest
import torch

from learner.config import make_config
from learner.demos import generate_demos
from learner.toy_env import scripted_expert
from learner.trainer import train

torch.set_num_threads(1)


@pytest.mark.slow
def test_ddpg_her_solves_point_reach(tmp_path):
    """~2 minutes on one core: success climbs from ~0.2 to ~1.0 within ~15 epochs (12k env steps)."""
    cfg = make_config("cpu", algo="ddpg-her", env_id="PointReach-v0", out=str(tmp_path / "run"), epochs=20,
                      n_test_episodes=50, progress=False)  # fmt: skip
    rows = train(cfg).metrics
    last = [r["success_rate"] for r in rows[-3:]]
    assert sum(last) / 3 >= 0.9, [r["success_rate"] for r in rows]


@pytest.mark.slow
def test_goal_sagail_learns_point_reach_and_grows_its_expert_buffer(tmp_path):
    demos = generate_demos("PointReach-v0", scripted_expert("PointReach-v0", noise=0.3), 20, seed=0)
    cfg = make_config("cpu", algo="goal-sagail", env_id="PointReach-v0", out=str(tmp_path / "run"), epochs=12,
                      n_test_episodes=50, progress=False)  # fmt: skip
    rows = train(cfg, demos=demos).metrics
    assert max(r["success_rate"] for r in rows[-3:]) >= 0.8, [r["success_rate"] for r in rows]
    assert rows[-1]["expert_buffer_episodes"] > 20  # self-generated episodes joined R_E
    assert sum(r["route_new_goal"] + r["route_better"] for r in rows) > 0
