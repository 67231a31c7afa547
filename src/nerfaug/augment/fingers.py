"""The fingers closed on the novel object: its grasp width, the opening over time, and the redrawn layers.

While an object is held the demo shows the fingers where the original object stopped them. The novel object,
put in the original's canonical frame, stops them at its own width across the pads (`pad_contact_width_m`, rays
over the pads' faces through its NeRF's density). `novel_opening` gives each frame's opening: the demo's outside
the grasps; inside them the demo's shifted by how much narrower (or wider) the novel object is than the original
there, when the original's model is known (the pads' give and the model's error cancel), else the novel width
itself; reached at the fingers' own speed (the fastest the demo's opening ever changes).
`refit` swaps the demo's fingers for the rendered ones (`segment.gripper_render`) where the two differ (`moved`):
the pixels they leave get the background, the pixels they come to get the rendered fingers, which also become the
occluder (with depth).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from nerfaug.geometry.se3 import inv_T

SURFACE_TAU = 0.3  # optical depth along a pad's ray at which it meets the object (1 - T = 26 %: the surface's onset)


@torch.no_grad()
def pad_contact_width_m(model, T_gripper_obj: np.ndarray, pad_half_x_m: float, pad_half_z_m: float, reach_m: float,
                        spacing_m: float = 0.01, step_m: float = 5e-4) -> float | None:
    """Opening at which both pads touch the object (metres): for each pad, rays at most `spacing_m` apart (at least
    5 a side: 5 x 5 on the lab's pads, as `sim.groundtruth.pad_contact` casts on the mesh) over its face (|x|, |z|
    within the pad's half sizes of the tool centre point) run along the closing axis from `reach_m` out (beyond the
    open pad) inwards through the model's density, every `step_m`; a ray stops where its optical depth reaches
    SURFACE_TAU, and the pad stops at the ray that stops first (the object's widest point between the pads).
    None when every ray of a pad misses. (Rays 2 mm apart read 0.5-1.0 mm wider on four of the five objects below:
    the widest of many rays is the NeRF's noisiest.)

    The opening it gives against the lab's pads closed on the mesh, while held: 0.1-0.2 mm wide on three of five
    objects, 1.5 mm wide and 1.7 mm narrow on the others, where the extent of the solid occupancy cells it replaced
    was 1.6-4.0 mm wide on four (the redrawn pads 1-2 px off in the wrist view; docs/benchmarks/augment_bench.md)."""
    dev = model.device
    travel = torch.arange(0.0, 2 * reach_m, step_m, dtype=torch.float64, device=dev)
    u, v = (torch.linspace(-h, h, max(5, math.ceil(2 * h / spacing_m) + 1), dtype=torch.float64, device=dev)
            for h in (pad_half_x_m, pad_half_z_m))
    xz = torch.stack(torch.meshgrid(u, v, indexing="ij"), -1).reshape(-1, 1, 2).expand(-1, len(travel), 2)
    T_og = torch.as_tensor(inv_T(T_gripper_obj), dtype=torch.float64, device=dev)
    faces = []
    for side in (1.0, -1.0):  # +y: the left pad; the ray runs towards -side
        y = (side * (reach_m - travel)).expand(xz.shape[0], -1)
        p = torch.stack([xz[..., 0], y, xz[..., 1]], -1)  # gripper frame
        x_obj = (p @ T_og[:3, :3].T + T_og[:3, 3]).reshape(-1, 3).float()
        sigma = torch.cat([model.field(x_obj[i:i + (1 << 17)])[0] for i in range(0, len(x_obj), 1 << 17)])
        sigma = sigma.reshape(y.shape).double()
        hit = torch.cumsum(sigma * step_m, -1) >= SURFACE_TAU
        ok = hit.any(-1)
        if not bool(ok.any()):
            return None
        faces.append(float((reach_m - travel[hit.float().argmax(-1)[ok]]).max()))  # the face's distance from the TCP
    return faces[0] + faces[1]


def novel_opening(opening: np.ndarray, events, T_world_gripper: np.ndarray, T_world_obj: np.ndarray,
                  width_fn, original_width_fn=None) -> np.ndarray:
    """opening [T] metres (the demo's) -> [T]: while each attached grasp holds the object, the demo's opening plus
    width_fn - original_width_fn (each `(T_gripper_obj) -> metres or None`; None keeps the demo's), or width_fn
    alone without original_width_fn; no wider than the demo ever opens. Rate-limited to the demo's fastest change
    per step, so the fingers close and open over as many frames as they do in the demo."""
    w = np.asarray(opening, np.float64)
    target = w.copy()
    for ev in events:
        if not ev.attached:
            continue
        t0, t1 = ev.t_grasp, min(ev.t_release, len(w))
        T_go = inv_T(T_world_gripper[t0]) @ T_world_obj[t0]
        width = width_fn(T_go)
        ref = original_width_fn(T_go) if original_width_fn is not None else None
        if width is None or (original_width_fn is not None and ref is None):
            continue
        target[t0:t1] = np.clip(w[t0:t1] + (width - ref) if ref is not None else width, 0.0, w.max())
    speed = float(np.abs(np.diff(w)).max(initial=0.0))
    if speed <= 0:
        return target
    out = target.copy()
    for t in range(1, len(out)):
        out[t] = np.clip(target[t], out[t - 1] - speed, out[t - 1] + speed)
    return out


def moved(old_mask: np.ndarray, new_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The demo's fingers old_mask and the redrawn ones new_mask, bool [T, H, W] -> (left, redraw): the pixels the
    fingers leave (the old fingers and their antialiased rims, not under the new ones) and those drawn anew (the new
    fingers). Both only where the two pictures differ, grown a pixel for the rims: where an edge stays put (a
    finger's far side while it slides along the closing axis, the palm) the demo's own pixels are kept, so no rim of
    background colour is drawn round the unmoved outline."""
    k = np.ones((3, 3), np.uint8)
    grow = lambda m: np.stack([cv2.dilate(x.astype(np.uint8), k) > 0 for x in m])  # noqa: E731
    changed = grow(old_mask ^ new_mask)
    return grow(old_mask) & ~new_mask & changed, new_mask & changed


def refit(bg: np.ndarray, occ: np.ndarray, occ_depth: np.ndarray, left: np.ndarray, redraw: np.ndarray,
          new_mask: np.ndarray, new_rgb: np.ndarray, new_depth: np.ndarray, fill: np.ndarray):
    """One camera's frames: bg uint8 [T, H, W, 3] (object-free), occ uint8 [T, H, W] (in front of the object),
    occ_depth [T, H, W] metres (0 = always in front); `left` / `redraw` bool (`moved`), the novel opening's fingers
    new_mask / new_rgb / new_depth; fill uint8 [T, H, W, 3], the background where the fingers leave.
    -> (bg, occ, occ_depth) with the fingers moved; the new fingers are the occluder (with depth) wherever they are."""
    bg = np.where(left[..., None], fill, bg)
    bg = np.where(redraw[..., None], new_rgb, bg)
    occ = np.where(new_mask, 255, np.where(left, 0, occ)).astype(np.uint8)
    occ_depth = np.where(new_mask, new_depth, np.where(left, 0.0, occ_depth)).astype(np.float32)
    return bg, occ, occ_depth
