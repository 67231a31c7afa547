"""Original-object masks from its model: render alpha at the pose chain's T_obj_cam(t), refine with GrabCut.

`model` is anything with `render(intr, T_obj_cam [B, 4, 4] float32 tensor) -> (rgb [B, H, W, 3], alpha [B, H, W],
depth [B, H, W])`, as `nerfaug.nerf.ObjectModel` has (tests pass an analytic one). The band GrabCut may move the
boundary in is the pose uncertainty projected to pixels, larger while the object is held (grasp slip).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import torch

from nerfaug.geometry.camera import Intrinsics
from nerfaug.geometry.se3 import inv_T
from nerfaug.segment.refine import feather, refine_mask, uncertainty_radius_px


@dataclasses.dataclass(frozen=True)
class MaskOptions:
    """How a rendered silhouette becomes a mask (a subset of EraseConfig)."""

    sigma_t_m: float = 0.003
    """Pose translation uncertainty of the resting object (metres, one sigma)."""
    sigma_r_rad: float = 0.03
    """Pose rotation uncertainty (radians, one sigma)."""
    held_sigma_scale: float = 1.5
    """Uncertainty multiplier while the object is held (grasp slip)."""
    n_sigma: float = 2.0
    """Band half-width in sigmas."""
    max_band_px: float = 10.0
    """Cap on the band half-width in pixels (a camera right at the object)."""
    min_sure_px: int = 16
    """GrabCut only where its sure foreground (the silhouette eroded by the band) keeps this many pixels; else the
    rendered silhouette (`refine.refine_mask`; measured on place_in_chest's static view, a 30-70 px bottle)."""
    grabcut_iters: int = 3
    """GrabCut iterations per frame (0: keep the rendered silhouette, no refinement)."""
    explain_threshold: float = 0.2
    """A pixel inside the silhouette is 'explained' by the model when its colour is within this (of 1.0) of the
    render's: what is still in a wrist view and not explained is in front of the object (the fingers)."""
    chunk_frames: int = 16
    """Frames rendered per model call."""
    front_min_px: int = 0
    """> 0: blobs of at least this many pixels inside the silhouette that the render explains not even as a
    shade of itself are something in front of the object (the pear on serve_on_plate's plate): cut out of the
    mask and returned as occluders. 0: off (erase turns it on only for never-grasped objects, whose render at an
    exact static pose is close enough to the image)."""
    front_threshold: float = 0.16
    """Largest per-channel colour error (of 1.0), after the best shade factor, a pixel of the object may have."""

    def __post_init__(self) -> None:
        if min(self.sigma_t_m, self.sigma_r_rad) < 0 or self.held_sigma_scale < 1 or self.n_sigma <= 0:
            raise ValueError("MaskOptions: sigmas >= 0, held_sigma_scale >= 1 and n_sigma > 0 are required")
        if self.grabcut_iters < 0 or self.chunk_frames < 1 or self.max_band_px < 1:
            raise ValueError("MaskOptions: grabcut_iters >= 0, chunk_frames >= 1, max_band_px >= 1 are required")
        if self.front_min_px < 0 or not 0 < self.front_threshold <= 1:
            raise ValueError(f"MaskOptions: front_min_px >= 0 (0 = off) and front_threshold in (0, 1] are required, "
                             f"got {self.front_min_px}, {self.front_threshold}")
        if not 0 < self.explain_threshold <= 1:
            raise ValueError(f"MaskOptions.explain_threshold must be in (0, 1], got {self.explain_threshold}")


def render_model(model, intr: Intrinsics, T_obj_cam: np.ndarray, chunk: int, device: str = "cpu"):
    """-> rgb uint8 [T, H, W, 3], alpha float32 [T, H, W], depth float32 [T, H, W] at every pose (no grad).

    Each distinct pose is rendered once (a resting object in a static camera keeps one for many frames)."""
    H, W = intr.height, intr.width
    if not len(T_obj_cam):
        z = np.zeros((0, H, W), np.float32)
        return np.zeros((0, H, W, 3), np.uint8), z, z
    poses = np.asarray(T_obj_cam, np.float32)
    _, first, back = np.unique(poses.reshape(len(poses), -1), axis=0, return_index=True, return_inverse=True)
    rgbs, alphas, depths = [], [], []
    for s in range(0, len(first), chunk):
        with torch.no_grad():
            c, a, d = model.render(intr, torch.from_numpy(poses[first[s:s + chunk]]).to(device))
        rgbs.append((c.float().clamp(0, 1) * 255 + 0.5).to(torch.uint8).cpu().numpy())
        alphas.append(a.float().cpu().numpy())
        depths.append(d.float().cpu().numpy())
    back = back.reshape(-1)
    return np.concatenate(rgbs)[back], np.concatenate(alphas)[back], np.concatenate(depths)[back]


GAIN_RANGE = (0.25, 2.0)  # beyond this the "object" pixels are surely something else (a wrong pose, a hand)


def exposure_gain(frames: np.ndarray, rgb: np.ndarray, alpha: np.ndarray, min_pixels: int = 30,
                  window: int = 5) -> np.ndarray:
    """How much brighter the original object looks in each frame than its model renders it -> float32 [T].

    The model learned the object under the capture's light; in a demo it may sit in the gripper's shadow or
    under another exposure. The gain is the median luminance ratio observed / rendered over the confidently
    covered silhouette (alpha >= 0.95, eroded 1 px); the median shrugs off fingers covering under half of it.
    Frames with fewer than `min_pixels` such pixels take the nearest measured frame's gain (1 with none), and a
    running median over `window` frames removes flicker. frames, rgb uint8 [T, H, W, 3]; alpha float [T, H, W].
    """
    import cv2

    w = np.array([0.299, 0.587, 0.114], np.float32)
    gains = np.full(len(alpha), np.nan, np.float32)
    for t in range(len(alpha)):
        inner = cv2.erode((alpha[t] >= 0.95).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        if inner.sum() >= min_pixels:
            y_obs, y_ren = frames[t][inner].astype(np.float32) @ w, rgb[t][inner].astype(np.float32) @ w
            gains[t] = np.median((y_obs + 1.0) / (y_ren + 1.0))
    ok = np.flatnonzero(np.isfinite(gains))
    if not len(ok):
        return np.ones(len(alpha), np.float32)
    gains = gains[ok[np.abs(np.arange(len(alpha))[:, None] - ok[None]).argmin(1)]]
    h = window // 2
    smooth = np.array([np.median(gains[max(0, t - h): t + h + 1]) for t in range(len(gains))], np.float32)
    return np.clip(smooth, *GAIN_RANGE).astype(np.float32)


IN_FRONT_MARGIN_M = 0.005  # see in_front
SHADE_RANGE = (0.3, 1.25)  # observed / rendered luminance a shadow or a highlight on the object can explain


def front_of_object(frames: np.ndarray, rgb: np.ndarray, alpha: np.ndarray, threshold: float,
                    min_px: int) -> np.ndarray:
    """Pixels in front of the object -> uint8 [T, H, W] {0, 1}: inside its silhouette (alpha >= 0.5, eroded 1 px so
    the rim's blend with the background never counts), unexplained by the render even as a shade of it, in blobs
    of at least `min_px` pixels after a 3x3 opening (not grown back: the thing's anti-aliased rim is then erased
    with the object, which costs less than leaving a ring of the object around it).

    'A shade of it': with k = observed / rendered luminance, the pixel is explained when k is in SHADE_RANGE and
    |observed - k * rendered| <= threshold * 255 in every channel. A shadow (the arm's, over a white plate) keeps
    the colour's direction and passes; a different object (an olive pear on it) does not, whatever its brightness.
    """
    import cv2

    w = np.array([0.299, 0.587, 0.114], np.float32)
    k3 = np.ones((3, 3), np.uint8)
    out = np.zeros(alpha.shape, np.uint8)
    for t in range(len(alpha)):
        sil = (alpha[t] >= 0.5).astype(np.uint8)
        if not sil.any():
            continue
        o, r = frames[t].astype(np.float32), rgb[t].astype(np.float32)
        k = (o @ w + 1.0) / (r @ w + 1.0)
        resid = np.abs(o - np.clip(k, *SHADE_RANGE)[..., None] * r).max(axis=-1)
        bad = (resid > threshold * 255) | (k < SHADE_RANGE[0]) | (k > SHADE_RANGE[1])
        u = cv2.morphologyEx((bad & (cv2.erode(sil, k3) > 0)).astype(np.uint8), cv2.MORPH_OPEN, k3)
        n, lab, stats, _ = cv2.connectedComponentsWithStats(u, connectivity=8)
        keep = np.zeros(n, bool)
        keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
        out[t] = keep[lab]
    return out


def in_front(occ: np.ndarray, occ_depth: np.ndarray, alpha: np.ndarray, depth: np.ndarray,
             margin_m: float = IN_FRONT_MARGIN_M) -> np.ndarray:
    """Which occluder pixels stand in front of the object -> bool [T, H, W]: all of them outside its rendered
    silhouette (alpha < 0.5) or without a known depth (0), else those nearer the camera than the object's render
    by more than margin_m (a held object hides the pads behind it: they are not in front of it; where a pad
    presses on it the two depths meet, and the render's depth is a few millimetres off). Depths: camera z, metres."""
    return (occ > 0) & ((occ_depth <= 0) | (alpha < 0.5) | ~(depth > 0) | (occ_depth < depth - margin_m))


def plate_error(frames: np.ndarray, plate: np.ndarray) -> np.ndarray:
    """The frame's largest channel difference from a static camera's plate -> int16 [T, H, W]."""
    return np.abs(frames.astype(np.int16) - plate[None].astype(np.int16)).max(-1)


def nearer_plate(plate_err: np.ndarray, render_err: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Where the frame is clearly nearer the plate than the object's render -> bool [T, H, W]: the plate valid and
    render_err above twice plate_err plus 8 %, so that an object coloured like what is behind it stays object."""
    return valid[None] & (render_err.astype(np.int16) > 2 * plate_err + 20)


def shows_plate(frames: np.ndarray, render_err: np.ndarray, plate: np.ndarray, valid: np.ndarray,
                threshold: float) -> np.ndarray:
    """Where a static camera sees its background plate rather than the object's render -> bool [T, H, W]: the
    frame within threshold (of 1.0, every channel) of the plate and `nearer_plate` (render_err: the frame's largest
    channel difference from the render, 255 off the silhouette).
    frames uint8 [T, H, W, 3], render_err uint8 [T, H, W], plate uint8 [H, W, 3], valid bool [H, W]."""
    plate_err = plate_error(frames, plate)
    return (plate_err <= threshold * 255) & nearer_plate(plate_err, render_err, valid)


class ModelMasks(NamedTuple):
    mask: np.ndarray  # soft mask uint8 [T, H, W] of the object's visible pixels
    front: np.ndarray  # uint8 [T, H, W] {0, 1}: `front_of_object` (zeros when opts.front_min_px is 0)
    gain: np.ndarray  # exposure gain float32 [T] (`exposure_gain`)
    occluders: np.ndarray | None  # kept in front, uint8 {0, 255} (`in_front` with occluder_depth; None without)
    depth: np.ndarray  # the render's z-depth float32 [T, H, W] in metres on its silhouette (alpha >= 0.5), 0 off it
    render_err: np.ndarray  # uint8 [T, H, W]: on the silhouette the frame's largest channel difference from the render
    rgb: np.ndarray  # the render itself, uint8 [T, H, W, 3], and its alpha float32 [T, H, W] (`exposure_gain` again
    alpha: np.ndarray  # with the gripper's shadow on the render: `augment.erase_stages.original_light`)


def masks_from_model(
    model, intr: Intrinsics, frames: np.ndarray, T_obj_cam: np.ndarray, held: np.ndarray, radius_m: float,
    opts: MaskOptions, occluders: np.ndarray | None = None, device: str = "cpu",
    occluder_depth: np.ndarray | None = None,
) -> ModelMasks:
    """One camera of one episode -> `ModelMasks`.

    frames uint8 [T, H, W, 3]; T_obj_cam [T, 4, 4]; held bool [T] (object in the gripper); radius_m the object's
    bounding radius; occluders uint8 [T, H, W] (> 0: in front of the object, never object) with their z-depth
    occluder_depth float [T, H, W] in metres (0: unknown, always in front).
    """
    rgb, alpha, depth = render_model(model, intr, T_obj_cam, opts.chunk_frames, device)
    if occluders is not None and occluder_depth is not None:
        occluders = in_front(occluders > 127, occluder_depth, alpha, depth).astype(np.uint8) * 255
    given = occluders
    front = np.zeros(alpha.shape, np.uint8)
    if opts.front_min_px > 0:
        front = front_of_object(frames, rgb, alpha, opts.front_threshold, opts.front_min_px)
        occluders = front * 255 if occluders is None else np.maximum(occluders, front * 255)
    z_origin = inv_T(T_obj_cam)[:, 2, 3]
    out = np.zeros(alpha.shape, np.uint8)
    diff = np.abs(frames.astype(np.int16) - rgb.astype(np.int16)).max(axis=-1)
    explained = ((alpha >= 0.5) & (diff <= opts.explain_threshold * 255)).astype(np.uint8)
    for t in range(len(alpha)):
        sil = alpha[t] >= 0.5
        if not sil.any():
            continue
        occ = None if occluders is None else (occluders[t] > 127).astype(np.uint8)
        if opts.grabcut_iters == 0:
            m = (sil & (occ == 0 if occ is not None else True)).astype(np.uint8)
        else:
            z = float(np.median(depth[t][sil])) if np.isfinite(depth[t][sil]).all() else float(z_origin[t])
            scale = opts.held_sigma_scale if held[t] else 1.0
            r = uncertainty_radius_px(intr, z, scale * opts.sigma_t_m, scale * opts.sigma_r_rad, radius_m,
                                      opts.n_sigma, max_px=opts.max_band_px)
            m = refine_mask(frames[t], alpha[t], r, occluder=occ, iters=opts.grabcut_iters, explained=explained[t],
                            min_sure_px=opts.min_sure_px)
        out[t] = feather(m)
        if occ is not None:
            out[t][occ > 0] = 0
    depth = np.where((alpha >= 0.5) & np.isfinite(depth), depth, 0.0).astype(np.float32)
    render_err = np.where(alpha >= 0.5, diff, 255).astype(np.uint8)
    return ModelMasks(out, front, exposure_gain(frames, rgb, alpha), given, depth, render_err, rgb, alpha)
