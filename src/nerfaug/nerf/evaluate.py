"""Held-out evaluation of an object model against object-only ground truth (or the capture's masks)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from nerfaug.geometry.se3 import inv_T
from nerfaug.nerf.metrics import mask_iou, psnr, rgba_psnr, ssim

GT_DIR = "gt_object_rgba"  # the lab's layout: <capture>/gt_object_rgba/<image name>, RGBA PNG (evaluation only)


def load_gt_rgba(capture_dir: Path, names: list[str], frames) -> tuple[np.ndarray, np.ndarray] | None:
    """Object-only ground truth for `frames` -> (straight rgb float [N, H, W, 3], alpha float [N, H, W]) or None."""
    import cv2

    rgbs, alphas = [], []
    for i in frames:
        p = Path(capture_dir) / GT_DIR / Path(names[i]).name
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED) if p.is_file() else None
        if img is None or img.ndim != 3 or img.shape[2] != 4:
            return None
        rgbs.append(cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2RGB).astype(np.float32) / 255)
        alphas.append(img[..., 3].astype(np.float32) / 255)
    return np.stack(rgbs), np.stack(alphas)


def holdout_frames(model, capture) -> np.ndarray:
    """The frames the model held out when trained on this capture (every 8th frame for another capture)."""
    from nerfaug.nerf.prepare import capture_hash

    cap = model.provenance.get("capture", {})
    if cap.get("content_hash") == capture_hash(capture) and cap.get("holdout_frames"):
        return np.asarray(cap["holdout_frames"], dtype=int)
    return np.arange(0, len(capture.images), 8)


@torch.no_grad()
def evaluate_views(model, capture, frames, gt: tuple[np.ndarray, np.ndarray] | None = None, batch: int = 16) -> dict:
    """Render `frames` of `capture` and score them. gt: object-only (rgb, alpha) for those frames; without it
    the capture's masks are the alpha and image * mask the colour (object pixels only, no anti-aliasing).
    Metrics (means over frames): psnr_rgba (premultiplied, whole frame), ssim (premultiplied), iou (alpha > 0.5),
    psnr_masked (straight colour inside the ground-truth mask), render_fps."""
    frames = np.asarray(frames, dtype=int)
    if gt is None:
        if capture.masks is None:
            raise ValueError("evaluate: the capture has no masks and no object-only ground truth was given; pass "
                             f"a capture with masks/ or {GT_DIR}/ beside its images")
        a = capture.masks[frames].astype(np.float32) / 255
        gt = (capture.images[frames].astype(np.float32) / 255 * a[..., None], a)
    rgb_gt, a_gt = (torch.as_tensor(x, device=model.device) for x in gt)
    intr = capture.intrinsics
    T = inv_T(model.T_world_obj_capture) @ np.asarray(capture.T_world_cam)[frames]
    out = {k: [] for k in ("psnr_rgba", "ssim", "iou", "psnr_masked")}
    seconds = 0.0
    for s in range(0, len(frames), batch):
        sl = slice(s, s + batch)
        same = all(intr[i] == intr[frames[s]] for i in frames[sl])
        groups = [list(range(len(frames)))[sl]] if same else [[j] for j in range(len(frames))[sl]]
        for g in groups:
            t0 = time.perf_counter()
            rgb, alpha, _ = model.render(intr[frames[g[0]]], T[g])
            seconds += time.perf_counter() - t0
            for k, j in enumerate(g):
                m = a_gt[j] > 0.5
                out["psnr_rgba"].append(float(rgba_psnr(rgb[k], alpha[k], rgb_gt[j], a_gt[j])))
                out["ssim"].append(float(ssim(rgb[k] * alpha[k, ..., None], rgb_gt[j] * a_gt[j, ..., None])))
                out["iou"].append(float(mask_iou(alpha[k], a_gt[j])))
                out["psnr_masked"].append(float(psnr(rgb[k][m], rgb_gt[j][m])) if bool(m.any()) else float("nan"))
    res = {k: float(np.nanmean(v)) for k, v in out.items()}
    res.update({"frames": frames.tolist(), "per_frame": out, "render_fps": len(frames) / max(seconds, 1e-9)})
    return res
