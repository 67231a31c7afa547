"""Sampling along rays with empty-space skipping; the field and the occupancy grid are passed in.

Training (`march_dense`): jittered samples at a fixed step between the ray's box entry and exit; only samples in
occupied cells are sent through the field, the rest carry sigma = 0. Rendering (`march_windows`): start at a
conservative first-hit depth (`splat_first_hit`, from the occupied surface voxels), evaluate a short window of
samples, and only rays that are still transparent go on to the next window (early ray termination).
All rays here have unit directions; t is metres along the ray.
"""

from __future__ import annotations

import math

import torch

from nerfaug.geometry.camera import Intrinsics
from nerfaug.nerf.render import volume_render


def _eval_masked(field, pts: torch.Tensor, dirs: torch.Tensor, keep: torch.Tensor):
    """Field at pts[keep] scattered into dense sigma [...], rgb [..., 3] (zeros elsewhere)."""
    sig = torch.zeros(keep.shape, dtype=pts.dtype, device=pts.device)
    rgb = torch.zeros(keep.shape + (3,), dtype=pts.dtype, device=pts.device)
    if bool(keep.any()):
        d = dirs[:, None, :].expand(pts.shape)[keep] if field.spec.sh_degree else None  # colour without view
        s, c = field(pts[keep], d)
        sig = sig.masked_scatter(keep, s)
        rgb = rgb.masked_scatter(keep[..., None].expand(rgb.shape), c)
    return sig, rgb


def march_dense(field, occ, o: torch.Tensor, d: torch.Tensor, t_near: torch.Tensor, t_far: torch.Tensor,
                step: float, n_max: int, generator: torch.Generator | None = None):
    """o, d [R, 3], t_near/t_far [R] -> sigmas [R, K], rgbs [R, K, 3], deltas [R, K], ts [R, K], n_eval.

    Candidates: n_max samples of spacing `step` from t_near (jittered per ray when a generator is given). Only
    those in occupied cells are kept, packed to the front of each row in depth order (K = most kept on a ray);
    skipped samples are empty space, so dropping them leaves the quadrature unchanged."""
    R = o.shape[0]
    if generator is not None:
        u = torch.rand(R, 1, generator=generator, device="cpu").to(o)
    else:
        u = torch.full((R, 1), 0.5, dtype=o.dtype, device=o.device)
    k = torch.arange(n_max, dtype=o.dtype, device=o.device)[None]
    with torch.no_grad():
        ts_all = t_near[:, None] + (k + u) * step
        pts = o[:, None, :].detach() + ts_all[..., None] * d[:, None, :].detach()
        keep = (ts_all < t_far[:, None]) & occ.query(pts)
        counts = keep.sum(dim=1)
        K = max(int(counts.max()) if R else 0, 1)
        # Stable sort puts kept samples first, in their original (depth) order.
        order = torch.sort((~keep).to(torch.int8), dim=1, stable=True).indices[:, :K]
        kept = torch.gather(keep, 1, order)
        ts = torch.gather(ts_all, 1, order)
    pts = o[:, None, :] + ts[..., None] * d[:, None, :]  # differentiable in o, d (pose refinement)
    sig, rgb = _eval_masked(field, pts, d, kept)
    deltas = torch.full_like(ts, step)
    return sig, rgb, deltas, ts, int(counts.sum())


@torch.no_grad()
def march_windows(field, occ, o: torch.Tensor, d: torch.Tensor, t_start: torch.Tensor, t_far: torch.Tensor,
                  step: float, window: int = 4, t_min: float = 5e-2, max_window: int = 8):
    """Front-to-back marching in windows (of `window` samples, doubling up to `max_window`); a ray stops once its
    transmittance < t_min or it leaves the box. Returns premultiplied rgb [R, 3], alpha [R], depth t [R] (alpha-normalised)."""
    R = o.shape[0]
    rgb = torch.zeros(R, 3, dtype=o.dtype, device=o.device)
    trans = torch.ones(R, dtype=o.dtype, device=o.device)
    depth_acc = torch.zeros(R, dtype=o.dtype, device=o.device)
    live = torch.nonzero(t_start < t_far).squeeze(-1)
    t0 = t_start.clone()
    n = window
    while live.numel() > 0:
        k = (torch.arange(n, dtype=o.dtype, device=o.device)[None] + 0.5) * step
        ts = t0[live, None] + k
        pts = o[live, None, :] + ts[..., None] * d[live, None, :]
        keep = (ts < t_far[live, None]) & occ.query(pts)
        sig, col = _eval_masked(field, pts, d[live], keep)
        w, c, a, _ = volume_render(sig, col, torch.full_like(ts, step), None)
        tl = trans[live]
        rgb[live] += tl[:, None] * c
        depth_acc[live] += tl * (w * ts).sum(-1)
        trans[live] = tl * (1.0 - a)
        t0[live] = t0[live] + n * step
        go = (trans[live] > t_min) & (t0[live] < t_far[live])
        live = live[go]
        n = min(2 * n, max_window)  # rays still going are mostly crossing empty occupied cells: longer windows
    # A ray stopped by termination is opaque: what is left of its transmittance goes to what it already hit.
    stopped = trans <= t_min
    scale = torch.where(stopped, 1.0 / (1.0 - trans).clamp_min(1e-6), torch.ones_like(trans))
    alpha = torch.where(stopped, torch.ones_like(trans), 1.0 - trans)
    return rgb * scale[:, None], alpha, depth_acc * scale / alpha.clamp_min(1e-10)


def _distort_torch(intr: Intrinsics, xn: torch.Tensor, yn: torch.Tensor):
    k1, k2, p1, p2, k3 = (list(intr.dist) + [0.0] * 5)[:5]
    r2 = xn * xn + yn * yn
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    return (xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn),
            yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn)


@torch.no_grad()
def splat_first_hit(centres: torch.Tensor, radius: float, intr: Intrinsics, T_cam_obj: torch.Tensor,
                    max_kernel: int = 31) -> torch.Tensor | None:
    """A lower bound on the z-depth of the first occupied point along every pixel ray.

    centres [V, 3] (object frame) of surface voxels with bounding radius `radius`; T_cam_obj [B, 4, 4].
    Returns z [B, H, W] (inf where no voxel can be hit), or None when the bound would be too loose to help
    (a voxel at or behind the camera, or a footprint wider than `max_kernel` pixels): march from the box entry.
    """
    B, H, W = T_cam_obj.shape[0], intr.height, intr.width
    if centres.shape[0] == 0:
        return torch.full((B, H, W), math.inf, dtype=T_cam_obj.dtype, device=T_cam_obj.device)
    p = torch.einsum("bij,vj->bvi", T_cam_obj[:, :3, :3], centres) + T_cam_obj[:, None, :3, 3]
    z = p[..., 2]
    z_near = z - radius
    if float(z_near.min()) <= 1e-3:
        return None
    xn, yn = p[..., 0] / z, p[..., 1] / z
    if intr.has_distortion:
        xn, yn = _distort_torch(intr, xn, yn)
    u = intr.fx * xn + intr.cx
    v = intr.fy * yn + intr.cy
    # Footprint radius in pixels of the nearest voxel bounds every voxel's; a one-pixel margin covers rounding.
    r_px = max(intr.fx, intr.fy) * radius / float(z_near.min()) + 1.0
    ksize = 2 * int(math.ceil(r_px)) + 1
    if ksize > max_kernel:
        return None
    col = torch.floor(u).long()
    row = torch.floor(v).long()
    pad = ksize // 2
    inb = (col >= -pad) & (col < W + pad) & (row >= -pad) & (row < H + pad)
    Hp, Wp = H + 2 * pad, W + 2 * pad
    lin = (torch.arange(B, device=p.device)[:, None] * Hp + (row + pad).clamp(0, Hp - 1)) * Wp + \
        (col + pad).clamp(0, Wp - 1)
    zbuf = torch.full((B * Hp * Wp,), math.inf, dtype=z.dtype, device=z.device)
    zbuf.scatter_reduce_(0, lin[inb], z_near[inb], reduce="amin")
    zbuf = zbuf.view(B, Hp, Wp)
    return _window_min(_window_min(zbuf, ksize, 1), ksize, 2)  # [B, H, W]


def _window_min(x: torch.Tensor, k: int, dim: int) -> torch.Tensor:
    """Min over every window of k along dim (length n -> n - k + 1), by doubling: windows of 1, 2, 4, .. w <= k,
    then two overlapping ones of w for k. A square window's min is this along rows, then along columns: about
    2 log2 k elementwise minima a pixel, where max_pool2d compares k^2 (31: 4x faster for a whole splat)."""
    w = 1
    while 2 * w <= k:
        n = x.shape[dim] - w
        x, w = torch.minimum(x.narrow(dim, 0, n), x.narrow(dim, w, n)), 2 * w
    r = k - w
    return torch.minimum(x.narrow(dim, 0, x.shape[dim] - r), x.narrow(dim, r, x.shape[dim] - r)) if r else x
