"""Pure functions of volume rendering: tensors in, tensors out; the field is passed in, never owned.

Samples along a ray are dense `[..., N]` (unused samples carry sigma = 0). Quadrature (Max 1995, as in NeRF):
    alpha_i = 1 - exp(-sigma_i * delta_i),   T_i = prod_{j<i} (1 - alpha_j) = exp(-sum_{j<i} sigma_j delta_j),
    w_i = T_i * alpha_i,  rgb = sum_i w_i c_i (premultiplied),  alpha = sum_i w_i = 1 - T_N.
"""

from __future__ import annotations

import torch

_EPS = 1e-10


def volume_render(
    sigmas: torch.Tensor, rgbs: torch.Tensor, deltas: torch.Tensor, ts: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Composite samples front to back.

    sigmas [..., N] (>= 0, per unit length), rgbs [..., N, 3], deltas [..., N] (segment lengths), ts [..., N]
    (sample depths, any unit; None -> depth is zeros). Returns
    weights [..., N], rgb [..., 3] (premultiplied: sum w c), alpha [..., ] (sum w = 1 - transmittance),
    depth [...] (expected depth of the hit, sum w t / alpha; 0 where alpha is 0).
    """
    if sigmas.shape != deltas.shape:
        raise ValueError(f"volume_render: sigmas {tuple(sigmas.shape)} and deltas {tuple(deltas.shape)} must match")
    if rgbs.shape != sigmas.shape + (3,):
        raise ValueError(f"volume_render: rgbs must be sigmas.shape + (3,) = {tuple(sigmas.shape) + (3,)}, "
                         f"got {tuple(rgbs.shape)}")
    tau = sigmas * deltas
    # Exclusive cumulative optical depth: T_i = exp(-sum_{j<i} tau_j), exact (no product of (1 - alpha)).
    excl = torch.cumsum(tau, dim=-1) - tau
    trans = torch.exp(-excl)
    weights = trans * (1.0 - torch.exp(-tau))
    alpha = weights.sum(dim=-1)
    rgb = (weights[..., None] * rgbs).sum(dim=-2)
    if ts is None:
        depth = torch.zeros_like(alpha)
    else:
        depth = (weights * ts).sum(dim=-1) / alpha.clamp_min(_EPS)
    return weights, rgb, alpha, depth


def distortion_loss(weights: torch.Tensor, ts: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
    """mip-NeRF 360's distortion loss per ray [...] for depth-sorted samples, in O(N):
    sum_ij w_i w_j |t_i - t_j| + 1/3 sum_i w_i^2 delta_i. Small when each ray's weight sits in one short interval,
    i.e. when surfaces are sharp (fewer samples to march at render time)."""
    w_before = torch.cumsum(weights, dim=-1) - weights
    wt_before = torch.cumsum(weights * ts, dim=-1) - weights * ts
    pair = 2 * (weights * (ts * w_before - wt_before)).sum(dim=-1)
    return pair + (weights ** 2 * deltas).sum(dim=-1) / 3


def transmittance_after(sigmas: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
    """Transmittance left after all N samples [...] = exp(-sum sigma delta)."""
    return torch.exp(-(sigmas * deltas).sum(dim=-1))


def ray_aabb(
    origins: torch.Tensor, dirs: torch.Tensor, box_min: torch.Tensor, box_max: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Slab test. origins, dirs [..., 3]; box [3]. Returns t_near, t_far [...] with t_near >= 0 (a camera inside
    the box starts at 0); a miss has t_far <= t_near. t is in units of |dirs|."""
    inv = 1.0 / torch.where(dirs.abs() < 1e-12, torch.full_like(dirs, 1e-12), dirs)
    t0 = (box_min - origins) * inv
    t1 = (box_max - origins) * inv
    t_near = torch.minimum(t0, t1).amax(dim=-1).clamp_min(0.0)
    t_far = torch.maximum(t0, t1).amin(dim=-1)
    return t_near, t_far


def composite_over(rgb_premult: torch.Tensor, alpha: torch.Tensor, background: torch.Tensor) -> torch.Tensor:
    """Premultiplied colour [..., 3] over a background [..., 3] (or [3]) with coverage alpha [...]."""
    return rgb_premult + (1.0 - alpha)[..., None] * background


def unpremultiply(rgb_premult: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Straight colour c with rgb_premult = c * alpha (0 where alpha is 0), so eq. 4 reads I = c*M + bg*(1-M)."""
    return (rgb_premult / alpha.clamp_min(1e-6)[..., None]).clamp(0.0, 1.0)
