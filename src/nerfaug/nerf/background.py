"""What the capture sees behind the object, so that the object's field need not explain it.

The support plane is known (z = 0 in the object frame): the background is a colour texture on that plane, plus,
for rays that leave the plane's texture, a texture on a sphere of radius `far_radius` around the object (walls
and clutter at about that distance, with their parallax). Both are cheap 2D lookups, trained on every pixel of
the capture (most of which never cross the ROI), so the object field is left to explain only the object: that is
what lets a capture without masks come out clean.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class PlaneBackground(nn.Module):
    """texture over [lo, hi] (xy, metres) of the plane z = 0, far texture on a sphere; colours in [0, 1]."""

    def __init__(self, lo: torch.Tensor, hi: torch.Tensor, resolution: int = 384, far_radius: float = 1.5,
                 far_size: tuple = (64, 128)):
        super().__init__()
        self.register_buffer("lo", torch.as_tensor(lo, dtype=torch.float32).clone())
        self.register_buffer("hi", torch.as_tensor(hi, dtype=torch.float32).clone())
        self.far_radius = float(far_radius)
        self.texture = nn.Parameter(torch.zeros(1, 3, resolution, resolution))
        self.far = nn.Parameter(torch.zeros(1, 3, *far_size))

    def _lookup(self, o: torch.Tensor, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """-> hit_plane [R], plane uv [R, 2], far uv [R, 2] (grid_sample coordinates in [-1, 1])."""
        dz = d[:, 2]
        down = dz < -1e-6
        t = torch.where(down, -o[:, 2] / torch.where(down, dz, -torch.ones_like(dz)), torch.zeros_like(dz))
        p = o[:, :2] + t[:, None] * d[:, :2]
        uv = 2 * (p - self.lo) / (self.hi - self.lo) - 1  # grid_sample: x indexes width (plane x), y height
        hit = down & (t > 0) & (uv.abs() <= 1).all(dim=-1)
        # Far: where the ray leaves a sphere of radius far_radius around the object's origin (cameras inside).
        # No gradient to the rays (the poses being refined): acos / atan2 have infinite slopes at the sphere's
        # poles, and a ray straight down the object's axis, which hits the plane and so sends the far lookup a
        # zero gradient, turned 0 * inf into NaN corrections (a blue plate's 45 s NeRF, forty-eighth stop).
        o, d = o.detach(), d.detach()
        b = (o * d).sum(-1)
        c = (o * o).sum(-1) - self.far_radius ** 2
        s = -b + torch.sqrt((b * b - c).clamp_min(0.0))
        q = o + s[:, None] * d
        q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        phi = torch.atan2(q[:, 1], q[:, 0]) / math.pi
        theta = 2 * torch.acos(q[:, 2].clamp(-1, 1)) / math.pi - 1
        return hit, uv, torch.stack([phi, theta], -1)

    def forward(self, o: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        """o, d [R, 3] (object frame, d unit) -> rgb [R, 3]."""
        hit, uv, uv_far = self._lookup(o, d)
        tex = F.grid_sample(self.texture, uv[None, None], mode="bilinear", padding_mode="border",
                            align_corners=False)[0, :, 0].T
        far = F.grid_sample(self.far, uv_far[None, None], mode="bilinear", padding_mode="border",
                            align_corners=False)[0, :, 0].T
        return torch.sigmoid(torch.where(hit[:, None], tex, far))

    @torch.no_grad()
    def init_from(self, o: torch.Tensor, d: torch.Tensor, rgb: torch.Tensor, iters: int = 3) -> None:
        """Start from a robust mean of the colours seen per texel (reweighted toward the majority, so that the
        views through the object do not tint the table behind it); holes are filled from coarser averages.
        The background is then right from the first step, before the object's field could absorb it."""
        hit, uv, uv_far = self._lookup(o, d)
        rgb = rgb.float()
        for param, sel, coords in ((self.texture, hit, uv), (self.far, ~hit, uv_far)):
            _, _, H, W = param.shape
            col = ((coords[sel, 0] + 1) / 2 * W).long().clamp(0, W - 1)
            row = ((coords[sel, 1] + 1) / 2 * H).long().clamp(0, H - 1)
            lin, c = row * W + col, rgb[sel]
            w = torch.ones(lin.shape[0], device=o.device)
            for it in range(iters):
                sums = torch.zeros(H * W, 3, device=o.device).index_add_(0, lin, c * w[:, None])
                cnt = torch.zeros(H * W, device=o.device).index_add_(0, lin, w)
                mean = _fill_holes(sums.T.reshape(1, 3, H, W), cnt.reshape(1, 1, H, W))
                if it < iters - 1:
                    err = ((c - mean.reshape(3, -1).T[lin]) ** 2).sum(-1)
                    w = torch.exp(-err / (2 * 0.05 ** 2))
            param.copy_(torch.logit(mean.clamp(0.02, 0.98)))


def _fill_holes(sums: torch.Tensor, cnt: torch.Tensor) -> torch.Tensor:
    """Mean colour per texel; empty texels take the mean of the finest coarser level that has data."""
    if cnt.shape[-1] <= 1 and cnt.shape[-2] <= 1:
        return sums / cnt.clamp_min(1e-6) if float(cnt.sum()) > 0 else torch.full_like(sums, 0.5)
    coarse = _fill_holes(F.avg_pool2d(sums, 2, ceil_mode=True), F.avg_pool2d(cnt, 2, ceil_mode=True))
    up = F.interpolate(coarse, scale_factor=2, mode="nearest")[..., : sums.shape[-2], : sums.shape[-1]]
    return torch.where(cnt > 0, sums / cnt.clamp_min(1e-6), up)
