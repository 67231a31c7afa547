"""The pure rendering core: hand-derived weights, gradcheck, shapes; marching and splatting against references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nerfaug.geometry.camera import Intrinsics, rays_cam
from nerfaug.nerf.field import FieldSpec, TriPlaneField
from nerfaug.nerf.occupancy import OccupancyGrid
from nerfaug.nerf.raymarch import march_dense, march_windows, splat_first_hit
from nerfaug.nerf.render import ray_aabb, volume_render


def test_two_samples_hand_derived():
    # tau = sigma * delta = (0.5, 0.5): w1 = 1 - e^-0.5, w2 = e^-0.5 (1 - e^-0.5), alpha = 1 - e^-1.
    sig = torch.tensor([[1.0, 2.0]], dtype=torch.float64)
    delta = torch.tensor([[0.5, 0.25]], dtype=torch.float64)
    rgb = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]], dtype=torch.float64)
    ts = torch.tensor([[1.0, 3.0]], dtype=torch.float64)
    w, c, a, d = volume_render(sig, rgb, delta, ts)
    e = math.exp(-0.5)
    w_ref = [1 - e, e * (1 - e)]
    np.testing.assert_allclose(w[0].numpy(), w_ref, rtol=1e-12)
    np.testing.assert_allclose(a.numpy(), [1 - math.exp(-1.0)], rtol=1e-12)
    np.testing.assert_allclose(c[0].numpy(), [w_ref[0], w_ref[1], 0.0], rtol=1e-12)
    np.testing.assert_allclose(d.numpy(), [(w_ref[0] * 1 + w_ref[1] * 3) / (1 - math.exp(-1))], rtol=1e-12)


def test_opaque_first_sample_hides_the_rest_and_empty_ray_is_zero():
    sig = torch.tensor([[1e6, 5.0], [0.0, 0.0]], dtype=torch.float64)
    rgb = torch.rand(2, 2, 3, dtype=torch.float64)
    w, c, a, d = volume_render(sig, rgb, torch.full_like(sig, 0.1), torch.tensor([[1.0, 2.0], [1.0, 2.0]]).double())
    np.testing.assert_allclose(w[0].numpy(), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(c[0].numpy(), rgb[0, 0].numpy(), atol=1e-12)
    assert float(a[1]) == 0.0 and float(d[1]) == 0.0 and float(c[1].abs().sum()) == 0.0


def test_volume_render_gradcheck_float64():
    g = torch.Generator().manual_seed(0)
    sig = (torch.rand(3, 5, generator=g, dtype=torch.float64) * 3).requires_grad_()
    rgb = torch.rand(3, 5, 3, generator=g, dtype=torch.float64).requires_grad_()
    delta = (torch.rand(3, 5, generator=g, dtype=torch.float64) * 0.5 + 0.1).requires_grad_()
    ts = torch.cumsum(delta.detach(), -1).requires_grad_()
    assert torch.autograd.gradcheck(lambda *x: volume_render(*x), (sig, rgb, delta, ts), eps=1e-6, atol=1e-7)


@pytest.mark.parametrize("shapes", [((4, 3), (4, 3, 3), (4, 2)), ((4, 3), (4, 3), (4, 3)), ((4, 3), (4, 2, 3), (4, 3))])
def test_volume_render_rejects_bad_shapes(shapes):
    s, c, d = (torch.zeros(x) for x in shapes)
    with pytest.raises(ValueError, match="volume_render"):
        volume_render(s, c, d)


def test_ray_aabb_hand_values():
    o = torch.tensor([[-2.0, 0.0, 0.0], [-2.0, 5.0, 0.0], [0.0, 0.0, 0.0]])
    d = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    tn, tf = ray_aabb(o, d, -torch.ones(3), torch.ones(3))
    np.testing.assert_allclose(tn.numpy(), [1.0, tn[1], 0.0])
    np.testing.assert_allclose(tf[[0, 2]].numpy(), [3.0, 1.0])
    assert float(tf[1]) <= float(tn[1])  # a miss


def _random_scene(seed: int = 0):
    torch.manual_seed(seed)
    lo, hi = torch.tensor([-0.05, -0.05, 0.0]), torch.tensor([0.05, 0.05, 0.1])
    field = TriPlaneField(FieldSpec((8, 16), 4, 16), lo, hi)
    with torch.no_grad():
        field.mlp[-1].bias[0] = 1.0  # fairly dense
        for p in field.planes:
            p.mul_(20)
    occ = OccupancyGrid.covering(lo, hi, 16)
    ball = (occ.cell_centres() - torch.tensor([0.0, 0.0, 0.05])).norm(dim=-1) < 0.035
    occ.set_prior(ball)
    return field, occ


def _camera_rays(T_obj_cam: np.ndarray, intr: Intrinsics):
    d_cam = torch.as_tensor(rays_cam(intr), dtype=torch.float32).reshape(-1, 3)
    T = torch.as_tensor(T_obj_cam, dtype=torch.float32)
    d = (d_cam / d_cam.norm(dim=-1, keepdim=True)) @ T[:3, :3].T
    return T[:3, 3].expand_as(d), d, d_cam


def _look(eye):
    from nerfaug.nerf.commands import look_at_T

    return look_at_T(np.asarray(eye, float), np.array([0.0, 0.0, 0.05]))


def test_windowed_marching_with_early_termination_matches_full_quadrature():
    field, occ = _random_scene()
    intr = Intrinsics(24, 20, 30.0, 30.0, 12.0, 10.0)
    o, d, _ = _camera_rays(_look([0.25, 0.1, 0.15]), intr)
    tn, tf = ray_aabb(o, d, field.box_min, field.box_max)
    step = 0.002
    n = int(math.ceil(float((tf - tn).clamp_min(0).max()) / step)) + 1
    with torch.no_grad():
        s, c, de, ts, _ = march_dense(field, occ, o, d, tn, tf, step, n, generator=None)
        _, rgb_ref, a_ref, _ = volume_render(s, c, de, ts)
    rgb, a, _ = march_windows(field, occ, o, d, tn, tf, step, window=4, t_min=1e-5)
    assert float(a_ref.max()) > 0.9 and float(a_ref.min()) < 0.01  # the test sees both object and empty space
    np.testing.assert_allclose(a.numpy(), a_ref.numpy(), atol=2e-4)
    np.testing.assert_allclose(rgb.numpy(), rgb_ref.numpy(), atol=2e-4)


def test_splatted_first_hit_is_a_lower_bound_and_covers_every_hit():
    _, occ = _random_scene()
    intr = Intrinsics(32, 24, 40.0, 40.0, 16.0, 12.0, (0.05, -0.01, 0.0, 0.0))
    T = _look([0.2, -0.15, 0.2])
    z0 = splat_first_hit(occ.surface_centres(), 0.5 * math.sqrt(3) * occ.cell, intr,
                         torch.as_tensor(np.linalg.inv(T), dtype=torch.float32)[None])[0].reshape(-1)
    o, d, d_cam = _camera_rays(T, intr)
    t = torch.linspace(0.0, 0.5, 4000)
    hit = occ.query(o[:, None] + t[None, :, None] * d[:, None])  # brute force along each ray
    first = torch.where(hit.any(1), t[hit.float().argmax(1)], torch.full((o.shape[0],), math.inf))
    z_first = first / d_cam.norm(dim=-1)  # distance -> z-depth
    assert bool(hit.any(1).sum() > 20)
    assert bool((z0[hit.any(1)] <= z_first[hit.any(1)] + 1e-4).all())


@pytest.mark.parametrize("k", [1, 2, 3, 7, 16, 31])
def test_the_window_min_is_max_pool_s_min(k):
    from nerfaug.nerf.raymarch import _window_min

    z = torch.rand(2, 40, 37, generator=torch.Generator().manual_seed(k))
    z[z > 0.3] = math.inf  # the splat's empty pixels
    want = -torch.nn.functional.max_pool2d(-z[:, None], k, stride=1)[:, 0]  # the slow reference: k^2 a pixel
    got = _window_min(_window_min(z, k, 1), k, 2)
    assert got.shape == (2, 41 - k, 38 - k)
    assert torch.equal(got, want)


def test_distortion_loss_matches_the_double_sum():
    from nerfaug.nerf.render import distortion_loss

    g = torch.Generator().manual_seed(1)
    w = torch.rand(4, 7, generator=g, dtype=torch.float64)
    de = torch.rand(4, 7, generator=g, dtype=torch.float64) + 0.1
    ts = torch.cumsum(de, -1)
    ref = (w[:, :, None] * w[:, None, :] * (ts[:, :, None] - ts[:, None, :]).abs()).sum((1, 2)) + (w ** 2 * de).sum(-1) / 3
    np.testing.assert_allclose(distortion_loss(w, ts, de).numpy(), ref.numpy(), rtol=1e-12)


def test_fast_hidden_layer_matches_the_feature_concatenation_reference():
    field, _ = _random_scene()
    field.level_weights.copy_(torch.tensor([1.0, 0.3]))
    x = torch.rand(500, 3) * 0.1 - torch.tensor([0.05, 0.05, 0.0])
    xn = field.normalise(x).requires_grad_(True)
    ref = field.hidden_reference(xn)
    fast = field._hidden(xn).T
    np.testing.assert_allclose(fast.detach().numpy(), ref.detach().numpy(), atol=1e-5)
    g_ref, = torch.autograd.grad(ref.square().sum(), field.planes[1])
    g_fast, = torch.autograd.grad(fast.square().sum(), field.planes[1])
    np.testing.assert_allclose(g_fast.numpy(), g_ref.numpy(), atol=1e-4)
    assert float(g_ref.abs().max()) > 0


def test_a_per_cell_grid_is_read_at_the_cell_a_point_falls_in_and_zero_outside():
    from nerfaug.nerf.occupancy import OccupancyGrid

    occ = OccupancyGrid(torch.tensor([0.0, 0.0, 0.0]), 0.5, (2, 3, 4))
    values = torch.arange(24, dtype=torch.float32).reshape(2, 3, 4)
    x = torch.tensor([[0.1, 0.1, 0.1], [0.7, 1.2, 1.9], [0.9, 1.4, 1.99], [-0.1, 0.2, 0.2], [0.2, 0.2, 2.1]])
    assert occ.lookup(values, x).tolist() == [0.0, values[1, 2, 3].item(), values[1, 2, 3].item(), 0.0, 0.0]


def test_occupancy_query_matches_a_per_point_reference_inside_outside_and_on_the_faces():
    from nerfaug.nerf.occupancy import OccupancyGrid

    g = torch.Generator().manual_seed(3)
    occ = OccupancyGrid(torch.tensor([-0.1, 0.0, 0.2]), 0.05, (3, 4, 5))
    occ.occ.copy_(torch.rand(3, 4, 5, generator=g) > 0.5)
    lo, hi = occ.box_min - 0.05, occ.box_max + 0.05  # the grid's box and a margin around it
    x = lo + torch.rand(2000, 3, generator=g) * (hi - lo)
    faces = torch.stack([occ.box_min, occ.box_max, occ.box_max - 1e-6, occ.box_min - 1e-6])
    x = torch.cat([x, faces])
    cells = torch.floor((x - occ.box_min) / occ.cell).long()
    ref = []
    for c in cells.tolist():
        inside = all(0 <= c[k] < occ.dims[k] for k in range(3))
        ref.append(bool(occ.occ[c[0], c[1], c[2]]) if inside else False)
    assert occ.query(x).tolist() == ref
    assert 100 < sum(ref) < 1000 and ref[-4:] == [bool(occ.occ[0, 0, 0]), False, bool(occ.occ[2, 3, 4]), False]
