"""The gripper's cast shadow on the novel object (beyond the paper).

The object NeRF learned the novel object under the capture's open light; in a demo the gripper hangs over the
object and the room's main light throws the gripper's shadow onto it (in the lab's wrist view the held soup can
reads 0.6x its model's brightness; with the light's shadow switched off, 0.95x). The original object's exposure
gain cannot carry this over: a tall narrow original stays lit where a wide squat novel object is shaded.

With the gripper's MJCF (posed per frame at the demo's T_world_gripper and the novel object's opening) and its
shadow-casting light, each drawn pixel's surface point (from the render's depth) is tested for the gripper
between it and the light: a segment against every gripper geom's box (`mujoco`'s geom_aabb, posed; a slab test).
Shadowed pixels are scaled by the shadow's darkness, measured per episode on the table in the object-free
frames, where the real gripper's shadow lies (median luminance of table pixels the same test shades over that of
those it leaves lit), and carried to the surface's own orientation (a face turned from the light loses less).
World +z is up (the support plane's normal), as everywhere in nerfaug.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from nerfaug.augment.composite import plane_hits

MIN_TABLE_PX = 300  # shaded and lit table pixels each needed to measure the darkness
DARKNESS_RANGE = (0.2, 1.0)
TABLE_RADIUS_M = 0.15
ABOVE_PLANE_M = 0.01  # occupied cells this far over the plane hide it (a chest's floor; the table's own density is lower)
_LUMA = np.array([0.299, 0.587, 0.114], np.float32)


def segment_blocked(P: torch.Tensor, light: torch.Tensor, directional: bool, centre: torch.Tensor, R: torch.Tensor,
                    half: torch.Tensor) -> torch.Tensor:
    """Does any box lie between each point and the light? -> bool [N].

    P [N, 3] world points; light [3]: a point light's position, or for a directional light the direction the
    light travels (the segment then runs 10 m from P towards where it comes from); boxes: centre [G, 3], axes
    R [G, 3, 3] (columns = the box's axes in world), half sizes [G, 3]. A slab test in each box's frame, all boxes
    by one matrix product; hits within 0.1 mm of P (its own surface) do not count."""
    G = centre.shape[0]
    R_all = R.permute(1, 0, 2).reshape(3, 3 * G)  # x @ R_all = every box's local axes of x at once
    PR = (P @ R_all).view(-1, G, 3)
    o = PR - torch.einsum("gi,gij->gj", centre, R)
    if directional:
        v = -light / light.norm() * 10.0
        d = (v @ R_all).view(1, G, 3).expand_as(o)
        length = torch.full((P.shape[0], 1), 10.0, dtype=P.dtype, device=P.device)
    else:
        d = (light @ R_all).view(1, G, 3) - PR
        length = (light - P).norm(dim=-1, keepdim=True)
    d = torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)
    t1, t2 = (-half - o) / d, (half - o) / d
    t_in = torch.minimum(t1, t2).amax(-1)
    t_out = torch.maximum(t1, t2).amin(-1)
    hit = (t_out >= torch.maximum(t_in, 1e-4 / length)) & (t_in <= 1.0)
    return hit.any(-1)


def surface_points(rays: torch.Tensor, depth: torch.Tensor, T_world_cam: torch.Tensor) -> torch.Tensor:
    """Camera rays [N, 3] scaled to z = 1 (`geometry.camera.rays_cam`, the renderer's own, lens model included) at
    z-depths [B, N] in cameras T_world_cam [B, 4, 4] -> world points [B, N, 3]."""
    dt = depth.dtype
    T = T_world_cam.to(dt)
    return torch.einsum("bij,bnj->bni", T[:, :3, :3], rays.to(dt)[None] * depth[..., None]) + T[:, None, :3, 3]


def shade(depth: torch.Tensor, alpha: torch.Tensor, T_world_cam: torch.Tensor, rays: torch.Tensor, light,
          boxes, darkness: float) -> torch.Tensor:
    """Per-pixel factor [B, H, W]: < 1 where the drawn surface (alpha > 0) is in the gripper's shadow, else 1.

    The shadow takes away the light's direct share. On the table (normal +z) that leaves `darkness`; a surface
    turned from the light (normal n, unit vector l to the light) had a smaller share: with brightness
    ambient + direct * max(0, n.l), the factor is 1 / (1 + r max(0, n.l)), r = (1 / darkness - 1) / l_z, so the top
    of an object darkens as the table does and a side face far less. Normals from the depth map (`_normals`);
    pixels without one take `darkness`. rays: [H * W, 3] as `surface_points` (computed here for the drawn pixels
    only); light: (position or direction [3], directional bool); boxes: (centre [B, G, 3], R [B, G, 3, 3],
    half [G, 3])."""
    out = torch.ones_like(depth)
    drawn = (alpha > 0) & (depth > 0)
    if darkness >= 1.0 or not bool(drawn.any()):
        return out
    B, H, W = depth.shape
    dt, dev = depth.dtype, depth.device
    src = torch.as_tensor(light[0], dtype=dt, device=dev)
    c, R, h = (torch.as_tensor(x, dtype=dt, device=dev) for x in boxes)
    rays, T = rays.to(dt), T_world_cam.to(dt)
    for b in range(B):  # per frame (its own gripper pose): the shadow test on its drawn pixels only
        idx = torch.nonzero(drawn[b].reshape(-1)).squeeze(-1)
        if not idx.numel():
            continue
        world = functools.partial(_world_at, rays, depth[b].reshape(-1), T[b])
        P = world(idx)
        shaded = segment_blocked(P, src, light[1], c[b], R[b], h)
        hit = idx[shaded]
        if not hit.numel():
            continue
        n, ok = _normals(world, hit, P[shaded], depth[b], W, H, T[b, :3, 3])
        to_light = -src / src.norm() if light[1] else src - P[shaded]
        to_light = to_light / to_light.norm(dim=-1, keepdim=True)
        r = (1.0 / darkness - 1.0) / to_light[..., 2].clamp_min(0.1)
        ndl = (n * to_light).sum(-1).clamp_min(0.0)
        out[b].view(-1)[hit] = torch.where(ok, 1.0 / (1.0 + r * ndl), torch.full_like(ndl, darkness))
    return out


def _world_at(rays: torch.Tensor, z: torch.Tensor, T_world_cam: torch.Tensor, j: torch.Tensor) -> torch.Tensor:
    """`surface_points` of one frame at flat pixel indices j -> [len(j), 3]."""
    return surface_points(rays[j], z[None, j], T_world_cam[None])[0]


def _normals(world, i: torch.Tensor, P_i: torch.Tensor, depth: torch.Tensor, W: int, H: int, cam_pos: torch.Tensor,
             step: int = 2, max_jump: float = 0.1):
    """Unit normals [N, 3] at flat pixel indices i [N] (world points P_i [N, 3]) of one depth map [H, W] whose world
    points at flat indices j are world(j) [len(j), 3], facing the camera at cam_pos [3]. Central differences over
    `step` pixels (smooths the NeRF's depth noise; one-sided at the image border); valid [N] where all four
    neighbours are drawn and their depths lie within `max_jump` of each other, relative (not across a silhouette or
    a step)."""
    y, x = i // W, i % W
    nb = [y * W + (x + step).clamp(max=W - 1), y * W + (x - step).clamp(min=0),
          (y + step).clamp(max=H - 1) * W + x, (y - step).clamp(min=0) * W + x]
    z = depth.reshape(-1)
    zs = [z[j] for j in nb]
    zi = z[i]
    ok = (torch.stack(zs).amin(0) > 0) & ((zs[0] - zs[1]).abs() < max_jump * zi) & ((zs[2] - zs[3]).abs() < max_jump * zi)
    Q = world(torch.cat(nb)).view(4, -1, 3)  # the four neighbours, in one product
    n = torch.linalg.cross(Q[0] - Q[1], Q[2] - Q[3], dim=-1)
    length = n.norm(dim=-1, keepdim=True)
    ok &= length[:, 0] > 1e-12
    n = n / length.clamp_min(1e-12)
    n = torch.where(((cam_pos - P_i) * n).sum(-1, keepdim=True) < 0, -n, n)
    return n, ok


def table_samples(frames_u8: np.ndarray, exclude: np.ndarray, T_world_cam: np.ndarray, K_inv: np.ndarray,
                  xy_obj: np.ndarray, support_z: float, light, boxes, stride: int = 0, occupied=None):
    """Luminance of table pixels in object-free frames that the gripper shades, and of those it leaves lit -> two
    float tensors (pooled by the caller over cameras, see `darkness`).

    frames_u8 [B, H, W, 3]; exclude [B, H, W] bool (the erased object, the gripper); xy_obj [B, 2] the object's
    position (only table points within TABLE_RADIUS_M of it: the same light, no far clutter); boxes as `shade`
    for these B frames; every `stride`-th pixel row and column (0: about 64 samples across the width); with
    `occupied`, pixels whose ray passes the background's occupied cells over the plane are no table (`floor_shadowed`)."""
    B, H, W = exclude.shape
    stride = stride or max(1, W // 64)
    pts, valid = plane_hits(torch.as_tensor(K_inv, dtype=torch.float32),
                            torch.as_tensor(T_world_cam, dtype=torch.float32), H, W, support_z)
    pts, valid = pts[:, ::stride, ::stride], valid[:, ::stride, ::stride]
    near = (pts[..., :2] - torch.as_tensor(xy_obj, dtype=torch.float32)[:, None, None]).norm(dim=-1) < TABLE_RADIUS_M
    use = valid & near & ~torch.as_tensor(exclude[:, ::stride, ::stride])
    lum = torch.as_tensor(frames_u8[:, ::stride, ::stride].astype(np.float32) @ _LUMA)
    src = torch.as_tensor(light[0], dtype=torch.float32)
    c, R, h = (torch.as_tensor(x, dtype=torch.float32) for x in boxes)
    o = torch.as_tensor(T_world_cam[:, :3, 3], dtype=torch.float32)
    shaded, lit = [torch.zeros(0)], [torch.zeros(0)]
    for b in range(B):
        idx = torch.nonzero(use[b].reshape(-1)).squeeze(-1)
        if occupied is not None and idx.numel():
            idx = idx[~_blocked_above(occupied, o[b], pts[b].reshape(-1, 3)[idx], support_z + ABOVE_PLANE_M)]
        if idx.numel():
            hit = segment_blocked(pts[b].reshape(-1, 3)[idx], src, light[1], c[b], R[b], h)
            y = lum[b].reshape(-1)[idx]
            shaded.append(y[hit])
            lit.append(y[~hit])
    return torch.cat(shaded), torch.cat(lit)


def darkness(shaded: torch.Tensor, lit: torch.Tensor) -> float | None:
    """Median shaded over median lit luminance, clipped to DARKNESS_RANGE; None with under MIN_TABLE_PX of either."""
    if shaded.numel() < MIN_TABLE_PX or lit.numel() < MIN_TABLE_PX:
        return None
    return float(np.clip(float((shaded.median() + 1.0) / (lit.median() + 1.0)), *DARKNESS_RANGE))


def exclusion(object_mask: np.ndarray, gripper_mask: np.ndarray | None) -> np.ndarray:
    """Pixels no table sample may come from: the object's (> 0) grown 3 px (its soft rim, its contact shadow) and
    the gripper's (> 0), bool [T, H, W]."""
    out = np.stack([cv2.dilate((m > 0).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0 for m in object_mask])
    return out if gripper_mask is None else out | (gripper_mask > 0)


def episode_darkness(renderer, frames: dict, exclude: dict, T_world_cam: dict, K: dict, T_world_obj: np.ndarray,
                     T_world_gripper: np.ndarray, opening: np.ndarray, support_z: float, light) -> float | None:
    """The gripper shadow's darkness in one episode, pooled over its cameras (`darkness`), or None.

    Every 4th frame while the object still rests where it started (the table about it is then table, not a chest
    or a shelf it is carried over); the light is a constant, cheap to pool. frames {cam: uint8 [T, H, W, 3]}
    (object-free, or the demo's own: the object's pixels are excluded); exclude {cam: bool [T, H, W]} (the object
    grown 3 px, the gripper: `exclusion`); T_world_cam {cam: [T, 4, 4]}; K {cam: 3 x 3}; the gripper posed with the
    demo's own opening (the shadow the frames show); renderer a `segment.gripper_render.GripperRenderer` (its
    boxes)."""
    at_rest = np.linalg.norm(T_world_obj[:, :3, 3] - T_world_obj[:1, :3, 3], axis=1) < 0.005
    ts = np.flatnonzero(at_rest)[::4]
    if not len(ts):
        return None
    boxes = renderer.geom_boxes(np.asarray(T_world_gripper, np.float64)[ts], np.asarray(opening, np.float64)[ts])
    shaded, lit = [], []
    for cam in frames:
        sh, li = table_samples(frames[cam][ts], exclude[cam][ts], T_world_cam[cam][ts], np.linalg.inv(K[cam]),
                               T_world_obj[ts, :2, 3], support_z, light, boxes)
        shaded.append(sh)
        lit.append(li)
    return darkness(torch.cat(shaded), torch.cat(lit))


def floor_shadowed(K_inv: np.ndarray, T_world_cam: np.ndarray, H: int, W: int, support_z: float, light, boxes,
                   where: np.ndarray, occupied=None, above_m: float = ABOVE_PLANE_M) -> np.ndarray:
    """bool [B, H, W]: pixels (of `where`, bool [B, H, W]) whose ray meets the support plane at a point the
    gripper's boxes (as `shade`, for these B frames) hide from the light. The plane stands in for the surface, so
    with `occupied` (world points [..., 3] -> bool: the background NeRF's occupancy grid) a ray that passes an
    occupied cell more than above_m over the plane on its way is left out: it shows a chest's floor, a pot's inside
    or a wall, not the plane point the test is about."""
    pts, valid = plane_hits(torch.as_tensor(K_inv, dtype=torch.float32),
                            torch.as_tensor(T_world_cam, dtype=torch.float32), H, W, support_z)
    use = valid & torch.as_tensor(np.asarray(where, bool))
    src = torch.as_tensor(light[0], dtype=torch.float32)
    c, R, h = (torch.as_tensor(x, dtype=torch.float32) for x in boxes)
    o = torch.as_tensor(T_world_cam[:, :3, 3], dtype=torch.float32)
    out = torch.zeros(use.shape, dtype=torch.bool)
    for b in range(len(use)):
        idx = torch.nonzero(use[b].reshape(-1)).squeeze(-1)
        if not idx.numel():
            continue
        P = pts[b].reshape(-1, 3)[idx]
        box = _shadow_xy_box(src, light[1], c[b], R[b], h, support_z)
        if box is not None:  # only what lies under the boxes' projected corners can be shaded
            near = ((P[:, :2] >= box[0]) & (P[:, :2] <= box[1])).all(-1)
            idx, P = idx[near], P[near]
        hit = segment_blocked(P, src, light[1], c[b], R[b], h)
        idx, P = idx[hit], P[hit]
        if occupied is not None and idx.numel():  # the few shaded ones only: the march is the dear part
            idx = idx[~_blocked_above(occupied, o[b], P, support_z + above_m)]
        out[b].view(-1)[idx] = True
    return out.numpy()


def _shadow_xy_box(src: torch.Tensor, directional: bool, c: torch.Tensor, R: torch.Tensor, h: torch.Tensor, z: float,
                   margin_m: float = 1e-3):
    """xy bounds (lo [2], hi [2]) of the boxes' shadow on the plane z: their corners projected from the light (the
    shadow of a convex box is the hull of its corners' shadows); None when the light is not above every corner."""
    signs = torch.tensor([[x, y, w] for x in (-1, 1) for y in (-1, 1) for w in (-1, 1)], dtype=c.dtype)
    X = (c[:, None] + torch.einsum("gij,gkj->gki", R, signs[None] * h[:, None])).reshape(-1, 3)
    if directional:
        if src[2] >= 0:
            return None
        xy = X[:, :2] + ((X[:, 2] - z) / -src[2])[:, None] * src[:2]
    else:
        if bool((src[2] <= X[:, 2]).any()):
            return None
        xy = src[:2] + ((src[2] - z) / (src[2] - X[:, 2]))[:, None] * (X[:, :2] - src[:2])
    return xy.amin(0) - margin_m, xy.amax(0) + margin_m


def _blocked_above(occupied, o: torch.Tensor, P: torch.Tensor, z_min: float, n: int = 48) -> torch.Tensor:
    """bool [M]: the segment from o [3] to P [M, 3] passes an occupied point above z = z_min (n points from 10 % of
    the way on: what lies nearer the camera is the gripper, never the background)."""
    s = torch.linspace(0.1, 0.995, n)
    x = o + s[None, :, None] * (P - o)[:, None]
    return (occupied(x) & (x[..., 2] > z_min)).any(-1)
