"""Image metrics the benchmarks share: PSNR, masked (region) PSNR, SSIM, mask IoU, on uint8 frames.

PSNR, SSIM (Wang et al. 2004, 11x11 gaussian window, sigma 1.5, valid windows) and IoU are the object NeRF's
own (`nerfaug.nerf.metrics`), re-exported here so every figure of the project is computed by one function.
What is added: the PSNR of a pixel region pooled over many frames, mask dilation, and `frame_fidelity`, the
per-episode comparison of an augmented (or baseline) episode against the lab's ground truth.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from nerfaug.nerf.metrics import mask_iou, psnr, ssim

__all__ = ["psnr", "ssim", "mask_iou", "psnr_from_mse", "masked_sq_error", "dilate", "frame_fidelity", "error_split",
           "ERROR_REGIONS"]


def psnr_from_mse(mse: float, peak: float = 1.0) -> float:
    """10 log10(peak^2 / mse) in dB; +inf for mse == 0 (identical), nan for a nan mse (nothing compared)."""
    if math.isnan(mse):
        return float("nan")
    return float("inf") if mse <= 0 else 10.0 * math.log10(peak ** 2 / mse)


def masked_sq_error(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> tuple[float, int]:
    """Sum of squared errors (images in [0, 1]) over the masked pixels and all channels, and the number of
    values summed. a, b: [..., H, W, C] (uint8 is scaled by 1/255); mask: bool [..., H, W]. Pool these over
    frames and take psnr_from_mse(sum / count) for a region PSNR that tiny regions cannot dominate."""
    a, b, mask = np.asarray(a), np.asarray(b), np.asarray(mask, dtype=bool)
    if a.shape != b.shape or a.shape[:-1] != mask.shape:
        raise ValueError(f"masked_sq_error: images {a.shape}, {b.shape} and mask {mask.shape} must agree "
                         "([..., H, W, C] and [..., H, W])")
    scale = 1 / 255 if a.dtype == np.uint8 else 1.0
    d = (a[mask].astype(np.float64) - b[mask].astype(np.float64)) * scale
    return float((d ** 2).sum()), int(d.size)


def dilate(mask: np.ndarray, px: int) -> np.ndarray:
    """Grow a bool mask [..., H, W] by `px` pixels (square structuring element, 8-connected); px = 0: unchanged."""
    import cv2

    m = np.asarray(mask, dtype=bool)
    if px < 0:
        raise ValueError(f"dilate: px must be >= 0, got {px}")
    if px == 0:
        return m.copy()
    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    flat = m.reshape(-1, *m.shape[-2:]).astype(np.uint8)
    return np.stack([cv2.dilate(x, k) > 0 for x in flat]).reshape(m.shape)


def frame_fidelity(pred: np.ndarray, gt: np.ndarray, pred_mask: np.ndarray, gt_mask: np.ndarray,
                   dilate_px: int = 3) -> dict:
    """Compare frames against ground truth. pred, gt: uint8 [T, H, W, 3]; pred_mask, gt_mask: uint8 [T, H, W]
    (255 = the object; > 127 counts as object). Returns:
    psnr and ssim (means over the frames where either mask is non-empty, `object_frames` of them, of the full-frame
    figures: a frame without the object in view is identical in both and would add 120 dB; nan if none),
    per_frame_psnr (every frame), region_sse / region_count (squared
    error inside dilate(pred_mask | gt_mask, dilate_px), to pool over episodes), region_psnr (of this episode),
    iou (mean over frames where either mask is non-empty; nan if none), iou_frames (how many), inter / union
    (pixel counts summed over frames, for an IoU pooled over episodes)."""
    pred, gt = np.asarray(pred), np.asarray(gt)
    if pred.shape != gt.shape or pred.ndim != 4 or pred.dtype != np.uint8 or gt.dtype != np.uint8:
        raise ValueError(f"frame_fidelity: need two uint8 [T, H, W, 3] arrays of one shape, got {pred.shape} "
                         f"{pred.dtype} and {gt.shape} {gt.dtype}")
    if pred_mask.shape != pred.shape[:3] or gt_mask.shape != pred.shape[:3]:
        raise ValueError(f"frame_fidelity: masks {pred_mask.shape}, {gt_mask.shape} must be [T, H, W] = "
                         f"{pred.shape[:3]}")
    a = torch.from_numpy(pred).float() / 255
    b = torch.from_numpy(gt).float() / 255
    psnrs = [float(psnr(a[t], b[t])) for t in range(len(a))]
    pm, gm = pred_mask > 127, gt_mask > 127
    seen = [t for t in range(len(pm)) if pm[t].any() or gm[t].any()]
    ssims = [float(ssim(a[t], b[t])) for t in seen]
    region = dilate(pm | gm, dilate_px)
    sse, n = masked_sq_error(pred, gt, region)
    ious = [float(mask_iou(torch.from_numpy(pm[t]).float(), torch.from_numpy(gm[t]).float())) for t in seen]
    mean = lambda v: float(np.mean(v)) if len(v) else float("nan")  # noqa: E731
    return {"psnr": mean([psnrs[t] for t in seen]), "ssim": mean(ssims), "object_frames": len(seen),
            "region_sse": sse, "region_count": n,
            "region_psnr": psnr_from_mse(sse / n) if n else float("nan"),
            "iou": float(np.mean(ious)) if ious else float("nan"), "iou_frames": len(ious), "frames": len(psnrs),
            "inter": int((pm & gm).sum()), "union": int((pm | gm).sum()),
            "per_frame_psnr": psnrs}


ERROR_REGIONS = ("object", "fill", "gripper", "rest")


def error_split(pred: np.ndarray, gt: np.ndarray, pred_mask: np.ndarray, gt_mask: np.ndarray,
                object_mask: np.ndarray, gripper_mask: np.ndarray, dilate_px: int = 3) -> dict:
    """Where an augmented episode's squared error lies, over the frames `frame_fidelity` averages (either novel
    mask non-empty). Disjoint regions, each taking what the ones before it left: object = dilate(pred_mask |
    gt_mask), fill = dilate(object_mask) (erase's mask of the original: the pixels its fill made), gripper =
    dilate(gripper_mask) (erase's occluder mask: the fingers the novel object moved), rest = everything else.
    pred, gt uint8 [T, H, W, 3]; masks uint8 [T, H, W] (> 127 counts) -> {"sse": {region: sum}, "count":
    {region: values}} in [0, 1] units, to pool over episodes; the share of a region is its sse over the sum."""
    shapes = {np.shape(m) for m in (pred_mask, gt_mask, object_mask, gripper_mask)}
    if np.shape(pred) != np.shape(gt) or np.ndim(pred) != 4 or shapes != {np.shape(pred)[:3]}:
        raise ValueError(f"error_split: frames {np.shape(pred)}, {np.shape(gt)} must be one [T, H, W, 3] shape and "
                         f"the four masks [T, H, W] = {np.shape(pred)[:3]}, got {sorted(shapes)}")
    pm, gm = np.asarray(pred_mask) > 127, np.asarray(gt_mask) > 127
    seen = (pm | gm).any(axis=(1, 2))
    left = np.ones(pm[seen].shape, bool)
    sse, count = {}, {}
    for name, m in zip(ERROR_REGIONS, (pm | gm, np.asarray(object_mask) > 127, np.asarray(gripper_mask) > 127, None)):
        region = left.copy() if m is None else dilate(m[seen], dilate_px) & left
        left &= ~region
        sse[name], count[name] = masked_sq_error(np.asarray(pred)[seen], np.asarray(gt)[seen], region)
    return {"sse": sse, "count": count}
