"""Compositing the novel object's render into object-free frames: eq. 4, finger occlusion, contact shadow,
colour jitter. Pure torch functions on float32 images in [0, 1]; batch dims lead."""

from __future__ import annotations

import math

import torch


def composite(
    rgb_nerf: torch.Tensor, alpha_nerf: torch.Tensor, background: torch.Tensor, occluder: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 4, I = I_nerf * M + I_no_object * (1 - M), with M = alpha * (1 - occluder).

    rgb_nerf: [B, H, W, 3] straight (not premultiplied) colour; alpha_nerf: [B, H, W] soft in [0, 1];
    background: [B, H, W, 3]; occluder: [B, H, W] in [0, 1], pixels in front of the object (the fingers in a
    wrist view) that keep the background frame's pixel. Returns (image [B, H, W, 3], M [B, H, W]).
    """
    M = alpha_nerf if occluder is None else alpha_nerf * (1.0 - occluder)
    m = M[..., None]
    return rgb_nerf * m + background * (1.0 - m), M


def occluder_in_front(occluder: torch.Tensor, occluder_depth: torch.Tensor, object_depth: torch.Tensor,
                      margin_m: float = 0.002, bias_m: float = 0.0) -> torch.Tensor:
    """The occluder [B, H, W] less where the object's surface is nearer than the occluder by `margin_m` (a novel
    object wider than the original covers the fingers that showed beside it). occluder_depth [B, H, W] metres,
    0 = unknown (always in front); object_depth [B, H, W] metres, 0 where the object is not drawn. The fingers'
    depth (`segment.fingers.finger_layers`, on the pads' inner planes) reads ~8 mm near in the lab: `bias_m` is
    added to every known occluder depth (augment's --finger-depth-bias-m)."""
    behind = (occluder_depth > 0) & (object_depth > 0) & (object_depth < occluder_depth + bias_m - margin_m)
    return occluder * (~behind).to(occluder.dtype)


def plane_hits(K_inv: torch.Tensor, T_world_cam: torch.Tensor, H: int, W: int, plane_z: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each pixel's ray meets the plane z = plane_z (world): points [B, H, W, 3] and a validity mask.

    Pixel centres at +0.5 (see geometry.camera); rays that run parallel to or away from the plane are invalid.
    """
    dev, dt = T_world_cam.device, T_world_cam.dtype
    v, u = torch.meshgrid(torch.arange(H, device=dev, dtype=dt) + 0.5, torch.arange(W, device=dev, dtype=dt) + 0.5, indexing="ij")
    pix = torch.stack([u, v, torch.ones_like(u)], -1)  # [H, W, 3]
    d_cam = pix @ K_inv.T.to(dt)
    d_world = torch.einsum("bij,hwj->bhwi", T_world_cam[:, :3, :3], d_cam)
    o = T_world_cam[:, None, None, :3, 3]
    s = (plane_z - o[..., 2]) / d_world[..., 2].where(d_world[..., 2].abs() > 1e-9, torch.full_like(d_world[..., 2], 1e-9))
    return o + s[..., None] * d_world, s > 0


def contact_shadow(
    K_inv: torch.Tensor,
    T_world_cam: torch.Tensor,
    T_world_obj: torch.Tensor,
    H: int,
    W: int,
    support_z: float,
    half_extent_xy: tuple[float, float],
    strength: float = 0.35,
    softness_m: float = 0.015,
    fade_height_m: float = 0.05,
) -> torch.Tensor:
    """A soft darkening [B, H, W] in [0, strength] on the support plane under the object (ambient occlusion).

    The footprint is the object's base rectangle (half extents in its own x, y) blurred by `softness_m`; it
    fades as exp(-h / fade_height_m) while the object is lifted h metres above the plane.
    """
    p, valid = plane_hits(K_inv, T_world_cam, H, W, support_z)
    c = T_world_obj[:, None, None, :3, 3]
    yaw_x = T_world_obj[:, :2, 0]
    yaw_x = yaw_x / yaw_x.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    dx, dy = p[..., 0] - c[..., 0], p[..., 1] - c[..., 1]
    ux = dx * yaw_x[:, None, None, 0] + dy * yaw_x[:, None, None, 1]
    uy = -dx * yaw_x[:, None, None, 1] + dy * yaw_x[:, None, None, 0]
    # Signed distance to the rectangle (outside > 0); a gaussian falloff outside, full shade inside.
    qx, qy = ux.abs() - half_extent_xy[0], uy.abs() - half_extent_xy[1]
    outside = torch.sqrt(qx.clamp_min(0) ** 2 + qy.clamp_min(0) ** 2)
    shade = torch.exp(-0.5 * (outside / softness_m) ** 2)
    h = (T_world_obj[:, 2, 3] - support_z).clamp_min(0)
    fade = torch.exp(-h / fade_height_m)[:, None, None]
    return (strength * shade * fade * valid).to(torch.float32)


def apply_shadow(background: torch.Tensor, shadow: torch.Tensor, occluder: torch.Tensor | None = None) -> torch.Tensor:
    """Darken the background [B, H, W, 3] by shadow [B, H, W]; occluders (fingers) are not shadowed."""
    s = shadow if occluder is None else shadow * (1.0 - occluder)
    return background * (1.0 - s[..., None])


def _rgb_to_gray(x: torch.Tensor) -> torch.Tensor:
    return (0.299 * x[..., 0] + 0.587 * x[..., 1] + 0.114 * x[..., 2])[..., None]


def color_jitter(rgb: torch.Tensor, brightness: float, contrast: float, saturation: float, hue: float) -> torch.Tensor:
    """Deterministic colour jitter of rgb [..., 3] in [0, 1]: factors are multiplicative (1 = identity) except
    `hue`, a rotation in turns (0 = identity) about the grey axis. Output clamped to [0, 1]."""
    x = rgb * brightness
    mean = _rgb_to_gray(x).mean(dim=tuple(range(x.dim() - 1)), keepdim=True)
    x = (x - mean) * contrast + mean
    g = _rgb_to_gray(x)
    x = (x - g) * saturation + g
    if hue != 0.0:
        # Rodrigues rotation about the unit grey axis (1, 1, 1)/sqrt(3): keeps luminance-ish, rotates chroma.
        a = 2 * math.pi * hue
        k = torch.full((3,), 1 / math.sqrt(3), dtype=x.dtype, device=x.device)
        cos, sin = math.cos(a), math.sin(a)
        x = x * cos + torch.cross(k.expand_as(x), x, dim=-1) * sin + k * (x @ k)[..., None] * (1 - cos)
    return x.clamp(0.0, 1.0)
