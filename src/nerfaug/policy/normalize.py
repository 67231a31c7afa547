"""Action normalisation from dataset statistics (saved with the checkpoint, JSON-serialisable)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

MIN_STD = 1e-6
"""A dimension whose standard deviation is below this (e.g. a constant gripper command) is only centred."""


@dataclass
class ActionNormalizer:
    """`normalize(a) = (a - mean) / std` per action dimension; `unnormalize` is its exact inverse."""

    mean: np.ndarray  # [A] float64
    std: np.ndarray  # [A] float64, > 0

    def __post_init__(self) -> None:
        self.mean = np.asarray(self.mean, dtype=np.float64).reshape(-1)
        self.std = np.asarray(self.std, dtype=np.float64).reshape(-1)
        if self.mean.shape != self.std.shape:
            raise ValueError(f"ActionNormalizer: mean {self.mean.shape} and std {self.std.shape} differ in shape")
        if not (np.isfinite(self.mean).all() and np.isfinite(self.std).all() and (self.std > 0).all()):
            raise ValueError(f"ActionNormalizer: need finite mean and std > 0, got mean={self.mean}, std={self.std}")

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])

    @staticmethod
    def fit(actions: np.ndarray) -> "ActionNormalizer":
        """actions: [N, A] -> statistics over N (std below MIN_STD is replaced by 1)."""
        a = np.asarray(actions, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] < 1:
            raise ValueError(f"ActionNormalizer.fit: expected actions [N, A] with N >= 1, got shape {a.shape}")
        std = a.std(axis=0)
        return ActionNormalizer(a.mean(axis=0), np.where(std < MIN_STD, 1.0, std))

    def _check(self, a: torch.Tensor | np.ndarray) -> None:
        if a.shape[-1] != self.dim:
            raise ValueError(f"ActionNormalizer: actions have {a.shape[-1]} dims, the statistics have {self.dim}")

    def normalize(self, a: torch.Tensor) -> torch.Tensor:
        """a: [..., A] tensor -> same shape, normalised (computed in a's dtype on a's device)."""
        self._check(a)
        mean, std = (torch.as_tensor(x, dtype=a.dtype, device=a.device) for x in (self.mean, self.std))
        return (a - mean) / std

    def unnormalize(self, z: torch.Tensor) -> torch.Tensor:
        """z: [..., A] normalised -> actions in dataset units."""
        self._check(z)
        mean, std = (torch.as_tensor(x, dtype=z.dtype, device=z.device) for x in (self.mean, self.std))
        return z * std + mean

    def to_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @staticmethod
    def from_dict(d: dict) -> "ActionNormalizer":
        return ActionNormalizer(np.asarray(d["mean"]), np.asarray(d["std"]))
