"""The goal-conditioned discriminator tells expert from random transitions, and scores experts high."""

from __future__ import annotations

import numpy as np
import torch

from learner.buffer import EpisodeBuffer
from learner.demos import generate_demos
from learner.discriminator import Discriminator
from learner.envs import env_info, make_env
from learner.her import sample_her
from learner.normalizer import Normalizer
from learner.rollout import rollout_episodes
from learner.toy_env import scripted_expert

torch.set_num_threads(1)
ENV = "PointReach-v0"


def _buffers():
    env = make_env(ENV)
    info = env_info(env, ENV)
    expert = EpisodeBuffer(40, info.horizon, info.obs_dim, info.goal_dim, info.act_dim)
    expert.add_episode_list(generate_demos(ENV, scripted_expert(ENV), 30, seed=0))
    rng = np.random.default_rng(1)
    agent = EpisodeBuffer(40, info.horizon, info.obs_dim, info.goal_dim, info.act_dim)
    for _ in range(6):
        batch = rollout_episodes(
            [env], info.horizon, lambda o, ag, g: rng.uniform(-1, 1, (len(o), 3)), rng.integers(0, 2**31, 1)
        )
        agent.add(batch.obs, batch.ag, batch.g, batch.u, batch.returns)
    env.close()
    return info, expert, agent


def test_discriminator_separates_expert_from_random():
    torch.manual_seed(0)
    info, expert, agent = _buffers()
    rng = np.random.default_rng(2)
    o_norm, g_norm = Normalizer(info.obs_dim), Normalizer(info.goal_dim)
    for buf in (expert, agent):
        tr = sample_her(buf, 2000, rng, info.family.reward)
        o_norm.update(tr.o)
        g_norm.update(tr.g)
    disc = Discriminator(info.obs_dim, info.goal_dim, info.act_dim, info.max_u, hidden=64, layers=2, lr=1e-3)
    for _ in range(300):
        e = sample_her(expert, 128, rng, info.family.reward)
        a = sample_her(agent, 128, rng, info.family.reward)
        disc.update(e, a, o_norm, g_norm)
    e = sample_her(expert, 1000, np.random.default_rng(9), info.family.reward)
    a = sample_her(agent, 1000, np.random.default_rng(10), info.family.reward)
    d_e, d_a = disc.prob_expert(e, o_norm, g_norm), disc.prob_expert(a, o_norm, g_norm)
    accuracy = 0.5 * ((d_e > 0.5).mean() + (d_a < 0.5).mean())
    assert accuracy > 0.9, accuracy
    assert d_e.mean() > d_a.mean() + 0.5  # D is P(expert): the GAIL reward term is high for expert-like
