"""`ObjectModel`: the trained object in its canonical frame, its renderer, and its versioned checkpoint.

Canonical object frame: the capture ROI's `T_world_obj` when it gives one (the user's object frame); otherwise
origin at the centre of the object's base on the support plane (the centre of the occupied footprint's bounding
box, at the support height), z up along the support plane's normal, x and y parallel to the capture world's x
and y. `T_world_obj_capture` places it in the capture's world.
Checkpoint = a directory with `model.safetensors` (tensors only, no pickle) and `config.json`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from nerfaug.data.atomic import atomic_write, write_json_atomic
from nerfaug.geometry.camera import Intrinsics, rays_cam
from nerfaug.geometry.se3 import validate_T
from nerfaug.nerf.field import FieldSpec, TriPlaneField
from nerfaug.nerf.occupancy import OccupancyGrid
from nerfaug.nerf.raymarch import march_windows, splat_first_hit
from nerfaug.nerf.render import ray_aabb, unpremultiply

SCHEMA = "nerfaug.object_nerf"
RENDER_STEP_MULT = 2.0  # render step / training step: measured -0.1 dB PSNR for 2.5x fewer field evaluations
SCHEMA_VERSION = 1
CANONICAL_FRAME = ("the capture ROI's T_world_obj when given; else origin at the centre of the object's base on "
                   "the support plane, z up (support-plane normal), x, y parallel to the capture world's x, y")


class ObjectModel(nn.Module):
    """An object NeRF. `render(intr, T_obj_cam)` -> (rgb, alpha, depth); see `render` below."""

    def __init__(self, field: TriPlaneField, occ: OccupancyGrid, step: float,
                 T_world_obj_capture: np.ndarray, provenance: dict | None = None) -> None:
        super().__init__()
        self.field = field
        self.occ = occ
        self.step = float(step)
        self.T_world_obj_capture = np.asarray(T_world_obj_capture, dtype=np.float64)
        self.provenance: dict = dict(provenance or {})
        self._rays_cache: dict = {}
        lo, hi = occ.occupied_bbox() or (field.box_min, field.box_max)
        self.register_buffer("bbox_min", lo.clone().float())
        self.register_buffer("bbox_max", hi.clone().float())

    @property
    def device(self) -> torch.device:
        return self.field.box_min.device

    @property
    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """Tight bounds (object frame, metres) of the solid object (see `OccupancyGrid.solid_bbox`)."""
        return (self.bbox_min.cpu().numpy().astype(np.float64), self.bbox_max.cpu().numpy().astype(np.float64))

    def set_bbox(self, lo: torch.Tensor, hi: torch.Tensor) -> None:
        with torch.no_grad():
            self.bbox_min.copy_(lo)
            self.bbox_max.copy_(hi)

    @property
    def extent(self) -> np.ndarray:
        lo, hi = self.bbox
        return hi - lo

    def render(self, intr: Intrinsics, T_obj_cam, chunk: int = 1 << 16, step_mult: float = RENDER_STEP_MULT):
        return render(self, intr, T_obj_cam, chunk=chunk, step_mult=step_mult)

    # ---------------------------------------------------------------- checkpoint
    def config_dict(self) -> dict:
        lo, hi = self.bbox
        return {
            "schema": SCHEMA, "schema_version": SCHEMA_VERSION, "convention": "opencv", "units": "m",
            "canonical_frame": CANONICAL_FRAME,
            "T_world_obj_capture": self.T_world_obj_capture.tolist(),
            "bbox_min": lo.tolist(), "bbox_max": hi.tolist(), "extent": (hi - lo).tolist(),
            "field": self.field.spec.to_dict(),
            "field_box_min": self.field.box_min.tolist(), "field_box_max": self.field.box_max.tolist(),
            "occupancy_box_min": self.occ.box_min.tolist(), "occupancy_dims": list(self.occ.dims),
            "occupancy_cell": self.occ.cell, "step": self.step, "provenance": self.provenance,
        }

    def save(self, path) -> Path:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        tensors = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        # Each file atomically, config.json last: it is what marks a model as complete.
        atomic_write(path / "model.safetensors", lambda tmp: save_file(tensors, str(tmp), metadata={"schema": SCHEMA}),
                     fsync=True, mode=0o644)
        write_json_atomic(path / "config.json", self.config_dict())
        return path

    @staticmethod
    def load(path, device: str | torch.device = "cpu") -> "ObjectModel":
        path = Path(path)
        cfg_path, w_path = path / "config.json", path / "model.safetensors"
        if not cfg_path.is_file() or not w_path.is_file():
            raise FileNotFoundError(f"{path}: not an object model checkpoint (expected config.json and "
                                    f"model.safetensors in that directory; train one with `nerfaug object train`)")
        cfg = json.loads(cfg_path.read_text())
        if cfg.get("schema") != SCHEMA:
            raise ValueError(f"{cfg_path}: field 'schema': found {cfg.get('schema')!r}, expected {SCHEMA!r}")
        if cfg.get("schema_version") != SCHEMA_VERSION:
            raise ValueError(f"{cfg_path}: field 'schema_version': found {cfg.get('schema_version')!r}, expected "
                             f"{SCHEMA_VERSION} (re-train the model with this version of nerfaug)")
        for key, want in (("convention", "opencv"), ("units", "m")):
            if cfg.get(key) != want:
                raise ValueError(f"{cfg_path}: field {key!r}: found {cfg.get(key)!r}, expected {want!r}")
        T = validate_T(np.asarray(cfg["T_world_obj_capture"]), f"{cfg_path}: T_world_obj_capture")
        field = TriPlaneField(FieldSpec.from_dict(cfg["field"]), torch.tensor(cfg["field_box_min"]),
                              torch.tensor(cfg["field_box_max"]))
        occ = OccupancyGrid(torch.tensor(cfg["occupancy_box_min"]), cfg["occupancy_cell"], cfg["occupancy_dims"])
        model = ObjectModel(field, occ, cfg["step"], T, cfg.get("provenance", {}))
        model.load_state_dict(load_file(str(w_path)))
        return model.to(device).eval()


def _as_T_batch(T_obj_cam, device) -> torch.Tensor:
    T = torch.as_tensor(np.asarray(T_obj_cam) if not isinstance(T_obj_cam, torch.Tensor) else T_obj_cam)
    if T.shape[-2:] != (4, 4) or T.dim() not in (2, 3):
        raise ValueError(f"render: T_obj_cam must be [4, 4] or [B, 4, 4], got shape {tuple(T.shape)}")
    validate_T(T.detach().cpu().double().numpy(), "render: T_obj_cam")
    T = T.reshape(-1, 4, 4).to(device=device, dtype=torch.float64)
    return T


@torch.no_grad()
def render(model: ObjectModel, intr: Intrinsics, T_obj_cam, chunk: int = 1 << 16,
           step_mult: float = RENDER_STEP_MULT):
    """Render the object alone from OpenCV cameras at poses T_obj_cam ([4, 4] or [B, 4, 4], object frame).

    Returns float32 tensors on model.device: rgb [B, H, W, 3] (straight colour, so eq. 4 is
    `I = rgb * alpha + I_bg * (1 - alpha)`), alpha [B, H, W] (the paper's M_nerf), depth [B, H, W] (z-depth in
    metres of the expected hit; 0 where alpha is 0). At most `chunk` rays are marched at once, with a step of
    `step_mult` training steps (rays stop at transmittance 0.05; see `march_windows`).
    """
    dev = model.device
    T = _as_T_batch(T_obj_cam, dev)
    B, H, W = T.shape[0], intr.height, intr.width
    key = (intr, str(dev))
    if key not in model._rays_cache:
        d_cam = torch.as_tensor(rays_cam(intr), dtype=torch.float32, device=dev).reshape(-1, 3)
        model._rays_cache = {key: d_cam}
    d_cam = model._rays_cache[key]
    T_cam_obj = torch.linalg.inv(T).float()
    T = T.float()
    z0 = splat_first_hit(model.occ.surface_centres(), 0.5 * 3 ** 0.5 * model.occ.cell, intr, T_cam_obj)
    rgb = torch.zeros(B * H * W, 3, device=dev)
    alpha = torch.zeros(B * H * W, device=dev)
    depth = torch.zeros(B * H * W, device=dev)
    norm = d_cam.norm(dim=-1)
    occ_bb = model.occ.occupied_bbox()
    box_lo, box_hi = occ_bb if occ_bb is not None else (model.field.box_min, model.field.box_max)
    box_lo, box_hi = torch.maximum(model.field.box_min, box_lo), torch.minimum(model.field.box_max, box_hi)
    # All frames' candidate rays in one batch: pixels with a possible hit (all pixels when the splat gave up).
    ray_ids = torch.nonzero(torch.isfinite(z0.reshape(-1))).squeeze(-1) if z0 is not None else \
        torch.arange(B * H * W, device=dev)
    for s in range(0, ray_ids.numel(), chunk):
        i = ray_ids[s:s + chunk]
        b, p = i // (H * W), i % (H * W)
        d = torch.einsum("rij,rj->ri", T[b, :3, :3], d_cam[p] / norm[p, None])
        o = T[b, :3, 3]
        t_near, t_far = ray_aabb(o, d, box_lo, box_hi)
        if z0 is not None:
            t_near = torch.maximum(t_near, z0.reshape(-1)[i] * norm[p])
        c, a, t = march_windows(model.field, model.occ, o, d, t_near, t_far, model.step * step_mult)
        rgb[i], alpha[i], depth[i] = c, a, torch.where(a > 1e-4, t / norm[p], torch.zeros_like(t))
    rgb = unpremultiply(rgb, alpha)
    return rgb.view(B, H, W, 3), alpha.view(B, H, W), depth.view(B, H, W)
