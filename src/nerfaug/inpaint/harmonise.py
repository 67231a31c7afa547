"""Match a rendered fill to the frame around the hole: per-pixel gain carried in from the hole's border.

The background NeRF renders the scene as it is on average; a frame has its own shading there: the gripper's
moving shadow crossing the hole, exposure, a NeRF colour bias. On a ring just outside the hole both are known,
so the log ratio `log(frame) - log(render)` is measured there and inpainted (Telea) across the hole, then the
render is multiplied by it: a shadow edge entering the hole is continued into it, a bias is removed. It is
Poisson-style blending with a multiplicative model, computed with OpenCV's fast marching.
"""

from __future__ import annotations

import cv2
import numpy as np

from nerfaug.segment.refine import _disk


def harmonise(frame: np.ndarray, render: np.ndarray, region: np.ndarray, ring_valid: np.ndarray,
              ring_px: int = 3, max_gain: float = 4.0) -> np.ndarray:
    """frame, render uint8 [H, W, 3] (render valid on region and its ring), region bool [H, W] (the hole),
    ring_valid bool [H, W] (pixels that may be measured: not object, not gripper) -> adjusted render uint8."""
    if not region.any():
        return render
    ring = (cv2.dilate(region.astype(np.uint8), _disk(ring_px)) > 0) & ~region & ring_valid
    if ring.sum() < 4:
        return render
    # Only the hole's neighbourhood: fast marching costs by the unknown pixels, and far ones do not reach the hole.
    ys, xs = np.nonzero(region)
    m = 2 * ring_px + 4
    y0, y1, x0, x1 = max(ys.min() - m, 0), ys.max() + 1 + m, max(xs.min() - m, 0), xs.max() + 1 + m
    out = render.copy()
    out[y0:y1, x0:x1] = _harmonise_crop(frame[y0:y1, x0:x1], render[y0:y1, x0:x1], region[y0:y1, x0:x1],
                                        ring[y0:y1, x0:x1], ring_px, max_gain)
    return out


def _harmonise_crop(frame, render, region, ring, ring_px, max_gain):
    eps = 4.0
    lim = float(np.log(max_gain))
    log_r = np.log(frame.astype(np.float32) + eps) - np.log(render.astype(np.float32) + eps)
    # OpenCV's fast marching is reliable on 8-bit images only: the log gain is quantised to 2 lim / 255
    # (about 1 % for a gain limit of 4), far below what the eye or PSNR notice.
    q = np.round((np.clip(log_r, -lim, lim) + lim) * (255 / (2 * lim))).astype(np.uint8)
    q = np.where(ring[..., None], q, 0).astype(np.uint8)
    unknown = (~ring).astype(np.uint8)
    gain = cv2.inpaint(q, unknown, ring_px + 1, cv2.INPAINT_TELEA).astype(np.float32) * (2 * lim / 255) - lim
    out = (render.astype(np.float32) + eps) * np.exp(gain) - eps
    return np.where(region[..., None], out.clip(0, 255) + 0.5, render).astype(np.uint8)
