"""Render-and-compare correction of the pose chain's guesses: where a grasped object really sat.

The chain (eq. 3) freezes the object in the gripper at the grasp and sets it on the support plane at the release.
A real grasp slips (the lab's bottle slides 1 cm down the pads as it is lifted) and a released object lands on what
is below it (a chest's floor, 12 mm above the table). Each such segment of frames gets one translation `delta` in the
object's frame (constant in the gripper while held, in the world once released) that best explains the frames of
every camera: the original's model is rendered once per sampled frame at the chain's pose, its silhouette's surface
points are moved by `delta` and projected, and the frame's object-vs-background colour log-odds are summed under
them (region-based tracking, as PWP3D). Coarse-to-fine grid search, no gradients. Measured in `nerfaug bench erase`
against the sim's object pose (its "pose error" columns).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from nerfaug.geometry.camera import Intrinsics, pixel_centers, project, unproject


ONE_VIEW_M = 0.01  # a camera's positions in the object's frame closer than this over a span: one view of it


@dataclasses.dataclass(frozen=True)
class RefineOptions:
    """How the chain's grasp and release poses are corrected (a subset of EraseConfig)."""

    range_m: float = 0.015
    """Largest correction per axis (metres)."""
    frames: int = 8
    """Frames sampled per segment and camera."""
    points_per_frame: int = 400
    """About this many silhouette points per sampled frame: larger silhouettes are sampled on a coarser pixel grid."""
    bins: int = 8
    """Colour histogram bins per channel of the object and background models."""
    ring_px: tuple[int, int] = (3, 8)
    """The background model's pixels lie this far (inner, outer) outside the chain's silhouette."""
    min_gain: float = 0.02
    """The correction is kept only when it raises the mean log-odds per point by this much against none."""
    one_view: bool = True
    """Also correct a span that no camera sees from poses `ONE_VIEW_M` apart (a hold seen by the wrist camera alone:
    it keeps one pose in that view, where its depth shows only as its size and the colours decide). On the policy
    benchmark's wrist-only demos: place_in_chest's bottle, which slides 1 cm down the pads, 9.9 -> 5.0 mm with it
    (NeRF-Aug, training seeds 0 / 1: 20 / 16 of 20 on the wine bottle, 11 / 18 without); but every hold the chain
    had right to 0.1-0.5 mm on lift_up_high, remove_object and cook_with_pot moved by 7-14 mm, leaving a strip of
    the carton beside the fingers (docs/benchmarks/pictures/policy_s35_lift_hold_pose.png)."""

    def __post_init__(self) -> None:
        if not (self.range_m > 0 and self.frames >= 1 and self.points_per_frame >= 1 and self.bins >= 2
                and 0 <= self.ring_px[0] < self.ring_px[1] and self.min_gain >= 0):
            raise ValueError(f"RefineOptions: range_m > 0, frames >= 1, points_per_frame >= 1, bins >= 2, "
                             f"0 <= ring_px[0] < ring_px[1] and min_gain >= 0 are required, got {self}")


@dataclasses.dataclass
class Views:
    """The sampled frames of one segment in one camera, as object log-odds on a pixel grid of `stride`, and the
    object's surface points at the chain's pose."""

    intr: Intrinsics
    log_odds: np.ndarray  # float32 [F, Hs, Ws]: log P(colour | object) / P(colour | background); 0 on occluders
    stride: int
    R_cam_obj: np.ndarray  # [F, 3, 3]: turns the object frame's delta into the camera's
    p_cam: np.ndarray  # [N, 3] silhouette points in the camera frame at the chain's pose
    frame_of: np.ndarray  # int [N]


def colour_log_odds(frames: np.ndarray, fg: np.ndarray, bg: np.ndarray, bins: int) -> np.ndarray:
    """Per-pixel log P(c | object) / P(c | background) -> float32 [F, H, W], clipped to +-3, from colour histograms
    of the object's pixels fg [F, H, W] and the background's bg (both bool, pooled over the frames)."""
    q = (frames.astype(np.int32) * bins // 256) @ np.array([bins * bins, bins, 1])
    h_fg = np.bincount(q[fg], minlength=bins ** 3) / max(fg.sum(), 1)
    h_bg = np.bincount(q[bg], minlength=bins ** 3) / max(bg.sum(), 1)
    a = 1.0 / bins ** 3
    return np.clip(np.log((h_fg + a) / (h_bg + a)), -3, 3).astype(np.float32)[q]


def surface_views(intr: Intrinsics, frames: np.ndarray, alpha: np.ndarray, depth: np.ndarray, T_obj_cam: np.ndarray,
                  blocked: np.ndarray, opts: RefineOptions) -> Views:
    """Sampled frames uint8 [F, H, W, 3], the model's alpha and z-depth [F, H, W] there at the chain's T_obj_cam
    [F, 4, 4] (the camera's pose in the object's frame), occluders bool [F, H, W] -> `Views`. The object's colours
    are the frame's under the silhouette (alpha >= 0.9), the background's those in a ring around it (`ring_px`)."""
    sil = (alpha >= 0.5) & np.isfinite(depth) & (depth > 0)
    disk = lambda r: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    grow = lambda m, r: np.stack([cv2.dilate(x.astype(np.uint8), disk(r)) > 0 for x in m]) if r else m
    r_in, r_out = opts.ring_px
    ring = grow(sil, r_out) & ~grow(sil, r_in) & ~blocked
    odds = colour_log_odds(frames, (alpha >= 0.9) & ~blocked, ring, opts.bins)
    odds[blocked] = 0.0  # what an occluder covers says nothing of where the object is
    n = max(sil.sum() / max(len(sil), 1), 1)
    s = max(1, int(round(np.sqrt(n / opts.points_per_frame))))
    H, W = alpha.shape[1:]
    Hs, Ws = -(-H // s), -(-W // s)
    pad = np.zeros((len(odds), Hs * s, Ws * s), np.float32)
    pad[:, :H, :W] = odds
    pooled = pad.reshape(len(odds), Hs, s, Ws, s).mean((2, 4))
    f, v, u = np.nonzero(sil[:, ::s, ::s])
    v, u = v * s, u * s
    uv = pixel_centers(intr)[v, u]
    return Views(intr, pooled, s, np.swapaxes(T_obj_cam[:, :3, :3], 1, 2).astype(np.float64),
                 unproject(intr, uv, depth[f, v, u]), f)


def _bilinear(img: np.ndarray, f: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """img [F, H, W] at frame f and continuous coordinates (x, y) of cell centres; 0 off the image."""
    H, W = img.shape[1:]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    ax, ay = x - x0, y - y0
    out = np.zeros(x.shape, np.float64)
    for dy, wy in ((0, 1 - ay), (1, ay)):
        for dx, wx in ((0, 1 - ax), (1, ax)):
            xi, yi = x0 + dx, y0 + dy
            ok = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
            out += np.where(ok, img[f, np.clip(yi, 0, H - 1), np.clip(xi, 0, W - 1)], 0.0) * wx * wy
    return out


def camera_scores(views: list[Views], deltas: np.ndarray) -> np.ndarray:
    """Mean object log-odds under the silhouette moved by each candidate deltas [C, 3] (object frame, metres), per
    camera that sees the object -> [V, C] (V may be 0).

    The silhouette's points lie on a regular pixel grid, each standing for its cell, and a small move keeps them
    one (a move in depth scales each cell's area by (z / z')^2), so the area-weighted sum of the log-odds sampled
    (bilinearly: sub-pixel moves count) at the moved points is the log-likelihood of the labelling 'object
    inside, background outside' up to a constant (region-based pose tracking, as PWP3D): it rewards covering the
    object's pixels and leaving the background's, not just staying on the object. Per camera the sum over its
    frames over its point count."""
    rows = []
    for v in views:
        if not len(v.p_cam):
            continue
        shift = np.einsum("fij,cj->cfi", v.R_cam_obj, deltas)[:, v.frame_of]  # [C, N, 3]
        p = v.p_cam[None] + shift
        uv = project(v.intr, np.where(p[..., 2:] > 1e-4, p, 1e-4))
        f = np.broadcast_to(v.frame_of, uv.shape[:2])
        lo = _bilinear(v.log_odds, f, uv[..., 0] / v.stride - 0.5, uv[..., 1] / v.stride - 0.5)
        area = (v.p_cam[None, :, 2] / np.maximum(p[..., 2], 1e-4)) ** 2  # a point's pixel area scales as 1 / z^2
        rows.append((lo * area).sum(1) / len(v.p_cam))
    return np.array(rows).reshape(len(rows), len(deltas))


def score(views: list[Views], deltas: np.ndarray) -> np.ndarray:
    """`camera_scores` averaged over the cameras -> [C] (0 when no camera sees the object)."""
    s = camera_scores(views, deltas)
    return s.mean(0) if len(s) else np.zeros(len(deltas))


def best_delta(views: list[Views], opts: RefineOptions) -> tuple[np.ndarray, float, float]:
    """Coarse-to-fine grid search -> (delta [3] metres, score at delta, score at zero). Steps of range/3, then a
    third of that twice, each a 7x7x7 or 5x5x5 grid around the best so far (about 0.5 mm at the end for 15 mm).
    No correction when it gains less than `min_gain` or any camera that sees the object scores it lower."""
    best, step = np.zeros(3), opts.range_m / 3
    for half in (3, 2, 2):
        g = np.arange(-half, half + 1) * step
        cand = best + np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        cand = cand[(np.abs(cand) <= opts.range_m + 1e-9).all(1)]
        best, step = cand[int(np.argmax(score(views, cand)))], step / 3
    per_cam = camera_scores(views, np.stack([np.zeros(3), best]))  # [V, 2]: at zero, at the best
    if not len(per_cam):
        return np.zeros(3), 0.0, 0.0
    zero, val = (float(x) for x in per_cam.mean(0))
    # a real slip explains every camera that sees the object better
    if val - zero < opts.min_gain or (per_cam[:, 1] < per_cam[:, 0]).any():
        return np.zeros(3), zero, zero
    return best, val, zero


def segments(events, T: int) -> list[tuple[int, int, bool]]:
    """(t0, t1, held) of every span the chain guessed: each attached grasp's hold, and the rest after its release
    until the next closing (the pose before the first grasp is the dataset's or the grasp's own estimate)."""
    out, starts = [], sorted(e.t_grasp for e in events)
    for e in events:
        if not e.attached:
            continue
        out.append((e.t_grasp, e.t_release, True))
        if e.t_release < T:
            out.append((e.t_release, min([s for s in starts if s >= e.t_release] + [T]), False))
    return [s for s in out if s[1] > s[0]]


def refine_trajectory(model, cams: list[tuple], T_world_obj: np.ndarray, events, opts: RefineOptions, chunk: int = 16,
                      device: str = "cpu") -> tuple[np.ndarray, list[dict]]:
    """cams: [(Intrinsics, frames uint8 [T, H, W, 3], T_world_cam [T, 4, 4], blocked bool [T, H, W] or None)].
    -> (T_world_obj [T, 4, 4] with each segment moved by its delta in the object's frame, one dict per segment
    searched (without `one_view`, those seen from more than one pose): t0, t1, held, delta_m, err, err0)."""
    from nerfaug.geometry.pose_chain import T_obj_cam
    from nerfaug.segment.object_masks import render_model

    T_wo, fixes = np.asarray(T_world_obj, np.float64), []
    for t0, t1, held in segments(events, len(T_wo)):
        ts = np.unique(np.linspace(t0, t1 - 1, min(opts.frames, t1 - t0)).round().astype(int))
        T_ocs = [T_obj_cam(T_wo[ts], T_wc[ts]) for _, _, T_wc, _ in cams]
        if not opts.one_view and max(baseline_m(T_oc) for T_oc in T_ocs) < ONE_VIEW_M:
            continue
        views = []
        for (intr, frames, T_wc, blocked), T_oc in zip(cams, T_ocs):
            _, alpha, depth = render_model(model, intr, T_oc, chunk, device)
            blk = np.zeros(alpha.shape, bool) if blocked is None else np.asarray(blocked[ts]) > 0
            views.append(surface_views(intr, np.asarray(frames[ts]), alpha, depth, T_oc, blk, opts))
        delta, err, err0 = best_delta(views, opts)
        fixes.append({"t0": t0, "t1": t1, "held": held, "delta_m": delta.tolist(), "err": err, "err0": err0})
    return apply_fixes(T_wo, fixes), fixes


def baseline_m(T_obj_cam: np.ndarray) -> float:
    """The widest distance between a camera's positions in the object's frame over frames [F, 4, 4] (metres)."""
    p = T_obj_cam[:, :3, 3]
    return float(np.linalg.norm(p[:, None] - p[None], axis=-1).max()) if len(p) else 0.0


def apply_fixes(T_world_obj: np.ndarray, fixes: list[dict]) -> np.ndarray:
    """T_world_obj [T, 4, 4] with each fix's frames moved by its delta_m in the object's frame."""
    from nerfaug.geometry.se3 import make_T

    T_wo = np.array(T_world_obj, np.float64)
    for f in fixes:
        T_wo[f["t0"]:f["t1"]] = T_wo[f["t0"]:f["t1"]] @ make_T(np.eye(3), np.asarray(f["delta_m"], np.float64))
    return T_wo
