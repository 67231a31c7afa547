"""A static camera's background plate: the per-pixel median of its object-free observations.

For a camera that never moves, the image-based background model is exact: every pixel's background is what
it shows whenever neither the object nor the robot covers it, and across episodes (the object starts elsewhere
each time) almost every pixel is uncovered often. Pixels seen fewer than `min_obs` times are not valid and
are filled by the background NeRF instead.
"""

from __future__ import annotations

import numpy as np


def estimate_plate(frames: np.ndarray, excluded: np.ndarray, min_obs: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """frames uint8 [N, H, W, 3], excluded bool [N, H, W] (object / robot) -> (plate uint8 [H, W, 3], valid [H, W])."""
    if frames.shape[:3] != excluded.shape:
        raise ValueError(f"estimate_plate: frames {frames.shape[:3]} and exclusion masks {excluded.shape} disagree")
    x = frames.astype(np.float32)
    x[excluded] = np.nan
    count = (~excluded).sum(axis=0)
    valid = count >= min_obs
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns are the invalid pixels
            med = np.nanmedian(x, axis=0)
    plate = np.where(valid[..., None], np.nan_to_num(med), 0).round().clip(0, 255).astype(np.uint8)
    return plate, valid
