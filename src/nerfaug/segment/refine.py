"""Refine a rendered object mask against the image: GrabCut seeded by the render.

The original object's alpha, rendered at the pose chain's `T_obj_cam(t)`, is right up to the pose error (an
estimated initial pose, grasp slip, calibration). That error, projected to pixels, sizes a trimap:

- sure foreground: rendered alpha >= `fg_alpha`, more than r px inside the silhouette (erosion by r);
- sure background: outside the silhouette dilated by r px, and every pixel known to be in front of the object
  (the fingers of a wrist view), since the mask is of the object's *visible* pixels;
- probable foreground / background: the band in between, split by the render (alpha >= 0.5 or not).

with `r = n_sigma * f * sqrt(sigma_t^2 + (sigma_r * radius)^2) / z` (`uncertainty_radius_px`): a translation
error sigma_t, or a rotation sigma_r moving the object's far points by sigma_r * radius, seen at depth z.
GrabCut (colour GMMs + graph cut) then decides the band. Images are uint8 [H, W, 3] RGB; masks uint8 {0, 1}.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from nerfaug.geometry.camera import Intrinsics


def uncertainty_radius_px(
    intr: Intrinsics, depth_m: float, sigma_t_m: float, sigma_r_rad: float, radius_m: float,
    n_sigma: float = 2.0, min_px: float = 2.0, max_px: float = 24.0,
) -> float:
    """Pose uncertainty projected to pixels at depth `depth_m`: n_sigma * f * sqrt(st^2 + (sr * radius)^2) / z."""
    if not depth_m > 0:
        return float(max_px)
    f = 0.5 * (intr.fx + intr.fy)
    r = n_sigma * f * math.hypot(sigma_t_m, sigma_r_rad * radius_m) / depth_m
    return float(min(max(r, min_px), max_px))


def _disk(r: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def trimap_from_alpha(
    alpha: np.ndarray, radius_px: float, fg_alpha: float = 0.9, occluder: np.ndarray | None = None
) -> np.ndarray:
    """alpha float [H, W] in [0, 1] -> GrabCut mask uint8 [H, W] of GC_BGD / GC_FGD / GC_PR_BGD / GC_PR_FGD."""
    sil = (alpha >= 0.5).astype(np.uint8)
    r = max(1, int(math.ceil(radius_px)))
    grown = cv2.dilate(sil, _disk(r))
    inner = cv2.erode((alpha >= fg_alpha).astype(np.uint8), _disk(r), borderType=cv2.BORDER_REPLICATE)
    tri = np.full(alpha.shape, cv2.GC_BGD, np.uint8)
    tri[grown > 0] = cv2.GC_PR_BGD
    tri[sil > 0] = cv2.GC_PR_FGD
    tri[inner > 0] = cv2.GC_FGD
    if occluder is not None:
        tri[occluder > 0] = cv2.GC_BGD
    return tri


def grabcut(image: np.ndarray, trimap: np.ndarray, iters: int = 3, margin_px: int = 8) -> np.ndarray:
    """Run GrabCut on the crop around the undecided band (background colours come from its margin).

    image uint8 [H, W, 3] RGB, trimap from `trimap_from_alpha` -> mask uint8 [H, W] {0, 1}. When the crop has no
    foreground or no background seed the trimap's own foreground (sure + probable) is returned.
    """
    fg_any = (trimap == cv2.GC_FGD) | (trimap == cv2.GC_PR_FGD)
    undecided = (trimap == cv2.GC_PR_FGD) | (trimap == cv2.GC_PR_BGD)
    if not fg_any.any() or not undecided.any():
        return fg_any.astype(np.uint8)
    ys, xs = np.nonzero(undecided | fg_any)
    H, W = trimap.shape
    y0, y1 = max(0, ys.min() - margin_px), min(H, ys.max() + 1 + margin_px)
    x0, x1 = max(0, xs.min() - margin_px), min(W, xs.max() + 1 + margin_px)
    crop = np.ascontiguousarray(trimap[y0:y1, x0:x1])
    is_bg = (crop == cv2.GC_BGD) | (crop == cv2.GC_PR_BGD)
    is_fg = (crop == cv2.GC_FGD) | (crop == cv2.GC_PR_FGD)
    if is_bg.sum() < 8 or is_fg.sum() < 8:
        return fg_any.astype(np.uint8)
    img = np.ascontiguousarray(image[y0:y1, x0:x1, ::-1])  # OpenCV wants BGR (only matters for the GMM's order)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    try:
        cv2.grabCut(img, crop, None, bgd, fgd, iters, cv2.GC_INIT_WITH_MASK)
    except cv2.error:  # degenerate colour statistics (e.g. a constant image): keep the seeds
        return fg_any.astype(np.uint8)
    out = np.zeros((H, W), np.uint8)
    out[y0:y1, x0:x1] = (crop == cv2.GC_FGD) | (crop == cv2.GC_PR_FGD)
    return out


def largest_components(mask: np.ndarray, seed: np.ndarray, min_px: int = 4) -> np.ndarray:
    """Keep the connected components of `mask` that touch `seed` (or are >= min_px), dropping stray specks."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    touched = np.unique(lab[(seed > 0) & (mask > 0)])
    keep[touched] = True
    keep[1:] |= stats[1:, cv2.CC_STAT_AREA] >= max(min_px, int(0.2 * stats[1:, cv2.CC_STAT_AREA].max(initial=0)))
    keep[0] = False
    return keep[lab].astype(np.uint8)


def refine_mask(
    image: np.ndarray, alpha: np.ndarray, radius_px: float, occluder: np.ndarray | None = None,
    iters: int = 3, fg_alpha: float = 0.9, max_area_ratio: float = 2.0, explained: np.ndarray | None = None,
    min_sure_px: int = 0,
) -> np.ndarray:
    """The object's visible pixels uint8 [H, W] {0, 1} from the image and the rendered alpha [H, W].

    A GrabCut result whose area is not within [1 / max_area_ratio, max_area_ratio] of the render's (a failed
    cut: object and background of one colour) falls back to the render's silhouette, minus occluders.
    explained {0, 1} [H, W]: pixels whose colour the render reproduces; they stay object whatever GrabCut says
    (a dark part of the object next to a dark background is cut by colour alone). min_sure_px: with fewer sure
    foreground pixels than this (a silhouette a few band widths across, as a bottle 50 cm from a static camera),
    GrabCut's colour model of the object has too little to go on and the render's silhouette is kept.
    """
    tri = trimap_from_alpha(alpha, radius_px, fg_alpha, occluder)
    render = ((alpha >= 0.5) & ((occluder == 0) if occluder is not None else True)).astype(np.uint8)
    a_render = int(render.sum())
    if a_render == 0 or (tri == cv2.GC_FGD).sum() < min_sure_px:
        return render
    cut = largest_components(grabcut(image, tri, iters), tri == cv2.GC_FGD)
    a_cut = int(cut.sum())
    if not (a_render / max_area_ratio <= a_cut <= a_render * max_area_ratio):
        cut = render
    if explained is not None:
        cut = cut | (explained.astype(bool) & (render > 0)).astype(np.uint8)
    return cut


def feather(mask: np.ndarray, sigma_px: float = 0.6) -> np.ndarray:
    """Binary mask {0, 1} [..., H, W] -> soft uint8 [..., H, W] with anti-aliased edges (interior stays 255)."""
    m = np.asarray(mask, np.float32)
    if sigma_px <= 0:
        return (m * 255 + 0.5).astype(np.uint8)
    flat = m.reshape((-1,) + m.shape[-2:])
    out = np.stack([cv2.GaussianBlur(f, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE) for f in flat])
    out = np.maximum(out, m.reshape(out.shape) * 0.5)  # a pixel labelled object stays >= 50 %
    return (np.clip(out, 0, 1) * 255 + 0.5).astype(np.uint8).reshape(m.shape)
