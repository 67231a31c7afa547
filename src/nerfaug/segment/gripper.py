"""Masks of what is in front of the object: the fingers in a wrist view, the robot in a static view.

Wrist cameras ride on the gripper, so the fingers stay at fixed pixels while the world moves past them, except
that they move with the gripper opening. Frames are binned by opening; within a bin, a pixel is gripper when

- it is still: it almost never departs from its median colour (`changed fraction <= max_changed_fraction`);
- it is not the world: a uniform table is as still as the fingers, so each frame is also compared with other
  frames of its episode warped onto it through the support plane (`plane_warp`, from the camera poses); the
  world agrees with such warps, the fingers (and anything else riding on the camera) do not;
- it is not the held object (as still as the fingers once grasped): pixels inside the object's masks are out.

Components that do not touch the image border are dropped (fingers enter from the edge), and the mask is grown
a little to cover the edges that move inside one bin.

Static cameras see the robot moving over a fixed scene: there the mask is the pixels that differ from the
camera's background plate (the per-pixel median of the object-free observations, `inpaint.plate`).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np


@dataclasses.dataclass(frozen=True)
class GripperMaskConfig:
    """How the wrist camera's finger mask is estimated from the demos."""

    n_bins: int = 4
    """Opening bins (equal width between the smallest and largest opening); sparse bins merge into neighbours."""
    min_frames_per_bin: int = 12
    """A bin with fewer frames is merged into its neighbour (its median would be unreliable)."""
    max_frames_per_bin: int = 400
    """Frames used per bin (evenly subsampled): the statistic converges long before."""
    change_threshold: float = 0.12
    """A pixel 'changed' in a frame when its colour departs from the bin median by more than this (of 1.0)."""
    max_changed_fraction: float = 0.06
    """A pixel is gripper when it changed in at most this fraction of the bin's frames."""
    grow_px: int = 1
    """Dilation of the final mask (finger edges move a little within a bin)."""
    border_connected: bool = True
    """Keep only components touching the image border (fingers enter the view from its edge)."""

    def __post_init__(self) -> None:
        if self.n_bins < 1 or self.min_frames_per_bin < 2 or self.max_frames_per_bin < self.min_frames_per_bin:
            raise ValueError("GripperMaskConfig: need n_bins >= 1 and 2 <= min_frames_per_bin <= max_frames_per_bin")
        if not 0 < self.change_threshold < 1 or not 0 <= self.max_changed_fraction < 1:
            raise ValueError("GripperMaskConfig: change_threshold in (0, 1) and max_changed_fraction in [0, 1)")
        if self.grow_px < 0:
            raise ValueError(f"GripperMaskConfig.grow_px must be >= 0, got {self.grow_px}")


@dataclasses.dataclass
class GripperModel:
    """Finger masks per opening bin: `edges` [K + 1] metres, `masks` bool [K, H, W] (the visible gripper).

    For putting back the fingers a held object hid (`segment.fingers`): `hidden` bool [K, H, W] (pixels the
    object covers in most of a bin's frames: unknown), `medians` uint8 [K, H, W, 3] (per-bin median colours),
    `bin_opening` [K] metres (median opening per bin).
    """

    edges: np.ndarray
    masks: np.ndarray
    hidden: np.ndarray | None = None
    medians: np.ndarray | None = None
    bin_opening: np.ndarray | None = None

    def masks_for(self, opening: np.ndarray) -> np.ndarray:
        """gripper opening [T] metres -> uint8 [T, H, W] {0, 255}, the mask of each frame's bin."""
        return self.masks[self.bin_of(opening)].astype(np.uint8) * 255

    def bin_of(self, opening: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.edges[1:-1], np.asarray(opening), side="right"), 0, len(self.masks) - 1)

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {"edges": self.edges.astype(np.float64), "masks": self.masks.astype(np.uint8)}
        if self.medians is not None:
            out.update(hidden=self.hidden.astype(np.uint8), medians=self.medians.astype(np.uint8),
                       bin_opening=np.asarray(self.bin_opening, np.float64))
        return out

    @staticmethod
    def from_arrays(d: dict) -> "GripperModel":
        gm = GripperModel(np.asarray(d["edges"], np.float64), np.asarray(d["masks"]).astype(bool))
        if "medians" in d:
            gm.hidden, gm.medians = np.asarray(d["hidden"]).astype(bool), np.asarray(d["medians"], np.uint8)
            gm.bin_opening = np.asarray(d["bin_opening"], np.float64)
        return gm


def _bin_edges(opening: np.ndarray, cfg: GripperMaskConfig) -> np.ndarray:
    lo, hi = float(opening.min()), float(opening.max())
    if hi - lo < 1e-6:
        return np.array([lo - 1.0, hi + 1.0])
    edges = list(np.linspace(lo, hi, cfg.n_bins + 1))
    edges[0], edges[-1] = -np.inf, np.inf
    while len(edges) > 2:  # merge the sparsest bin into its smaller neighbour until all are dense enough
        counts = np.histogram(opening, bins=np.array(edges))[0]
        k = int(np.argmin(counts))
        if counts[k] >= cfg.min_frames_per_bin:
            break
        if k == 0:
            del edges[1]
        elif k == len(counts) - 1:
            del edges[-2]
        else:
            del edges[k if counts[k - 1] <= counts[k + 1] else k + 1]
    return np.array(edges)


def static_pixels(frames: np.ndarray, change_threshold: float, max_changed_fraction: float) -> np.ndarray:
    """frames uint8 [N, H, W, 3] -> bool [H, W]: pixels that rarely depart from their median colour."""
    med = np.median(frames, axis=0).astype(np.int16)
    thr = change_threshold * 255
    changed = np.zeros(frames.shape[1:3], np.int32)
    for s in range(0, len(frames), 64):  # chunks keep the int16 copy small
        d = np.abs(frames[s:s + 64].astype(np.int16) - med).max(axis=-1)
        changed += (d > thr).sum(axis=0)
    return changed <= max_changed_fraction * len(frames)


def plane_warp(intr, T_world_cam_a: np.ndarray, T_world_cam_b: np.ndarray, plane_z: float) -> tuple[np.ndarray, np.ndarray]:
    """Where each pixel of camera a sees the plane z = plane_z, in camera b's pixels: map [H, W, 2] (for
    cv2.remap, pixel-index coordinates) and valid bool [H, W] (the plane is in front of both, inside b)."""
    from nerfaug.geometry.camera import project, rays_world

    o, d = rays_world(intr, T_world_cam_a)
    s = (plane_z - o[..., 2]) / np.where(np.abs(d[..., 2]) > 1e-9, d[..., 2], 1e-9)
    p = o + s[..., None] * d
    R, t = T_world_cam_b[:3, :3], T_world_cam_b[:3, 3]
    p_b = (p - t) @ R  # = R^T (p - t)
    uv = project(intr, np.where(p_b[..., 2:3] > 1e-6, p_b, 1.0)) - 0.5
    valid = (s > 0) & (p_b[..., 2] > 1e-6) & (uv[..., 0] >= 0) & (uv[..., 1] >= 0)
    valid &= (uv[..., 0] <= intr.width - 1) & (uv[..., 1] <= intr.height - 1)
    return uv.astype(np.float32), valid


def world_disagreement(frames: list[np.ndarray], T_world_cam: list[np.ndarray], intr, plane_z: float,
                       threshold: float, pairs: list[tuple[int, int, int]], min_shift: float = 0.15):
    """For (episode, t, t2) pairs: how often frame t disagrees with frame t2 warped onto it through the plane.

    Only pixels whose plane point moved at least `min_shift` of the image width between the two frames count:
    a smaller shift could compare a finger with itself. -> (disagree count int [H, W], compared count int [H, W])."""
    H, W = frames[0].shape[1:3]
    min_shift_px = min_shift * W
    bad, n = np.zeros((H, W), np.int32), np.zeros((H, W), np.int32)
    grid = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).astype(np.float32)
    for e, t, t2 in pairs:
        uv, valid = plane_warp(intr, T_world_cam[e][t], T_world_cam[e][t2], plane_z)
        valid &= np.linalg.norm(uv - grid, axis=-1) >= min_shift_px
        warped = cv2.remap(frames[e][t2], uv[..., 0], uv[..., 1], cv2.INTER_LINEAR)
        d = np.abs(frames[e][t].astype(np.int16) - warped.astype(np.int16)).max(-1) > threshold * 255
        bad += d & valid
        n += valid
    return bad, n


def _pairs(T_world_cam: list[np.ndarray], picks: list[tuple[int, int]], rng, per_frame: int = 3,
           candidates: int = 12) -> list[tuple[int, int, int]]:
    """For each picked frame, the frames of its episode between which the camera moved the most."""
    out = []
    for e, t in picks:
        T = T_world_cam[e]
        cand = rng.permutation(len(T))[:candidates]
        move = np.linalg.norm(T[cand, :3, 3] - T[t, :3, 3], axis=1)
        turn = np.arccos(np.clip((np.einsum("nij,ij->n", T[cand, :3, :3], T[t, :3, :3]) - 1) / 2, -1, 1))
        score = move + 0.1 * turn  # 0.1 m per radian: a turn shifts the table about as much as a 10 cm move
        out += [(e, t, int(c)) for c in cand[np.argsort(-score)[:per_frame]] if c != t]
    return out


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """bool [H, W] -> the mask with every region it encloses (not connected to the image border) filled."""
    H, W = mask.shape
    inv = np.pad((~mask).astype(np.uint8), 1, constant_values=1)
    ff = inv.copy()
    cv2.floodFill(ff, np.zeros((H + 4, W + 4), np.uint8), (0, 0), 2)
    return mask | (ff[1:-1, 1:-1] == 1)


def _clean(mask: np.ndarray, cfg: GripperMaskConfig) -> np.ndarray:
    # Rigid parts whose faces change shading with the gripper's orientation only show their still outlines:
    # what those outlines enclose is gripper too.
    mask = fill_holes(cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) > 0)
    m = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    if cfg.border_connected:
        n, lab = cv2.connectedComponents(m, connectivity=8)
        border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        m = np.isin(lab, border[border > 0]).astype(np.uint8)
    if cfg.grow_px > 0:
        m = cv2.dilate(m, np.ones((2 * cfg.grow_px + 1,) * 2, np.uint8))
    return m.astype(bool)


def estimate_gripper_model(
    frames: list[np.ndarray], openings: list[np.ndarray], cfg: GripperMaskConfig,
    objects: list[np.ndarray] | None = None, rng_seed: int = 0, max_object_fraction: float = 0.5,
    world: tuple | None = None,
) -> GripperModel:
    """Fit the finger masks of one wrist camera.

    frames: per episode uint8 [T_i, H, W, 3]; openings: per episode [T_i] metres. Pixels are compared within
    an opening bin across all episodes, so the fingers must stay still while the camera moves. objects: per
    episode uint8 [T_i, H, W] masks of the object (soft, > 127 = object): a held object is as still as the
    fingers, so pixels that are object in more than `max_object_fraction` of a bin's frames are not gripper.
    world: (intrinsics, per-episode T_world_cam [T_i, 4, 4], support_z): pixels that agree with the world warped
    through the support plane in at least half of the comparisons are not gripper (a uniform table is still too).
    """
    if not frames or len(frames) != len(openings):
        raise ValueError(f"estimate_gripper_model: {len(frames)} frame arrays for {len(openings)} opening signals")
    for i, (f, o) in enumerate(zip(frames, openings)):
        if f.ndim != 4 or len(f) != len(o):
            raise ValueError(f"episode {i}: {len(f)} frames but {len(o)} gripper openings")
    opening = np.concatenate([np.asarray(o, np.float64) for o in openings])
    index = np.concatenate([np.stack([np.full(len(o), i), np.arange(len(o))], 1) for i, o in enumerate(openings)])
    edges = _bin_edges(opening, cfg)
    bins = np.clip(np.searchsorted(edges[1:-1], opening, side="right"), 0, len(edges) - 2)
    rng = np.random.default_rng(rng_seed)
    masks, ambiguous, medians = [], [], []
    for k in range(len(edges) - 1):
        pick = np.nonzero(bins == k)[0]
        if len(pick) > cfg.max_frames_per_bin:
            pick = np.sort(rng.choice(pick, cfg.max_frames_per_bin, replace=False))
        stack = np.stack([frames[index[j, 0]][index[j, 1]] for j in pick])
        still = static_pixels(stack, cfg.change_threshold, cfg.max_changed_fraction)
        medians.append(np.median(stack, axis=0).astype(np.int16))
        if world is not None:
            intr, T_wc, plane_z = world
            pairs = _pairs(T_wc, [tuple(index[j]) for j in pick[:: max(1, len(pick) // 100)]], rng)
            if pairs:
                bad, n = world_disagreement(frames, T_wc, intr, plane_z, cfg.change_threshold, pairs)
                still &= ~((n >= 3) & (bad < 0.5 * n))
        m = _clean(still, cfg)
        amb = np.zeros_like(m)
        if objects is not None:  # after hole filling, which would re-take a held object between the fingers
            obj = np.stack([objects[index[j, 0]][index[j, 1]] > 127 for j in pick]).mean(axis=0)
            amb = obj > max_object_fraction
            m &= ~amb
        masks.append(m)
        ambiguous.append(amb)
    # A held object's mask also covers the gripper parts in front of it (the render cannot know them). Where a
    # bin is ambiguous, a gripper pixel of a wider bin that shows the same colour there is taken over: the parts
    # that do not move with the opening (the palm) are found where nothing covers them. Only wider bins: a
    # narrower one may hold something else, as still as the fingers and outside the object's masks (cook's lid
    # at 31 mm passed its dark pixels on to the held can's bin, where they kept the can's label in the erase).
    bin_opening = np.array([np.median(opening[bins == k]) for k in range(len(masks))])
    out = [m.copy() for m in masks]
    for k in range(len(masks)):
        for j in range(len(masks)):
            if bin_opening[j] > bin_opening[k] and ambiguous[k].any():
                same = np.abs(medians[k] - medians[j]).max(axis=-1) <= cfg.change_threshold * 255
                out[k] |= ambiguous[k] & ~ambiguous[j] & masks[j] & same
    return GripperModel(edges, np.stack(out), np.stack(ambiguous) & ~np.stack(out),
                        np.stack(medians).clip(0, 255).astype(np.uint8), bin_opening)


def robot_masks(frames: np.ndarray, plate: np.ndarray, valid: np.ndarray, change_threshold: float,
                exclude: np.ndarray | None = None) -> np.ndarray:
    """Static camera: frames uint8 [T, H, W, 3] vs the plate uint8 [H, W, 3] -> uint8 [T, H, W] {0, 255}.

    valid bool [H, W]: plate pixels observed often enough; elsewhere nothing is marked. exclude uint8 [T, H, W]:
    pixels already explained (the object), never marked.
    """
    d = np.abs(frames.astype(np.int16) - plate.astype(np.int16)).max(axis=-1) > change_threshold * 255
    d &= valid[None]
    if exclude is not None:
        d &= exclude == 0
    k = np.ones((3, 3), np.uint8)
    out = np.stack([cv2.dilate(cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_OPEN, k), k) for m in d])
    return out * 255
