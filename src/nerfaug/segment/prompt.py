"""Masks without a model of the original object: a prompt -> GrabCut -> tracked through the video.

Prompts: a box or points on the first frame of an episode (`Prompt`), or the object's box in its own frame
projected through the pose chain into every frame (`roi_boxes`). Tracking warps the previous mask by dense
optical flow (DIS) and re-segments it with GrabCut in a band of `band_px` (`refine.refine_mask`), so drift is
corrected by the image every frame; a projected ROI box, when given, bounds the mask in every frame.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np

from nerfaug.geometry.camera import Intrinsics, project
from nerfaug.geometry.se3 import inv_T
from nerfaug.segment.refine import _disk, grabcut, largest_components, refine_mask


@dataclasses.dataclass(frozen=True)
class Prompt:
    """Where the object is on an episode's first frame: a box (x0, y0, x1, y1) in pixels and/or points (x, y)."""

    box_xyxy: tuple[float, float, float, float] | None = None
    points_xy: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if self.box_xyxy is None and not self.points_xy:
            raise ValueError("Prompt: give a box (x0, y0, x1, y1) or at least one point (x, y)")
        if self.box_xyxy is not None:
            x0, y0, x1, y1 = self.box_xyxy
            if not (x1 > x0 and y1 > y0):
                raise ValueError(f"Prompt: box {self.box_xyxy} must have x1 > x0 and y1 > y0")

    def check(self, width: int, height: int, where: str) -> None:
        """Raise naming `where` when the prompt is not inside the image of width x height."""
        if self.box_xyxy is not None:
            x0, y0, x1, y1 = self.box_xyxy
            if x0 < 0 or y0 < 0 or x1 > width or y1 > height:
                raise ValueError(f"{where}: prompt box {self.box_xyxy} is outside the {width}x{height} image "
                                 f"(pixels are 0..{width} x 0..{height})")
        for x, y in self.points_xy:
            if not (0 <= x < width and 0 <= y < height):
                raise ValueError(f"{where}: prompt point ({x}, {y}) is outside the {width}x{height} image")


def load_prompts(path: str | Path) -> dict[int, Prompt]:
    """JSON {"<episode index>": {"box": [x0, y0, x1, y1]} | {"points": [[x, y], ...]}, ...} -> prompts."""
    try:
        raw = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"prompts file {path}: unreadable ({e}); expected JSON {{episode: {{box | points}}}}")
    out = {}
    for k, v in raw.items():
        try:
            out[int(k)] = Prompt(tuple(v["box"]) if v.get("box") else None,
                                 tuple(tuple(p) for p in v.get("points", ())))
        except (TypeError, ValueError, AttributeError) as e:
            raise ValueError(f"prompts file {path}: episode {k!r}: {e}") from None
    return out


def segment_prompt(image: np.ndarray, prompt: Prompt, iters: int = 5, point_margin_px: int = 12) -> np.ndarray:
    """First-frame mask uint8 [H, W] {0, 1} from a box (GrabCut's rectangle) and/or points (sure seeds)."""
    H, W = image.shape[:2]
    if prompt.box_xyxy is not None:
        x0, y0, x1, y1 = (int(round(v)) for v in prompt.box_xyxy)
    else:
        pts = np.asarray(prompt.points_xy)
        x0, y0 = (np.floor(pts.min(0)) - point_margin_px).astype(int)
        x1, y1 = (np.ceil(pts.max(0)) + 1 + point_margin_px).astype(int)
    x0, y0, x1, y1 = max(0, x0), max(0, y0), min(W, x1), min(H, y1)
    tri = np.full((H, W), cv2.GC_BGD, np.uint8)
    tri[y0:y1, x0:x1] = cv2.GC_PR_FGD if prompt.box_xyxy is not None else cv2.GC_PR_BGD
    seeds = np.zeros((H, W), np.uint8)
    for x, y in prompt.points_xy:
        cv2.circle(seeds, (int(x), int(y)), 2, 1, -1)
    tri[seeds > 0] = cv2.GC_FGD
    m = grabcut(image, tri, iters)
    return largest_components(m, seeds if seeds.any() else m)


def roi_boxes(intr: Intrinsics, T_obj_cam: np.ndarray, box_min: np.ndarray, box_max: np.ndarray,
              margin_px: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Project the object-frame box [box_min, box_max] (metres) into every frame.

    T_obj_cam [T, 4, 4] -> boxes float [T, 4] (x0, y0, x1, y1, clipped to the image, grown by margin_px) and
    visible bool [T] (all corners in front of the camera and the box overlaps the image).
    """
    c = np.array(np.meshgrid(*zip(box_min, box_max), indexing="ij")).reshape(3, -1).T  # [8, 3]
    T_cam_obj = inv_T(T_obj_cam)
    p = np.einsum("tij,nj->tni", T_cam_obj[:, :3, :3], c) + T_cam_obj[:, None, :3, 3]
    front = (p[..., 2] > 1e-3).all(axis=1)
    uv = project(intr, np.where(p[..., 2:3] > 1e-3, p, 1.0))
    lo, hi = uv.min(axis=1) - margin_px, uv.max(axis=1) + margin_px
    boxes = np.concatenate([np.clip(lo, 0, [intr.width, intr.height]), np.clip(hi, 0, [intr.width, intr.height])], 1)
    visible = front & (boxes[:, 2] - boxes[:, 0] >= 1) & (boxes[:, 3] - boxes[:, 1] >= 1)
    return boxes, visible


def _box_mask(box: np.ndarray, H: int, W: int) -> np.ndarray:
    m = np.zeros((H, W), np.uint8)
    x0, y0 = int(np.floor(box[0])), int(np.floor(box[1]))
    m[max(0, y0):int(np.ceil(box[3])), max(0, x0):int(np.ceil(box[2]))] = 1
    return m


def track(frames: np.ndarray, first_mask: np.ndarray, band_px: float = 4.0, iters: int = 2,
          boxes: np.ndarray | None = None, visible: np.ndarray | None = None,
          occluders: np.ndarray | None = None) -> np.ndarray:
    """Propagate a mask through a video: flow-warp the previous mask, re-segment it in a band of band_px.

    frames uint8 [T, H, W, 3], first_mask {0, 1} [H, W] -> masks uint8 [T, H, W] {0, 1}. Optional per-frame
    boxes [T, 4] / visible [T] (`roi_boxes`) bound the mask and restart a lost track; occluders [T, H, W] are
    never object.
    """
    T, H, W = frames.shape[:3]
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    grid = np.stack(np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32)), -1)
    out = np.zeros((T, H, W), np.uint8)
    out[0] = first_mask
    gray_prev = cv2.cvtColor(frames[0], cv2.COLOR_RGB2GRAY)
    for t in range(1, T):
        gray = cv2.cvtColor(frames[t], cv2.COLOR_RGB2GRAY)
        flow = dis.calc(gray, gray_prev, None)  # for each pixel of t: where it was in t-1
        warped = cv2.remap(out[t - 1].astype(np.float32), grid + flow, None, cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        occ = None if occluders is None else occluders[t]
        if boxes is not None:
            inside = _box_mask(boxes[t], H, W) if (visible is None or visible[t]) else np.zeros((H, W), np.uint8)
            warped *= cv2.dilate(inside, _disk(2))
            if warped.max() < 0.5 and inside.any():  # lost (or newly visible): restart from the box
                warped = cv2.erode(inside, _disk(int(band_px))).astype(np.float32)
            occ = (1 - inside) if occ is None else np.maximum(occ, 1 - inside)
        out[t] = refine_mask(frames[t], warped, band_px, occluder=occ, iters=iters, fg_alpha=0.99)
        gray_prev = gray
    return out
