"""Image metrics in torch: PSNR, SSIM (Wang et al. 2004, 11x11 gaussian window, sigma 1.5), mask IoU.

RGBA PSNR compares premultiplied colour, i.e. both images composited over black: `rgb * alpha` against the
ground truth's `rgb_gt * alpha_gt`, over the whole frame. That is the term `I_nerf * M_nerf` of eq. 4, so an
error in colour or in coverage both count.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def psnr(a: torch.Tensor, b: torch.Tensor, peak: float = 1.0) -> torch.Tensor:
    """PSNR in dB over all elements of a, b (same shape, values in [0, peak])."""
    mse = torch.mean((a.float() - b.float()) ** 2)
    return 10 * torch.log10(peak ** 2 / mse.clamp_min(1e-12))


def rgba_psnr(rgb: torch.Tensor, alpha: torch.Tensor, rgb_gt: torch.Tensor, alpha_gt: torch.Tensor) -> torch.Tensor:
    """rgb [..., H, W, 3] straight colour, alpha [..., H, W]; ground truth the same. Premultiplied comparison."""
    return psnr(rgb * alpha[..., None], rgb_gt * alpha_gt[..., None])


def _gaussian(size: int, sigma: float, dtype, device) -> torch.Tensor:
    x = torch.arange(size, dtype=dtype, device=device) - (size - 1) / 2
    g = torch.exp(-x ** 2 / (2 * sigma ** 2))
    return g / g.sum()


def ssim(a: torch.Tensor, b: torch.Tensor, window: int = 11, sigma: float = 1.5, peak: float = 1.0) -> torch.Tensor:
    """Mean SSIM of images a, b [H, W, 3] or [B, H, W, 3] in [0, peak]; 'valid' windows only (no padding)."""
    if a.shape != b.shape or a.dim() not in (3, 4) or a.shape[-1] != 3:
        raise ValueError(f"ssim: need two images [H, W, 3] or [B, H, W, 3] of one shape, got {tuple(a.shape)}, "
                         f"{tuple(b.shape)}")
    x = a.reshape(-1, *a.shape[-3:]).permute(0, 3, 1, 2).double()
    y = b.reshape(-1, *b.shape[-3:]).permute(0, 3, 1, 2).double()
    if min(x.shape[-2:]) < window:
        raise ValueError(f"ssim: images must be at least {window} pixels on each side, got {tuple(x.shape[-2:])}")
    g = _gaussian(window, sigma, x.dtype, x.device)
    kernel = (g[:, None] * g[None, :]).expand(3, 1, window, window)

    def blur(t):
        return F.conv2d(t, kernel, groups=3)

    c1, c2 = (0.01 * peak) ** 2, (0.03 * peak) ** 2
    mx, my = blur(x), blur(y)
    vx, vy, cxy = blur(x * x) - mx ** 2, blur(y * y) - my ** 2, blur(x * y) - mx * my
    s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx ** 2 + my ** 2 + c1) * (vx + vy + c2))
    return s.mean().float()


def mask_iou(alpha: torch.Tensor, alpha_gt: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
    """IoU of alpha > threshold against alpha_gt > threshold (1 when both are empty)."""
    p, g = alpha > threshold, alpha_gt > threshold
    union = (p | g).sum()
    return torch.where(union > 0, (p & g).sum() / union.clamp_min(1), torch.ones((), device=alpha.device))
