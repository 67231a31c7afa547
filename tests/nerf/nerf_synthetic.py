"""A tiny analytic scene for tests: a textured sphere resting on a checkered table, ray-traced in numpy.

`make_capture(n, size)` returns a Capture (with masks and an ROI) and `render_object(T_world_cam, intr)` the
object-only ground truth (rgb, alpha). Lighting is a fixed directional light (view-independent shading), and
every pixel is supersampled 3x3 so object edges carry fractional coverage, as a real camera's do.
"""

from __future__ import annotations

import numpy as np

from nerfaug.data.capture import ROI, Capture
from nerfaug.geometry.camera import Intrinsics, intrinsics_from_fovy
from nerfaug.geometry.se3 import make_T

CENTRE = np.array([0.02, -0.01, 0.04])  # sphere centre (world), resting on z = 0
RADIUS = 0.04
LIGHT = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T_world_cam (OpenCV: z toward the target, y down) with world z up."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return make_T(np.stack([x, y, z], axis=1), eye)


def _sphere_colour(n: np.ndarray) -> np.ndarray:
    lon = np.arctan2(n[..., 1], n[..., 0])
    lat = np.arcsin(np.clip(n[..., 2], -1, 1))
    stripes = (np.floor(lon / (np.pi / 4)) % 2).astype(float)
    band = 0.5 + 0.5 * np.sin(3 * lat)
    base = np.stack([0.85 * stripes + 0.1, 0.3 + 0.5 * band, 0.8 - 0.6 * stripes], axis=-1)
    shade = 0.35 + 0.65 * np.clip((n * LIGHT).sum(-1), 0, 1)
    return np.clip(base * shade[..., None], 0, 1)


def _trace(o: np.ndarray, d: np.ndarray, with_scene: bool):
    """o, d [..., 3] -> rgb [..., 3], hit_object [...]."""
    oc = o - CENTRE
    b = (oc * d).sum(-1)
    c = (oc * oc).sum(-1) - RADIUS ** 2
    a = (d * d).sum(-1)
    disc = b * b - a * c
    hit = disc > 0
    t = (-b - np.sqrt(np.maximum(disc, 0))) / a
    hit &= t > 0
    n = (o + t[..., None] * d - CENTRE) / RADIUS
    obj = _sphere_colour(n)
    if not with_scene:
        return np.where(hit[..., None], obj, 0.0), hit
    tp = np.where(d[..., 2] < -1e-9, -o[..., 2] / np.where(d[..., 2] < -1e-9, d[..., 2], -1), np.inf)
    p = o + np.where(np.isfinite(tp), tp, 0)[..., None] * d
    checker = ((np.floor(p[..., 0] / 0.03) + np.floor(p[..., 1] / 0.03)) % 2)[..., None]
    table = 0.25 + 0.45 * checker * np.array([1.0, 0.9, 0.7]) + 0.1 * np.array([0.2, 0.3, 0.5])
    shadow = np.linalg.norm(np.cross(p - CENTRE, LIGHT), axis=-1) < RADIUS
    table = table * np.where(shadow, 0.6, 1.0)[..., None]
    sky = np.array([0.6, 0.7, 0.9]) * (0.6 + 0.4 * np.clip(d[..., 2:3] / np.linalg.norm(d, axis=-1, keepdims=True), 0, 1))
    bg = np.where(np.isfinite(tp)[..., None], table, sky)
    return np.where(hit[..., None], obj, bg), hit


def _render(T_world_cam: np.ndarray, intr: Intrinsics, with_scene: bool, ss: int = 3):
    H, W = intr.height, intr.width
    off = (np.arange(ss) + 0.5) / ss
    u = (np.arange(W)[None, :, None, None] + off[None, None, None, :])
    v = (np.arange(H)[:, None, None, None] + off[None, None, :, None])
    x = (u - intr.cx) / intr.fx + 0 * v
    y = (v - intr.cy) / intr.fy + 0 * u
    d_cam = np.stack([x, y, np.ones_like(x)], axis=-1)  # [H, W, ss, ss, 3]
    d = d_cam @ T_world_cam[:3, :3].T
    o = np.broadcast_to(T_world_cam[:3, 3], d.shape)
    rgb, hit = _trace(o, d, with_scene)
    return rgb.mean(axis=(2, 3)), hit.mean(axis=(2, 3))


def depth_map(T_world_cam: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """z-depth [H, W] at the pixel centres of the first surface (sphere or table; inf at the sky). The rays have
    z_cam = 1, so the ray parameter t is the z-depth."""
    v, u = np.meshgrid(np.arange(intr.height) + 0.5, np.arange(intr.width) + 0.5, indexing="ij")
    d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1) @ T_world_cam[:3, :3].T
    o = np.broadcast_to(T_world_cam[:3, 3], d.shape)
    oc = o - CENTRE
    b, c, a = (oc * d).sum(-1), (oc * oc).sum(-1) - RADIUS ** 2, (d * d).sum(-1)
    disc = b * b - a * c
    t_sphere = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
    t_table = np.where(d[..., 2] < -1e-9, -o[..., 2] / np.where(d[..., 2] < -1e-9, d[..., 2], -1), np.inf)
    return np.minimum(np.where(t_sphere > 0, t_sphere, np.inf), t_table)


def render_object(T_world_cam: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Object-only ground truth: premultiplied rgb [H, W, 3] and alpha [H, W], float in [0, 1]."""
    return _render(T_world_cam, intr, with_scene=False)


def camera_poses(n: int, seed: int = 0, radius: float = 0.28) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = []
    for i in range(n):
        az = 2 * np.pi * (i / n) + rng.uniform(-0.1, 0.1)
        el = np.radians(rng.uniform(25, 65))
        eye = CENTRE + radius * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        poses.append(look_at(eye, CENTRE + rng.uniform(-0.01, 0.01, 3)))
    return np.stack(poses)


def make_capture(n: int = 24, size: int = 40, seed: int = 0, masks: bool = True, depths: bool = False) -> Capture:
    intr = intrinsics_from_fovy(size, size, 45.0)
    T = camera_poses(n, seed)
    imgs, ms = [], []
    for Ti in T:
        rgb, cov = _render(Ti, intr, with_scene=True)
        imgs.append(np.round(rgb * 255).astype(np.uint8))
        ms.append(np.where(cov >= 0.5, 255, 0).astype(np.uint8))
    roi = ROI(CENTRE - [0.06, 0.06, 0.06], CENTRE + [0.06, 0.06, 0.05], support_z=0.0)
    dep = np.stack([depth_map(Ti, intr) for Ti in T]) if depths else None
    dep = None if dep is None else np.where(np.isfinite(dep), dep, 0.0).astype(np.float32)  # sky: unknown
    return Capture(np.stack(imgs), T, [intr] * n, np.stack(ms) if masks else None, roi=roi, depths=dep)
