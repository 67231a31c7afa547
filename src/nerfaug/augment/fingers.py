"""The fingers closed on the novel object: its grasp width, the opening over time, and the redrawn layers.

While an object is held the demo shows the fingers where the original object stopped them. The novel object,
put in the original's canonical frame, stops them at its own width across the pads (`grasp_width_m`, from its
NeRF's solid cells between the pads). `novel_opening` gives each frame's opening: the demo's outside the grasps;
inside them the demo's shifted by how much narrower (or wider) the novel object is than the original there, when
the original's model is known (the pads' give and the model's error cancel: the lab's soup can measures 6.27 cm
where the pads stop at 6.01), else the novel width itself; reached at the fingers' own speed (the fastest the
demo's opening ever changes).
`refit` swaps the demo's fingers for the rendered ones (`segment.gripper_render`): the pixels they leave get the
background, the pixels they come to get the rendered fingers, which also become the occluder (with depth).
"""

from __future__ import annotations

import numpy as np
import torch

from nerfaug.geometry.se3 import inv_T

LN2 = 0.6931471805599453


def solid_points(model) -> np.ndarray:
    """Centres [V, 3] (object frame, metres) of occupied cells dense enough to make one cell half opaque."""
    occ = model.occ
    c = occ.cell_centres()[occ.occ]
    if c.shape[0] == 0:
        return np.zeros((0, 3))
    with torch.no_grad():
        sigma = torch.cat([model.field(c[i:i + (1 << 16)])[0] for i in range(0, c.shape[0], 1 << 16)])
    return c[sigma.reshape(-1) * occ.cell > LN2].cpu().numpy().astype(np.float64)


def grasp_width_m(points_obj: np.ndarray, T_gripper_obj: np.ndarray, pad_half_x_m: float, pad_half_z_m: float,
                  cell_m: float) -> float | None:
    """Extent along the closing axis (gripper y) of the solid points between the pads (|x|, |z| within the pad's
    half sizes of the tool centre point). None when nothing is there (the fingers would close on nothing)."""
    p = points_obj @ T_gripper_obj[:3, :3].T + T_gripper_obj[:3, 3]
    sel = (np.abs(p[:, 0]) <= pad_half_x_m) & (np.abs(p[:, 2]) <= pad_half_z_m)
    if not sel.any():
        return None
    return float(p[sel, 1].max() - p[sel, 1].min() + cell_m)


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


def refit(bg: np.ndarray, occ: np.ndarray, occ_depth: np.ndarray, old_mask: np.ndarray, new_mask: np.ndarray,
          new_rgb: np.ndarray, new_depth: np.ndarray, fill: np.ndarray):
    """One camera's frames: bg uint8 [T, H, W, 3] (object-free), occ uint8 [T, H, W] (in front of the object),
    occ_depth [T, H, W] metres (0 = always in front); the demo's fingers old_mask bool, the novel opening's
    fingers new_mask / new_rgb / new_depth; fill uint8 [T, H, W, 3], the background where the fingers leave.
    -> (bg, occ, occ_depth) with the fingers moved."""
    left = old_mask & ~new_mask
    bg = np.where(left[..., None], fill, bg)
    bg = np.where(new_mask[..., None], new_rgb, bg)
    occ = np.where(new_mask, 255, np.where(old_mask, 0, occ)).astype(np.uint8)
    occ_depth = np.where(new_mask, new_depth, np.where(old_mask, 0.0, occ_depth)).astype(np.float32)
    return bg, occ, occ_depth
