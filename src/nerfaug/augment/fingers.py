"""The fingers closed on the novel object: its grasp width, the opening over time, and the redrawn layers.

While an object is held the demo shows the fingers where the original object stopped them. The novel object,
put in the original's canonical frame, stops them at its own width across the pads (`pad_contact_width_m`, rays
over the pads' faces through its NeRF's density). `novel_opening` gives each frame's opening: the demo's outside
the grasps; inside them the demo's shifted by how much narrower (or wider) the novel object is than the original
there, when the original's model is known (the pads' give and the model's error cancel), else the novel width
itself; reached at the fingers' own speed (the fastest the demo's opening ever changes).
`refit` swaps the demo's fingers for the rendered ones (`segment.gripper_render`) where the two differ (`moved`):
the pixels they leave get the background, the pixels they come to get the demo's own finger pixels slid with the
finger where the demo shows them (`carry_demo_fingers`), else the rendered fingers; the new fingers also become the
occluder (with depth). `square_to_pads` turns a held box flush to the pads first, as closing pads turn a real one.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from nerfaug.geometry.se3 import inv_T, make_T, rot_z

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


@torch.no_grad()
def solid_points(model, step_m: float = 0.001, max_cells: int = 2_000_000) -> np.ndarray:
    """Centres [N, 3] (object frame, metres) of the cells of a step_m grid over the model's bbox whose density
    would stop a pad's ray within the cell (optical depth over step_m >= SURFACE_TAU). The grid coarsens to at most
    max_cells (a 1 m object at 1 mm would be 10^9 cells; anything a parallel gripper holds stays at 1 mm)."""
    lo, hi = model.bbox
    step_m = max(step_m, float(np.prod(np.asarray(hi) - np.asarray(lo)) / max_cells) ** (1 / 3))
    axes = [torch.arange(a + step_m / 2, b, step_m, dtype=torch.float32) for a, b in zip(lo, hi)]
    x = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).to(model.device)
    sigma = torch.cat([model.field(x[i:i + (1 << 17)])[0] for i in range(0, len(x), 1 << 17)])
    return x[sigma * step_m >= SURFACE_TAU].cpu().numpy().astype(np.float64)


def points_width_m(points: np.ndarray, T_gripper_obj: np.ndarray, pad_half_x_m: float, pad_half_z_m: float) -> float | None:
    """The opening at which both pads touch a solid point cloud (object frame): its extent along the closing axis
    (the gripper's y) over the pads' faces; None when no point lies between them. `pad_contact_width_m` from
    points: the turn reads 91 yaws a grasp, 0.03-0.1 s an episode on the cook demos, where the pads' rays 2 mm apart
    took ~20 s (beside a training)."""
    p = points @ T_gripper_obj[:3, :3].T + T_gripper_obj[:3, 3]
    y = p[(np.abs(p[:, 0]) <= pad_half_x_m) & (np.abs(p[:, 2]) <= pad_half_z_m), 1]
    return float(y.max() - y.min()) if len(y) else None


def square_to_pads(T_world_obj: np.ndarray, T_world_gripper: np.ndarray, events, width_fn, max_deg: float = 45.0,
                   step_deg: float = 1.0, min_gain_m: float = 2e-3) -> np.ndarray:
    """Turn the object about its own vertical axis at each attached grasp as closing parallel pads turn it: towards
    the nearest orientation where its width across the pads is least (a box's face flush with a pad; a cylinder's
    width does not change, so it stays). The chain keeps the original's yaw in the fingers, which for a round
    original is arbitrary: a box drawn there sits 10-16 degrees off the pads where the real one squares up.

    width_fn (`(T_gripper_obj) -> metres or None`) is read every step_deg within +-max_deg, smoothed over 5 steps
    (a NeRF's surface is noisy by a cell or so), and descended from 0; the turn applies only when it narrows the
    width by at least min_gain_m, to every frame from the grasp to the next one (the hold and the rest after it)."""
    T_wo = np.asarray(T_world_obj, np.float64).copy()
    grasps = sorted(ev.t_grasp for ev in events if ev.attached)
    angles = np.radians(np.arange(-max_deg, max_deg + step_deg / 2, step_deg))
    for k, t0 in enumerate(grasps):
        T_go = inv_T(T_world_gripper[t0]) @ T_wo[t0]
        w = np.array([np.inf if (x := width_fn(T_go @ make_T(rot_z(a), np.zeros(3)))) is None else x for a in angles])
        if not np.isfinite(w[len(w) // 2]):
            continue
        w, c = np.convolve(np.pad(w, 2, mode="edge"), np.ones(5) / 5, mode="valid"), len(w) // 2
        i = min(_downhill(w, c, -1), _downhill(w, c, 1), key=lambda j: (w[j], abs(j - c)))
        if w[c] - w[i] >= min_gain_m:
            t1 = grasps[k + 1] if k + 1 < len(grasps) else len(T_wo)
            T_wo[t0:t1] = T_wo[t0:t1] @ make_T(rot_z(angles[i]), np.zeros(3))
    return T_wo


def _downhill(w: np.ndarray, i: int, step: int) -> int:
    """Walk w from i by `step` while it does not rise (widths measured on a grid come in steps: ties are plateaus,
    not minima) -> the index of the least value on the way."""
    best = i
    while 0 <= i + step < len(w) and w[i + step] <= w[i]:
        i += step
        best = i if w[i] < w[best] else best
    return best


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


def carry_demo_fingers(frames: np.ndarray, new_parts: np.ndarray, new_z: np.ndarray, old_parts: np.ndarray,
                       move_cam: np.ndarray, intr, blocked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The demo's own finger pixels moved to the novel opening: a rendered colour is the MJCF's material under its
    lights, without the scene's shadows on the fingers (a gripper-only render of the lab's fingers at the demo's own
    opening is 21-24 RMSE off the demo's pixels). Each finger slides rigidly, so a pixel of finger f at the novel
    opening (depth z) shows the point that, moved by -move_cam[t, f], the demo shows in its frame.

    frames uint8 [T, H, W, 3] (the demo's); new_parts / old_parts int8 [T, H, W] (finger index per pixel, -1 none)
    at the novel / the demo's opening; new_z [T, H, W] camera z-depth (metres) of the novel opening's fingers;
    move_cam [T, F, 3] each finger's move from the demo's to the novel opening in camera (OpenCV) coordinates; intr
    the camera's `Intrinsics`; blocked bool [T, H, W] demo pixels that do not show the fingers (the original in front).
    -> (rgb uint8 [T, H, W, 3], ok bool [T, H, W]: where rgb holds a demo pixel of the same finger, all four of its
    bilinear neighbours on it)."""
    from nerfaug.geometry.camera import project, rays_cam

    T, H, W = new_parts.shape
    rays = rays_cam(intr).astype(np.float64)
    rgb, ok = np.zeros((T, H, W, 3), np.uint8), np.zeros((T, H, W), bool)
    for t in range(T):
        P = rays * np.where(new_z[t] > 0, new_z[t], 1.0)[..., None]
        for f in range(move_cam.shape[1]):
            P[new_parts[t] == f] -= move_cam[t, f]
        uv = project(intr, P).astype(np.float32) - 0.5  # cv2.remap's integer coordinates are pixel centres
        for f in range(move_cam.shape[1]):
            seen = ((old_parts[t] == f) & ~blocked[t]).astype(np.float32)
            ok[t] |= (new_parts[t] == f) & (cv2.remap(seen, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR) > 0.999)
        ok[t] &= new_z[t] > 0
        rgb[t][ok[t]] = cv2.remap(frames[t], uv[..., 0], uv[..., 1], cv2.INTER_LINEAR)[ok[t]]
    return rgb, ok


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


def whole_gripper(occ: np.ndarray, occ_depth: np.ndarray, mask: np.ndarray, depth: np.ndarray):
    """occ uint8 / occ_depth [T, H, W] (0 = always in front) with every pixel of the gripper's render (mask bool,
    depth its z-depth in metres) made an occluder at that depth. Erase's occluders are what stands in front of the
    *original* object; a novel object larger than it reaches gripper pixels beside that silhouette (the palm over a
    taller can, a finger beside a wider one), which the depth test must see too. Pixels erase keeps always in front
    (the still scene before a static view's object) stay so."""
    add = mask & ~((occ > 0) & (occ_depth <= 0))
    return np.where(add, 255, occ).astype(np.uint8), np.where(add, depth, occ_depth).astype(np.float32)
