"""Goal-conditioned GAIL discriminator D(s, g, a) (Goal-GAIL; Goal-SAGAIL's section on the discriminator).

Sign convention, stated once: here D(s, g, a) = sigmoid(logit) is the probability that a transition is
the EXPERT's. The paper writes the GAIL objective L = E_agent[log D~] + E_expert[log(1 - D~)] with D~ the
probability of "agent" (Ho & Ermon's convention, maximised by the discriminator); with D = 1 - D~ that is
the binary cross-entropy below, minimised, expert label 1 and agent label 0. The policy's reward term is
then D itself (high for expert-like transitions), as in Goal-GAIL and the authors' code:
    paper:          r = (1 - delta) r_env + delta D(s, g, a)
    authors' code:  r = r_env + delta D(s, g, a)
Expert and agent batches are both HER-relabelled, so D judges (state, action) pairs for any goal that the
trajectory did reach, not only the one it was given.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from learner.her import Transitions
from learner.networks import QNetwork


def gail_reward(r_env: np.ndarray, d: np.ndarray, delta: float, mix: str) -> np.ndarray:
    """Mixed reward: mix='paper' -> (1 - delta) r_env + delta D; mix='add' -> r_env + delta D."""
    if mix == "paper":
        return (1.0 - delta) * r_env + delta * d
    if mix == "add":
        return r_env + delta * d
    raise ValueError(f"unknown gail reward mix {mix!r}; available: paper, add")


class Discriminator:
    def __init__(self, obs_dim: int, goal_dim: int, act_dim: int, max_u: float, hidden=256, layers=4,
                 lr: float = 1e-3, device: str = "cpu", precision: str = "fp32"):  # fmt: skip
        self.device = torch.device(device)
        self.net = QNetwork(obs_dim, goal_dim, act_dim, max_u, hidden, layers, precision).to(self.device)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=lr)

    def _inputs(self, batch: Transitions, o_norm, g_norm):
        dev = self.device
        return (o_norm.torch_normalize(batch.o, dev), g_norm.torch_normalize(batch.g, dev),
                torch.as_tensor(batch.u, dtype=torch.float32, device=dev))  # fmt: skip

    def update(self, expert: Transitions, agent: Transitions, o_norm, g_norm) -> dict:
        xe, xa = self._inputs(expert, o_norm, g_norm), self._inputs(agent, o_norm, g_norm)
        le, la = self.net(*xe), self.net(*xa)
        # BCE form of the paper's L: -E_expert[log D] - E_agent[log(1 - D)], D = P(expert)
        loss = F.binary_cross_entropy_with_logits(le, torch.ones_like(le)) + F.binary_cross_entropy_with_logits(
            la, torch.zeros_like(la)
        )
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        with torch.no_grad():
            return {
                "disc/loss": float(loss),
                "disc/expert_acc": float((le > 0).float().mean()),
                "disc/agent_acc": float((la < 0).float().mean()),
            }

    @torch.no_grad()
    def prob_expert(self, batch: Transitions, o_norm, g_norm) -> np.ndarray:
        return torch.sigmoid(self.net(*self._inputs(batch, o_norm, g_norm))).cpu().numpy()

    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])
