"""From a capture to training tensors: checks, the training frame, rays that can see the object, visual hull."""

from __future__ import annotations

import dataclasses
import hashlib

import cv2
import numpy as np
import torch

from nerfaug.data.errors import CaptureError
from nerfaug.geometry.camera import Intrinsics, pixel_centers, rays_cam, unproject
from nerfaug.geometry.se3 import inv_T, make_T, validate_T
from nerfaug.nerf.render import ray_aabb


def check_capture(capture) -> None:
    """Raise CaptureError naming the field when a capture cannot train an object model."""
    images = np.asarray(capture.images) if capture.images is not None else None
    if images is None or images.ndim != 4 or images.shape[0] == 0:
        raise CaptureError(f"capture: field 'images': found {None if images is None else images.shape}, expected "
                           "[N, H, W, 3] uint8 with N >= 1 frames (the capture has no frames)")
    if images.shape[-1] != 3 or images.dtype != np.uint8:
        raise CaptureError(f"capture: field 'images': found shape {images.shape} dtype {images.dtype}, expected "
                           "[N, H, W, 3] uint8")
    n = images.shape[0]
    T = np.asarray(capture.T_world_cam)
    if T.shape != (n, 4, 4):
        raise CaptureError(f"capture: field 'T_world_cam': found shape {T.shape}, expected ({n}, 4, 4)")
    try:
        validate_T(T, "capture: field 'T_world_cam'")
    except ValueError as e:
        raise CaptureError(str(e)) from None
    if len(capture.intrinsics) != n:
        raise CaptureError(f"capture: field 'intrinsics': found {len(capture.intrinsics)}, expected {n} (one a frame)")
    for i, intr in enumerate(capture.intrinsics):
        if (intr.height, intr.width) != images.shape[1:3]:
            raise CaptureError(f"capture: frame {i}: image is {images.shape[2]}x{images.shape[1]} but its "
                               f"intrinsics say {intr.width}x{intr.height} (w x h); fix w/h in transforms.json")
    if capture.masks is not None and np.asarray(capture.masks).shape != images.shape[:3]:
        raise CaptureError(f"capture: field 'masks': found shape {np.asarray(capture.masks).shape}, expected "
                           f"{images.shape[:3]}")
    roi = capture.roi
    if roi is None:
        raise CaptureError("capture: field 'roi': found nothing, expected the object's box and support plane "
                           "(roi.json beside transforms.json, or pass --roi)")
    lo, hi = np.asarray(roi.box_min, float), np.asarray(roi.box_max, float)
    top = hi[2] + (roi.T_world_obj[2, 3] if roi.T_world_obj is not None else 0.0)  # world z of the box top
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(np.r_[lo, hi, roi.support_z])):
        raise CaptureError(f"capture: field 'roi': found box_min={lo.tolist()}, box_max={hi.tolist()}, expected two "
                           "finite 3-vectors")
    if np.any(hi <= lo) or top <= roi.support_z:
        raise CaptureError(f"capture: field 'roi': the box {lo.tolist()} .. {hi.tolist()} above the support plane "
                           f"z = {roi.support_z} is empty; expected box_min < box_max and box_max.z > support_z")


def capture_hash(capture) -> str:
    h = hashlib.sha256()
    for a in (capture.images, capture.T_world_cam, capture.masks):
        if a is not None:
            a = np.ascontiguousarray(a)
            h.update(str(a.shape).encode() + a.tobytes())
    h.update(repr([i.to_dict() for i in capture.intrinsics]).encode())
    r = capture.roi
    h.update(repr((list(map(float, r.box_min)), list(map(float, r.box_max)), float(r.support_z))).encode())
    return "sha256:" + h.hexdigest()


def resize_capture(capture, resolution: int):
    """Frames whose longer side exceeds `resolution` are resampled (area filter); intrinsics follow."""
    H, W = capture.images.shape[1:3]
    if resolution <= 0 or max(H, W) <= resolution:
        return capture
    s = resolution / max(H, W)
    w, h = max(1, round(W * s)), max(1, round(H * s))
    imgs = np.stack([cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA) for im in capture.images])
    masks = None
    if capture.masks is not None:
        masks = np.stack([cv2.resize(m, (w, h), interpolation=cv2.INTER_AREA) for m in capture.masks])
        masks = np.where(masks >= 128, 255, 0).astype(np.uint8)
    intr = [i.scaled(w, h) for i in capture.intrinsics]
    return dataclasses.replace(capture, images=imgs, masks=masks, intrinsics=intr, depths=None)


@dataclasses.dataclass
class TrainRays:
    """Every pixel of the training frames (P rays, F frames); `box` lists those crossing the padded field box."""

    frame: torch.Tensor  # [P] long, index into T_obj_cam
    d_cam: torch.Tensor  # [P, 3] unit directions in the camera frame
    z_scale: torch.Tensor  # [P] z-depth per unit distance along the ray (= d_cam[:, 2])
    rgb: torch.Tensor  # [P, 3] float32 in [0, 1]
    mask: torch.Tensor | None  # [P] float32: 1 object, 0 background, -1 ignore (the mask's boundary band)
    box: torch.Tensor  # [Q] long: indices of the rays that cross the padded field box (the others: background)


def masks_from_depth(capture, min_height_m: float = 0.002, grow_px: int = 0) -> np.ndarray:
    """Object masks of an RGB-D capture: pixels whose depth point lies inside the ROI box and more than
    `min_height_m` above the support plane (depth 0 = unknown = not the object). uint8 [N, H, W], 255 = object,
    grown by `grow_px`. Not grown by default: training already leaves a 1-px band at the boundary out of the alpha
    loss and dilates the masks by 2 px for the visual hull (which so never cuts the base band under the height);
    grown by 1 px, the white plate's NeRF came out fat (static-camera silhouette IoU 0.893 vs 0.918 ungrown)."""
    roi = capture.roi
    if roi is None or capture.depths is None:
        raise CaptureError("capture: masks from depth need the capture's 'depths' and its ROI (roi.json)")
    T_box_world = inv_T(roi.T_world_obj) if roi.T_world_obj is not None else np.eye(4)
    k = np.ones((2 * grow_px + 1, 2 * grow_px + 1), np.uint8)
    out = np.zeros(np.shape(capture.depths), np.uint8)
    for i, (d, intr, T) in enumerate(zip(capture.depths, capture.intrinsics, np.asarray(capture.T_world_cam))):
        p_cam = unproject(intr, pixel_centers(intr), d)
        p_w = p_cam @ T[:3, :3].T + T[:3, 3]
        p_b = p_w @ T_box_world[:3, :3].T + T_box_world[:3, 3]
        in_box = ((p_b >= roi.box_min) & (p_b <= roi.box_max)).all(-1)
        m = (d > 0) & in_box & (p_w[..., 2] > roi.support_z + min_height_m)
        out[i] = cv2.dilate(m.astype(np.uint8), k) * 255 if grow_px > 0 else m.astype(np.uint8) * 255
    return out


def training_frame(roi) -> np.ndarray:
    """T_world_obj for training: the ROI's object frame when given, else the world's axes at the box's centre
    on the support plane."""
    if roi.T_world_obj is not None:
        return np.array(roi.T_world_obj, dtype=np.float64)
    lo, hi = np.asarray(roi.box_min, float), np.asarray(roi.box_max, float)
    return make_T(np.eye(3), [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, float(roi.support_z)])


def field_box(roi, T_world_obj: np.ndarray, support_margin: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The ROI above the support plane (+ margin), in the object frame."""
    off = np.zeros(3) if roi.T_world_obj is not None else T_world_obj[:3, 3]  # an oriented box is already there
    lo = np.asarray(roi.box_min, float) - off
    hi = np.asarray(roi.box_max, float) - off
    lo[2] = max(lo[2], support_margin)
    if hi[2] <= lo[2]:
        raise CaptureError(f"capture: field 'roi': box top z = {roi.box_max[2]} is not above the support plane "
                           f"z = {roi.support_z} + margin {support_margin} m")
    return torch.tensor(lo, dtype=torch.float32), torch.tensor(hi, dtype=torch.float32)


def build_rays(capture, frames: np.ndarray, T_obj_cam: np.ndarray, box_lo, box_hi, pad: float) -> TrainRays:
    parts = {k: [] for k in ("frame", "d", "rgb", "mask", "box")}
    offset = 0
    lo, hi = box_lo.double() - pad, box_hi.double() + pad
    for j, i in enumerate(frames):
        intr: Intrinsics = capture.intrinsics[i]
        d_cam = torch.as_tensor(rays_cam(intr)).reshape(-1, 3)
        d_cam = d_cam / d_cam.norm(dim=-1, keepdim=True)
        T = torch.as_tensor(T_obj_cam[j])
        d = d_cam @ T[:3, :3].T
        t0, t1 = ray_aabb(T[:3, 3].expand_as(d), d, lo, hi)
        parts["box"].append(torch.nonzero(t1 > t0).squeeze(-1) + offset)
        offset += d.shape[0]
        parts["frame"].append(torch.full((d.shape[0],), j, dtype=torch.long))
        parts["d"].append(d_cam.float())
        parts["rgb"].append(torch.as_tensor(capture.images[i].reshape(-1, 3)))
        if capture.masks is not None:
            parts["mask"].append(torch.as_tensor(_mask_targets(capture.masks[i]).reshape(-1)))
    d_cam = torch.cat(parts["d"])
    return TrainRays(torch.cat(parts["frame"]), d_cam, d_cam[:, 2].clone(), torch.cat(parts["rgb"]).float() / 255,
                     torch.cat(parts["mask"]) if parts["mask"] else None, torch.cat(parts["box"]))


def _mask_targets(mask: np.ndarray) -> np.ndarray:
    """1 inside, 0 outside, -1 on the one-pixel band around the boundary (binary masks cannot say coverage)."""
    m = (mask >= 128).astype(np.uint8)
    k = np.ones((3, 3), np.uint8)
    band = cv2.dilate(m, k) != cv2.erode(m, k)
    return np.where(band, -1.0, m.astype(np.float32)).astype(np.float32)


@torch.no_grad()
def visual_hull(centres: torch.Tensor, capture, frames, T_obj_cam: np.ndarray, dilate_px: int = 2,
                min_votes: int = 2) -> torch.Tensor:
    """Cells [X, Y, Z, 3] -> keep [X, Y, Z]: carved where >= min_votes views see them outside their (dilated) mask."""
    from nerfaug.nerf.raymarch import _distort_torch

    pts = centres.reshape(-1, 3).float()
    votes = torch.zeros(pts.shape[0], dtype=torch.int32)
    alive = torch.arange(pts.shape[0])  # cells not carved yet: later views only look at these
    k = np.ones((2 * dilate_px + 1,) * 2, np.uint8)
    for j, i in enumerate(frames):
        intr = capture.intrinsics[i]
        m = torch.as_tensor(cv2.dilate((capture.masks[i] >= 128).astype(np.uint8), k) > 0)
        T_cam_obj = torch.as_tensor(inv_T(T_obj_cam[j]), dtype=torch.float32)
        p = pts[alive] @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
        z = p[:, 2]
        front = z > 1e-3
        zs = torch.where(front, z, torch.ones_like(z))
        xn, yn = p[:, 0] / zs, p[:, 1] / zs
        if intr.has_distortion:
            xn, yn = _distort_torch(intr, xn, yn)
        u = torch.floor(intr.fx * xn + intr.cx).long()
        v = torch.floor(intr.fy * yn + intr.cy).long()
        inimg = front & (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
        outside = inimg & ~m[v.clamp(0, intr.height - 1), u.clamp(0, intr.width - 1)]
        votes[alive] += outside.int()
        alive = alive[votes[alive] < min_votes]
    return (votes < min_votes).reshape(centres.shape[:-1])


def plane_extent(rays: TrainRays, T_obj_cam: torch.Tensor, box_lo, box_hi) -> tuple[torch.Tensor, torch.Tensor]:
    """xy bounds of where the training rays meet the support plane (robust percentiles), for the texture."""
    T = T_obj_cam[rays.frame[rays.box]]
    d = (T[:, :3, :3] @ rays.d_cam[rays.box].double()[..., None])[..., 0]
    o = T[:, :3, 3]
    down = d[:, 2] < -1e-6
    t = -o[down, 2] / d[down, 2]
    p = (o[down] + t[:, None] * d[down])[:, :2]
    if p.shape[0] < 10:
        return box_lo[:2] - 0.1, box_hi[:2] + 0.1
    q = torch.quantile(p[torch.randperm(p.shape[0])[:100000]], torch.tensor([0.005, 0.995], dtype=p.dtype), dim=0)
    size = float((box_hi - box_lo)[:2].max())
    lo = torch.maximum(q[0], box_lo[:2].double() - 4 * size)
    hi = torch.minimum(q[1], box_hi[:2].double() + 4 * size)
    return lo.float() - 0.01, hi.float() + 0.01
