"""Per-camera conv encoder: small ResNet-ish stages with GroupNorm, optional FiLM, spatial softmax or avg pool."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


def _groups(c: int, max_groups: int = 8) -> int:
    return max(g for g in range(1, max_groups + 1) if c % g == 0)


def _norm(c: int) -> nn.GroupNorm:
    return nn.GroupNorm(_groups(c), c)


class FiLMResBlock(nn.Module):
    """conv-GN-ReLU-conv-GN, FiLM (h * (1 + gamma) + beta) on the second norm, residual, ReLU."""

    def __init__(self, c: int, film_dim: int) -> None:
        super().__init__()
        self.conv1, self.norm1 = nn.Conv2d(c, c, 3, padding=1, bias=False), _norm(c)
        self.conv2, self.norm2 = nn.Conv2d(c, c, 3, padding=1, bias=False), _norm(c)
        self.film = nn.Linear(film_dim, 2 * c) if film_dim > 0 else None
        if self.film is not None:  # start as the identity modulation
            nn.init.zeros_(self.film.weight)
            nn.init.zeros_(self.film.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor | None) -> torch.Tensor:
        h = F.relu(self.norm1(self.conv1(x)))
        h = self.norm2(self.conv2(h))
        if self.film is not None:
            if cond is None:
                raise ValueError("FiLMResBlock: this encoder is task-conditioned; pass the task embedding")
            gamma, beta = self.film(cond)[:, :, None, None].chunk(2, dim=1)
            h = h * (1 + gamma) + beta
        return F.relu(h + x)


class SpatialSoftmax(nn.Module):
    """[M, C, H, W] -> [M, 2K]: expected (x, y) in [-1, 1] of K learned keypoint heat maps (Levine et al.)."""

    def __init__(self, c: int, keypoints: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(c, keypoints, 1)
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        M, _, H, W = x.shape
        # fp32 under bf16 autocast: the expectations are sub-cell positions, bf16 would round them to ~1/128
        logits = self.proj(x).float().flatten(2) / self.log_temperature.exp()  # [M, K, H*W]
        p = logits.softmax(dim=-1)
        ys = torch.linspace(-1, 1, H, device=x.device, dtype=p.dtype)
        xs = torch.linspace(-1, 1, W, device=x.device, dtype=p.dtype)
        gy, gx = torch.meshgrid(ys, xs, indexing="ij")
        ex = (p * gx.reshape(1, 1, -1)).sum(-1)
        ey = (p * gy.reshape(1, 1, -1)).sum(-1)
        return torch.cat([ex, ey], dim=-1)


class ConvEncoder(nn.Module):
    """img [M, 3, S, S] float in [0, 1] (+ cond [M, film_dim]) -> feature [M, d_out].

    Each stage: stride-2 conv-GN-ReLU then one FiLM residual block, so S shrinks by 2**len(channels).
    """

    def __init__(self, channels: tuple[int, ...], pool: str, keypoints: int, d_out: int, film_dim: int) -> None:
        super().__init__()
        self.downs = nn.ModuleList()
        self.blocks = nn.ModuleList()
        c_in = 3
        for c in channels:
            self.downs.append(nn.Sequential(nn.Conv2d(c_in, c, 3, stride=2, padding=1, bias=False), _norm(c), nn.ReLU()))
            self.blocks.append(FiLMResBlock(c, film_dim))
            c_in = c
        if pool == "spatial_softmax":
            self.pool: nn.Module = SpatialSoftmax(c_in, keypoints)
            pooled = 2 * keypoints
        else:
            self.pool = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten())
            pooled = c_in
        self.out = nn.Sequential(nn.Linear(pooled, d_out), nn.LayerNorm(d_out))

    def forward(self, img: torch.Tensor, cond: torch.Tensor | None = None) -> torch.Tensor:
        x = img - 0.5
        for down, block in zip(self.downs, self.blocks):
            x = block(down(x), cond)
        return self.out(self.pool(x))
