"""The object NeRF's plane + far background: finite ray gradients everywhere (pose refinement backpropagates
through it), and the plane's texture still pulls the rays."""

import torch

from nerfaug.nerf.background import PlaneBackground


def _bg() -> PlaneBackground:
    bg = PlaneBackground(torch.tensor([-0.2, -0.2]), torch.tensor([0.2, 0.2]), resolution=8, far_size=(4, 8))
    with torch.no_grad():  # a textured plane and far field, so that every lookup has a slope
        bg.texture.copy_(torch.linspace(-2, 2, 3 * 8 * 8).reshape(1, 3, 8, 8))
        bg.far.copy_(torch.linspace(-1, 1, 3 * 4 * 8).reshape(1, 3, 4, 8))
    return bg


def test_ray_gradients_finite_at_the_far_spheres_poles():
    # straight down the object's axis (hits the plane; its far lookup is at the bottom pole), straight up (the
    # far field's top pole), and an oblique ray
    o = torch.tensor([[0.0, 0.0, 0.3], [0.0, 0.0, 0.3], [0.05, 0.02, 0.3]], requires_grad=True)
    d = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.3, 0.1, -0.9]])
    d = (d / d.norm(dim=-1, keepdim=True)).requires_grad_(True)
    _bg()(o, d).sum().backward()
    assert torch.isfinite(o.grad).all() and torch.isfinite(d.grad).all()


def test_plane_texture_still_pulls_the_ray():
    o = torch.tensor([[0.05, 0.02, 0.3]], requires_grad=True)
    d = torch.tensor([[0.3, 0.1, -0.9]])
    d = (d / d.norm(dim=-1, keepdim=True)).requires_grad_(True)
    _bg()(o, d).sum().backward()
    assert o.grad[0, :2].abs().sum() > 0 and d.grad.abs().sum() > 0
