"""Render-and-compare correction of the pose chain: a box drawn where it really was is found there."""

import numpy as np
import pytest
import torch

from nerfaug.geometry import camera, se3
from nerfaug.geometry.pose_chain import GraspEvent
from nerfaug.nerf.render import ray_aabb
from nerfaug.segment.pose_refine import RefineOptions, colour_log_odds, refine_trajectory, segments

INTR = camera.Intrinsics(64, 64, 90.0, 90.0, 32.0, 32.0)
LO, HI = np.array([-0.02, -0.015, 0.0]), np.array([0.02, 0.015, 0.06])  # a box standing on its base


def _hit(T_obj_cam: np.ndarray):
    """Rays of every pixel against the box, in the object frame -> (hit bool [B, H, W], z-depth [B, H, W])."""
    o, d = camera.rays_world(INTR, T_obj_cam)  # d has z_cam = 1: the ray parameter is the z-depth
    tn, tf = (t.numpy() for t in ray_aabb(*(torch.tensor(x) for x in (o, d, LO, HI))))
    hit = (tf > tn) & (tn > 0)
    return hit, np.where(hit, tn, 0.0)


class Box:
    def render(self, intr, T_obj_cam):
        hit, depth = _hit(T_obj_cam.double().numpy())
        rgb = np.zeros(hit.shape + (3,), np.float32)
        rgb[hit] = (0.2, 0.7, 0.25)
        return torch.from_numpy(rgb), torch.from_numpy(hit.astype(np.float32)), torch.from_numpy(depth.astype(np.float32))


def _look_at(eye, target):
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0.0, 0.0])
    return se3.make_T(np.stack([x, np.cross(z, x), z], 1), eye)


def _scene(delta_true, T: int = 10):
    """A box held from t = 3 to 8 (the chain's pose moves with the gripper), drawn at the chain's pose moved by
    delta_true in its frame while held; two cameras (a side view and one from above), textured backgrounds."""
    path = np.linspace(0.0, 0.05, T)
    T_wo = np.stack([se3.make_T(np.eye(3), [0.0, p, 0.0]) for p in path])
    events = [GraspEvent(3, 8, True)]
    seen = T_wo.copy()
    seen[3:8] = seen[3:8] @ se3.make_T(np.eye(3), delta_true)
    rng = np.random.default_rng(0)
    cams = []
    for eye in ([0.35, 0.05, 0.12], [0.02, 0.0, 0.4]):
        T_wc = np.repeat(_look_at(np.array(eye), [0.0, 0.025, 0.03])[None], T, 0)
        bg = (rng.uniform(0.45, 0.95, (1, 64, 64, 1)) * np.array([1.0, 0.8, 0.6]) * 255).astype(np.uint8)
        frames = np.repeat(bg, T, 0)
        hit, _ = _hit(se3.inv_T(seen) @ T_wc)
        frames[hit] = (50, 180, 60)
        cams.append((INTR, frames, T_wc, None))
    return cams, T_wo, events


def test_a_slipped_grasp_is_found_and_only_its_frames_move():
    delta_true = np.array([0.003, -0.004, -0.008])
    cams, T_wo, events = _scene(delta_true)
    T_new, fixes = refine_trajectory(Box(), cams, T_wo, events, RefineOptions())
    assert [(f["t0"], f["t1"], f["held"]) for f in fixes] == [(3, 8, True), (8, 10, False)]
    np.testing.assert_allclose(fixes[0]["delta_m"], delta_true, atol=1e-3)
    assert fixes[0]["err"] > fixes[0]["err0"]
    assert fixes[1]["delta_m"] == [0.0, 0.0, 0.0]  # the rest after the release was drawn where the chain put it
    np.testing.assert_array_equal(T_new[:3], T_wo[:3])
    np.testing.assert_allclose(T_new[3:8, :3, 3] - T_wo[3:8, :3, 3], np.repeat(delta_true[None], 5, 0), atol=1e-3)


def test_without_one_view_a_hold_seen_from_one_pose_keeps_the_chains_pose():
    cams, T_wo, events = _scene(np.array([0.003, -0.004, -0.008]))
    # Cameras carried with the object (a wrist camera and what it holds): one view of it for the whole hold.
    T_mount = [se3.inv_T(T_wo[3]) @ T_wc[3] for _, _, T_wc, _ in cams]
    cams = [(i, f, T_wo @ M, b) for (i, f, _, b), M in zip(cams, T_mount)]
    T_new, fixes = refine_trajectory(Box(), cams, T_wo, events, RefineOptions(one_view=False))
    assert fixes == []
    np.testing.assert_array_equal(T_new, T_wo)
    _, fixes = refine_trajectory(Box(), cams, T_wo, events, RefineOptions())
    assert [f["held"] for f in fixes][:1] == [True]  # by default the hold is searched all the same


def test_frames_at_the_chains_pose_keep_it_exactly():
    cams, T_wo, events = _scene(np.zeros(3))
    T_new, fixes = refine_trajectory(Box(), cams, T_wo, events, RefineOptions())
    np.testing.assert_array_equal(T_new, T_wo)
    assert all(f["delta_m"] == [0.0, 0.0, 0.0] for f in fixes)


def test_a_camera_that_disagrees_vetoes_the_correction():
    cams, T_wo, events = _scene(np.array([0.0, 0.0, -0.008]))
    _, frames, T_wc, _ = cams[1]
    hit, _ = _hit(se3.inv_T(T_wo) @ T_wc)  # the view from above shows the box where the chain says
    still = np.repeat(frames[:1], len(frames), 0)
    still[hit] = (50, 180, 60)
    cams[1] = (INTR, still, T_wc, None)
    _, fixes = refine_trajectory(Box(), cams, T_wo, events, RefineOptions())
    assert fixes[0]["delta_m"] == [0.0, 0.0, 0.0]


def test_segments_by_hand():
    ev = [GraspEvent(2, 5, True), GraspEvent(7, 9, False), GraspEvent(11, 14, True)]
    assert segments(ev, 20) == [(2, 5, True), (5, 7, False), (11, 14, True), (14, 20, False)]
    assert segments([GraspEvent(3, 10, True)], 10) == [(3, 10, True)]


def test_colour_log_odds_by_hand():
    frames = np.zeros((1, 2, 2, 3), np.uint8)
    frames[0, 0] = (200, 30, 30)  # two red pixels: the object's
    frames[0, 1, 0] = (30, 30, 200)  # one blue: the background's
    frames[0, 1, 1] = (30, 200, 30)  # green: seen in neither
    fg = np.array([[[True, True], [False, False]]])
    bg = np.array([[[False, False], [True, False]]])
    lo = colour_log_odds(frames, fg, bg, bins=4)
    a = 1 / 64
    np.testing.assert_allclose(lo[0, 0], np.log((1 + a) / a).clip(-3, 3))
    np.testing.assert_allclose(lo[0, 1], [-np.log((1 + a) / a).clip(-3, 3), 0.0], atol=1e-6)


@pytest.mark.parametrize("kw", [dict(range_m=0.0), dict(frames=0), dict(bins=1), dict(ring_px=(5, 3)),
                                dict(min_gain=-1.0)])
def test_bad_options_are_refused(kw):
    with pytest.raises(ValueError, match="RefineOptions"):
        RefineOptions(**kw)


@pytest.mark.parametrize("kw, match", [(dict(refine_pose_m=-0.01), "--refine-pose-m"),
                                       (dict(refine_pose_m=float("nan")), "--refine-pose-m"),
                                       (dict(refine_pose_m=0.2), "--refine-pose-m"),
                                       (dict(grabcut_min_px=-1), "--grabcut-min-px")])
def test_erase_refuses_bad_refine_and_grabcut_options(tmp_path, kw, match):
    from nerfaug.augment.erase_config import EraseConfig

    with pytest.raises(ValueError, match=match):
        EraseConfig(dataset=tmp_path / "d", out=tmp_path / "o", roi_min=(0, 0, 0), roi_max=(1, 1, 1), **kw)
