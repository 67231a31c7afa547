"""`train_object`: fit an `ObjectModel` to a capture (posed images + the object's ROI)."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from nerfaug.geometry.se3 import inv_T, make_T
from nerfaug.nerf import prepare
from nerfaug.nerf.background import PlaneBackground
from nerfaug.nerf.field import FieldSpec, TriPlaneField
from nerfaug.nerf.model import ObjectModel
from nerfaug.nerf.occupancy import OccupancyGrid
from nerfaug.nerf.poses import PoseCorrections, remove_global_motion
from nerfaug.nerf.raymarch import march_dense
from nerfaug.nerf.render import distortion_loss, ray_aabb, volume_render
from nerfaug.nerf.train_state import load_state, save_state


@dataclass
class ObjectTrainConfig:
    """Training of an object NeRF. Stops at `steps` or after `seconds` of training, whichever comes first."""

    steps: int = 2000
    """Maximum optimisation steps (the schedule is laid over min(steps, seconds))."""
    seconds: float = 60.0
    """Wall-clock budget for optimisation in seconds (0 = none: step-bounded runs are exactly repeatable)."""
    lr: float = 0.02
    """Adam learning rate of the tri-plane features and the MLP (decays 10x over the run)."""
    batch_rays: int = 4096
    """Rays per step at most."""
    batch_points: int = 98304
    """Field samples per step aimed at; fewer rays are drawn while the occupancy grid is still loose."""
    resolution: int = 0
    """Resample frames whose longer side exceeds this many pixels (0 = keep the capture's size)."""
    plane_resolutions: tuple[int, ...] = (32, 64, 128, 256)
    """Tri-plane sizes, coarse to fine (the planes span the ROI's longest side)."""
    plane_channels: int = 4
    """Feature channels per plane and level."""
    hidden: int = 32
    """Width of the MLP's hidden layer."""
    sh_degree: int = 0
    """0: view-independent colour; 1: first-order spherical harmonics."""
    occupancy_resolution: int = 64
    """Cells of the occupancy grid along the ROI's longest side."""
    march_steps: int = 128
    """Samples across the ROI's longest side (sets the marching step)."""
    seed: int = 0
    """Seed of the initialisation and of the ray sampling."""
    device: str = "cpu"
    """Torch device ('cpu', 'cuda', 'cuda:1', ...)."""
    use_masks: bool = True
    """Use the capture's object masks when it has them (alpha loss + visual hull)."""
    mask_weight: float = 0.1
    """Weight of the alpha-vs-mask loss."""
    masks_from_depth: bool = True
    """An RGB-D capture without masks gets them from its depth (points in the ROI box above the support plane;
    `prepare.masks_from_depth`): what separates a white plate from a white table is its height, not its colour."""
    depth_mask_height_m: float = 0.002
    """Height above the support plane (metres) from which a depth point counts as the object."""
    distortion: float = 0.0
    """Weight of the distortion loss (sharp surfaces: fewer samples per ray when rendering)."""
    distortion_late: float = 0.0
    """Distortion weight from `distortion_from` on (1e-3 measured -1.4 dB on orange_juice, no clear fps gain)."""
    distortion_from: float = 0.75
    """Fraction of the run after which `distortion_late` is on."""
    sparsity: float = 0.01
    """Weight of an L1 penalty on the object's alpha: what the background can explain stays background."""
    bg_lr_mult: float = 5.0
    """Learning-rate multiplier of the background (table texture + far sphere)."""
    pose_refine: bool = True
    """Learn a per-frame SE(3) correction of every training camera."""
    pose_lr: float = 1e-3
    """Adam learning rate of the pose corrections (metres, radians)."""
    pose_from: float = 0.2
    """Fraction of the run after which the cameras move (the field gets some shape first)."""
    coarse_to_fine: float = 0.0
    """Fraction of the run over which finer tri-plane levels fade in (0 = all on from the start)."""
    support_margin: float = 0.001
    """Density below support_z + this (metres) is cut: the table never becomes part of the object."""
    holdout_every: int = 8
    """Frames i with i % holdout_every == 0 are held out for evaluation (0 = train on all)."""
    save_every: int = 500
    """Write a resumable training state into out_dir every this many steps."""
    progress: bool = True
    """Show a progress bar with the training PSNR."""

    def __post_init__(self) -> None:
        def need(ok: bool, msg: str) -> None:
            if not ok:
                raise ValueError(f"ObjectTrainConfig: {msg}")

        need(self.steps >= 1, f"steps must be >= 1, got {self.steps}")
        need(self.seconds >= 0, f"seconds must be >= 0 (0 = no time limit), got {self.seconds}")
        need(self.lr > 0 and self.pose_lr > 0, f"lr and pose_lr must be > 0, got {self.lr}, {self.pose_lr}")
        need(self.batch_rays >= 64, f"batch_rays must be >= 64, got {self.batch_rays}")
        need(self.batch_points >= self.batch_rays, f"batch_points ({self.batch_points}) must be >= batch_rays")
        need(self.resolution >= 0, f"resolution must be >= 0 (0 = native), got {self.resolution}")
        need(self.occupancy_resolution >= 8, f"occupancy_resolution must be >= 8, got {self.occupancy_resolution}")
        need(self.march_steps >= 16, f"march_steps must be >= 16, got {self.march_steps}")
        need(self.holdout_every >= 0 and self.holdout_every != 1,
             f"holdout_every must be 0 (none) or >= 2, got {self.holdout_every}")
        need(0 <= self.coarse_to_fine < 1, f"coarse_to_fine must be in [0, 1), got {self.coarse_to_fine}")
        need(0 <= self.pose_from < 1 and 0 <= self.distortion_from <= 1 and self.distortion_late >= 0,
             "pose_from must be in [0, 1), distortion_from in [0, 1], distortion_late >= 0")
        need(self.mask_weight >= 0 and self.support_margin >= 0, "mask_weight and support_margin must be >= 0")
        need(0 <= self.depth_mask_height_m <= 0.05, f"depth_mask_height_m must be in [0, 0.05] m, got "
             f"{self.depth_mask_height_m}")
        need(self.save_every >= 1, f"save_every must be >= 1, got {self.save_every}")
        self.plane_resolutions = tuple(int(r) for r in self.plane_resolutions)
        FieldSpec(self.plane_resolutions, self.plane_channels, self.hidden, self.sh_degree)  # validates
        try:
            torch.device(self.device)
        except RuntimeError:
            raise ValueError(f"ObjectTrainConfig: device {self.device!r} is not a torch device (e.g. 'cpu', 'cuda:0')")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["plane_resolutions"] = list(self.plane_resolutions)
        return d


def split_frames(n: int, holdout_every: int) -> tuple[np.ndarray, np.ndarray]:
    idx = np.arange(n)
    if holdout_every == 0 or n < 2:
        return idx, idx[:0]
    held = idx % holdout_every == 0
    return idx[~held], idx[held]


class _Trainer:
    """All the state of one run; `step()` is one optimisation step."""

    def __init__(self, capture, cfg: ObjectTrainConfig) -> None:
        self.cfg, dev = cfg, torch.device(cfg.device)
        self.train_idx, self.test_idx = split_frames(len(capture.images), cfg.holdout_every)
        self.T_world_obj = prepare.training_frame(capture.roi)
        self.frame_given = capture.roi.T_world_obj is not None  # then the canonical frame is the user's, as is
        T_obj_cam = inv_T(self.T_world_obj) @ np.asarray(capture.T_world_cam, float)
        self.T_obj_cam_all = T_obj_cam
        box_lo, box_hi = prepare.field_box(capture.roi, self.T_world_obj, cfg.support_margin)
        self.use_masks = cfg.use_masks and capture.masks is not None
        pad = 0.02 * float((box_hi - box_lo).max()) + 0.005
        self.rays = prepare.build_rays(capture, self.train_idx, T_obj_cam[self.train_idx], box_lo, box_hi, pad)
        if self.rays.box.numel() == 0:
            raise ValueError("train_object: no training pixel sees the ROI; check the ROI and that the poses are in "
                             "the ROI's world frame")
        outside = torch.ones(self.rays.frame.numel(), dtype=torch.bool)
        outside[self.rays.box] = False
        self.bg_only = torch.nonzero(outside).squeeze(-1)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            spec = FieldSpec(cfg.plane_resolutions, cfg.plane_channels, cfg.hidden, cfg.sh_degree)
            self.field = TriPlaneField(spec, box_lo, box_hi)
        self.occ = OccupancyGrid.covering(box_lo, box_hi, cfg.occupancy_resolution)
        if self.use_masks:
            self.occ.set_prior(prepare.visual_hull(self.occ.cell_centres(), capture, self.train_idx,
                                                   T_obj_cam[self.train_idx]))
        self.T_train = torch.as_tensor(T_obj_cam[self.train_idx])
        lo, hi = prepare.plane_extent(self.rays, self.T_train, box_lo, box_hi)
        self.bg = PlaneBackground(lo, hi)
        ob, db = self.batch_rays(self.bg_only, False)
        self.bg.init_from(ob, db, self.rays.rgb[self.bg_only], iters=1)
        self.poses = PoseCorrections(len(self.train_idx))
        for m in (self.field, self.occ, self.bg, self.poses):
            m.to(dev)
        self.T_train = self.T_train.to(dev)
        self.rays = prepare.TrainRays(*(None if t is None else t.to(dev) for t in dataclasses.astuple(self.rays)))
        self.bg_only = self.bg_only.to(dev)
        self.step_len = float((box_hi - box_lo).max()) / cfg.march_steps
        self.gauge_scale = float(self.T_train[:, :3, 3].norm(dim=-1).mean())
        self.opt = torch.optim.Adam([{"params": list(self.field.parameters()), "lr": cfg.lr},
                                     {"params": list(self.bg.parameters()), "lr": cfg.lr * cfg.bg_lr_mult}], betas=(0.9, 0.99), eps=1e-15)
        self.pose_opt = torch.optim.Adam(self.poses.parameters(), lr=cfg.pose_lr) if cfg.pose_refine else None
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.step_i, self.elapsed, self.n_rays, self.psnr_ema = 0, 0.0, min(cfg.batch_rays, 1024), 0.0
        self.occ_threshold = 0.01 / self.occ.cell

    def progress(self) -> float:
        p = self.step_i / self.cfg.steps
        return max(p, self.elapsed / self.cfg.seconds) if self.cfg.seconds > 0 else p

    def batch_rays(self, idx: torch.Tensor, refine: bool):
        f = self.rays.frame[idx]
        T = self.poses(self.T_train[f], f) if refine else self.T_train[f].double()
        d = (T[:, :3, :3] @ self.rays.d_cam[idx].double()[..., None])[..., 0].float()
        return T[:, :3, 3].float(), d

    def step(self) -> dict:
        cfg, dev = self.cfg, torch.device(self.cfg.device)
        prog = self.progress()
        lr = cfg.lr * 0.1 ** min(prog, 1.0)
        self.opt.param_groups[0]["lr"] = lr
        self.opt.param_groups[1]["lr"] = lr * cfg.bg_lr_mult
        self.field.set_progress(prog, cfg.coarse_to_fine)
        idx = self.rays.box[torch.randint(self.rays.box.numel(), (self.n_rays,), generator=self.gen).to(dev)]
        refine = self.pose_opt is not None
        o, d = self.batch_rays(idx, refine)
        t_near, t_far = ray_aabb(o, d, self.field.box_min, self.field.box_max)
        bb = self.occ.occupied_bbox()
        if bb is not None:
            t0, t1 = ray_aabb(o, d, *bb)
            t_near, t_far = torch.maximum(t_near, t0), torch.minimum(t_far, t1)
        span = float((t_far - t_near).detach().clamp_min(0).max()) if t_far.numel() else 0.0
        n_max = max(1, int(math.ceil(span / self.step_len)))
        sig, col, deltas, ts, n_eval = march_dense(self.field, self.occ, o, d, t_near, t_far, self.step_len, n_max,
                                                   self.gen)
        w, rgb, alpha, _ = volume_render(sig, col, deltas, ts)
        pred = rgb + (1 - alpha)[:, None] * self.bg(o, d)
        mse = torch.mean((pred - self.rays.rgb[idx]) ** 2)
        loss = mse
        if self.bg_only.numel() > 0:  # pixels that never cross the ROI: the background alone explains them
            jdx = self.bg_only[torch.randint(self.bg_only.numel(), (cfg.batch_rays,), generator=self.gen).to(dev)]
            ob, db = self.batch_rays(jdx, False)
            loss = loss + torch.mean((self.bg(ob, db) - self.rays.rgb[jdx]) ** 2)
        w_dist = cfg.distortion + (cfg.distortion_late if prog >= cfg.distortion_from else 0.0)
        if w_dist > 0:  # in units of marching steps
            loss = loss + w_dist * distortion_loss(w, ts / self.step_len, deltas / self.step_len).mean()
        if cfg.sparsity > 0:
            loss = loss + cfg.sparsity * alpha.mean()
        if self.use_masks and cfg.mask_weight > 0:
            m = self.rays.mask[idx]
            ok = m >= 0
            loss = loss + cfg.mask_weight * torch.sum(((alpha - m) ** 2) * ok) / ok.sum().clamp_min(1)
        self.opt.zero_grad(set_to_none=True)
        if refine:
            self.pose_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        if refine and prog >= cfg.pose_from:  # let the field settle before the cameras move
            self.pose_opt.step()
            with torch.no_grad():  # fix the gauge: no common drift of all cameras
                self.poses.xi.copy_(remove_global_motion(self.poses.xi, self.T_train, self.gauge_scale))
        per_ray = max(n_eval / self.n_rays, 1.0)
        self.n_rays = int(min(cfg.batch_rays, max(256, cfg.batch_points / per_ray)))
        if self.step_i % 16 == 15 and self.step_i >= 31:
            self.occ.update(lambda x: self.field(x)[0], self.occ_threshold, decay=0.5, generator=self.gen)
        self.step_i += 1
        psnr = float(-10 * torch.log10(mse.detach().clamp_min(1e-10)))
        self.psnr_ema = psnr if self.step_i == 1 else 0.9 * self.psnr_ema + 0.1 * psnr
        return {"loss": float(loss.detach()), "psnr": psnr, "rays": len(idx), "points": n_eval}

    def finish(self, provenance: dict) -> ObjectModel:
        """Final occupancy, the canonical frame (the ROI's object frame, else the centre of the occupied
        footprint on the support plane)."""
        sigma = lambda x: self.field(x)[0]  # noqa: E731
        gen = torch.Generator().manual_seed(self.cfg.seed + 1)  # the training stream stays untouched (resume)
        bb = self.occ.solid_bbox(sigma) or self.occ.occupied_bbox() or (self.field.box_min, self.field.box_max)
        lo, hi = (torch.maximum(bb[0], self.field.box_min).cpu(), torch.minimum(bb[1], self.field.box_max).cpu())
        cx, cy = (0.0, 0.0) if self.frame_given else [float(v) for v in (0.5 * (lo + hi))[:2]]
        field = TriPlaneField(self.field.spec, self.field.box_min.cpu(), self.field.box_max.cpu())
        field.load_state_dict(self.field.state_dict())
        occ = OccupancyGrid(self.occ.box_min.cpu(), self.occ.cell, self.occ.dims)
        occ.load_state_dict(self.occ.state_dict())
        occ.to(self.field.box_min.device).finalize(sigma, self.occ_threshold, generator=gen)
        offset = torch.tensor([-cx, -cy, 0.0])
        field.shift(offset)
        occ.shift(offset)
        T_world_obj = self.T_world_obj @ make_T(np.eye(3), [cx, cy, 0.0])
        model = ObjectModel(field, occ, self.step_len, T_world_obj, provenance)
        model.set_bbox(lo + offset, hi + offset)
        return model.to(self.cfg.device).eval()


def train_object(capture, cfg: ObjectTrainConfig, out_dir: Path | None = None, resume: bool = True, *,
                 callback: Callable[[int, float, "ObjectModel"], None] | None = None,
                 callback_every_s: float = 0.0, source: str | None = None) -> ObjectModel:
    """Fit an object model to `capture` (a `nerfaug.data.capture.Capture` with its `roi`).

    out_dir: where the model (model.safetensors + config.json) and a resumable `train_state/` are written; with
    resume=True a matching state there is continued. callback(step, train_seconds, model) runs every
    `callback_every_s` seconds of training, off the clock (the benchmark's PSNR-vs-time curve). source: the
    capture's path, recorded in the model's provenance.
    """
    prepare.check_capture(capture)
    depth_masks = cfg.masks_from_depth and capture.masks is None and capture.depths is not None
    if depth_masks:
        capture = dataclasses.replace(capture, masks=prepare.masks_from_depth(capture, cfg.depth_mask_height_m))
    capture = prepare.resize_capture(capture, cfg.resolution)
    tr = _Trainer(capture, cfg)
    chash = prepare.capture_hash(capture)
    state_dir = Path(out_dir) / "train_state" if out_dir is not None else None
    if resume and state_dir is not None and (state_dir / "state.json").is_file():
        load_state(tr, state_dir, chash)
    provenance = {"capture": {"path": source or "", "content_hash": chash,
                              "num_frames": int(len(capture.images)), "train_frames": tr.train_idx.tolist(),
                              "holdout_frames": tr.test_idx.tolist(), "used_masks": tr.use_masks,
                              "masks_from_depth": bool(depth_masks)},
                  "train_config": cfg.to_dict()}
    name = (capture.extra_meta or {}).get("object")  # the capture's own label (ours write it), else none
    if isinstance(name, str) and name:
        provenance["object_name"] = name
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = [TextColumn("object nerf"), BarColumn(), TextColumn("step {task.completed}/{task.total}"),
               TextColumn("psnr {task.fields[psnr]:.2f} dB"), TimeElapsedColumn()]
    next_cb = callback_every_s
    with Progress(*columns, disable=not cfg.progress, transient=False) as bar:
        task = bar.add_task("train", total=cfg.steps, completed=tr.step_i, psnr=tr.psnr_ema)
        while tr.step_i < cfg.steps and (cfg.seconds <= 0 or tr.elapsed < cfg.seconds):
            t0 = time.perf_counter()
            tr.step()
            tr.elapsed += time.perf_counter() - t0
            bar.update(task, completed=tr.step_i, psnr=tr.psnr_ema)
            if state_dir is not None and tr.step_i % cfg.save_every == 0:
                save_state(tr, state_dir, chash)
            if callback is not None and callback_every_s > 0 and tr.elapsed >= next_cb:
                callback(tr.step_i, tr.elapsed, tr.finish(provenance))
                next_cb += callback_every_s
    provenance["train"] = {"steps": tr.step_i, "seconds": round(tr.elapsed, 3),
                           "pose_corrections": pose_summary(tr)}
    model = tr.finish(provenance)
    if state_dir is not None:
        save_state(tr, state_dir, chash)
        model.save(out_dir)
    return model


def pose_summary(tr: _Trainer) -> dict:
    xi = tr.poses.xi.detach().cpu()
    if tr.pose_opt is None:
        return {"enabled": False}
    return {"enabled": True, "mean_translation_m": float(xi[:, :3].norm(dim=1).mean()),
            "mean_rotation_deg": math.degrees(float(xi[:, 3:].norm(dim=1).mean())),
            "xi_camera_frame": [[round(float(v), 7) for v in row] for row in xi]}


def refined_T_world_cam(tr: _Trainer) -> np.ndarray:
    """The training cameras after refinement, in the capture world [F_train, 4, 4]."""
    with torch.no_grad():
        T = tr.poses(tr.T_train, torch.arange(len(tr.train_idx), device=tr.T_train.device)).cpu().numpy()
    return tr.T_world_obj @ T

