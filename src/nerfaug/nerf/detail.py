"""Render no finer than the capture resolved the object.

A NeRF learns the detail its capture photos held: about `pixel_m` metres per pixel at the object's centre for the
nearest capture views. A wrist camera holding the object a few cm away samples it 2-4x finer than that, so most of
those rays resample detail the model never had. `render_detail_limited` renders such frames at 1/2 or 1/4 of the
resolution and upsamples (premultiplied colour, alpha, alpha-weighted depth: bilinear, pixel-centre convention of
`Intrinsics.scaled`, which keeps the distortion: normalised coordinates do not change). Cost falls with the square
of the factor; what is lost is below the model's own resolution.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from nerfaug.geometry.camera import Intrinsics

NEAR_QUANTILE = 0.1  # the capture's finest views: its nearest tenth


def capture_pixel_m(T_world_cam: np.ndarray, fx: np.ndarray, centre_world: np.ndarray) -> float:
    """Metres per pixel at the object's centre seen by the capture's nearest views (NEAR_QUANTILE of
    distance / fx over the views). T_world_cam [N, 4, 4], fx [N], centre_world [3]."""
    d = np.linalg.norm(np.asarray(T_world_cam)[:, :3, 3] - np.asarray(centre_world)[None], axis=1)
    return float(np.quantile(d / np.asarray(fx, dtype=np.float64), NEAR_QUANTILE))


def downscale_factors(T_obj_cam: torch.Tensor, centre_obj: torch.Tensor, fx: float, pixel_m: float,
                      max_factor: int = 4) -> torch.Tensor:
    """Per frame the largest power of two f <= max_factor whose pixels (f * distance / fx metres at the object's
    centre) are no coarser than the capture's `pixel_m`. T_obj_cam [B, 4, 4] (camera in the object frame)."""
    dist = (T_obj_cam[:, :3, 3] - centre_obj.to(T_obj_cam)).norm(dim=-1)
    ratio = pixel_m * fx / dist.clamp_min(1e-6)
    f = torch.ones_like(dist, dtype=torch.long)
    k = 2
    while k <= max_factor:
        f = torch.where(ratio >= k, torch.full_like(f, k), f)
        k *= 2
    return f


def _upsample(rgb: torch.Tensor, alpha: torch.Tensor, depth: torch.Tensor, H: int, W: int):
    """Straight rgb [B, h, w, 3], alpha, depth [B, h, w] -> the same at H x W (premultiplied interpolation)."""
    a = alpha[:, None]
    x = torch.cat([rgb.permute(0, 3, 1, 2) * a, a, depth[:, None] * a], dim=1)
    x = F.interpolate(x, size=(H, W), mode="bilinear", align_corners=False)
    a_up = x[:, 3].clamp(0.0, 1.0)
    inv = 1.0 / x[:, 3].clamp_min(1e-6)
    rgb_up = (x[:, :3] * inv[:, None]).clamp(0.0, 1.0).permute(0, 2, 3, 1)
    depth_up = torch.where(a_up > 1e-4, x[:, 4] * inv, torch.zeros_like(a_up))
    return rgb_up, a_up, depth_up


def render_detail_limited(model, intr: Intrinsics, T_obj_cam: torch.Tensor, pixel_m: float | None,
                          max_factor: int = 4):
    """`model.render` with each frame at the coarsest resolution that still holds the model's detail (see the
    module doc); pixel_m None or max_factor 1 renders everything at full resolution. Returns rgb [B, H, W, 3],
    alpha, depth [B, H, W] like `ObjectModel.render`."""
    if pixel_m is None or max_factor <= 1:
        return model.render(intr, T_obj_cam)
    T = T_obj_cam.reshape(-1, 4, 4)
    lo, hi = (torch.as_tensor(b, dtype=T.dtype, device=T.device) for b in model.bbox)
    factors = downscale_factors(T, 0.5 * (lo + hi), max(intr.fx, intr.fy), pixel_m, max_factor)
    H, W = intr.height, intr.width
    rgb = torch.zeros(T.shape[0], H, W, 3, device=model.device)
    alpha = torch.zeros(T.shape[0], H, W, device=model.device)
    depth = torch.zeros_like(alpha)
    for f in torch.unique(factors).tolist():
        idx = torch.nonzero(factors == f).squeeze(-1)
        h, w = max(1, round(H / f)), max(1, round(W / f))
        c, a, d = model.render(intr if f == 1 else intr.scaled(w, h), T[idx])
        if f > 1:
            c, a, d = _upsample(c, a, d, H, W)
        i = idx.to(model.device)
        rgb[i], alpha[i], depth[i] = c, a, d
    return rgb, alpha, depth


def model_pixel_m(model) -> float | None:
    """The capture's metres per pixel from the model's provenance (None for models trained before it was kept)."""
    v = ((getattr(model, "provenance", {}) or {}).get("capture") or {}).get("pixel_m")
    return float(v) if isinstance(v, (int, float)) and v > 0 else None
