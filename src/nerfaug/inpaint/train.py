"""Training the background NeRF on demo frames with the object and gripper pixels left out.

`RaySet` holds frames as uint8 (memory: 30 demos x 100 frames x 128^2 x 3 is 150 MB) and samples random valid
pixels by rejection (most pixels are valid); rays are built on the fly from each frame's `T_world_cam`.
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import Callable

import numpy as np
import torch

from nerfaug.geometry.camera import Intrinsics, rays_cam
from nerfaug.inpaint.background import BackgroundModel, render_rays
from nerfaug.nerf.field import FieldSpec


@dataclasses.dataclass(frozen=True)
class BackgroundOptions:
    """Background NeRF training (a subset of EraseConfig)."""

    iters: int = 1500
    """Optimiser steps."""
    rays_per_batch: int = 2048
    """Rays per step."""
    samples_per_ray: int = 32
    """Stratified samples per ray inside the box (before occupancy skipping)."""
    lr: float = 0.02
    """Adam learning rate of the planes and far field (the MLP uses a tenth)."""
    resolutions: tuple[int, ...] = (64, 128, 256)
    """Tri-plane resolutions (multi-resolution levels)."""
    occ_res: int = 64
    """Occupancy grid cells per side (empty-space skipping)."""
    occ_warmup: int = 100
    """Steps before the first occupancy update (the grid starts all occupied)."""
    occ_every: int = 100
    """Steps between occupancy updates."""
    explore: float = 0.05
    """Fraction of skipped (empty-cell) samples still evaluated in training, so missed density can grow back."""
    opacity_weight: float = 0.003
    """L1 penalty on the opacity above the support plane: the volume holds only what many views agree on."""
    trim_fraction: float = 0.1
    """The worst-fitting fraction of each batch's rays is left out of the loss (robust to transients such as the
    robot's moving shadow, which no static scene explains)."""
    near_m: float = 0.02
    """Rays start this far from the camera (skips the fingers of a wrist camera)."""
    seed: int = 0
    """Random seed of initialisation and ray sampling."""

    def __post_init__(self) -> None:
        if self.iters < 1 or self.rays_per_batch < 1 or self.samples_per_ray < 2:
            raise ValueError("BackgroundOptions: iters >= 1, rays_per_batch >= 1, samples_per_ray >= 2 are required")
        if not 0 <= self.trim_fraction < 1 or self.opacity_weight < 0:
            raise ValueError("BackgroundOptions: trim_fraction in [0, 1) and opacity_weight >= 0 are required")
        if not self.lr > 0 or self.occ_res < 4 or self.occ_every < 1 or self.near_m < 0:
            raise ValueError("BackgroundOptions: lr > 0, occ_res >= 4, occ_every >= 1, near_m >= 0 are required")


def unit_rays_cam(intr: Intrinsics) -> np.ndarray:
    d = rays_cam(intr)
    return (d / np.linalg.norm(d, axis=-1, keepdims=True)).astype(np.float32)


@dataclasses.dataclass
class RayGroup:
    """Frames of one camera: dirs_cam [H, W, 3] unit, frames uint8 [N, H, W, 3], valid bool [N, H, W],
    T_world_cam float32 [N, 4, 4]."""

    dirs_cam: torch.Tensor
    frames: torch.Tensor
    valid: torch.Tensor
    T_world_cam: torch.Tensor


class RaySet:
    """Random valid training rays over several cameras' frames."""

    def __init__(self, groups: list[RayGroup]) -> None:
        self.groups = [g for g in groups if len(g.frames) and bool(g.valid.any())]
        if not self.groups:
            raise ValueError("background NeRF: no valid training pixels (every pixel is object or gripper?)")
        counts = np.array([float(g.valid.sum()) for g in self.groups])
        self.p = counts / counts.sum()

    def sample(self, n: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """-> origins [n, 3], unit dirs [n, 3] (world), rgb [n, 3] float32 in [0, 1]."""
        counts = np.random.default_rng(int(torch.randint(0, 2**31, (1,), generator=gen))).multinomial(n, self.p)
        os_, ds, cs = [], [], []
        for g, k in zip(self.groups, counts):
            if k == 0:
                continue
            N, H, W = g.valid.shape
            got = 0
            while got < k:
                m = int(1.3 * (k - got)) + 8
                f = torch.randint(0, N, (m,), generator=gen)
                v = torch.randint(0, H, (m,), generator=gen)
                u = torch.randint(0, W, (m,), generator=gen)
                ok = g.valid[f, v, u]
                f, v, u = f[ok][: k - got], v[ok][: k - got], u[ok][: k - got]
                T = g.T_world_cam[f]
                ds.append(torch.einsum("nij,nj->ni", T[:, :3, :3], g.dirs_cam[v, u]))
                os_.append(T[:, :3, 3])
                cs.append(g.frames[f, v, u].float() / 255.0)
                got += len(f)
        return torch.cat(os_), torch.cat(ds), torch.cat(cs)


def train_background(
    rays: RaySet, box_min: np.ndarray, box_max: np.ndarray, opts: BackgroundOptions, device: str = "cpu",
    progress: Callable[[int, float], None] | None = None,
    at_step: tuple[int, Callable[[BackgroundModel], None]] | None = None,
) -> BackgroundModel:
    """Fit the background field to the rays' colours (MSE). progress(step, loss) is called every 50 steps;
    at_step (s, f): f(model) before step s (it may change the rays' frames in place)."""
    threads = torch.get_num_threads()
    if at_step is not None:  # the hook runs on the caller's threads, not on training's one
        s, f = at_step
        at_step = (s, lambda model: _with_threads(threads, f, model))
    with flush_denormals():
        return _train(rays, box_min, box_max, opts, device, progress, at_step)


def _with_threads(n: int, f, *args):
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        return f(*args)
    finally:
        torch.set_num_threads(old)


@contextlib.contextmanager
def flush_denormals(single_thread: bool = True):
    """Treat denormal floats as zero while inside (CPU), on one intra-op thread.

    The empty space of the field carries densities and gradients around 1e-40, and arithmetic on such numbers
    is ~100x slower on x86. `torch.set_flush_denormal` sets the flag of the calling thread only, not of
    torch's worker threads, so the work is kept on this thread: measured on the 2-core machine, a training
    step of 2048 rays took 2.1 s on 2 threads and 0.04 s on 1 thread with denormals flushed."""
    threads = torch.get_num_threads()
    torch.set_flush_denormal(True)
    if single_thread:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)
        torch.set_num_threads(threads)


def _train(rays, box_min, box_max, opts, device, progress, at_step) -> BackgroundModel:
    torch.manual_seed(opts.seed)
    gen = torch.Generator().manual_seed(opts.seed)
    spec = FieldSpec(resolutions=tuple(opts.resolutions), channels=4, hidden=32)
    model = BackgroundModel(torch.tensor(box_min, dtype=torch.float32), torch.tensor(box_max, dtype=torch.float32),
                            spec, occ_res=opts.occ_res).to(device)
    grids = list(model.field.planes.parameters()) + [model.env]
    optim = torch.optim.Adam([{"params": grids, "lr": opts.lr},
                              {"params": model.field.mlp.parameters(), "lr": opts.lr * 0.1}], eps=1e-12)
    sched = torch.optim.lr_scheduler.LambdaLR(optim, lambda s: 0.1 ** min(1.0, s / opts.iters))
    model.train()
    for step in range(opts.iters):
        if at_step is not None and step == at_step[0]:
            with torch.no_grad():
                at_step[1](model)
        model.field.set_progress(step / opts.iters, 0.3)
        if step >= opts.occ_warmup and (step - opts.occ_warmup) % opts.occ_every == 0:
            model.update_occupancy()
        o, d, c = rays.sample(opts.rays_per_batch, gen)
        rgb, _, opacity = render_rays(model, o.to(device), d.to(device), opts.samples_per_ray, stratified=True,
                                      near=opts.near_m, skip=step >= opts.occ_warmup, explore=opts.explore,
                                      with_opacity=True)
        err = ((rgb - c.to(device)) ** 2).mean(-1)
        if opts.trim_fraction > 0:
            keep = max(1, int(len(err) * (1 - opts.trim_fraction)))
            err = torch.topk(err, keep, largest=False, sorted=False).values
        loss = err.mean() + opts.opacity_weight * opacity.mean()
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        sched.step()
        if progress is not None and (step % 50 == 0 or step == opts.iters - 1):
            progress(step, loss.item())
    model.field.set_progress(1.0, 0.3)
    model.update_occupancy()
    return model.eval()
