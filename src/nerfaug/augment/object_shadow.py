"""The novel object's own shadow on the support plane, cast from the MJCF's light (beyond the paper).

The erased frames lost the original object's shadow; the novel object's must fall where the room's main light
throws it. With the gripper's MJCF its shadow-casting light is known (`segment.gripper_render.shadow_light`), and
so is the shadow's darkness on this table (`augment.gripper_shadow.darkness`, measured on the gripper's own shadow
per episode). Each pixel that sees the support plane gets the share of the light the novel object stops between
its plane point and the light: Beer-Lambert through the model's density, sampled every occupancy cell inside the
box of its dense cells (`density_grid`: the field's mean per cell, so the faint haze a render sees through adds up
to nothing). Without a light, `composite.contact_shadow`'s soft blob can stand in (`--contact-shadow`).
World +z is up (the support plane's normal), as everywhere in nerfaug.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from nerfaug.augment.composite import plane_hits
from nerfaug.nerf.render import ray_aabb

MAX_SAMPLES = 160
HAZE = 0.01  # optical depth per cell below which a cell bounds no shadow


@torch.no_grad()
def density_grid(model, samples: int = 4, chunk: int = 1 << 17) -> tuple[torch.Tensor, tuple | None]:
    """The model's density (per metre) per occupancy cell [X, Y, Z], the mean of the field at `samples` jittered
    points in each occupied cell (0 in the empty ones), and the box (object frame) of the cells denser than HAZE
    (None: none is). Cached on the model (one pass of about 0.5 M points). A mean, not the occupancy's max: a
    faint haze the renderer sees through must not add up to a shadow."""
    cached = getattr(model, "_shadow_density", None)
    if cached is not None:
        return cached
    occ = model.occ
    gen = torch.Generator().manual_seed(0)
    centres = occ.cell_centres()[occ.occ]
    acc = torch.zeros(centres.shape[0], device=centres.device)
    for _ in range(samples):
        x = centres + (torch.rand(centres.shape, generator=gen).to(centres) - 0.5) * occ.cell
        acc += torch.cat([model.field(x[i:i + chunk])[0] for i in range(0, x.shape[0], chunk)] or [acc[:0]])
    grid = torch.zeros(occ.dims, device=centres.device)
    grid[occ.occ] = acc / samples
    idx = torch.nonzero(grid * occ.cell > HAZE)  # the box that matters: the haze outside it stops < 1 % a cell
    box = None if not idx.shape[0] else (occ.box_min + idx.amin(0) * occ.cell,
                                         occ.box_min + (idx.amax(0) + 1) * occ.cell)
    model._shadow_density = grid, box
    return model._shadow_density


def opacity_towards(P_obj: torch.Tensor, towards_obj: torch.Tensor, directional: bool, occ, density: tuple
                    ) -> torch.Tensor:
    """How much of the light the object stops on its way to each point -> float [N] in [0, 1] (1 - transmittance).

    P_obj [N, 3] points in the object frame; towards_obj [3]: a point light's position in the object frame, or
    for a directional light the direction the light travels (then the segment runs 10 m towards its source);
    occ: the model's `nerf.occupancy.OccupancyGrid`, density its `density_grid`. The segment's part inside the
    dense box is sampled every cell (at most MAX_SAMPLES); the first cell from P does not count (P on the
    object's own base)."""
    sigma, box = density
    out = torch.zeros(P_obj.shape[0], dtype=torch.float32, device=P_obj.device)
    if box is None or not P_obj.shape[0]:
        return out
    lo, hi = (b.to(P_obj) for b in box)
    L = towards_obj.to(P_obj)
    d = (-L / L.norm() * 10.0).expand_as(P_obj) if directional else L - P_obj  # t in [0, 1] reaches the light
    t0, t1 = ray_aabb(P_obj, d, lo, hi)
    length = d.norm(dim=-1)
    t0 = torch.maximum(t0, occ.cell / length)
    t1 = t1.clamp(max=1.0)
    i = torch.nonzero(t1 > t0).squeeze(-1)
    if not i.numel():
        return out
    n = int(min(MAX_SAMPLES, max(2, float(((t1 - t0)[i] * length[i]).max()) / occ.cell + 1)))
    u = (torch.arange(n, device=P_obj.device, dtype=P_obj.dtype) + 0.5) / n
    t = t0[i, None] + (t1 - t0)[i, None] * u[None]
    s = occ.lookup(sigma, (P_obj[i, None] + t[..., None] * d[i, None]).float())
    step = ((t1 - t0)[i] * length[i] / n).float()
    out[i] = 1.0 - torch.exp(-(s.sum(-1) * step))
    return out


def cast_on_plane(model, T_world_obj: torch.Tensor, K_inv: torch.Tensor, T_world_cam: torch.Tensor, H: int, W: int,
                  support_z: float, light: tuple, gripper_boxes: tuple | None = None, stride: int = 2) -> torch.Tensor:
    """Where the object's shadow falls on the support plane in each frame -> float [B, H, W] in [0, 1] (the
    share of the light the object stops), traced every `stride` pixels and interpolated (the edge comes out
    softened over about a pixel, as a shadow map's filtered edge; 1/4 of the traces at 2).

    T_world_obj, T_world_cam [B, 4, 4]; light: (position or direction [3] in the world, directional bool);
    gripper_boxes: the gripper's boxes per frame (`augment.render.CastShadow.boxes_at`): where the gripper already
    stands between the plane and the light, the frame is dark already and the object adds no second shadow."""
    from nerfaug.augment.gripper_shadow import segment_blocked

    density = density_grid(model)
    dt = torch.float64
    h, w = -(-H // stride), -(-W // stride)
    # The coarse pixel centre u + 0.5 is the centre of its stride x stride block, stride (u + 0.5) in full pixels.
    S = torch.diag(torch.tensor([stride, stride, 1.0], dtype=dt, device=K_inv.device))
    p, valid = plane_hits(K_inv.to(dt) @ S, T_world_cam.to(dt), h, w, support_z)
    T_ow = torch.linalg.inv(T_world_obj.to(dt))
    src = torch.as_tensor(light[0], dtype=dt, device=p.device)
    boxes = None if gripper_boxes is None else [torch.as_tensor(x, dtype=dt, device=p.device) for x in gripper_boxes]
    out = torch.zeros(p.shape[:3], dtype=torch.float32, device=p.device)
    seen: dict = {}  # (object pose, camera pose) -> the object's opacity: a resting object in a still camera
    poses = torch.cat([T_world_obj.to(dt), T_world_cam.to(dt)], -1).reshape(len(T_ow), -1).cpu().numpy()
    for b in range(p.shape[0]):
        idx = torch.nonzero(valid[b].reshape(-1)).squeeze(-1)
        P_world = p[b].reshape(-1, 3)[idx]
        key = poses[b].tobytes()
        if key not in seen:
            L = T_ow[b, :3, :3] @ src if light[1] else T_ow[b, :3, :3] @ src + T_ow[b, :3, 3]
            seen[key] = opacity_towards(P_world @ T_ow[b, :3, :3].T + T_ow[b, :3, 3], L, light[1], model.occ, density)
        a = seen[key].clone()
        j = torch.nonzero(a > 0.01).squeeze(-1)
        if boxes is not None and j.numel():
            a[j] = torch.where(segment_blocked(P_world[j], src, light[1], boxes[0][b], boxes[1][b], boxes[2]), 0.0, a[j])
        out[b].view(-1)[idx] = a
    if stride == 1:  # a shadow map's filtered edge: softened over about a pixel
        return F.avg_pool2d(out[:, None], 3, stride=1, padding=1, count_include_pad=False)[:, 0]
    return F.interpolate(out[:, None], scale_factor=stride, mode="bilinear", align_corners=False)[:, 0, :H, :W]
