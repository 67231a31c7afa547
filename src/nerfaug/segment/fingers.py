"""The finger pixels a held object hid, predicted from a view in which they were visible.

A parallel-jaw gripper's fingers slide along the gripper frame's closing axis (nerfaug's convention: origin at the
tool centre point between the pads, +y the closing axis, +z the approach direction; `sim.gripper`). A wrist camera
is rigid on the gripper (`T_gripper_cam`), so the view of a finger at opening w is its view at a reference opening
w_ref moved by +-(w - w_ref) / 2 along y. The move's image shift depends on depth; each pixel's depth is taken
where its ray meets the plane y = +-(w / 2 + offset) (offset 0: the pads' inner faces). One backward map per
opening, so `cv2.remap` draws the reference view's gripper at any opening.

Erase uses it: where the original object hid the fingers, they are put back into the object-free frames (they
are there behind any narrower novel object, as in the lab's ground truth), instead of the background NeRF's table;
and it stores the visible fingers' depth on the same planes, so augment draws a wider novel object over them.
"""

from __future__ import annotations

import cv2
import numpy as np

from nerfaug.geometry.camera import project, rays_world


def finger_plane_points(intr, T_gripper_cam: np.ndarray, opening: float, offset: float = 0.0,
                        reach_m: float = 0.08) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each wrist pixel's ray meets its finger's plane y = side (opening / 2 + offset), gripper frame.
    -> points [H, W, 3] metres, side [H, W] (+1 / -1: the finger on that side of the tool centre point, by where
    the ray crosses the plane z = 0), valid bool [H, W] (met in front of the camera, within `reach_m` of the
    tool centre point along the approach axis)."""
    o, d = rays_world(intr, T_gripper_cam)  # gripper frame
    ahead = d[..., 2] > 1e-9
    s0 = np.where(ahead, -o[..., 2] / np.where(ahead, d[..., 2], 1.0), 0.0)
    side = np.sign(o[..., 1] + s0 * d[..., 1])
    dy = np.where(np.abs(d[..., 1]) > 1e-9, d[..., 1], 1e-9)
    s = (side * (0.5 * opening + offset) - o[..., 1]) / dy
    P = o + s[..., None] * d
    return P, side, ahead & (side != 0) & (s > 0) & (np.abs(P[..., 2]) <= reach_m)


def finger_map(intr, T_gripper_cam: np.ndarray, opening: float, ref_opening: float, offset: float = 0.0,
               reach_m: float = 0.08) -> tuple[np.ndarray, np.ndarray]:
    """Backward map from the view at `opening` to the view at `ref_opening` (metres): for each pixel, where the
    finger point it would show was seen at the reference opening. -> map float32 [H, W, 2] (cv2.remap pixel
    indices), valid bool [H, W] (`finger_plane_points` valid, and the point projects inside the reference image)."""
    return _map_from_points(intr, T_gripper_cam, *finger_plane_points(intr, T_gripper_cam, opening, offset, reach_m),
                            opening, ref_opening)


def _map_from_points(intr, T_gripper_cam, P, side, valid, opening: float, ref_opening: float):
    P = P.copy()
    P[..., 1] += side * 0.5 * (ref_opening - opening)
    R, t = T_gripper_cam[:3, :3], T_gripper_cam[:3, 3]
    p_cam = (P - t) @ R  # = R^T (P - t)
    uv = project(intr, np.where(p_cam[..., 2:3] > 1e-6, p_cam, 1.0)) - 0.5
    valid = valid & (p_cam[..., 2] > 1e-6)
    valid &= (uv[..., 0] >= 0) & (uv[..., 1] >= 0) & (uv[..., 0] <= intr.width - 1) & (uv[..., 1] <= intr.height - 1)
    return uv.astype(np.float32), valid


def warp_layer(ref_mask: np.ndarray, ref_rgb: np.ndarray, uv: np.ndarray, valid: np.ndarray):
    """Reference finger layer (bool [H, W], uint8 [H, W, 3]) through a `finger_map` -> (bool [H, W], uint8 [H, W, 3])."""
    m = cv2.remap(ref_mask.astype(np.float32), uv[..., 0], uv[..., 1], cv2.INTER_LINEAR) > 0.5
    rgb = cv2.remap(ref_rgb, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR)
    return m & valid, rgb


def reference_bin(gm) -> int:
    """The bin whose gripper is least hidden (the widest opening on ties): the fingers' reference view."""
    return int(np.lexsort((-gm.bin_opening, gm.hidden.reshape(len(gm.hidden), -1).sum(1)))[0])


def finger_layers(gm, opening: np.ndarray, intr, T_gripper_cam: np.ndarray, offset: float = 0.0,
                  step_m: float = 5e-4):
    """What a `GripperModel` says of each frame at its opening [T] (metres), one plane map per opening:

    - hidden mask bool [T, H, W] and rgb uint8 [T, H, W, 3]: the gripper behind whatever covers it, i.e. the
      reference bin's gripper moved to that opening where it was not gripper before (the fingers) and kept in
      place where it was (the palm, which does not move), less what is visible gripper in the frame's own bin;
    - depth float32 [T, H, W]: camera z-depth (metres) of the visible fingers on their planes, where a novel
      object's surface is nearer it is in front of them (a wider object hides the fingers that showed beside the
      original); 0 elsewhere: the palm (gripper or hidden in every bin), which nothing held gets in front of.

    All empty for a model without colours."""
    opening = np.asarray(opening, np.float64)
    T, (H, W) = len(opening), gm.masks.shape[1:]
    mask, rgb, depth = np.zeros((T, H, W), bool), np.zeros((T, H, W, 3), np.uint8), np.zeros((T, H, W), np.float32)
    if gm.medians is None:
        return mask, rgb, depth
    ref = reference_bin(gm)
    ref_mask, ref_rgb = gm.masks[ref], gm.medians[ref]
    fingers = gm.masks & ~np.logical_and.reduce(gm.masks | gm.hidden)  # per bin
    bins = gm.bin_of(opening)
    keys = np.round(opening / step_m).astype(np.int64)
    R, t = T_gripper_cam[:3, :3], T_gripper_cam[:3, 3]
    for key in np.unique(keys):
        w, sel = key * step_m, np.nonzero(keys == key)[0]
        P, side, valid = finger_plane_points(intr, T_gripper_cam, w, offset)
        moved, c = warp_layer(ref_mask, ref_rgb, *_map_from_points(intr, T_gripper_cam, P, side, valid, w,
                                                                    gm.bin_opening[ref]))
        moved &= ~ref_mask
        mask[sel] = (moved | ref_mask)[None] & ~gm.masks[bins[sel]]
        rgb[sel] = np.where(moved[..., None], c, ref_rgb)
        z = ((P - t) @ R)[..., 2]
        depth[sel] = np.where(fingers[bins[sel]] & (valid & (z > 0))[None], z[None], 0.0)
    return mask, rgb, depth
