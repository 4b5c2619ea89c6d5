"""Actor, critic and discriminator MLPs.

The paper uses 4 hidden layers of 256 units for all three; the authors' code used 3 x 256 (both via
`hidden`/`layers`). Inputs are already normalised observations and goals; actions enter scaled to
[-1, 1] by max_u, so the same nets work for any action bound.

`precision="bf16"` runs the hidden layers under bfloat16 autocast (mixed precision: weights, gradients,
optimiser state and the output layer stay float32). On a CPU with AMX that makes the 5,120-row updates
several times faster (benchmarks/precision.py); it changes the numbers a run produces, so it is a learning
setting, never mixed within a comparison. The module layout (and so the state_dict) is the same either way.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import nn

from learner.config import PRECISIONS, check_choice


def check_precision(precision: str) -> None:
    check_choice("precision", precision, PRECISIONS)


class MLP(nn.Sequential):
    """Linear-ReLU stack; with precision "bf16" all but the output layer run under bf16 autocast."""

    def __init__(self, n_in: int, n_out: int, hidden: int = 256, layers: int = 4, precision: str = "fp32"):
        check_precision(precision)
        mods: list[nn.Module] = []
        d = n_in
        for _ in range(layers):
            mods += [nn.Linear(d, hidden), nn.ReLU(inplace=True)]  # in place: the same numbers, one copy fewer
            d = hidden
        mods.append(nn.Linear(d, n_out))
        super().__init__(*mods)
        self.precision = precision

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.precision == "fp32":
            return super().forward(x)
        *body, head = self
        with torch.autocast(x.device.type, dtype=torch.bfloat16):
            for module in body:
                x = module(x)
        return head(x.float())


@contextlib.contextmanager
def run_in(module: nn.Module, precision: str | None) -> Iterator[nn.Module]:
    """Within the block every MLP inside `module` computes in `precision` (None: as built), same weights.

    For a decision that bf16 rounding would otherwise make (DDPGfD's Q-filter: results 2.5)."""
    mlps = [m for m in module.modules() if isinstance(m, MLP)]
    built = [m.precision for m in mlps]
    if precision is not None:
        check_precision(precision)
    try:
        for m in mlps:
            m.precision = precision or m.precision
        yield module
    finally:
        for m, p in zip(mlps, built, strict=True):
            m.precision = p


class Actor(nn.Module):
    """pi(s, g) = max_u * tanh(MLP([s, g]))."""

    def __init__(self, obs_dim: int, goal_dim: int, act_dim: int, max_u: float, hidden=256, layers=4,
                 precision: str = "fp32"):  # fmt: skip
        super().__init__()
        self.max_u = max_u
        self.net = MLP(obs_dim + goal_dim, act_dim, hidden, layers, precision)

    def forward(self, o: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.max_u * torch.tanh(self.net(torch.cat([o, g], dim=-1)))


class QNetwork(nn.Module):
    """Q(s, g, a) for the critic; the discriminator uses the same shape, returning a logit."""

    def __init__(self, obs_dim: int, goal_dim: int, act_dim: int, max_u: float, hidden=256, layers=4,
                 precision: str = "fp32"):  # fmt: skip
        super().__init__()
        self.max_u = max_u
        self.net = MLP(obs_dim + goal_dim + act_dim, 1, hidden, layers, precision)

    def forward(self, o: torch.Tensor, g: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([o, g, u / self.max_u], dim=-1)).squeeze(-1)
