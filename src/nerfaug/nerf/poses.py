"""Per-frame camera corrections: T_obj_cam_refined = T_obj_cam @ exp(xi), xi = (rho [m], phi [rad]) in the
camera frame. Differentiable float64 SE(3) exponential (Taylor expansions near zero keep gradients finite)."""

from __future__ import annotations

import torch
from torch import nn


def _skew(v: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(v[..., 0])
    return torch.stack([z, -v[..., 2], v[..., 1], v[..., 2], z, -v[..., 0], -v[..., 1], v[..., 0], z],
                       dim=-1).reshape(v.shape[:-1] + (3, 3))


def se3_exp_torch(xi: torch.Tensor) -> torch.Tensor:
    """xi [..., 6] (rho, phi) -> T [..., 4, 4]; matches nerfaug.geometry.se3.se3_exp."""
    rho, phi = xi[..., :3], xi[..., 3:]
    th2 = (phi * phi).sum(-1)[..., None, None]
    small = th2 < 1e-6
    th2s = torch.where(small, torch.ones_like(th2), th2)
    th = th2s.sqrt()
    a = torch.where(small, 1 - th2 / 6, torch.sin(th) / th)
    b = torch.where(small, 0.5 - th2 / 24, (1 - torch.cos(th)) / th2s)
    c = torch.where(small, 1.0 / 6 - th2 / 120, (th - torch.sin(th)) / (th2s * th))
    K = _skew(phi)
    K2 = K @ K
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device).expand(K.shape)
    R = eye + a * K + b * K2
    V = eye + b * K + c * K2
    t = (V @ rho[..., None])[..., 0]
    T = torch.zeros(xi.shape[:-1] + (4, 4), dtype=xi.dtype, device=xi.device)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


class PoseCorrections(nn.Module):
    """xi [F, 6], zero-initialised; `forward(T_obj_cam [F or R, 4, 4], idx [R])` -> corrected poses (float64)."""

    def __init__(self, n_frames: int) -> None:
        super().__init__()
        self.xi = nn.Parameter(torch.zeros(n_frames, 6, dtype=torch.float64))

    def forward(self, T_obj_cam: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        return T_obj_cam.double() @ se3_exp_torch(self.xi[idx])


@torch.no_grad()
def remove_global_motion(xi: torch.Tensor, T_obj_cam: torch.Tensor, scale: float) -> torch.Tensor:
    """The gauge of pose refinement: moving every camera by one rigid motion of the object frame (and the field
    with it) changes no image. To first order, fit that motion (v, w) to the corrections -- camera-centre shifts
    R_i rho_i ~ v + w x c_i and rotations R_i phi_i ~ w (weighted by `scale`, metres) -- and return xi minus it.
    xi [F, 6] (camera frame), T_obj_cam [F, 4, 4]; float64 least squares."""
    R, c = T_obj_cam[:, :3, :3].double(), T_obj_cam[:, :3, 3].double()
    xi = xi.double()
    dc = (R @ xi[:, :3, None])[..., 0]
    dr = (R @ xi[:, 3:, None])[..., 0]
    n = xi.shape[0]
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device).expand(n, 3, 3)
    A = torch.cat([torch.cat([eye, -_skew(c)], -1), torch.cat([torch.zeros_like(eye), scale * eye], -1)], 1)
    b = torch.cat([dc, scale * dr], -1)  # [F, 6]
    u = torch.linalg.lstsq(A.reshape(-1, 6), b.reshape(-1, 1)).solution[:, 0]
    v, w = u[:3], u[3:]
    dc = dc - v - torch.cross(w.expand_as(c), c, dim=-1)
    dr = dr - w
    Rt = R.transpose(1, 2)
    return torch.cat([(Rt @ dc[..., None])[..., 0], (Rt @ dr[..., None])[..., 0]], -1)
