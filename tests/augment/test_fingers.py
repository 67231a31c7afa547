"""The novel object's grasp width, the fingers' opening over time, and the layer swap, by hand."""

import types

import numpy as np
import torch

from nerfaug.augment.fingers import (SURFACE_TAU, moved, novel_opening, pad_contact_width_m, points_width_m, refit,
                                    solid_points, square_to_pads, whole_gripper)
from nerfaug.augment.render import RenderOptions, _square_to_pads
from nerfaug.geometry.pose_chain import GraspEvent
from nerfaug.geometry.se3 import make_T, rot_z


class _BoxModel:
    """A model whose density is `sigma` per metre inside an axis-aligned box of half sizes `half` (object frame)."""

    device = torch.device("cpu")

    def __init__(self, half, sigma=1e5):
        self.half, self.sigma = torch.tensor(half), sigma

    @property
    def bbox(self):
        return -self.half.double().numpy() - 0.005, self.half.double().numpy() + 0.005

    def field(self, x):
        inside = (x.abs() <= self.half).all(-1)
        return torch.where(inside, self.sigma, 0.0), torch.zeros_like(x)


def test_pad_contact_width_is_the_extent_between_the_pads():
    box = _BoxModel((0.02, 0.01, 0.04))  # 4 cm along x, 2 cm along y, 8 cm tall, centred on the tool centre point
    step = 5e-4
    # a dense box: each pad stops within one step of its face (the ray's optical depth reaches SURFACE_TAU there)
    assert abs(pad_contact_width_m(box, np.eye(4), 0.011, 0.019, 0.0525, step_m=step) - 0.02) <= 2 * step
    turned = make_T(rot_z(np.pi / 2), [0.0, 0.0, 0.0])  # the 4 cm side now across the pads
    assert abs(pad_contact_width_m(box, turned, 0.011, 0.019, 0.0525, step_m=step) - 0.04) <= 2 * step
    below = make_T(np.eye(3), [0.0, 0.0, 0.1])  # the object 10 cm beyond the fingertips: nothing between the pads
    assert pad_contact_width_m(box, below, 0.011, 0.019, 0.0525) is None


def test_a_pad_stops_where_the_optical_depth_reaches_the_surface_threshold():
    # a soft slab: sigma 100 / m, so the ray's optical depth reaches SURFACE_TAU = 0.3 after 3 mm inside each face
    slab = _BoxModel((0.02, 0.01, 0.04), sigma=100.0)
    w = pad_contact_width_m(slab, np.eye(4), 0.011, 0.019, 0.0525, step_m=1e-4)
    assert abs(w - (0.02 - 2 * SURFACE_TAU / 100.0)) <= 4e-4
    # the widest point between the pads stops the pad: a thin fin standing out 5 mm on one side
    class _Fin(_BoxModel):
        def field(self, x):
            s, c = super().field(x)
            fin = (x[:, 1] > 0) & (x[:, 1] <= 0.015) & (x[:, 0].abs() < 0.002) & (x[:, 2].abs() < 0.002)
            return torch.where(fin, self.sigma, s), c

    assert abs(pad_contact_width_m(_Fin((0.02, 0.01, 0.04)), np.eye(4), 0.011, 0.019, 0.0525, step_m=2.5e-4)
               - 0.025) <= 5e-4


class _CylinderModel(_BoxModel):
    def field(self, x):
        inside = (x[:, :2].norm(dim=-1) <= self.half[0]) & (x[:, 2].abs() <= self.half[2])
        return torch.where(inside, self.sigma, 0.0), torch.zeros_like(x)


def test_the_point_cloud_width_agrees_with_the_pads_rays():
    box = _BoxModel((0.015, 0.025, 0.02))
    points = solid_points(box)
    for yaw in (0.0, 0.4, np.pi / 2):
        T_go = make_T(rot_z(yaw), [0.002, 0.0, 0.0])
        assert abs(points_width_m(points, T_go, 0.011, 0.019) - pad_contact_width_m(box, T_go, 0.011, 0.019, 0.06,
                                                                                   spacing_m=0.001)) <= 2.5e-3
    assert points_width_m(points, make_T(np.eye(3), [0.0, 0.0, 0.1]), 0.011, 0.019) is None  # beyond the fingertips
    big = solid_points(_BoxModel((0.5, 0.5, 0.5)), max_cells=100_000)  # a 1 m object: the grid coarsens, not memory
    assert 50_000 < len(big) <= 100_000 and abs(big[:, 0].max() - big[:, 0].min() - 1.0) < 0.05


def _yaw_deg(T):
    return float(np.degrees(np.arctan2(T[1, 0], T[0, 0])))


def test_square_to_pads_turns_a_box_flush_from_the_grasp_on_and_leaves_a_cylinder():
    T = 30
    T_wg = np.repeat(make_T(rot_z(0.3), [0.1, 0.2, 0.05])[None], T, 0)  # the gripper still: only the yaw matters
    T_wo = T_wg @ make_T(rot_z(np.radians(16.0)), [0.0, 0.0, 0.0])  # held 16 degrees off the pads, as a can's yaw
    events = [GraspEvent(10, 20, True)]
    width = lambda model: lambda T_go, p=solid_points(model): points_width_m(p, T_go, 0.011, 0.019)  # noqa: E731
    butter = _BoxModel((0.04, 0.01, 0.02))  # 8 cm along x, 2 cm along y (across the pads at yaw 0)
    episode = types.SimpleNamespace(T_world_gripper=T_wg)
    out = _square_to_pads(butter, episode, T_wo, events, RenderOptions())  # as render_episode calls it
    np.testing.assert_allclose(out, square_to_pads(T_wo, T_wg, events, width(butter)), atol=1e-12)
    np.testing.assert_array_equal(out[:10], T_wo[:10])  # resting before the grasp: as the chain has it
    for t in (10, 19, 25):  # held, and left where released with the same turn
        assert abs(_yaw_deg(np.linalg.inv(T_wg[t]) @ out[t])) <= 1.5
        np.testing.assert_allclose(out[t][:3, 3], T_wo[t][:3, 3], atol=1e-12)  # turned about its own vertical axis
    assert abs(width(butter)(np.linalg.inv(T_wg[10]) @ out[10]) - 0.02) <= 1e-3
    # a 3 x 5 cm box turns to its nearest flush face, the wider one when that is nearer (as pads would turn it)
    box = _BoxModel((0.015, 0.025, 0.02))
    for start, flush in ((20.0, 0.0), (70.0, 90.0)):
        T_start = T_wg @ make_T(rot_z(np.radians(start)), [0.0, 0.0, 0.0])
        turned = square_to_pads(T_start, T_wg, events, width(box))[10]
        assert abs(_yaw_deg(np.linalg.inv(T_wg[10]) @ turned) - flush) <= 1.5
    np.testing.assert_array_equal(square_to_pads(T_wo, T_wg, events, width(_CylinderModel((0.03, 0.03, 0.04)))), T_wo)
    np.testing.assert_array_equal(square_to_pads(T_wo, T_wg, [GraspEvent(10, 20, False)], width(butter)), T_wo)


def _signal():
    w = np.full(40, 0.085)
    w[10:12] = [0.075, 0.065]
    w[12:30] = 0.06
    w[30:32] = [0.07, 0.08]
    return w


def test_opening_follows_the_novel_width_while_held_at_the_fingers_speed():
    w = _signal()
    T = np.repeat(np.eye(4)[None], len(w), 0)
    out = novel_opening(w, [GraspEvent(12, 30, True)], T, T, lambda T_go: 0.02)
    speed = 0.01  # the demo's fastest change per step
    np.testing.assert_allclose(out[:12], w[:12])
    np.testing.assert_allclose(out[12:16], [0.055, 0.045, 0.035, 0.025])  # closing on, one step of `speed` each
    np.testing.assert_allclose(out[16:30], 0.02)
    np.testing.assert_allclose(out[30:35], [0.03, 0.04, 0.05, 0.06, 0.07])  # opening after the release
    assert np.abs(np.diff(out)).max() <= speed + 1e-12
    np.testing.assert_allclose(novel_opening(w, [GraspEvent(12, 30, False)], T, T, lambda T_go: 0.02), w)
    np.testing.assert_allclose(novel_opening(w, [GraspEvent(12, 30, True)], T, T, lambda T_go: None), w)
    wide = novel_opening(w, [GraspEvent(12, 30, True)], T, T, lambda T_go: 0.2)
    assert wide.max() <= 0.085  # no wider than the gripper opens


def test_with_the_originals_width_the_demos_opening_is_shifted_by_the_difference():
    w = _signal()
    T = np.repeat(np.eye(4)[None], len(w), 0)
    ev = [GraspEvent(12, 30, True)]
    out = novel_opening(w, ev, T, T, lambda T_go: 0.02, lambda T_go: 0.063)  # the pads stop 3 mm inside the can
    np.testing.assert_allclose(out[18:30], 0.06 - 0.043)
    np.testing.assert_allclose(novel_opening(w, ev, T, T, lambda T_go: 0.02, lambda T_go: None), w)


def test_refit_moves_the_fingers_and_the_occluder():
    bg = np.full((1, 3, 3, 3), 10, np.uint8)
    occ = np.array([[[255, 255, 0], [0, 0, 0], [0, 0, 255]]], np.uint8)  # (0,0), (0,1) old fingers; (2,2) the palm
    depth = np.array([[[0.1, 0.1, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]], np.float32)
    old = np.zeros((1, 3, 3), bool)
    old[0, 0, :2] = True
    new = np.zeros((1, 3, 3), bool)
    new[0, 0, 1:] = True
    rgb, ndepth = np.full((1, 3, 3, 3), 200, np.uint8), np.full((1, 3, 3), 0.12, np.float32)
    fill = np.full((1, 3, 3, 3), 50, np.uint8)
    left, redraw = moved(old, new)
    b, o, d = refit(bg, occ, depth, left, redraw, new, rgb, ndepth, fill)
    np.testing.assert_array_equal(b[0, :, :, 0], [[50, 200, 200], [50, 50, 50], [10, 10, 10]])  # + the old rims
    np.testing.assert_array_equal(o[0], [[0, 255, 255], [0, 0, 0], [0, 0, 255]])
    np.testing.assert_allclose(d[0], [[0.0, 0.12, 0.12], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


def test_a_fingers_edge_that_stays_put_keeps_the_demos_pixels():
    """A plate slides one pixel right: only its two side edges change; its top edge and the rim above it (the
    demo's antialiased blend) are left as they are, where growing the old mask everywhere drew a rim of background."""
    old = np.zeros((1, 8, 12), bool)
    old[0, 3:, 2:8] = True
    new = np.roll(old, 1, axis=2)
    left, redraw = moved(old, new)
    assert not left[0, 2, 4:7].any() and not redraw[0, 3:, 4:7].any()  # the rim above the top edge, the middle
    assert left[0, 3:, 2].all() and left[0, 3:, 1].all()  # the column it leaves and the old rim beside it
    assert redraw[0, 3:, 8].all() and redraw[0, 3:, 7].all()  # the column it comes to, and the new edge's rim
    assert not (left & new).any()


def test_the_whole_gripper_occludes_at_its_depth_and_the_still_scene_stays_in_front():
    occ = np.array([[[255, 255, 0, 0]]], np.uint8)  # (0) the still scene (depth 0), (1) a finger before the original
    depth = np.array([[[0.0, 0.10, 0.0, 0.0]]], np.float32)
    mask = np.array([[[True, True, True, False]]])  # the render: over the scene's pixel, the finger, the palm beside
    rdepth = np.array([[[0.2, 0.11, 0.12, 0.0]]], np.float32)
    o, d = whole_gripper(occ, depth, mask, rdepth)
    np.testing.assert_array_equal(o[0], [[255, 255, 255, 0]])
    np.testing.assert_allclose(d[0], [[0.0, 0.11, 0.12, 0.0]])


def test_the_demos_own_finger_pixels_are_carried_to_the_novel_opening():
    """Hand-derived: at z = 0.1 m with fx = 32 px, a finger moved 6.25 mm along x shifts 2 px. Each new finger
    pixel gets the demo's pixel 2 px back towards where the finger was, where the demo shows that finger (not the
    other, not a blocked pixel) at all four bilinear neighbours; elsewhere ok is False."""
    from nerfaug.augment.fingers import carry_demo_fingers
    from nerfaug.geometry.camera import Intrinsics

    intr = Intrinsics(width=32, height=16, fx=32.0, fy=32.0, cx=16.0, cy=8.0)
    frames = (np.arange(32)[None, None, :, None] * 5 + np.arange(16)[None, :, None, None] * 3
              + np.array([0, 1, 2])[None, None, None]).astype(np.uint8)
    old = np.full((1, 16, 32), -1, np.int8)
    old[0, 4:12, 4:10], old[0, 4:12, 22:28] = 0, 1  # the two fingers at the demo's opening
    new = np.full((1, 16, 32), -1, np.int8)
    new[0, 4:12, 2:8], new[0, 4:12, 24:30] = 0, 1  # both 2 px further out at the novel opening
    z = np.where(new >= 0, 0.1, 0.0).astype(np.float32)
    move = np.array([[[-0.00625, 0, 0], [0.00625, 0, 0]]])  # left finger to -x, right to +x (camera frame)
    blocked = np.zeros((1, 16, 32), bool)
    blocked[0, 10, 5] = True  # the original in front of one demo finger pixel
    rgb, ok = carry_demo_fingers(frames, new, z, old, move, intr, blocked)
    want = np.zeros((16, 32), bool)
    want[4:12, 2:8] = True  # left: columns 2-7 carry demo columns 4-9, all on the old finger
    want[10, 3] = False  # ... but new (10, 3) reads the blocked demo (10, 5)
    want[4:12, 24:30] = True  # right: 24-29 read 22-27
    assert (ok[0] == want).all()
    np.testing.assert_array_equal(rgb[0, 6, 2:8], frames[0, 6, 4:10])
    np.testing.assert_array_equal(rgb[0, 6, 24:30], frames[0, 6, 22:28])
    assert (rgb[0][~ok[0]] == 0).all()
    _, ok = carry_demo_fingers(frames, new, z, old, -move, intr, blocked)  # the wrong way: columns 2-7 read 0-5
    want[:] = False
    want[4:12, 6:8] = True  # of which only 4-5 are the left finger
    want[10, 7] = False  # (10, 5) is blocked
    want[4:12, 24:26] = True  # the right finger's 24-29 read 26-31, of which 26-27 are finger
    assert (ok[0] == want).all()
