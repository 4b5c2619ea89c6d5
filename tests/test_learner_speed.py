"""The learner's speed changes leave its numbers as they were: the update against the code it
replaced, thread counts, env workers chosen automatically, and the per-phase thread chooser."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from learner.config import TrainConfig, make_config, parse_override
from learner.cores import PhaseThreads, resolve_device, resolve_env_workers, usable_cores
from learner.ddpg import DDPG, DDPGParams, bc_loss, q_filter_mask, td_target
from learner.discriminator import Discriminator
from learner.networks import run_in
from learner.runs import TIME_COLUMNS
from learner.trainer import train

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from flops import disc_update_gemms, flops, policy_update_gemms  # noqa: E402

ENV = "PointReach-v0"


def _batch(rng, n, obs=25, goal=3, act=4):
    from learner.her import Transitions

    o, o2, g, ag = (rng.standard_normal((n, d)) for d in (obs, obs, goal, goal))
    return Transitions(o=o, o2=o2, ag=ag, ag2=ag, g=g, u=rng.uniform(-1, 1, (n, act)),
                       r=-(rng.random(n) < 0.8).astype(np.float32))  # fmt: skip


def _reference_update(self: DDPG, batch, reward, is_demo=None) -> dict:
    """DDPG.update as it was before the in-place ReLUs and the once-normalised goal, line for line: the numbers
    to keep."""
    dev = self.device
    o, g = self.norm_og(batch.o, batch.g)
    o2, _ = self.norm_og(batch.o2, batch.g)
    u = torch.as_tensor(batch.u, dtype=torch.float32, device=dev)
    r = torch.as_tensor(reward, dtype=torch.float32, device=dev)
    with torch.no_grad():
        q_next = self.critic_target(o2, g, self.actor_target(o2, g))
        y = td_target(r, q_next, self.p.gamma, self.p.q_lo, self.p.q_hi)
    q = self.critic(o, g, u)
    critic_loss = torch.mean(torch.square(q - y))
    self.critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    self.critic_opt.step()
    pi = self.actor(o, g)
    q_pi = self.critic(o, g, pi)
    rl_loss = -q_pi.mean() + self.p.action_l2 * torch.mean(torch.square(pi / self.max_u))
    stats = {"train/critic_loss": critic_loss.item(), "train/q_mean": q.detach().mean().item()}
    if self.p.bc_loss and is_demo is not None and is_demo.any():
        demo = torch.as_tensor(is_demo, device=dev)
        with torch.no_grad():
            own = self.p.q_filter_precision in (None, self.p.precision)
            with run_in(self.critic, self.p.q_filter_precision):
                q_pi_filter = q_pi.detach() if own else self.critic(o, g, pi.detach())
                mask = q_filter_mask(self.critic(o, g, u), q_pi_filter, demo)
        cloning = bc_loss(pi, u, mask)
        actor_loss = self.p.prm_loss_weight * rl_loss + self.p.aux_loss_weight * cloning
        stats["train/bc_loss"] = cloning.item()
        stats["train/q_filter_pass"] = float(mask.sum()) / max(1, int(demo.sum()))
    else:
        actor_loss = rl_loss
    self.actor_opt.zero_grad(set_to_none=True)
    actor_loss.backward(inputs=list(self.actor.parameters()))
    self.actor_opt.step()
    stats["train/actor_loss"] = actor_loss.item()
    return stats


def _not_in_place(agent: DDPG) -> None:
    """The ReLUs as they were (a new tensor each): in place is the only change to the networks."""
    for net in (agent.actor, agent.critic, agent.actor_target, agent.critic_target):
        for m in net.modules():
            if isinstance(m, torch.nn.ReLU):
                m.inplace = False


def _pair(bc: bool, precision: str = "fp32") -> tuple[DDPG, DDPG]:
    torch.manual_seed(0)
    params = DDPGParams(hidden=32, layers=3, bc_loss=bc, precision=precision)
    new, old = DDPG(25, 3, 4, 1.0, params), DDPG(25, 3, 4, 1.0, params)
    old.load_state_dict(new.state_dict())
    _not_in_place(old)
    return new, old


def _same_state(a: DDPG, b: DDPG) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    nets = ("actor", "critic", "actor_target", "critic_target")
    return all(torch.equal(x, y) for n in nets for x, y in zip(sa[n].values(), sb[n].values(), strict=True))


@pytest.mark.parametrize("bc,precision", [(False, "fp32"), (True, "fp32"), (True, "bf16")])
def test_update_gives_the_numbers_of_the_code_it_replaced(bc, precision):
    rng = np.random.default_rng(0)
    new, old = _pair(bc, precision)
    seen_o, seen_g = rng.standard_normal((100, 25)), rng.standard_normal((100, 3))
    for agent in (new, old):
        agent.o_norm.update(seen_o)
        agent.g_norm.update(seen_g)
    for step in range(4):
        batch, demo = _batch(rng, 64), rng.random(64) < 0.5
        assert new.update(batch, batch.r, demo) == _reference_update(old, batch, batch.r, demo), step
        new.update_targets()
        old.update_targets()
    assert _same_state(new, old)


def test_thread_count_does_not_change_the_numbers():
    """What lets learner.cores choose each phase's threads by the machine's load."""
    rng = np.random.default_rng(1)
    batch, demo = _batch(rng, 512), rng.random(512) < 0.5
    before = torch.get_num_threads()
    results = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            torch.manual_seed(0)
            agent = DDPG(25, 3, 4, 1.0, DDPGParams(hidden=64, layers=3, bc_loss=True))
            agent.o_norm.update(batch.o)
            agent.g_norm.update(batch.g)
            disc = Discriminator(25, 3, 4, 1.0, 64, 3)
            stats = [agent.update(batch, batch.r, demo) for _ in range(3)]
            stats += [disc.update(batch, batch, agent.o_norm, agent.g_norm) for _ in range(3)]
            results.append((agent, disc, stats))
    finally:
        torch.set_num_threads(before)
    (a1, d1, s1), (a2, d2, s2) = results
    assert s1 == s2 and _same_state(a1, a2)
    assert all(
        torch.equal(x, y) for x, y in zip(d1.net.state_dict().values(), d2.net.state_dict().values(), strict=True)
    )


def test_env_workers_auto_follows_the_cores_the_run_may_use(monkeypatch):
    assert resolve_env_workers(3, 8, "FetchPush-v4") == 3 and resolve_env_workers(0, 8, "FetchPush-v4") == 0
    assert resolve_env_workers("auto", 8, "FetchPush-v4", torch_threads=2) == 2
    assert resolve_env_workers("auto", 8, "FetchPush-v4", torch_threads=1) == 0  # one core: in process
    assert resolve_env_workers("auto", 2, "FetchPush-v4", torch_threads=16) == 2  # at most num_envs
    assert resolve_env_workers("auto", 8, ENV, torch_threads=2) == 0  # the toy envs step faster in process
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0, 1, 2}, raising=False)
    assert usable_cores() == 3 and usable_cores(1) == 1
    assert resolve_env_workers("auto", 8, "FetchPush-v4") == 3
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {5}, raising=False)
    assert resolve_env_workers("auto", 8, "FetchPush-v4") == 0


def test_env_workers_setting_parses_and_validates():
    assert TrainConfig().env_workers == "auto" and TrainConfig().phase_threads == "auto"
    assert parse_override("env_workers=auto") == ("env_workers", "auto")
    assert parse_override("env_workers=2") == ("env_workers", 2)
    TrainConfig.from_dict({"env_workers": 0}).validate()  # what existing run records' config.json hold
    for bad in (9, -1, "two", True):
        with pytest.raises(ValueError, match="env_workers=.* must be auto or 0 to num_envs"):
            TrainConfig(env_workers=bad).validate()
    with pytest.raises(ValueError, match="phase_threads"):
        TrainConfig(phase_threads="fast").validate()


def test_phase_threads_probes_then_keeps_the_faster_count():
    chooser = PhaseThreads(2, reprobe=3, probe_calls=2)
    plan = chooser.plan("policy", 6)
    assert plan == [1, 1, 2, 2, None, None]
    fake = {1: 0.01, 2: 0.001}  # 2 threads faster
    import time as _time

    for threads in plan:
        with chooser.call("policy", threads):
            _time.sleep(fake.get(threads or chooser.best.get("policy", 2), 0.0))
    assert chooser.best["policy"] == 2 and torch.get_num_threads() == 2
    assert chooser.plan("policy", 6) == [2] * 6 and chooser.plan("policy", 6) == [2] * 6  # until the reprobe
    assert chooser.plan("policy", 6)[:4] == [1, 1, 2, 2]
    assert chooser.plan("disc", 3) == [2, 2, 2]  # too short a block to probe in
    assert PhaseThreads(1).plan("policy", 6) == [1] * 6  # one core: nothing to choose
    assert PhaseThreads(2, adaptive=False).plan("policy", 6) == [2] * 6


def _metrics(out: Path) -> list[dict]:
    with open(out / "metrics.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(f)]


def test_a_seeded_run_is_the_same_whatever_the_threads_and_workers(tmp_path):
    """Adaptive phase threads and env workers: how the run uses the machine, never what it computes."""
    from learner.toy_env import scripted_expert  # noqa: F401  (registers the toy ids)

    before = torch.get_num_threads()
    rows = {}
    try:
        runs = {"fixed-1": dict(torch_threads=1, phase_threads="fixed", env_workers=0),
                "auto-2": dict(torch_threads=2, phase_threads="auto", env_workers="auto"),
                "workers-2": dict(torch_threads=2, phase_threads="auto", env_workers=2)}  # fmt: skip
        for name, extra in runs.items():
            cfg = make_config("smoke", env_id=ENV, algo="ddpg-her", seed=7, n_batches=8, out=str(tmp_path / name),
                              **extra)  # fmt: skip
            train(cfg)
            rows[name] = _metrics(tmp_path / name)
    finally:
        torch.set_num_threads(before)
    assert rows["fixed-1"] == rows["auto-2"] == rows["workers-2"]


def test_flop_model_counts_the_update_by_hand():
    # one layer each: actor 2 -> 1, critic 3 -> 1 (hidden 4), batch 1: every product is 2 m k n
    a = policy_update_gemms(1, 1, 1, hidden=4, layers=1, batch=1)
    # actor (2->4, 4->1) fwd 2 (8 + 4) = 24 FLOP; critic (3->4, 4->1) fwd 2 (12 + 4) = 32. Targets 24 + 32; critic
    # step 32 fwd + 32 weight + 8 input (none for the first layer); actor 24 + 24 + 8; critic on pi 32 + 32
    assert flops(a) == 56 + 72 + 56 + 64
    assert flops(policy_update_gemms(1, 1, 1, 4, 1, 1, gail=True)) == flops(a) + 32
    assert flops(disc_update_gemms(1, 1, 1, 4, 1, disc_batch=2)) == 2 * 72
    big = policy_update_gemms(25, 3, 4, 256, 3, 5120, gail=True)
    assert abs(flops(big) / 1e9 - 15.55) < 0.01  # the 15.6 GFLOP of a Goal-SAGAIL update at 3 x 256


def test_device_auto_is_cuda_where_there_is_one(monkeypatch):
    """The GPU path itself is untested here (no GPU): benchmarks/gpu_check.sh runs it on a lent machine."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == "cpu" and resolve_device("cpu") == "cpu"
    with pytest.raises(ValueError, match="device=cuda but torch sees no CUDA device"):
        resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == "cuda" and resolve_device("cuda") == "cuda" and resolve_device("cpu") == "cpu"
