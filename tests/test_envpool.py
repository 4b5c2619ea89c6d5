"""Collection in worker processes gives exactly the episodes collection in this process gives."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from learner.config import make_config
from learner.envpool import AdaptiveEnvs, EnvPool, EnvWorkerError, make_env_group
from learner.rollout import rollout_episodes, seeded_batches
from learner.runs import TIME_COLUMNS
from learner.toy_env import scripted_expert
from learner.trainer import train

ENV = "PointReach-v0"


def _noisy(rng):
    expert = scripted_expert(ENV)
    return lambda o, ag, g: np.clip(expert(o, ag, g) + 0.3 * rng.standard_normal((len(o), 3)), -1, 1)


def _batches(group, seed: int, episodes: int):
    rng = np.random.default_rng(seed)
    return [b for b, _ in seeded_batches(group, 20, _noisy(np.random.default_rng(1)), rng, episodes)]


def test_pool_gives_the_same_episodes_as_local_envs():
    local, pool = make_env_group(ENV, 5), make_env_group(ENV, 5, workers=2)
    try:
        assert isinstance(pool, EnvPool) and len(pool) == 5 and len(pool[:3]) == 3
        a, b = _batches(local, 3, 12), _batches(pool, 3, 12)  # batches of 5, 5 and the first 2
        assert [x.n for x in b] == [5, 5, 2]
        for x, y in zip(a, b, strict=True):
            for name in ("obs", "ag", "g", "u", "rewards", "successes"):
                np.testing.assert_array_equal(getattr(x, name), getattr(y, name), err_msg=name)
        assert any(x.successes.any() for x in b)  # the comparison covers successful steps too
    finally:
        local.close()
        pool.close()


def test_adaptive_group_gives_the_same_episodes_whichever_side_runs_a_batch():
    local, both = make_env_group(ENV, 3), make_env_group(ENV, 3, workers=2, adaptive=True)
    try:
        assert isinstance(both, AdaptiveEnvs) and len(both) == 3 and len(both[:2]) == 2
        both.reprobe = 3  # batches 0 and 3 in process, 1 and 4 in the workers, 2 on the faster side
        a, b = _batches(local, 4, 14), _batches(both, 4, 14)  # batches of 3, 3, 3, 3 and 2
        assert both.chose["local"] >= 2 and both.chose["pool"] >= 2 and sum(both.chose.values()) == 5
        for x, y in zip(a, b, strict=True):
            for name in ("obs", "ag", "g", "u", "rewards", "successes"):
                np.testing.assert_array_equal(getattr(x, name), getattr(y, name), err_msg=name)
    finally:
        local.close()
        both.close()


def test_trainer_with_env_workers_reproduces_the_in_process_run(tmp_path):
    rows = {}
    for workers in (0, 2):
        cfg = make_config("smoke", env_id=ENV, algo="ddpg-her", seed=5, env_workers=workers,
                          out=str(tmp_path / f"w{workers}"))  # fmt: skip
        train(cfg)
        with open(tmp_path / f"w{workers}" / "metrics.csv", newline="") as f:
            rows[workers] = [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(f)]
    assert rows[0] == rows[2]


def test_pool_errors_are_one_line():
    with pytest.raises(ValueError, match="env_workers=3 must be auto or 0 to num_envs \\(2\\)"):
        make_config("smoke", env_id=ENV, env_workers=3)
    pool = EnvPool(ENV, 2, 2)
    try:
        pool.procs[1].terminate()
        pool.procs[1].join()
        with pytest.raises(
            EnvWorkerError, match=r"env worker 1 \(PointReach-v0\) died while reset \(killed by signal 15\)"
        ):
            rollout_episodes(pool, 20, scripted_expert(ENV), [1, 2])
    finally:
        pool.close()
