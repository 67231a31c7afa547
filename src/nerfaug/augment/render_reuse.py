"""Render each repeated noise-free pose once; give every frame its own pose noise by a depth warp.

The pose chain repeats T_obj_cam exactly over long spans: the wrist camera while the object is held (eq. 3), a
static camera while it rests. The paper's per-step noise (mm, ~1/100 rad) then is the only difference between
frames. A render at the shared pose, moved to each frame's noisy pose by backward warping with the rendered
depth, matches a render at that pose up to resampling: the parallax the noise adds across the object's depth is
far below a pixel (2 mm at 10-20 cm: under 0.1 px between its front and back). With the noise off it is exact.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from nerfaug.geometry.camera import Intrinsics, rays_cam
from nerfaug.geometry.se3 import inv_T
from nerfaug.nerf.render import unpremultiply

POSE_TOL = 1e-6
"""Noise-free poses closer than this (rotation entries, metres) are one pose."""
MIN_REUSE_PX = 600.0
"""Smaller renders are rendered per frame: they are cheap, and resampling blurs a few-pixel object the most
(a 6 px bottle in a static view: 27-29 dB between warp and render, against 34 dB for a held one filling the wrist view)."""


def repeated_poses(T: np.ndarray, min_frames: int = 2, tol: float = POSE_TOL) -> list[np.ndarray]:
    """Frame indices that share one pose, for each pose that at least `min_frames` frames share. T: [T, 4, 4]."""
    keys = np.round(np.asarray(T, np.float64)[:, :3, :].reshape(len(T), -1) / tol).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    return [np.nonzero(inverse == g)[0] for g in np.nonzero(counts >= min_frames)[0]]


def warp_render(rgb: torch.Tensor, alpha: torch.Tensor, depth: torch.Tensor, intr: Intrinsics,
                T_cam0_cam: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One render from camera 0 (rgb [H, W, 3] straight colour, alpha [H, W], z-depth [H, W], 0 = empty) seen from
    n cameras at T_cam0_cam [n, 4, 4] with the same pinhole intrinsics -> rgb [n, H, W, 3], alpha [n, H, W],
    depth [n, H, W].

    Each target pixel is back-projected at the depth camera 0 rendered at that pixel (the object's mean depth where
    it rendered nothing), moved into camera 0 and sampled bilinearly (premultiplied; zero outside the image).
    """
    H, W = alpha.shape
    dev, n = alpha.device, len(T_cam0_cam)
    mean_z = float((depth * alpha).sum() / alpha.sum().clamp_min(1e-6))
    z = torch.where(alpha > 1e-3, depth, torch.full_like(depth, mean_z if mean_z > 0 else 1.0))
    x = torch.as_tensor(rays_cam(intr), dtype=torch.float32, device=dev) * z[..., None]  # [H, W, 3]
    K_t = torch.as_tensor(intr.K, dtype=torch.float32, device=dev)
    M = torch.as_tensor(np.asarray(T_cam0_cam, np.float64), dtype=torch.float32, device=dev)
    p = torch.einsum("nij,hwj->nhwi", M[:, :3, :3], x) + M[:, None, None, :3, 3]  # target points in camera 0
    zc = p[..., 2].clamp_min(1e-6)
    us = K_t[0, 0] * p[..., 0] / zc + K_t[0, 2]
    vs = K_t[1, 1] * p[..., 1] / zc + K_t[1, 2]
    grid = torch.stack([us / W * 2 - 1, vs / H * 2 - 1], dim=-1)  # align_corners=False: pixel centres at +0.5
    src = torch.cat([rgb * alpha[..., None], alpha[..., None], (depth * alpha)[..., None]], dim=-1)
    src = src.permute(2, 0, 1)[None].expand(n, -1, -1, -1)
    out = F.grid_sample(src, grid, mode="bilinear", padding_mode="zeros", align_corners=False).permute(0, 2, 3, 1)
    a = out[..., 3].clamp(0, 1)
    depth_o = torch.where(a > 1e-6, out[..., 4] / a.clamp_min(1e-6), torch.zeros_like(a))
    return unpremultiply(out[..., :3], a), a, depth_o


def noisy_renderer(model, intr, T_oc: np.ndarray, noise: np.ndarray, reuse: bool, device: torch.device,
                   min_px: float = MIN_REUSE_PX):
    """render(frames) -> rgb [n, H, W, 3], alpha, depth [n, H, W] of the object at noise[t] @ T_oc[t] for the given
    frame indices (called chunk by chunk, so memory stays one chunk's).

    reuse: a pose repeated by several frames is rendered once, on first use, and warped to each frame's noisy
    pose (see the module doc) when its render covers at least `min_px` pixels; other frames, and every frame of a
    camera with lens distortion, are rendered at their noisy pose."""
    noisy = noise @ T_oc
    group = np.full(len(T_oc), -1)
    if reuse and not intr.has_distortion:
        for g, idx in enumerate(repeated_poses(T_oc)):
            group[idx] = g
    bases: dict[int, tuple] = {}  # group -> (its first frame, rgb, alpha, depth at the shared pose)

    def render(frames: np.ndarray):
        frames = np.asarray(frames)
        for g in np.unique(group[frames]):
            if g >= 0 and g not in bases:  # first use: render the shared, noise-free pose
                first = int(np.nonzero(group == g)[0][0])
                c, a, d = (x[0].to(device, torch.float32) for x in model.render(intr, T_oc[first][None]))
                bases[g] = (first, c, a, d)
                if float(a.sum()) < min_px:
                    group[group == g] = -1
        shape = (len(frames), intr.height, intr.width)
        rgb, alpha, depth = (torch.empty(shape + (3,), device=device), torch.empty(shape, device=device),
                             torch.empty(shape, device=device))
        direct = group[frames] < 0
        if direct.any():
            c, a, d = model.render(intr, torch.tensor(noisy[frames[direct]], dtype=torch.float32, device=device))
            k = np.nonzero(direct)[0]
            rgb[k], alpha[k], depth[k] = (x.to(device, torch.float32) for x in (c, a, d))
        for g in np.unique(group[frames][~direct]):
            k = np.nonzero(group[frames] == g)[0]
            first, c, a, d = bases[g]
            rgb[k], alpha[k], depth[k] = warp_render(c, a, d, intr, inv_T(T_oc[first])[None] @ noisy[frames[k]])
        return rgb, alpha, depth

    return render
