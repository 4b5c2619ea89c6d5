"""DDPG for goal-conditioned policies, with the optional DDPGfD behaviour-cloning loss.

Critic: y = r + gamma * Q'(s', g, pi'(s', g)), clipped to [q_lo, q_hi] (for the sparse -1/0 reward
[-1/(1-gamma), 0]: no return outside it is possible, and clipping stops the early over-estimation),
loss (Q(s, g, a) - y)^2. Actor: -Q(s, g, pi(s, g)) + action_l2 * (pi / max_u)^2. With demos (Nair et
al.'s DDPGfD, in OpenAI's weighting): actor loss = prm_w * that + aux_w * sum over demo samples where the
Q-filter passes of ||pi(s, g) - a_demo||^2; the Q-filter keeps a demo action only where the critic
rates it above the policy's own, Q(s, g, a_demo) > Q(s, g, pi(s, g)), so bad demos stop pulling.
`q_filter_precision="fp32"` makes that comparison in fp32 in a bf16 run: the two Q values mostly differ by
less than bf16's rounding, so a bf16 filter passes about twice fp32's share of demos (results 2.5).
Target nets are Polyak averaged, theta' <- polyak theta' + (1 - polyak) theta.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, fields

import numpy as np
import torch

from learner.config import TrainConfig
from learner.her import Transitions
from learner.networks import Actor, QNetwork, run_in
from learner.normalizer import Normalizer

_RUN = TrainConfig()  # the settings DDPG shares with a run take the run's defaults, stated once there


@dataclass
class DDPGParams:
    gamma: float = _RUN.gamma
    polyak: float = _RUN.polyak
    lr_actor: float = _RUN.lr_actor
    lr_critic: float = _RUN.lr_critic
    action_l2: float = _RUN.action_l2
    hidden: int = _RUN.hidden
    layers: int = _RUN.layers
    precision: str = _RUN.precision  # "bf16": hidden layers under bf16 autocast (networks.MLP)
    q_lo: float = -1.0 / (1.0 - _RUN.gamma)
    q_hi: float = 0.0
    bc_loss: bool = False
    prm_loss_weight: float = _RUN.prm_loss_weight
    aux_loss_weight: float = _RUN.aux_loss_weight
    q_filter_precision: str | None = _RUN.q_filter_precision  # None: as the nets; "fp32": the filter's Q in fp32
    clip_obs: float = _RUN.clip_obs
    norm_clip: float = _RUN.norm_clip
    norm_eps: float = 1e-2

    @classmethod
    def from_config(cls, cfg: TrainConfig, q_hi: float = 0.0, bc_loss: bool = False) -> DDPGParams:
        """A run's DDPG settings: every field the config has, by name; the critic's lower clip from its
        gamma (the sparse -1/0 reward's lowest return); `q_hi` and `bc_loss` depend on the algorithm."""
        shared = {f.name: getattr(cfg, f.name) for f in fields(cls) if hasattr(cfg, f.name)}
        return cls(**shared, q_lo=-1.0 / (1.0 - cfg.gamma), q_hi=q_hi, bc_loss=bc_loss)


def td_target(r: torch.Tensor, q_next: torch.Tensor, gamma: float, lo: float, hi: float) -> torch.Tensor:
    """y = clip(r + gamma Q'(s', g, pi'(s', g)), lo, hi)."""
    return torch.clamp(r + gamma * q_next, lo, hi)


def q_filter_mask(q_demo: torch.Tensor, q_pi: torch.Tensor, is_demo: torch.Tensor) -> torch.Tensor:
    """True where a sample is a demo AND the critic prefers the demo's action to the policy's."""
    return is_demo & (q_demo > q_pi)


def bc_loss(pi: torch.Tensor, a_demo: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum of squared action errors over the filtered demo samples (Nair et al., eq. 6 with Q-filter)."""
    return (torch.square(pi - a_demo).sum(dim=-1) * mask.to(pi.dtype)).sum()


class DDPG:
    def __init__(self, obs_dim: int, goal_dim: int, act_dim: int, max_u: float, params: DDPGParams,
                 device: str = "cpu"):  # fmt: skip
        self.p, self.device, self.max_u, self.act_dim = params, torch.device(device), max_u, act_dim
        self.o_norm = Normalizer(obs_dim, params.norm_eps, params.norm_clip, params.clip_obs)
        self.g_norm = Normalizer(goal_dim, params.norm_eps, params.norm_clip, params.clip_obs)
        net = (params.hidden, params.layers, params.precision)
        self.actor = Actor(obs_dim, goal_dim, act_dim, max_u, *net).to(self.device)
        self.critic = QNetwork(obs_dim, goal_dim, act_dim, max_u, *net).to(self.device)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=params.lr_actor)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=params.lr_critic)

    # -- acting -------------------------------------------------------------------------------------
    def norm_og(self, o, g) -> tuple[torch.Tensor, torch.Tensor]:
        return self.o_norm.torch_normalize(o, self.device), self.g_norm.torch_normalize(g, self.device)

    @torch.no_grad()
    def act(self, o, g, rng: np.random.Generator | None = None, noise_eps: float = 0.0,
            random_eps: float = 0.0) -> np.ndarray:  # fmt: skip
        """Batched actions. Exploration (HER code): Gaussian noise noise_eps * max_u, then with
        probability random_eps a uniformly random action instead. All noise is drawn every call,
        so the RNG stream does not depend on the settings' values."""
        on, gn = self.norm_og(o, g)
        u = self.actor(on, gn).cpu().numpy().astype(np.float64)
        if rng is not None:
            n = u.shape[0]
            u = np.clip(u + noise_eps * self.max_u * rng.standard_normal(u.shape), -self.max_u, self.max_u)
            random_u = rng.uniform(-self.max_u, self.max_u, u.shape)
            take = rng.random((n, 1)) < random_eps
            u = np.where(take, random_u, u)
        return u

    # -- learning -----------------------------------------------------------------------------------
    def update(self, batch: Transitions, reward: np.ndarray, is_demo: np.ndarray | None = None) -> dict:
        """One critic + actor step on a HER batch. `reward` is the reward to learn from (env reward,
        or the GAIL-mixed one); `is_demo` marks expert samples for the BC loss."""
        dev = self.device
        o, g = self.norm_og(batch.o, batch.g)
        o2 = self.o_norm.torch_normalize(batch.o2, dev)  # the goal is the same: normalised once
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
        # Only the actor's gradients: the pass through the critic then skips its weight-gradient GEMMs
        # (the same numbers, less time an update: benchmarks/ddpg_update.py).
        actor_loss.backward(inputs=list(self.actor.parameters()))
        self.actor_opt.step()
        stats["train/actor_loss"] = actor_loss.item()
        return stats

    @torch.no_grad()
    def update_targets(self) -> None:
        for net, target in ((self.actor, self.actor_target), (self.critic, self.critic_target)):
            for p, tp in zip(net.parameters(), target.parameters(), strict=True):
                tp.mul_(self.p.polyak).add_(p, alpha=1.0 - self.p.polyak)

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(), "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "o_norm": self.o_norm.state_dict(), "g_norm": self.g_norm.state_dict(),
        }  # fmt: skip

    def load_state_dict(self, state: dict) -> None:
        for name in ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(state[name])
        self.o_norm.load_state_dict(state["o_norm"])
        self.g_norm.load_state_dict(state["g_norm"])

    def policy_state_dict(self) -> dict:
        """What acting and evaluating need (no targets, no optimisers): a per-epoch snapshot is ~1/5 the size."""
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "o_norm": self.o_norm.state_dict(), "g_norm": self.g_norm.state_dict()}  # fmt: skip

    def load_policy_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.o_norm.load_state_dict(state["o_norm"])
        self.g_norm.load_state_dict(state["g_norm"])
