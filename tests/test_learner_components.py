"""Exact unit tests of the learner's parts: buffer, HER, normaliser, schedules, selection, DDPG pieces."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

import learner.ddpg
from learner.buffer import EpisodeBuffer
from learner.compare import DEMO_ONLY, compare_runs, demo_level, summarize, variant_labels
from learner.config import TrainConfig
from learner.ddpg import DDPG, DDPGParams, bc_loss, q_filter_mask, td_target
from learner.discriminator import gail_reward
from learner.envs import C_COMB_DEFAULT, env_info, goal_spec_from_env, make_env
from learner.her import future_p, gather, her_indices, sample_her
from learner.networks import MLP, QNetwork, run_in
from learner.normalizer import Normalizer
from learner.runs import read_metrics
from learner.schedules import Schedule
from learner.selection import Route, combined_distance, select_for_expert
from shadowhand_env import rotations
from shadowhand_env.goals import BLOCK_ROTATION, GoalSpec

torch.set_num_threads(1)
POS = GoalSpec(kind="position", threshold=0.05)


# -- buffer ---------------------------------------------------------------------------------------------
def _episodes(n, T, start=0, obs_dim=2, goal_dim=3, act_dim=1):
    """Episodes whose every value encodes (episode k, step t): obs = [k, t], ag = [10k + t, 0, 0]."""
    k = np.arange(start, start + n)[:, None]
    t = np.arange(T + 1)[None, :]
    obs = np.stack(np.broadcast_arrays(k, t), axis=-1).astype(float)
    ag = np.zeros((n, T + 1, goal_dim))
    ag[..., 0] = 10 * k + t
    g = np.zeros((n, T, goal_dim))
    g[..., 0] = 10 * k + 100  # never reached
    u = np.full((n, T, act_dim), 0.5) * k[..., None]
    returns = -np.arange(start, start + n, dtype=float)
    return obs, ag, g, u, returns


def test_buffer_stores_episodes_goal_pairs_and_returns():
    buf = EpisodeBuffer(capacity=4, horizon=3, obs_dim=2, goal_dim=3, act_dim=1)
    obs, ag, g, u, ret = _episodes(2, 3)
    slots = buf.add(obs, ag, g, u, ret)
    assert slots.tolist() == [0, 1] and len(buf) == 2 and buf.n_transitions == 6
    np.testing.assert_array_equal(buf.obs[1, :, 1], [0, 1, 2, 3])
    np.testing.assert_array_equal(buf.goal_pair[1], [[10, 0, 0], [110, 0, 0]])  # [ag_0, g_0]
    np.testing.assert_array_equal(buf.returns[:2], [0.0, -1.0])


def test_buffer_is_fifo_by_episode():
    buf = EpisodeBuffer(capacity=3, horizon=3, obs_dim=2, goal_dim=3, act_dim=1)
    buf.add(*_episodes(2, 3, start=0))  # "demos" 0, 1
    buf.add(*_episodes(2, 3, start=2))  # 2 evicts nothing, 3 evicts the oldest (0)
    assert len(buf) == 3 and buf.next == 1
    assert sorted(buf.obs[:3, 0, 0].tolist()) == [1.0, 2.0, 3.0]
    assert buf.obs[0, 0, 0] == 3.0 and buf.order[0] == 3
    buf.add(*_episodes(5, 3, start=10))  # more than capacity at once: only the newest 3 survive
    assert sorted(buf.obs[:3, 0, 0].tolist()) == [12.0, 13.0, 14.0]
    assert buf.total_added == 9


def test_buffer_variable_length_pads_with_last_values():
    buf = EpisodeBuffer(capacity=2, horizon=4, obs_dim=2, goal_dim=3, act_dim=1)
    obs, ag, g, u, ret = _episodes(1, 2)
    buf.add(obs, ag, g, u, ret)
    assert buf.lengths[0] == 2
    np.testing.assert_array_equal(buf.ag[0, :, 0], [0, 1, 2, 2, 2])
    np.testing.assert_array_equal(buf.u[0, :, 0], [0, 0, 0, 0])
    with pytest.raises(ValueError, match="does not fit"):
        buf.add(*_episodes(1, 5))


def test_buffer_state_dict_round_trip():
    buf = EpisodeBuffer(capacity=3, horizon=3, obs_dim=2, goal_dim=3, act_dim=1)
    buf.add(*_episodes(4, 3))
    other = EpisodeBuffer(capacity=3, horizon=3, obs_dim=2, goal_dim=3, act_dim=1)
    other.load_state_dict(buf.state_dict())
    for name in ("obs", "ag", "g", "u", "goal_pair", "returns", "lengths", "order"):
        np.testing.assert_array_equal(getattr(other, name), getattr(buf, name))
    assert (other.size, other.next, other.total_added) == (buf.size, buf.next, buf.total_added)


# -- HER ------------------------------------------------------------------------------------------------
class ScriptedRng:
    """Stands in for np.random.Generator with chosen draws, so HER indices can be checked exactly."""

    def __init__(self, integers, randoms):
        self._integers, self._randoms = np.asarray(integers), [np.asarray(r) for r in randoms]

    def integers(self, low, high, size):
        assert np.all((self._integers >= low) & (self._integers < high)) and len(self._integers) == size
        return self._integers

    def random(self, size):
        out = self._randoms.pop(0)
        assert len(out) == size
        return out


def test_future_p_for_k4_is_80_percent():
    assert future_p(4) == pytest.approx(0.8)


def test_her_indices_exact():
    lengths = np.array([3, 2])
    rng = ScriptedRng(
        integers=[0, 1, 1, 0],
        randoms=[[0.0, 0.5, 0.99, 0.0], [0.1, 0.9, 0.5, 0.79], [0.0, 0.99, 0.5, 0.99]],  # t, relabel, offset
    )
    idx = her_indices(rng, lengths, 4, 0.8)
    assert idx.episode.tolist() == [0, 1, 1, 0]
    assert idx.t.tolist() == [0, 1, 1, 0]  # floor(u * T_ep)
    assert idx.relabel.tolist() == [True, False, True, True]
    assert idx.future_t.tolist() == [1, 2, 2, 3]  # t + 1 + floor(u * (T_ep - t))


def test_her_gather_relabels_goals_and_recomputes_rewards():
    buf = EpisodeBuffer(capacity=2, horizon=3, obs_dim=2, goal_dim=3, act_dim=1)
    obs, ag, g, u, ret = _episodes(2, 3)
    buf.add(obs, ag, g, u, ret)
    rng = ScriptedRng([0, 1, 1, 0], [[0.0, 0.5, 0.99, 0.0], [0.1, 0.9, 0.5, 0.79], [0.0, 0.99, 0.5, 0.99]])
    idx = her_indices(rng, np.array([3, 3]), 4, 0.8)
    # episode 1 (length 3): t = floor(.5*3) = 1, floor(.99*3) = 2; futures 1+1+floor(.99*2) = 3, 2+1+0 = 3
    assert idx.t.tolist() == [0, 1, 2, 0] and idx.future_t.tolist() == [1, 3, 3, 3]
    tr = gather(buf, idx, POS.reward)
    np.testing.assert_array_equal(tr.g[:, 0], [1, 110, 13, 3])  # relabelled: ag[ep, t'], else g[ep, t]
    np.testing.assert_array_equal(tr.ag2[:, 0], [1, 12, 13, 1])  # ag[ep, t + 1]
    np.testing.assert_array_equal(tr.r, [0, -1, 0, -1])  # sparse reward of (ag_{t+1}, g')
    np.testing.assert_array_equal(tr.o[:, 1], [0, 1, 2, 0])
    np.testing.assert_array_equal(tr.o2[:, 1], [1, 2, 3, 1])
    np.testing.assert_array_equal(tr.u[:, 0], [0, 0.5, 0.5, 0])


def test_her_sampling_statistics_and_bounds():
    buf = EpisodeBuffer(capacity=5, horizon=6, obs_dim=2, goal_dim=3, act_dim=1)
    buf.add(*_episodes(3, 6))
    buf.add(*_episodes(2, 4, start=3))  # shorter episodes: never index past their end
    rng = np.random.default_rng(0)
    idx = her_indices(rng, buf.lengths[:5], 20000, 0.8)
    L = buf.lengths[idx.episode]
    assert np.all(idx.t < L) and np.all(idx.future_t > idx.t) and np.all(idx.future_t <= L)
    assert abs(idx.relabel.mean() - 0.8) < 0.01
    tr = sample_her(buf, 512, np.random.default_rng(1), POS.reward)
    assert tr.r.shape == (512,) and set(np.unique(tr.r)) <= {-1.0, 0.0}


# -- normaliser -----------------------------------------------------------------------------------------
def test_normalizer_mean_std_and_clips():
    n = Normalizer(2, eps=0.01, clip_range=5.0, clip_obs=200.0)
    n.update(np.array([[0.0, 1.0], [2.0, 1.0]]))
    np.testing.assert_allclose(n.mean, [1.0, 1.0])
    np.testing.assert_allclose(n.std, [1.0, 0.01])  # constant feature: std floored at eps
    np.testing.assert_allclose(n.normalize([[3.0, 1.0]]), [[2.0, 0.0]])
    np.testing.assert_allclose(n.normalize([[100.0, 1.02]]), [[5.0, 2.0]])  # clipped at 5 std
    m = Normalizer(1, clip_obs=200.0)
    m.update(np.array([[1000.0], [-1000.0]]))  # inputs clipped to +-200 before the statistics
    np.testing.assert_allclose(m.std, [200.0])
    m2 = Normalizer(1)
    m2.load_state_dict(m.state_dict())
    np.testing.assert_allclose(m2.mean, m.mean) and np.testing.assert_allclose(m2.std, m.std)


# -- schedules ------------------------------------------------------------------------------------------
def test_linear_schedule_exact():
    s = Schedule("linear", start=0.5, end=0.0, epochs=10)
    assert [s.value(e, 0.0) for e in (0, 5, 10, 20)] == [0.5, 0.25, 0.0, 0.0]
    up = Schedule("linear", start=0.5, end=0.1, epochs=4)
    assert up.value(2, 0.9) == pytest.approx(0.3)


def test_success_and_constant_schedules_exact():
    s = Schedule("success", start=0.5)
    assert s.value(0, 0.0) == 0.5 and s.value(7, 0.4) == pytest.approx(0.3) and s.value(3, 1.0) == 0.0
    assert Schedule("constant", start=0.2).value(99, 0.7) == 0.2
    with pytest.raises(ValueError, match="unknown schedule"):
        Schedule("cosine")


# -- expert selection (Goal-SAGAIL) ---------------------------------------------------------------------
def _gp(init, goal):
    return np.array([init, goal], dtype=float)


EXPERT_GP = np.stack([_gp([0, 0, 0], [1, 0, 0]), _gp([0, 0, 0], [0, 1, 0])])
EXPERT_RET = np.array([-10.0, -5.0])


def _select(cands, returns, any_s, final_s, c=0.25, **kw):
    return select_for_expert(
        np.stack(cands),
        np.array(returns, float),
        np.array(any_s),
        np.array(final_s),
        EXPERT_GP,
        EXPERT_RET,
        POS.distance,
        c,
        **kw,
    )


def test_selection_every_branch():
    near0 = _gp([0.0625, 0, 0], [1, 0, 0])  # d_comb 0.0625 to expert 0
    near1 = _gp([0, 0, 0], [0, 1.125, 0])  # d_comb 0.125 to expert 1
    edge0 = _gp([0.125, 0, 0], [1.125, 0, 0])  # d_comb exactly C_comb = 0.25: not "greater"
    far = _gp([0.5, 0, 0], [0.5, 0.5, 0])
    sel = _select(
        [near0, near1, near1, far, near0, edge0, far],
        [-8.0, -6.0, -5.0, -20.0, -1.0, -9.0, -3.0],
        [True, True, True, True, True, True, False],
        [True, True, True, True, True, True, False],
    )
    assert [Route(r) for r in sel.route] == [
        Route.BETTER,  # beats its nearest expert's return (-8 > -10)
        Route.NOT_BETTER,  # -6 < -5
        Route.NOT_BETTER,  # ties do not beat
        Route.NEW_GOAL,  # farther than C_comb from every expert
        Route.BETTER,
        Route.BETTER,  # at exactly C_comb it is compared on return (-9 > -10)
        Route.FAILED,
    ]
    assert sel.nearest[:3].tolist() == [0, 1, 1]
    np.testing.assert_allclose(sel.d_comb[:3], [0.0625, 0.125, 0.125])
    assert sel.to_expert.tolist() == [True, False, False, True, True, True, False]


def test_selection_authors_options():
    near0 = _gp([0.0625, 0, 0], [1, 0, 0])
    far = _gp([0.5, 0, 0], [0.5, 0.5, 0])
    cands = [near0, far, far, near0]
    returns = [-8.0, -1.0, -2.0, -8.0]
    any_s, final_s = [True, True, True, True], [False, True, True, True]
    plain = _select(cands, returns, any_s, final_s)
    assert [Route(r) for r in plain.route] == [Route.BETTER, Route.NEW_GOAL, Route.NEW_GOAL, Route.BETTER]
    opts = _select(cands, returns, any_s, final_s, require_final_success=True, trivial_return=-2.0)
    assert [Route(r) for r in opts.route] == [Route.NOT_FINAL, Route.TRIVIAL, Route.TRIVIAL, Route.BETTER]


def test_selection_with_empty_expert_set_and_rotation_goals():
    gp = np.stack([_gp([0, 0, 0], [1, 0, 0])])
    sel = select_for_expert(
        gp,
        np.array([-5.0]),
        np.array([True]),
        np.array([True]),
        np.zeros((0, 2, 3)),
        np.zeros(0),
        POS.distance,
        0.02,
    )
    assert sel.route.tolist() == [Route.NEW_GOAL] and sel.nearest.tolist() == [-1]

    def rot(angle):  # a 7-dim goal: position zeros + rotation about z
        return np.concatenate([np.zeros(3), rotations.from_axis_angle([0, 0, 1.0], angle)])

    experts = np.stack([np.stack([rot(0.0), rot(1.0)])])
    cands = np.stack([np.stack([rot(0.1), rot(1.1)]), np.stack([rot(0.2), rot(1.2)])])
    d = combined_distance(cands, experts, BLOCK_ROTATION.distance)
    np.testing.assert_allclose(d[:, 0], [0.2, 0.4], atol=1e-9)
    sel = select_for_expert(
        cands,
        np.array([-50.0, -50.0]),
        np.array([True, True]),
        np.array([True, True]),
        experts,
        np.array([-40.0]),
        BLOCK_ROTATION.distance,
        C_COMB_DEFAULT["rotation"],
    )
    assert [Route(r) for r in sel.route] == [Route.NOT_BETTER, Route.NEW_GOAL]


# -- DDPG pieces ----------------------------------------------------------------------------------------
def test_q_filter_and_bc_loss_exact():
    q_demo = torch.tensor([1.0, -2.0, 0.5, 3.0])
    q_pi = torch.tensor([0.0, -1.0, 0.5, 1.0])
    is_demo = torch.tensor([True, True, True, False])
    mask = q_filter_mask(q_demo, q_pi, is_demo)
    assert mask.tolist() == [True, False, False, False]  # strict >, and only demo samples
    pi = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [5.0, 5.0]])
    a = torch.tensor([[1.0, 2.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    assert bc_loss(pi, a, mask).item() == pytest.approx(5.0)  # only sample 0: 1 + 4


def test_td_target_is_clipped():
    r = torch.tensor([-1.0, 0.0, -1.0])
    q_next = torch.tensor([-100.0, 10.0, -10.0])
    y = td_target(r, q_next, 0.98, -50.0, 0.0)
    np.testing.assert_allclose(y.numpy(), [-50.0, 0.0, -10.8], rtol=1e-6)


def _agent(**kw):
    torch.manual_seed(0)
    return DDPG(3, 3, 2, 1.0, DDPGParams(hidden=8, layers=2, **kw))


def test_polyak_update_and_exploration():
    agent = _agent()
    with torch.no_grad():
        for p in agent.actor_target.parameters():
            p.zero_()
    before = [p.clone() for p in agent.actor.parameters()]
    agent.update_targets()
    for p, tp in zip(before, agent.actor_target.parameters(), strict=True):
        torch.testing.assert_close(tp, 0.05 * p)  # theta' <- 0.95 * 0 + 0.05 theta
    o = np.zeros((64, 3))
    greedy = agent.act(o, o)
    np.testing.assert_allclose(agent.act(o, o, np.random.default_rng(0), 0.0, 0.0), greedy, atol=1e-6)
    rand = agent.act(o, o, np.random.default_rng(0), 0.0, 1.0)
    assert np.all(np.abs(rand) <= 1.0) and rand.std() > 0.4  # all uniform random actions
    noisy = agent.act(o, o, np.random.default_rng(0), 0.2, 0.0)
    assert 0.1 < np.std(noisy - greedy) < 0.3


def test_ddpg_update_with_bc_reports_q_filter():
    agent = _agent(bc_loss=True)
    buf = EpisodeBuffer(4, 3, 3, 3, 2)
    rng = np.random.default_rng(0)
    buf.add(
        rng.normal(size=(4, 4, 3)),
        rng.normal(size=(4, 4, 3)),
        rng.normal(size=(4, 3, 3)),
        rng.uniform(-1, 1, (4, 3, 2)),
        np.zeros(4),
    )
    tr = sample_her(buf, 32, rng, POS.reward)
    stats = agent.update(tr, tr.r, np.arange(32) < 16)
    assert {"train/critic_loss", "train/actor_loss", "train/bc_loss", "train/q_filter_pass"} <= set(stats)
    assert 0.0 <= stats["train/q_filter_pass"] <= 1.0


@pytest.mark.parametrize("filter_precision", [None, "fp32"])
def test_q_filter_compares_in_its_own_precision_in_a_bf16_run(monkeypatch, filter_precision):
    """q_filter_precision="fp32" in a bf16 run: the filter's Q(s, a_demo) and Q(s, pi(s)) are the fp32
    values of the just-stepped critic (same weights); left unset, the bf16 ones the run trains with."""
    rng = np.random.default_rng(0)
    buf = EpisodeBuffer(4, 3, 3, 3, 2)
    buf.add(rng.normal(size=(4, 4, 3)), rng.normal(size=(4, 4, 3)), rng.normal(size=(4, 3, 3)),
            rng.uniform(-1, 1, (4, 3, 2)), np.zeros(4))  # fmt: skip
    tr = sample_her(buf, 64, rng, POS.reward)
    torch.manual_seed(0)
    agent = DDPG(3, 3, 2, 1.0, DDPGParams(hidden=64, layers=2, precision="bf16", bc_loss=True,
                                          q_filter_precision=filter_precision))  # fmt: skip
    actor_before = copy.deepcopy(agent.actor)
    seen = {}
    real_mask = learner.ddpg.q_filter_mask
    monkeypatch.setattr(
        learner.ddpg, "q_filter_mask", lambda qd, qp, d: seen.update(qd=qd, qp=qp) or real_mask(qd, qp, d)
    )
    agent.update(tr, tr.r, np.arange(64) < 32)
    o, g = agent.norm_og(tr.o, tr.g)
    u = torch.as_tensor(tr.u, dtype=torch.float32)
    with torch.no_grad(), run_in(agent.critic, filter_precision or "bf16"):  # the actor step leaves the critic
        expect_demo, expect_pi = agent.critic(o, g, u), agent.critic(o, g, actor_before(o, g))
    assert torch.equal(seen["qd"], expect_demo) and torch.equal(seen["qp"], expect_pi)
    assert all(m.precision == "bf16" for m in agent.critic.modules() if isinstance(m, MLP))  # restored


def test_run_in_switches_precision_within_the_block_only():
    torch.manual_seed(0)
    fp32, bf16 = QNetwork(25, 3, 4, 1.0, 64, 2), QNetwork(25, 3, 4, 1.0, 64, 2, precision="bf16")
    bf16.load_state_dict(fp32.state_dict())
    x = [torch.randn(256, n) for n in (25, 3, 4)]
    with torch.no_grad():
        with run_in(bf16, "fp32"):
            assert torch.equal(bf16(*x), fp32(*x))
        assert not torch.equal(bf16(*x), fp32(*x))
        with run_in(bf16, None):
            assert not torch.equal(bf16(*x), fp32(*x))
    with pytest.raises(ValueError, match="precision='fp16' is not one of fp32, bf16"):
        with run_in(bf16, "fp16"):
            pass


def test_actor_step_skips_the_critic_gradients_with_the_same_numbers(monkeypatch):
    """The actor's backward stops at the actor's parameters (it skips the critic's weight gradients, a
    speed-up); the weights must be exactly those a full backward gives."""
    rng = np.random.default_rng(0)
    buf = EpisodeBuffer(4, 3, 3, 3, 2)
    buf.add(rng.normal(size=(4, 4, 3)), rng.normal(size=(4, 4, 3)), rng.normal(size=(4, 3, 3)),
            rng.uniform(-1, 1, (4, 3, 2)), np.zeros(4))  # fmt: skip
    batches = [sample_her(buf, 32, rng, POS.reward) for _ in range(3)]
    demo = np.arange(32) < 16

    def trained():
        agent = _agent(bc_loss=True)
        for tr in batches:
            agent.update(tr, tr.r, demo)
        return agent

    fast = trained()
    full_backward = torch.Tensor.backward
    monkeypatch.setattr(torch.Tensor, "backward", lambda t, *a, inputs=None, **k: full_backward(t, *a, **k))
    full = trained()
    for net in ("actor", "critic", "actor_target", "critic_target"):
        for name, value in getattr(fast, net).state_dict().items():
            assert torch.equal(value, getattr(full, net).state_dict()[name]), f"{net}.{name}"
    # the critic's gradients left over are its own loss's alone in the fast path, not the actor pass's too
    pairs = zip(fast.critic.parameters(), full.critic.parameters(), strict=True)
    assert not all(torch.equal(a.grad, b.grad) for a, b in pairs)


def test_bf16_networks_keep_the_fp32_layout_and_outputs():
    torch.manual_seed(0)
    fp32 = QNetwork(25, 3, 4, 1.0, 256, 4)
    bf16 = QNetwork(25, 3, 4, 1.0, 256, 4, precision="bf16")
    assert fp32.state_dict().keys() == bf16.state_dict().keys()  # checkpoints load either way
    bf16.load_state_dict(fp32.state_dict())
    x = [torch.randn(512, n) for n in (25, 3, 4)]
    with torch.no_grad():
        q32, q16 = fp32(*x), bf16(*x)
    assert q16.dtype == torch.float32 and all(p.dtype == torch.float32 for p in bf16.parameters())
    assert not torch.equal(q16, q32)  # the hidden layers really ran in bf16
    torch.testing.assert_close(q16, q32, rtol=0.0, atol=0.02 * float(q32.abs().max()))
    bf16(*x).sum().backward()
    assert all(p.grad is not None and p.grad.dtype == torch.float32 for p in bf16.parameters())
    with pytest.raises(ValueError, match="precision='fp16' is not one of fp32, bf16"):
        MLP(3, 1, precision="fp16")


def test_gail_reward_mixes():
    r, d = np.array([-1.0, 0.0]), np.array([0.2, 1.0])
    np.testing.assert_allclose(gail_reward(r, d, 0.5, "paper"), [-0.4, 0.5])
    np.testing.assert_allclose(gail_reward(r, d, 0.5, "add"), [-0.9, 0.5])
    with pytest.raises(ValueError):
        gail_reward(r, d, 0.5, "mul")


# -- envs: goal family from the env -------------------------------------------------------------------
class _BareGoalEnv(gym.Env):
    def __init__(self, goal_dim, **attrs):
        box = lambda n: gym.spaces.Box(-1, 1, (n,))  # noqa: E731
        self.observation_space = gym.spaces.Dict(
            {"observation": box(5), "achieved_goal": box(goal_dim), "desired_goal": box(goal_dim)}
        )
        self.action_space = box(2)
        for k, v in attrs.items():
            setattr(self, k, v)


def test_goal_family_from_env_not_from_id():
    spec = goal_spec_from_env(_BareGoalEnv(7))
    assert spec.kind == "rotation" and spec.threshold == 0.1 and spec.ignore_position
    spec = goal_spec_from_env(_BareGoalEnv(7, rotation_threshold=0.2, target_position="random"))
    assert spec.threshold == 0.2 and not spec.ignore_position
    assert goal_spec_from_env(_BareGoalEnv(3, distance_threshold=0.07)) == GoalSpec("position", 0.07)
    with pytest.raises(ValueError, match="goal family"):
        goal_spec_from_env(_BareGoalEnv(5))


def test_toy_envs_info_and_batched_reward():
    for env_id, kind, goal_dim in (("PointReach-v0", "position", 3), ("ToyRotate-v0", "rotation", 7)):
        env = make_env(env_id)
        info = env_info(env, env_id)
        assert (info.family.kind, info.goal_dim, info.horizon, info.max_u) == (kind, goal_dim, 20, 1.0)
        obs, _ = env.reset(seed=0)
        ag = np.repeat(obs["achieved_goal"][None], 4, axis=0)
        np.testing.assert_array_equal(info.family.reward(ag, ag), np.zeros(4))
        env.close()
    with pytest.raises(ValueError, match="unknown env id"):
        make_env("NoSuchEnv-v0")
    with pytest.raises(ValueError, match="gymrobotics"):
        import importlib.util

        if importlib.util.find_spec("gymnasium_robotics") is not None:
            pytest.skip("gymnasium-robotics is installed")
        make_env("FetchPush-v4")


def test_expert_share_of_the_policy_batch():
    from learner.schedules import expert_fraction

    # blend: 0.5 at first whatever the buffers hold, uniform over R_B u R_E once annealed, linear between
    assert expert_fraction(0.5, 0.5, "blend", 200, 40) == 0.5
    assert expert_fraction(0.0, 0.5, "blend", 300, 700) == 0.3
    assert np.isclose(expert_fraction(0.25, 0.5, "blend", 300, 700), 0.25 + 0.5 * 0.3)
    assert expert_fraction(0.1, 0.5, "union", 300, 700) == 0.3
    assert expert_fraction(0.1, 0.5, "none", 300, 700) == 0.1
    assert expert_fraction(0.5, 0.5, "blend", 0, 700) == 0.0  # no R_E: nothing from it


def test_compare_grid_spans_what_every_seed_covers():
    # seed 0 logged every 100k to 1.4M, seed 1 every 20k to 1M (the FetchPush comparison's mix)
    a = np.arange(1, 15) * 100_000.0
    b = np.arange(1, 51) * 20_000.0
    groups = {("E", "ddpg-her"): [(0, a, a / 2e6, 1.0), (1, b, b / 1e6, 1.0)]}
    (t,) = summarize(groups)
    assert t["grid"][0] == 100_000 and t["grid"][-1] == 1_000_000 and t["env_steps"] == 1_000_000
    assert 520_000 in t["grid"]  # seed 1's finer points are kept
    i = list(t["grid"]).index(500_000)
    assert t["mean"][i] == pytest.approx((0.25 + 0.5) / 2)
    assert t["final_mean"] == pytest.approx((0.5 + 1.0) / 2)  # seed 0 read at 1M, not at its own 1.4M end


def test_compare_draws_the_demos_level_and_reads_the_curve_at_75_percent(tmp_path):
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    demos = root / "recordings" / "teleop-z-200"
    assert demo_level(demos) == 0.52  # 104 of the 200 demos end on a success step
    run = root / "docs" / "results" / "runs" / "learnability" / "ShadowHandBlockRotateZ-v0" / "ddpg-her-s0"
    (t,), plot = compare_runs([run], tmp_path, demos=demos)
    rows = read_metrics(run)
    steps, success = (np.array([float(r[k]) for r in rows]) for k in ("env_steps", "success_rate"))
    assert t["at_75%"] == pytest.approx(np.interp(1_125_000, steps, success))  # 75% of its 1.5M
    assert plot.exists() and "at_75%" in (tmp_path / "summary.csv").read_text().splitlines()[0]


def test_compare_smooths_each_run_over_its_last_k_evaluations(tmp_path):
    """--smooth K: each run's curve is the mean of its last K evaluations (fewer at the start), then the
    seeds are averaged; K = 1 is the curve as logged."""
    from pathlib import Path

    from learner.compare import running_mean
    from sagail.cli import main

    y = np.array([0.0, 0.6, 0.3, 0.9, 0.0])
    assert np.allclose(running_mean(y, 3), [0.0, 0.3, 0.3, 0.6, 0.4]) and running_mean(y, 1) is y
    root = Path(__file__).resolve().parents[1]
    run = root / "docs" / "results" / "runs" / "learnability" / "ShadowHandBlockRotateZ-v0" / "ddpg-her-s0"
    (raw,), _ = compare_runs([run], tmp_path / "raw")
    (smooth,), _ = compare_runs([run], tmp_path / "smooth", smooth=10)
    success = np.array([float(r["success_rate"]) for r in read_metrics(run)])
    assert np.allclose(raw["mean"], success) and np.allclose(smooth["mean"], running_mean(success, 10))
    assert smooth["final_mean"] == pytest.approx(success[-10:].mean())
    assert main(["compare", str(run), "--smooth", "0", "--out", str(tmp_path / "x")]) == 2


def test_compare_lines_split_by_settings_that_change_learning():
    runs = [
        TrainConfig(algo="goal-sagail", seed=0, out="a", torch_threads=2),
        TrainConfig(algo="goal-sagail", seed=1, out="b", epochs=14),
        TrainConfig(algo="goal-sagail", seed=0, trivial_return=-2.0),
        TrainConfig(algo="ddpg-her", seed=0, n_cycles=50),
        TrainConfig(algo="ddpg-her", seed=1, n_cycles=10, anneal_epochs=65),  # logs more often: same learner
        TrainConfig(algo="ddpg-her", seed=2, expert_cap=10_000, delta_start=1.0),  # demo settings it never reads
        TrainConfig(algo="goal-gail", seed=0, n_cycles=50),
        TrainConfig(algo="goal-gail", seed=1, n_cycles=10),  # its annealing is read per epoch: another schedule
    ]
    assert variant_labels(runs) == [
        "goal-sagail (trivial_return=None)", "goal-sagail (trivial_return=None)", "goal-sagail (trivial_return=-2.0)",
        "ddpg-her", "ddpg-her", "ddpg-her", "goal-gail (n_cycles=50)", "goal-gail (n_cycles=10)",
    ]  # fmt: skip
    assert DEMO_ONLY <= set(TrainConfig().to_dict())  # a renamed field would silently split lines again
    mixed = [TrainConfig(algo="ddpg-her", seed=s, precision=p) for s, p in ((0, "fp32"), (1, "fp32"), (0, "bf16"))]
    assert variant_labels(mixed) == ["ddpg-her (precision=fp32)"] * 2 + ["ddpg-her (precision=bf16)"]


def test_steps_label_keeps_plot_ticks_short():
    from learner.plots import steps_label

    assert [steps_label(x) for x in (0, 500, 20_000, 200_000, 1_000_000, 1_200_000)] == [
        "0", "500", "20k", "200k", "1M", "1.2M"
    ]  # fmt: skip


def test_compare_refuses_one_seed_of_a_line_given_twice(tmp_path):
    """A shipped record and its live run folder are the same seed: counted as two, they would halve the spread."""
    import shutil
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    run = root / "docs" / "results" / "runs" / "learnability" / "ShadowHandBlockRotateZ-v0" / "ddpg-her-s0"
    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    with pytest.raises(ValueError, match="are both ddpg-her seed 0 on ShadowHandBlockRotateZ-v0"):
        compare_runs([run, copy], tmp_path / "out")
