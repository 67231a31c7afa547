"""Occupancy grid for empty-space skipping: a boolean voxel grid over the field box.

Built from a visual hull when masks exist, refreshed from the field's density while training (Instant-NGP's
decaying max), and used at render time both to skip samples and to splat a first-hit depth per pixel.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class OccupancyGrid(nn.Module):
    """occ [X, Y, Z] bool over [box_min, box_max] (object frame, metres); cells are cubes of side `cell`."""

    def __init__(self, box_min, cell: float, dims) -> None:
        super().__init__()
        dims = tuple(int(n) for n in dims)
        if cell <= 0 or len(dims) != 3 or min(dims) < 1:
            raise ValueError(f"OccupancyGrid: need cell > 0 and 3 positive dims, got cell={cell}, dims={dims}")
        box_min = torch.as_tensor(box_min, dtype=torch.float32)
        self.register_buffer("box_min", box_min.clone())
        self.register_buffer("box_max", box_min + torch.tensor(dims, dtype=torch.float32) * cell)
        self.register_buffer("occ", torch.ones(dims, dtype=torch.bool))
        self.register_buffer("ema", torch.zeros(dims))
        self.register_buffer("prior", torch.ones(dims, dtype=torch.bool))
        self.cell = float(cell)

    @staticmethod
    def covering(box_min: torch.Tensor, box_max: torch.Tensor, resolution: int = 64) -> "OccupancyGrid":
        """A grid of cubic cells, `resolution` along the box's longest side, covering [box_min, box_max]."""
        box_min = torch.as_tensor(box_min, dtype=torch.float32)
        ext = torch.as_tensor(box_max, dtype=torch.float32) - box_min
        if not bool((ext > 0).all()):
            raise ValueError(f"OccupancyGrid: empty box {box_min.tolist()} .. {(box_min + ext).tolist()}")
        cell = float(ext.max()) / resolution
        dims = torch.clamp(torch.ceil(ext / cell - 1e-6), min=1).long().tolist()
        return OccupancyGrid(box_min, cell, dims)

    @property
    def dims(self) -> tuple[int, int, int]:
        return tuple(self.occ.shape)  # type: ignore[return-value]

    def shift(self, offset: torch.Tensor) -> None:
        with torch.no_grad():
            self.box_min += offset.to(self.box_min)
            self.box_max += offset.to(self.box_max)

    def cell_centres(self) -> torch.Tensor:
        """[X, Y, Z, 3] centres in the object frame."""
        axes = [self.box_min[i] + (torch.arange(n, device=self.occ.device) + 0.5) * self.cell
                for i, n in enumerate(self.dims)]
        return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1)

    def _padded_linear(self, x: torch.Tensor) -> torch.Tensor:
        """Flat indices [...] of points x [..., 3] into the grid padded by one cell on every side (`_padded`): a
        point outside the grid clamps to the padding, so no separate inside test is needed."""
        X, Y, Z = self.dims
        hi = torch.tensor([X + 1, Y + 1, Z + 1], dtype=x.dtype, device=x.device)
        g = torch.minimum(((x - self.box_min) * (1.0 / self.cell) + 1.0).clamp_(min=0.0), hi).floor_()
        return ((g[..., 0] * (Y + 2) + g[..., 1]) * (Z + 2) + g[..., 2]).long()  # exact in float32 below 2^24 cells

    def _padded(self, values: torch.Tensor) -> torch.Tensor:
        """values [X, Y, Z] in a zero (False) border of one cell, flat. Made per call (a quarter-million cells
        copied in well under a millisecond): the grid changes in place while training."""
        X, Y, Z = self.dims
        out = torch.zeros((X + 2, Y + 2, Z + 2), dtype=values.dtype, device=values.device)
        out[1:-1, 1:-1, 1:-1] = values
        return out.view(-1)

    def query(self, x: torch.Tensor) -> torch.Tensor:
        """x [..., 3] -> occupied [...] (False outside the grid)."""
        return self._padded(self.occ)[self._padded_linear(x)]

    def lookup(self, values: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """A per-cell grid `values` [X, Y, Z] read at points x [..., 3] (nearest cell) -> [...] (0 outside)."""
        return self._padded(values)[self._padded_linear(x)]

    def set_prior(self, prior: torch.Tensor) -> None:
        """Cells outside `prior` (e.g. a visual hull) stay empty for good."""
        self.prior.copy_(prior)
        self.occ &= prior

    @torch.no_grad()
    def update(self, sigma_fn, threshold: float, decay: float = 0.9, generator: torch.Generator | None = None,
               chunk: int = 1 << 17) -> float:
        """Refresh from density: ema = max(decay * ema, sigma(jittered centre)); occ = ema > threshold & prior.
        `sigma_fn(x [N, 3]) -> sigma [N]`. Returns the occupied fraction."""
        centres = self.cell_centres().reshape(-1, 3)
        jitter = (torch.rand(centres.shape, generator=generator, device="cpu").to(centres) - 0.5) * self.cell
        pts = centres + jitter
        sig = torch.cat([sigma_fn(pts[i:i + chunk]) for i in range(0, pts.shape[0], chunk)]).reshape(self.dims)
        self.ema.copy_(torch.maximum(self.ema * decay, sig))
        # Dilate by one cell so that surfaces between cell centres are never cut.
        occ = F.max_pool3d((self.ema > threshold).float()[None, None], 3, stride=1, padding=1)[0, 0] > 0
        self.occ.copy_(occ & self.prior)
        return float(self.occ.float().mean())

    @torch.no_grad()
    def finalize(self, sigma_fn, threshold: float, samples: int = 4, generator: torch.Generator | None = None) -> float:
        """For rendering: occ = max density over `samples` jittered points per cell > threshold (no dilation), so
        marching starts at the surface rather than a cell or two before it. Returns the occupied fraction."""
        self.ema.zero_()
        for _ in range(samples):
            self.update(sigma_fn, threshold, decay=1.0, generator=generator)
        self.occ.copy_((self.ema > threshold) & self.prior)
        return float(self.occ.float().mean())

    def surface_centres(self) -> torch.Tensor:
        """Centres [V, 3] of occupied cells with an empty (or out-of-grid) 6-neighbour: every first hit is one."""
        o = self.occ.float()[None, None]
        padded = F.pad(o, (1, 1, 1, 1, 1, 1), value=0.0)
        # Erosion with a 6-neighbourhood: min over the centre and its 6 neighbours.
        nb = [padded[..., 1:-1, 1:-1, 1:-1]]
        for d in range(3):
            for s in (0, 2):
                sl = [slice(1, -1)] * 3
                sl[d] = slice(s, s + self.dims[d])
                nb.append(padded[(..., *sl)])
        interior = torch.stack(nb).amin(dim=0)[0, 0] > 0
        surf = self.occ & ~interior
        return self.cell_centres()[surf]

    def occupied_bbox(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Tight [min, max] of occupied cells (object frame), or None when nothing is occupied."""
        idx = torch.nonzero(self.occ)
        if idx.shape[0] == 0:
            return None
        lo = self.box_min + idx.amin(0).float() * self.cell
        hi = self.box_min + (idx.amax(0).float() + 1) * self.cell
        return lo, hi

    @torch.no_grad()
    def solid_bbox(self, sigma_fn, sub: int = 2, chunk: int = 1 << 17) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Tight bounds of the solid part: points (on a grid `sub` times finer, inside occupied cells) whose
        density makes one fine cell at least half opaque. None when there is none."""
        c = self.cell_centres()[self.occ]
        if c.shape[0] == 0:
            return None
        h = self.cell / sub
        offs = (torch.stack(torch.meshgrid(*[torch.arange(sub)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) * h
        pts = (c[:, None, :] - 0.5 * self.cell + offs.to(c)[None]).reshape(-1, 3)
        sig = torch.cat([sigma_fn(pts[i:i + chunk]) for i in range(0, pts.shape[0], chunk)])
        solid = pts[sig * h > 0.6931]
        if solid.shape[0] == 0:
            return None
        return solid.amin(0) - 0.5 * h, solid.amax(0) + 0.5 * h

