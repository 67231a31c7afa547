"""The background NeRF: the paper's inpainter, a radiance field of the scene without the object.

World-frame tri-plane field (`nerfaug.nerf.field.TriPlaneField`, reused) over the workspace box, whose floor is
the support plane (`DatasetMeta.support_z`), known and opaque: a ray that reaches it takes the field's colour
there, so the table needs no density to be learnt and volume samples are only spent above it. A far field
(an equirectangular colour map by ray direction) colours rays that leave the box without meeting the floor. Speed
habits as for the object NeRF: samples only inside the box (empty-space skipping by the box, then by an
occupancy grid refreshed from the field's own density), and, when rendering, samples taken in chunks along
the ray with rays dropped once their transmittance falls below `stop_T` (early termination).

`render_rays` is a pure function of the model; `BackgroundModel.save/load` stores safetensors + JSON.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from torch import nn

from nerfaug.nerf.field import FieldSpec, TriPlaneField
from nerfaug.nerf.render import ray_aabb, volume_render

FORMAT = "nerfaug-background"
VERSION = 1


class BackgroundModel(nn.Module):
    """Field over [box_min, box_max] (world, metres; box_min z is the opaque floor) + far field + occupancy
    grid [G, G, G] (bool); shadow_darkness: the gripper shadow's darkness its training frames were divided by where
    it fell (None: trained on the frames as they are)."""

    def __init__(self, box_min, box_max, spec: FieldSpec, env_res: tuple[int, int] = (32, 64), occ_res: int = 64):
        super().__init__()
        self.spec, self.env_res, self.occ_res = spec, tuple(env_res), int(occ_res)
        self.field = TriPlaneField(spec, torch.as_tensor(box_min), torch.as_tensor(box_max))
        with torch.no_grad():
            # Start empty above the floor (sigma ~ 0.07 / m, below the occupancy threshold): the table is the floor,
            # so only the objects standing on it need density, and the grid prunes the rest at its first update.
            self.field.mlp[-1].bias[0] = -9.0
        self.env = nn.Parameter(torch.zeros(1, 3, *env_res))
        self.register_buffer("occ", torch.ones(occ_res, occ_res, occ_res, dtype=torch.bool))
        self.shadow_darkness: float | None = None  # set when it learnt the table lit (the gripper's shadow lifted)

    @property
    def box_min(self) -> torch.Tensor:
        return self.field.box_min

    @property
    def box_max(self) -> torch.Tensor:
        return self.field.box_max

    def far_colour(self, dirs: torch.Tensor) -> torch.Tensor:
        """Unit dirs [N, 3] (world) -> rgb [N, 3] of the far field (equirectangular in azimuth / elevation)."""
        az = torch.atan2(dirs[:, 1], dirs[:, 0]) / math.pi
        el = torch.asin(dirs[:, 2].clamp(-1, 1)) / (0.5 * math.pi)
        g = torch.stack([az, -el], -1)[None, None]  # [1, 1, N, 2]
        c = F.grid_sample(self.env, g, mode="bilinear", padding_mode="border", align_corners=False)
        return torch.sigmoid(c[0, :, 0].T)

    def occupied(self, x: torch.Tensor) -> torch.Tensor:
        """World points [..., 3] -> bool [...] on x's device: inside the box and in an occupied grid cell (the
        shadow tests ask with CPU points of a model on the GPU)."""
        u = (x.to(self.box_min.device) - self.box_min) / (self.box_max - self.box_min)
        inside = ((u >= 0) & (u <= 1)).all(-1)
        idx = (u.clamp(0, 1 - 1e-6) * self.occ_res).long()
        return (inside & self.occ[idx[..., 0], idx[..., 1], idx[..., 2]]).to(x.device)

    @torch.no_grad()
    def update_occupancy(self, min_alpha_per_cell: float = 0.005, chunk: int = 1 << 17) -> float:
        """Mark cells whose density (at a jittered point) makes a cell-length step at least this opaque; the grid
        is dilated by one cell so surfaces are never cut. Returns the occupied fraction."""
        G = self.occ_res
        ii = torch.stack(torch.meshgrid(*[torch.arange(G, device=self.occ.device)] * 3, indexing="ij"), -1)
        ii = ii.reshape(-1, 3).float()
        size = self.box_max - self.box_min
        cell = size / G
        x = self.box_min + (ii + torch.rand_like(ii)) * cell
        sig = torch.cat([self.field(x[s:s + chunk].to(self.box_min))[0] for s in range(0, len(x), chunk)])
        thr = -math.log(1 - min_alpha_per_cell) / float(cell.norm())
        occ = (sig > thr).float().reshape(1, 1, G, G, G)
        occ = F.max_pool3d(occ, 3, stride=1, padding=1)[0, 0] > 0
        self.occ.copy_(occ)
        return float(self.occ.float().mean())

    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        save_file({k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}, str(path / "background.safetensors"))
        cfg = {"format": FORMAT, "version": VERSION, "spec": self.spec.to_dict(), "env_res": list(self.env_res),
               "occ_res": self.occ_res, "box_min": self.box_min.tolist(), "box_max": self.box_max.tolist(),
               "shadow_darkness": self.shadow_darkness}
        (path / "background.json").write_text(json.dumps(cfg, indent=2))

    @staticmethod
    def load(path: str | Path, device: str = "cpu") -> "BackgroundModel":
        path = Path(path)
        try:
            cfg = json.loads((path / "background.json").read_text())
            if cfg.get("format") != FORMAT or cfg.get("version") != VERSION:
                raise ValueError(f"format {cfg.get('format')!r} v{cfg.get('version')}, expected {FORMAT!r} v{VERSION}")
            m = BackgroundModel(cfg["box_min"], cfg["box_max"], FieldSpec.from_dict(cfg["spec"]),
                                tuple(cfg["env_res"]), cfg["occ_res"])
            m.load_state_dict(load_file(str(path / "background.safetensors")))
            m.shadow_darkness = cfg.get("shadow_darkness")
        except (OSError, KeyError, ValueError, RuntimeError, json.JSONDecodeError) as e:
            raise ValueError(f"background model at {path} is missing or corrupt: {e}") from None
        return m.to(device).eval()


def sample_points(model: BackgroundModel, o: torch.Tensor, d: torch.Tensor, n: int, stratified: bool, near: float):
    """Samples inside the box along rays o, d [R, 3] (unit d), above the floor.

    -> ts [R, n], deltas [R, n], hit [R] (the ray crosses the box), t_floor [R] (inf where the floor is missed)."""
    t0, t1 = ray_aabb(o, d, model.box_min, model.box_max)
    t0 = t0.clamp_min(near)
    hit = t1 > t0
    t_floor = _floor_hit(model, o, d, t0, t1)
    t1 = torch.minimum(t1, t_floor)
    t1 = torch.where(hit, t1, t0 + 1e-4)
    u = (torch.arange(n, device=o.device, dtype=o.dtype) + 0.5) / n
    u = u.expand(len(o), n)
    if stratified:
        u = u + (torch.rand_like(u) - 0.5) / n
    ts = t0[:, None] + (t1 - t0)[:, None] * u
    deltas = ((t1 - t0) / n)[:, None].expand(-1, n)
    return ts, deltas * hit[:, None], hit, t_floor


def _floor_hit(model: BackgroundModel, o: torch.Tensor, d: torch.Tensor, t0: torch.Tensor, t1: torch.Tensor):
    """Ray depth where the floor z = box_min z is met inside the box's footprint; inf elsewhere."""
    z0 = model.box_min[2]
    dz = torch.where(d[:, 2].abs() > 1e-9, d[:, 2], torch.full_like(d[:, 2], -1e-9))
    t = (z0 - o[:, 2]) / dz
    p = o + t[:, None] * d
    ok = (t > 0) & (d[:, 2] < 0) & (o[:, 2] > z0)
    ok &= ((p[:, :2] >= model.box_min[:2]) & (p[:, :2] <= model.box_max[:2])).all(-1) & (t >= t0 - 1e-6)
    return torch.where(ok, t, torch.full_like(t, float("inf")))


def _beyond(model: BackgroundModel, o: torch.Tensor, d: torch.Tensor, t_floor: torch.Tensor) -> torch.Tensor:
    """Colour a ray gets once it has crossed the volume: the floor's colour where it meets the floor, else
    the far field. -> rgb [R, 3]."""
    out = model.far_colour(d)
    on = torch.isfinite(t_floor)
    if on.any():
        p = o[on] + t_floor[on, None] * d[on]
        p = torch.cat([p[:, :2], (model.box_min[2] + 1e-5).expand(len(p), 1)], -1)
        out = out.index_put((on,), model.field(p)[1])
    return out


def _field_at(model: BackgroundModel, x: torch.Tensor, skip: bool, explore: float = 0.0):
    """Density [R, S] and colour [R, S, 3] at points x [R, S, 3]. With `skip` the field is evaluated only in
    occupied cells, plus a random `explore` fraction of the others (training: so that density can still grow
    where the grid was emptied too early); the rest count as empty."""
    R, S = x.shape[:2]
    sigma = torch.zeros(R, S, device=x.device)
    rgb = torch.zeros(R, S, 3, device=x.device)
    keep = model.occupied(x) if skip else model.field.inside(x)
    if skip and explore > 0:
        keep |= model.field.inside(x) & (torch.rand(R, S, device=x.device) < explore)
    if keep.any():
        s, c = model.field(x[keep])
        sigma = sigma.index_put((keep,), s)
        rgb = rgb.index_put((keep,), c)
    return sigma, rgb


def render_rays(model: BackgroundModel, o: torch.Tensor, d: torch.Tensor, n_samples: int = 64,
                stratified: bool = False, near: float = 0.02, skip: bool = True,
                explore: float = 0.0, with_opacity: bool = False):
    """Differentiable render of rays o, d [R, 3] (world, unit d) -> rgb [R, 3], depth [R] of the volume part
    (and the volume's opacity [R] above the floor when with_opacity)."""
    ts, deltas, hit, t_floor = sample_points(model, o, d, n_samples, stratified, near)
    x = o[:, None] + ts[..., None] * d[:, None]
    sigma, rgb = _field_at(model, x, skip, explore)
    w, c, a, depth = volume_render(sigma, rgb, deltas, ts)
    out = c + (1 - a)[:, None] * _beyond(model, o, d, t_floor)
    return (out, depth, a) if with_opacity else (out, depth)


@torch.no_grad()
def render_rays_fast(model: BackgroundModel, o: torch.Tensor, d: torch.Tensor, n_samples: int = 64,
                     chunk_samples: int = 16, stop_T: float = 1e-3, near: float = 0.02) -> torch.Tensor:
    """Inference render with early termination: samples in chunks; rays stop once T < stop_T. -> rgb [R, 3]."""
    ts, deltas, hit, t_floor = sample_points(model, o, d, n_samples, False, near)
    R = len(o)
    acc = torch.zeros(R, 3, device=o.device)
    log_T = torch.zeros(R, device=o.device)
    alive = hit.clone()
    for s in range(0, n_samples, chunk_samples):
        idx = torch.nonzero(alive).squeeze(1)
        if len(idx) == 0:
            break
        t_c, dl = ts[idx, s:s + chunk_samples], deltas[idx, s:s + chunk_samples]
        x = o[idx, None] + t_c[..., None] * d[idx, None]
        sigma, rgb = _field_at(model, x, True)
        tau = sigma * dl
        excl = torch.cumsum(tau, -1) - tau
        w = torch.exp(-(log_T[idx, None] + excl)) * (1 - torch.exp(-tau))
        acc[idx] += (w[..., None] * rgb).sum(1)
        log_T[idx] += tau.sum(-1)
        alive[idx] = torch.exp(-log_T[idx]) > stop_T
    return acc + torch.exp(-log_T)[:, None] * _beyond(model, o, d, t_floor)


def auto_box(T_world_cam: np.ndarray, dirs_cam: np.ndarray, support_z: float, height_m: float,
             max_extent_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Workspace box from where the cameras' rays meet the support plane (1st-99th percentile of the hits, grown
    by 20 %), capped to max_extent_m around their middle; z from support_z (the floor) to support_z + height_m.

    T_world_cam [N, 4, 4]; dirs_cam [M, 3] a few pixel directions (camera frame) per camera."""
    R, t = T_world_cam[:, :3, :3], T_world_cam[:, :3, 3]
    d = np.einsum("nij,mj->nmi", R, dirs_cam)
    s = (support_z - t[:, None, 2]) / np.where(np.abs(d[..., 2]) > 1e-9, d[..., 2], 1e-9)
    hits = (t[:, None, :2] + s[..., None] * d[..., :2])[s > 0]
    if len(hits) == 0:
        raise ValueError("background box: no camera ray meets the support plane; give the box explicitly")
    lo, hi = np.percentile(hits, 1, axis=0), np.percentile(hits, 99, axis=0)
    mid, half = 0.5 * (lo + hi), np.minimum(0.6 * (hi - lo), 0.5 * max_extent_m)
    half = np.maximum(half, 0.05)
    return (np.array([*(mid - half), support_z]), np.array([*(mid + half), support_z + height_m]))
