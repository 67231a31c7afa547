"""The novel object's cast shadow on the support plane: a solid box's shadow against hand-derived extents (a
slanted sun, a lamp overhead), a thin box's opacity against Beer-Lambert, the density grid against the field, the
gripper's shadow not darkened twice, and the shadow seen by a camera."""

from __future__ import annotations

import math
import types

import numpy as np
import torch

from nerfaug.augment import object_shadow as OS
from nerfaug.geometry.camera import Intrinsics
from nerfaug.nerf.occupancy import OccupancyGrid

A, H = 0.01, 0.04  # the box: 2 x 2 cm footprint centred at the origin, 4 cm tall, standing on z = 0


def _box_occ() -> OccupancyGrid:
    return OccupancyGrid(torch.tensor([-A, -A, 0.0]), 0.001, (20, 20, 40))  # every cell occupied


def _box_model(sigma_per_m: float = 1e4):
    occ = _box_occ()
    field = lambda x: (torch.full((x.shape[0],), sigma_per_m), None)  # noqa: E731  (density, colour)
    return types.SimpleNamespace(occ=occ, field=field)


def _opacity(xs, light, directional, sigma_per_m=1e4):
    P = torch.tensor([[x, 0.0, 0.0] for x in xs], dtype=torch.float64)
    m = _box_model(sigma_per_m)
    return OS.opacity_towards(P, torch.tensor(light, dtype=torch.float64), directional, m.occ,
                              OS.density_grid(m)).tolist()


def _blocked(xs, light, directional):
    return [a > 0.99 for a in _opacity(xs, light, directional)]


def test_a_slanted_sun_throws_the_box_s_height_along_its_direction():
    # light travelling along (1, 0, -1): the top edge x = A lands at x = A + H on the plane
    xs = [A + H - 0.003, A + H + 0.003, A + 0.5 * H, -A - 0.003]
    assert _blocked(xs, (1.0, 0.0, -1.0), True) == [True, False, True, False]


def test_a_lamp_overhead_widens_the_shadow_by_similar_triangles():
    z = 0.5  # point light at (0, 0, z): the top edge x = A at height H lands at A z / (z - H) on the plane
    edge = A * z / (z - H)
    assert _blocked([edge - 0.0015, edge + 0.0015, 0.5 * A], (0.0, 0.0, z), False) == [True, False, True]


def test_a_thin_medium_lets_light_through_as_beer_lambert_says():
    # straight down through the box's 4 cm less the first cell (P's own base): 1 - exp(-sigma * 0.039 m)
    a = _opacity([0.0], (0.0, 0.0, -1.0), True, sigma_per_m=20.0)[0]
    assert math.isclose(a, 1 - math.exp(-20.0 * (H - 0.001)), rel_tol=1e-3)


def test_the_density_grid_is_the_field_in_occupied_cells_and_nothing_elsewhere():
    m = _box_model(50.0)
    m.occ.occ[:, :, 20:] = False
    g, box = OS.density_grid(m)
    assert torch.all(g[:, :, :20] == 50.0) and torch.all(g[:, :, 20:] == 0.0)
    assert torch.allclose(box[1], torch.tensor([A, A, 0.02]))  # the dense cells' box: the lower half
    assert OS.density_grid(m)[0] is g  # cached on the model


def test_nothing_is_blocked_when_the_model_is_empty():
    m = _box_model()
    m.occ.occ.zero_()
    P = torch.zeros(3, 3, dtype=torch.float64)
    L = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    assert not OS.opacity_towards(P, L, False, m.occ, OS.density_grid(m)).any()


def _top_down(n=128, f=256.0, height=0.5):
    """A camera straight down over the origin (OpenCV: +z forward = world -z) and its K^-1."""
    intr = Intrinsics(width=n, height=n, fx=f, fy=f, cx=n / 2, cy=n / 2)
    R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.0, 0.0, height]
    return intr, torch.tensor(T[None]), torch.tensor(np.linalg.inv(intr.K))


def test_a_camera_sees_the_shadow_where_the_plane_is_shaded_and_the_gripper_s_shadow_is_not_doubled():
    intr, T_wc, K_inv = _top_down()
    sun = ((1.0, 0.0, -1.0), True)
    sh = OS.cast_on_plane(_box_model(), torch.eye(4, dtype=torch.float64)[None], K_inv, T_wc, 128, 128, 0.0, sun)[0]
    # plane x at pixel column u: (u + 0.5 - 64) / 256 * 0.5 m (2 mm); the shadow spans x in [-A, A + H], |y| <= A
    u = lambda x: int(round(x / 0.5 * 256 + 64 - 0.5))  # noqa: E731
    v = 64
    assert sh[v, u(0.5 * (A + H))] == 1.0 and sh[v, u(A + H + 0.01)] == 0.0 and sh[v, u(-A - 0.01)] == 0.0
    assert sh[u(2 * A + 0.01), u(0.02)] == 0.0  # beyond the box's width in y (image rows run along -y)
    # a gripper box already blocking the light above the whole scene: no second shadow
    grip = (torch.tensor([[[0.0, 0.0, 0.2]]]), torch.eye(3)[None, None], torch.tensor([[0.3, 0.3, 0.01]]))
    none = OS.cast_on_plane(_box_model(), torch.eye(4, dtype=torch.float64)[None], K_inv, T_wc, 128, 128, 0.0, sun, grip)
    assert float(none.max()) == 0.0
    # the box moved 12 coarse pixels (4.7 cm) along x: so is its shadow, and its area is the same
    T_wo = torch.eye(4, dtype=torch.float64)
    T_wo[0, 3] = 24 * 0.5 / 256
    moved = OS.cast_on_plane(_box_model(), T_wo[None], K_inv, T_wc, 128, 128, 0.0, sun)[0]
    assert moved[v, u(0.047 + 0.5 * (A + H))] == 1.0 and sh[v, u(0.03)] == 1.0 and moved[v, u(0.03)] == 0.0
    assert math.isclose(float(moved.sum()), float(sh.sum()), rel_tol=1e-3)
    # traced at every pixel, the area is the rectangle's: (A + H + A) x 2A over (2 mm)^2 pixels
    full = OS.cast_on_plane(_box_model(), torch.eye(4, dtype=torch.float64)[None], K_inv, T_wc, 128, 128, 0.0, sun,
                            stride=1)[0]
    assert math.isclose(float(full.sum()), (2 * A + H) * 2 * A / (0.5 / 256) ** 2, rel_tol=0.05)


def test_frames_at_a_repeated_pose_get_the_shadow_each_gets_alone_and_their_own_gripper_s_shadow():
    intr, T_wc, K_inv = _top_down()
    sun = ((1.0, 0.0, -1.0), True)
    T_wo = torch.eye(4, dtype=torch.float64).repeat(4, 1, 1)
    T_wo[2, 0, 3] = 0.03  # the third frame moved; the others share one pose
    T_wcs = T_wc.to(torch.float64).expand(4, 4, 4) if T_wc.dim() == 3 else T_wc.to(torch.float64)[None].expand(4, 4, 4)
    # a gripper box above the whole scene in the second frame only (far away in the others)
    centre = torch.tensor([[[0.0, 0.0, 0.2]], [[0.0, 0.0, 0.2]], [[5.0, 5.0, 5.0]], [[5.0, 5.0, 5.0]]])
    centre[0, 0] = torch.tensor([5.0, 5.0, 5.0])
    grip = (centre, torch.eye(3).expand(4, 1, 3, 3), torch.tensor([[0.3, 0.3, 0.01]]))
    batch = OS.cast_on_plane(_box_model(), T_wo, K_inv, T_wcs, 128, 128, 0.0, sun, grip)
    for b in range(4):
        alone = OS.cast_on_plane(_box_model(), T_wo[b:b + 1], K_inv, T_wcs[b:b + 1], 128, 128, 0.0, sun,
                                 tuple(x[b:b + 1] if i < 2 else x for i, x in enumerate(grip)))
        assert torch.equal(batch[b], alone[0])
    assert float(batch[1].max()) == 0.0 and float(batch[0].sum()) > 100 and torch.equal(batch[0], batch[3])
    assert not torch.equal(batch[0], batch[2])
