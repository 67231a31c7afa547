"""Metrics: SSIM against hand values, PSNR, IoU; SE(3) exponential in torch against numpy's."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nerfaug.geometry.se3 import se3_exp
from nerfaug.nerf.metrics import mask_iou, psnr, rgba_psnr, ssim
from nerfaug.nerf.poses import se3_exp_torch


def test_ssim_of_constant_images_is_the_luminance_term():
    a, b = torch.full((16, 16, 3), 0.2), torch.full((16, 16, 3), 0.6)
    c1 = 0.01 ** 2
    assert float(ssim(a, b)) == pytest.approx((2 * 0.2 * 0.6 + c1) / (0.2 ** 2 + 0.6 ** 2 + c1), rel=1e-6)


def test_ssim_identity_and_noise():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(32, 32, 3, generator=g)
    assert float(ssim(x, x)) == pytest.approx(1.0, abs=1e-6)
    noisy = (x + 0.1 * torch.randn(32, 32, 3, generator=g)).clamp(0, 1)
    assert 0.3 < float(ssim(x, noisy)) < 0.95
    with pytest.raises(ValueError, match="ssim"):
        ssim(x[:8, :8], x[:8, :8])


def test_psnr_and_rgba_psnr():
    a = torch.zeros(4, 4, 3)
    assert float(psnr(a, a + 0.1)) == pytest.approx(20.0, rel=1e-5)
    alpha = torch.zeros(4, 4)
    # Colour under zero alpha does not count in premultiplied RGBA.
    assert float(rgba_psnr(torch.rand(4, 4, 3), alpha, torch.rand(4, 4, 3), alpha)) > 100


def test_mask_iou():
    a = torch.zeros(4, 4)
    b = torch.zeros(4, 4)
    a[:2] = 1
    b[1:3] = 1
    assert float(mask_iou(a, b)) == pytest.approx(1 / 3)
    assert float(mask_iou(torch.zeros(2, 2), torch.zeros(2, 2))) == 1.0


def test_se3_exp_torch_matches_numpy_and_has_finite_gradients_at_zero():
    rng = np.random.default_rng(0)
    xi = np.concatenate([rng.normal(0, 0.1, (5, 3)), rng.normal(0, 0.5, (5, 3))], 1)
    xi[0] = 0.0
    xi[1, 3:] = 1e-5
    np.testing.assert_allclose(se3_exp_torch(torch.as_tensor(xi)).numpy(), se3_exp(xi), atol=1e-12)
    x = torch.zeros(2, 6, dtype=torch.float64, requires_grad=True)
    se3_exp_torch(x).sum().backward()
    assert torch.isfinite(x.grad).all()
    assert torch.autograd.gradcheck(se3_exp_torch, (torch.randn(3, 6, dtype=torch.float64, requires_grad=True),))


def test_remove_global_motion_cancels_a_common_rigid_motion_and_keeps_the_rest():
    from nerfaug.nerf.commands import look_at_T
    from nerfaug.nerf.poses import remove_global_motion

    rng = np.random.default_rng(1)
    eyes = rng.normal(0, 1, (12, 3))
    eyes = 0.4 * eyes / np.linalg.norm(eyes, axis=1, keepdims=True)
    T = torch.as_tensor(np.stack([look_at_T(e, np.zeros(3)) for e in eyes]))  # T_obj_cam
    v, w = torch.tensor([0.004, -0.002, 0.003], dtype=torch.float64), torch.tensor([0.01, 0.0, -0.02],
                                                                                    dtype=torch.float64)
    # The same object-frame motion seen by each camera: centre shift v + w x c, rotation w.
    R, c = T[:, :3, :3], T[:, :3, 3]
    dc = v + torch.cross(w.expand_as(c), c, dim=-1)
    xi_global = torch.cat([(R.transpose(1, 2) @ dc[..., None])[..., 0],
                           (R.transpose(1, 2) @ w.expand_as(c)[..., None])[..., 0]], -1)
    local = torch.as_tensor(rng.normal(0, 1e-3, (12, 6)))
    local = remove_global_motion(local, T, 0.4)  # a gauge-free part stays as it is
    np.testing.assert_allclose(remove_global_motion(local, T, 0.4).numpy(), local.numpy(), atol=1e-12)
    out = remove_global_motion(local + xi_global, T, 0.4)
    np.testing.assert_allclose(out.numpy(), local.numpy(), atol=1e-9)
    assert float(xi_global.abs().max()) > 1e-3
