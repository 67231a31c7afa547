"""The cheap fill and the baseline to beat: OpenCV inpainting (Telea's fast marching, Navier-Stokes)."""

from __future__ import annotations

import cv2
import numpy as np

METHODS = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS}


def fill_opencv(image: np.ndarray, mask: np.ndarray, method: str = "telea", radius_px: float = 3.0) -> np.ndarray:
    """image uint8 [H, W, 3] RGB, mask [H, W] (> 0: fill) -> uint8 [H, W, 3] with the masked pixels inpainted."""
    if method not in METHODS:
        raise ValueError(f"fill_opencv: method {method!r} is not one of {sorted(METHODS)}")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"fill_opencv: expected a uint8 [H, W, 3] image, got {image.dtype} {image.shape}")
    if mask.shape != image.shape[:2]:
        raise ValueError(f"fill_opencv: mask {mask.shape} does not match the image {image.shape[:2]}")
    m = (mask > 0).astype(np.uint8)
    if not m.any():
        return image.copy()
    return cv2.inpaint(np.ascontiguousarray(image), m, float(radius_px), METHODS[method])


def fill_video_opencv(frames: np.ndarray, masks: np.ndarray, method: str = "telea", radius_px: float = 3.0) -> np.ndarray:
    """frames uint8 [T, H, W, 3], masks [T, H, W] -> filled uint8 [T, H, W, 3], frame by frame."""
    return np.stack([fill_opencv(f, m, method, radius_px) for f, m in zip(frames, masks)]) if len(frames) else frames.copy()
