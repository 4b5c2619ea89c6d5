"""Running mean/std normaliser for observations and goals (as in the HER reference code).

Inputs are first clipped to +-clip_obs (200), statistics are running sums over everything seen, the std
has a floor `eps` so constant features do not blow up, and the output is clipped to +-clip_range (5 std)
so one outlier cannot saturate the networks.
"""

from __future__ import annotations

import numpy as np
import torch


class Normalizer:
    def __init__(self, size: int, eps: float = 1e-2, clip_range: float = 5.0, clip_obs: float = 200.0):
        self.size, self.eps, self.clip_range, self.clip_obs = size, eps, clip_range, clip_obs
        self.sum = np.zeros(size, np.float64)
        self.sumsq = np.zeros(size, np.float64)
        self.count = 0
        self.mean = np.zeros(size, np.float64)
        self.std = np.ones(size, np.float64)

    def update(self, x) -> None:
        x = np.clip(np.asarray(x, np.float64).reshape(-1, self.size), -self.clip_obs, self.clip_obs)
        self.sum += x.sum(axis=0)
        self.sumsq += np.square(x).sum(axis=0)
        self.count += x.shape[0]
        self.mean = self.sum / self.count
        var = self.sumsq / self.count - np.square(self.mean)
        self.std = np.sqrt(np.maximum(self.eps**2, var))

    def normalize(self, x) -> np.ndarray:
        x = np.clip(np.asarray(x, np.float64), -self.clip_obs, self.clip_obs)
        return np.clip((x - self.mean) / self.std, -self.clip_range, self.clip_range)

    def torch_normalize(self, x: np.ndarray, device="cpu") -> torch.Tensor:
        return torch.as_tensor(self.normalize(x), dtype=torch.float32, device=device)

    def state_dict(self) -> dict:
        return {"sum": self.sum.copy(), "sumsq": self.sumsq.copy(), "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        self.sum = np.asarray(state["sum"], np.float64).copy()
        self.sumsq = np.asarray(state["sumsq"], np.float64).copy()
        self.count = int(state["count"])
        if self.count:
            self.mean = self.sum / self.count
            self.std = np.sqrt(np.maximum(self.eps**2, self.sumsq / self.count - np.square(self.mean)))
