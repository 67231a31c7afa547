"""The gripper's cast shadow: the segment-box test against hand-derived cases and a brute-force march, the shading
of a plane under a box, and the darkness measured on a table whose shadow is drawn analytically."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nerfaug.augment import gripper_shadow as GS
from nerfaug.geometry.camera import Intrinsics, rays_cam


def _box(centre, half, yaw=0.0):
    c, s = math.cos(yaw), math.sin(yaw)
    R = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    return (torch.tensor([centre], dtype=torch.float64), R[None], torch.tensor([half], dtype=torch.float64))


def _blocked(points, light, box, directional=False):
    P = torch.tensor(points, dtype=torch.float64)
    return GS.segment_blocked(P, torch.tensor(light, dtype=torch.float64), directional, *box).tolist()


def test_a_box_between_point_and_light_blocks_it_and_nothing_else_does():
    box = _box((0.0, 0.0, 1.0), (0.1, 0.1, 0.1))
    # under the box | beside it (the segment to the light at x = 0.5 (1 - z / 2) passes x = 0.25 > 0.1 at z = 1)
    # | above the box (between it and the light) | on the box's top face (its own surface does not count)
    assert _blocked([(0, 0, 0), (0.5, 0, 0), (0, 0, 1.5), (0, 0, 1.1)], (0, 0, 2), box) == [True, False, False, False]
    assert _blocked([(0, 0, 0)], (0, 0, 0.5), box) == [False]  # the light below the box: the segment ends first
    # a directional light travelling straight down: only what lies under the box's footprint
    assert _blocked([(0, 0, 0), (0.2, 0, 0), (0.09, -0.09, -3)], (0, 0, -1), box, directional=True) == [True, False, True]


def test_a_turned_box_shades_along_its_own_axes():
    box = _box((0.0, 0.0, 1.0), (0.1, 0.01, 0.1), yaw=math.pi / 4)  # long axis along (1, 1) / sqrt 2
    assert _blocked([(0.05, 0.05, 0), (0.05, -0.05, 0)], (0, 0, 10), box, directional=False) == [True, False]


def test_the_slab_test_agrees_with_marching_the_segment():
    rng = np.random.default_rng(0)
    N, G = 400, 3
    centre = torch.tensor(rng.uniform(-0.2, 0.2, (G, 3)) + [0, 0, 0.6])
    R = torch.stack([torch.linalg.qr(torch.tensor(rng.normal(size=(3, 3))))[0] for _ in range(G)])
    half = torch.tensor(rng.uniform(0.02, 0.12, (G, 3)))
    P = torch.tensor(rng.uniform(-0.4, 0.4, (N, 3)) * [1, 1, 0.3])
    light = torch.tensor([0.3, -0.2, 2.0], dtype=torch.float64)
    got = GS.segment_blocked(P, light, False, centre, R, half)
    s = torch.linspace(1e-3, 1.0, 4000, dtype=torch.float64)
    x = P[:, None, :] + s[None, :, None] * (light - P)[:, None, :]  # [N, S, 3]
    local = torch.einsum("gji,nsgj->nsgi", R, x[:, :, None, :] - centre[None, None])
    want = (local.abs() <= half).all(-1).any(-1).any(-1)
    assert got.sum() > 20 and (~got).sum() > 20
    assert (got == want).float().mean() > 0.99  # the march misses grazing hits thinner than its step


def test_a_plane_under_a_box_is_shaded_exactly_below_it():
    intr = Intrinsics(64, 64, 100.0, 100.0, 32.0, 32.0)
    T_world_cam = torch.eye(4, dtype=torch.float32)[None]  # looking down +z: the plane z = 1 is the "table"
    T_world_cam[0, 1, 1] = T_world_cam[0, 2, 2] = -1.0  # camera at the origin looking down -z
    T_world_cam[0, 2, 3] = 1.0
    depth = torch.full((1, 64, 64), 1.0)
    alpha = torch.ones(1, 64, 64)
    alpha[0, :, :4] = 0.0  # not drawn: left alone
    c, R, h = _box((0.0, 0.0, 0.5), (0.1, 0.1, 0.05))
    box = (c[None].float(), R[None].float(), h.float())  # frame 0's boxes
    rays = torch.as_tensor(rays_cam(intr).reshape(-1, 3), dtype=torch.float32)
    f = GS.shade(depth, alpha, T_world_cam, rays, ((0.0, 0.0, 5.0), False), box, 0.4)[0]
    P = GS.surface_points(rays, depth.reshape(1, -1), T_world_cam).view(64, 64, 3)
    assert torch.allclose(P[..., 2], torch.zeros(64, 64), atol=1e-6)  # the plane z = 0 in the world
    # the shadow of a 0.1 m half-wide box 0.45 m up, light at 5 m: |x|, |y| < 0.1 * 5 / 4.45 on the plane
    edge = 0.1 * 5 / 4.45
    inside = (P[..., 0].abs() < edge - 0.01) & (P[..., 1].abs() < edge - 0.01)
    outside = (P[..., 0].abs() > edge + 0.01) | (P[..., 1].abs() > edge + 0.01)
    assert inside.sum() > 100 and outside.sum() > 100
    assert (f[inside] == 0.4).all() and (f[outside] == 1.0).all()
    assert (f[:, :4] == 1.0).all()


def test_the_floor_under_a_box_is_shadowed_pixel_by_pixel():
    """Camera 1 m above the plane z = 0 looking down (fx 80, cx 31.5 after the +0.5 pixel centre: x = (u - 31.5) / 80);
    box |x|, |y| < 0.1, z in [0.4, 0.6]; light at z = 2: a floor point x is hidden where the segment to the light,
    at x (1 - z / 2), is inside the box, widest at its top z = 0.6: |x| < 0.1 / 0.7 = 0.143, i.e. columns 21..42
    (|x| = 0.131 at both ends; 20 and 43 sit at 0.144)."""
    intr = Intrinsics(64, 64, 80.0, 80.0, 32.0, 32.0)
    T_world_cam = np.eye(4)
    T_world_cam[1, 1] = T_world_cam[2, 2] = -1.0
    T_world_cam[2, 3] = 1.0
    c, R, h = _box((0.0, 0.0, 0.5), (0.1, 0.1, 0.1))
    box = (c[None].numpy(), R[None].numpy(), h.numpy())
    where = np.ones((1, 64, 64), bool)
    where[0, :, :4] = False  # not asked: never shadowed
    got = GS.floor_shadowed(np.linalg.inv(intr.K), T_world_cam[None], 64, 64, 0.0, ((0.0, 0.0, 2.0), False), box, where)
    want = np.zeros((64, 64), bool)
    want[21:43, 21:43] = True
    np.testing.assert_array_equal(got[0], want)
    up = T_world_cam.copy()
    up[:3, :3] = np.diag([1.0, 1.0, 1.0])  # looking up: no ray meets the floor
    assert not GS.floor_shadowed(np.linalg.inv(intr.K), up[None], 64, 64, 0.0, ((0.0, 0.0, 2.0), False), box, where).any()
    # a directional light travelling straight down shades the box's footprint: |x| < 0.1, columns 24..39
    down = GS.floor_shadowed(np.linalg.inv(intr.K), T_world_cam[None], 64, 64, 0.0, ((0.0, 0.0, -1.0), True), box, where)
    foot = np.zeros((64, 64), bool)
    foot[24:40, 24:40] = True
    np.testing.assert_array_equal(down[0], foot)
    # a block 20 cm tall on the floor's +x half (columns 32..: x > 0) hides the plane from those rays: left out;
    # density within 1 cm of the floor (the table's own) hides nothing
    block = lambda x: (x[..., 0] > 0) & (x[..., 2] < 0.2)
    want[:, 32:] = False
    for occupied, expect in ((block, want), (lambda x: x[..., 2] < 0.005, got[0])):
        got2 = GS.floor_shadowed(np.linalg.inv(intr.K), T_world_cam[None], 64, 64, 0.0, ((0.0, 0.0, 2.0), False), box,
                                 where, occupied)
        np.testing.assert_array_equal(got2[0], expect)


def test_the_darkness_is_read_off_a_table_shadow():
    intr = Intrinsics(96, 96, 70.0, 70.0, 48.0, 48.0)
    T_world_cam = np.eye(4)
    T_world_cam[1, 1] = T_world_cam[2, 2] = -1.0
    T_world_cam[2, 3] = 0.5  # 0.5 m above the table z = 0, looking down
    K_inv = np.linalg.inv(intr.K)
    light = ((0.0, 0.0, 10.0), False)
    c, R, h = _box((0.0, 0.0, 0.2), (0.08, 0.08, 0.01))
    box = (c[None].numpy(), R[None].numpy(), h.numpy())
    # the frame: 200 grey, 100 in the box's shadow (|x|, |y| < 0.08 * 10 / 9.79 on the table)
    from nerfaug.augment.composite import plane_hits

    pts, _ = plane_hits(torch.tensor(K_inv), torch.tensor(T_world_cam)[None], 96, 96, 0.0)
    edge = 0.08 * 10 / 9.79
    shadow = ((pts[0, ..., 0].abs() < edge) & (pts[0, ..., 1].abs() < edge)).numpy()
    frame = np.where(shadow[..., None], 100, 200).astype(np.uint8).repeat(3, -1)[None]
    none = np.zeros((1, 96, 96), bool)
    sh, li = GS.table_samples(frame, none, T_world_cam[None], K_inv, np.zeros((1, 2)), 0.0, light, box, stride=1)
    assert GS.darkness(sh, li) == pytest.approx(101 / 201, abs=0.01)
    sh, li = GS.table_samples(frame, ~none, T_world_cam[None], K_inv, np.zeros((1, 2)), 0.0, light, box, stride=1)
    assert GS.darkness(sh, li) is None  # everything excluded: nothing to measure
    # a wider box, and a dark chest (30) under 60 % of its shadow (x > -edge / 5): read as table it drags
    # the darkness under its floor, 0.2 (what place_in_chest's erase read before the occupancy); its pixels' rays
    # pass occupied cells over the plane, so with the occupancy they are left out and it reads 101 / 201 again
    c2, R2, h2 = _box((0.0, 0.0, 0.2), (0.105, 0.105, 0.01))
    box2, edge2 = (c2[None].numpy(), R2[None].numpy(), h2.numpy()), 0.105 * 10 / 9.79
    x, y = pts[0, ..., 0].numpy(), pts[0, ..., 1].numpy()
    shadow2 = (np.abs(x) < edge2) & (np.abs(y) < edge2)
    chest = shadow2 & (x > -edge2 / 5)
    dark = np.where(chest, 30, np.where(shadow2, 100, 200)).astype(np.uint8)[None, ..., None].repeat(3, -1)
    args = (T_world_cam[None], K_inv, np.zeros((1, 2)), 0.0, light, box2, 1)
    assert GS.darkness(*GS.table_samples(dark, none, *args)) == GS.DARKNESS_RANGE[0]
    occupied = lambda p: (p[..., 0] > -edge2 / 5) & (p[..., 0].abs() < edge2) & (p[..., 1].abs() < edge2) & (p[..., 2] < 0.05)  # noqa: E731
    assert GS.darkness(*GS.table_samples(dark, none, *args, occupied=occupied)) == pytest.approx(101 / 201, abs=0.01)


def test_a_face_turned_from_the_light_darkens_less():
    """Light straight down, darkness 0.4 on the table: a plane tilted 60 deg had half the table's direct share,
    so in shadow it keeps 1 / (1 + (1 / 0.4 - 1) * cos 60) = 0.571 of its brightness (hand-derived)."""
    intr = Intrinsics(48, 48, 100.0, 100.0, 24.0, 24.0)
    T_world_cam = torch.eye(4, dtype=torch.float64)[None]
    T_world_cam[0, 1, 1] = T_world_cam[0, 2, 2] = -1.0
    T_world_cam[0, 2, 3] = 1.0  # 1 m up, looking down -z
    u = torch.arange(48, dtype=torch.float64) + 0.5
    x_n = ((u - 24.0) / 100.0)[None, :].expand(48, 48)
    depth = (1.0 / (1.0 + math.sqrt(3.0) * x_n))[None]  # the plane z = sqrt(3) x: normal 60 deg from +z
    c, R, h = _box((0.0, 0.0, 2.0), (5.0, 5.0, 0.1))  # above everything: all in shadow
    rays = torch.as_tensor(rays_cam(intr).reshape(-1, 3))
    alpha = torch.ones_like(depth)
    alpha[0, :, :4] = 0.0
    f = GS.shade(depth, alpha, T_world_cam, rays, ((0.0, 0.0, -1.0), True), (c[None], R[None], h), 0.4)[0]
    assert f[:, 8:].numpy() == pytest.approx(1 / (1 + 1.5 * 0.5), abs=1e-3)
    assert (f[:, :4] == 1.0).all()  # not drawn
    assert (f[:, 4] == 0.4).all()  # a neighbour not drawn: no normal, the table's darkness
