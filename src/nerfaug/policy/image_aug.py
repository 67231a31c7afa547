"""Training-time image augmentation in pure torch (no torchvision): colour jitter and random shift.

Images are float in [0, 1], channels first `[..., 3, H, W]`; batch dims lead. The functions that apply an
augmentation take their random draws as tensors (deterministic, testable); `sample_*` draws them.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

# ITU-R BT.601 luma, as torchvision's rgb_to_grayscale.
_LUMA = (0.299, 0.587, 0.114)


def grayscale(img: torch.Tensor) -> torch.Tensor:
    """img: [..., 3, H, W] -> [..., 1, H, W]."""
    r, g, b = img.unbind(-3)
    return (_LUMA[0] * r + _LUMA[1] * g + _LUMA[2] * b).unsqueeze(-3)


def shift_hue(img: torch.Tensor, turns: torch.Tensor) -> torch.Tensor:
    """img: [..., 3, H, W] RGB in [0, 1]; turns: [...] -> HSV's hue turned by `turns`, saturation and value kept.

    HSV's hue rotation without building HSV: with v = max, delta = max - min and the rotated hue h in turns,
    channel n (R: 5, G: 3, B: 1) is v - delta * clamp(min(k, 4 - k), 0, 1), k = (n + 6h) mod 6. ~0.4x the time of
    rgb -> hsv -> rgb (a training step's 32 x 2 64-px images on one core: hue 33-37 -> 14 ms, the jitter 39 -> 16)."""
    r, g, b = img.unbind(-3)
    lo, v = torch.aminmax(img, dim=-3)
    delta = v - lo
    inv = 1.0 / delta.clamp_min(1e-12)
    h6 = torch.where(v == r, (g - b) * inv, torch.where(v == g, (b - r) * inv + 2.0, (r - g) * inv + 4.0))
    h6.add_(6.0 * turns[..., None, None]).remainder_(6.0)  # a grey pixel (delta 0) comes out as v whatever its hue
    out = torch.empty_like(img)
    for i, n in enumerate((5.0, 3.0, 1.0)):
        k = (h6 + n).remainder_(6.0)
        torch.sub(v, torch.minimum(k, 4.0 - k).clamp_(0.0, 1.0).mul_(delta), out=out.select(-3, i))
    return out


def _per_image(x: torch.Tensor) -> torch.Tensor:
    return x[..., None, None, None]


def color_jitter(img: torch.Tensor, brightness: torch.Tensor, contrast: torch.Tensor,
                 saturation: torch.Tensor, hue: torch.Tensor) -> torch.Tensor:
    """Apply brightness, contrast, saturation (multiplicative factors, 1 = unchanged) and hue (shift in turns,
    0 = unchanged), in that order, clamping to [0, 1] after each. img: [..., 3, H, W]; factors: [...] (or
    broadcastable to it). A factor exactly at its identity value leaves the image bit-identical."""
    out = img
    if not bool((brightness == 1).all()):
        out = (out * _per_image(brightness)).clamp(0, 1)
    if not bool((contrast == 1).all()):
        mean = grayscale(out).mean(dim=(-3, -2, -1), keepdim=True)
        out = ((out - mean) * _per_image(contrast) + mean).clamp(0, 1)
    if not bool((saturation == 1).all()):
        gray = grayscale(out)
        out = ((out - gray) * _per_image(saturation) + gray).clamp(0, 1)
    if not bool((hue == 0).all()):
        out = shift_hue(out, hue).clamp(0, 1)
    return out


def sample_color_jitter(shape: tuple[int, ...], strength: float, device: torch.device | str,
                        generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """Draw factors for `color_jitter`: brightness/contrast/saturation uniform in [1-s, 1+s], hue in [-s/6, s/6]."""
    def u(lo: float, hi: float) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand(shape, device=device, generator=generator)

    s = float(strength)
    return {"brightness": u(1 - s, 1 + s), "contrast": u(1 - s, 1 + s), "saturation": u(1 - s, 1 + s),
            "hue": u(-s / 6, s / 6)}


def shift_crop(img: torch.Tensor, pad: int, offsets: torch.Tensor) -> torch.Tensor:
    """Pad by `pad` pixels (replicate) and crop the original size at `offsets` (DrQ's random shift).

    img: [M, C, H, W]; offsets: [M, 2] integer (dy, dx) in [0, 2 * pad]; offset (pad, pad) is the identity.
    Output pixel (i, j) = input pixel (clamp(i + dy - pad), clamp(j + dx - pad)).
    """
    if pad == 0:
        return img
    M, C, H, W = img.shape
    padded = F.pad(img, (pad, pad, pad, pad), mode="replicate")
    rows = offsets[:, 0:1].long() + torch.arange(H, device=img.device)  # [M, H]
    cols = offsets[:, 1:2].long() + torch.arange(W, device=img.device)  # [M, W]
    m = torch.arange(M, device=img.device)[:, None, None]
    out = padded[m, :, rows[:, :, None], cols[:, None, :]]  # [M, H, W, C]
    return out.permute(0, 3, 1, 2)


def sample_shift(m: int, pad: int, device: torch.device | str, generator: torch.Generator | None = None) -> torch.Tensor:
    """[m, 2] offsets uniform in {0, ..., 2 * pad}."""
    return torch.randint(0, 2 * pad + 1, (m, 2), device=device, generator=generator)
