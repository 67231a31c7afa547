"""The lab renders non-trivial images, and MuJoCo cameras agree with nerfaug's OpenCV intrinsics."""

import numpy as np
import pytest

from nerfaug.geometry.camera import Intrinsics, d455_intrinsics, project
from nerfaug.geometry.se3 import inv_T, make_T
from nerfaug.sim.capture import render_object_only
from nerfaug.sim.scene import look_at


def test_scene_renders_textured_images_with_fingers():
    from nerfaug.sim.env import LabEnv

    cams = {"wrist": d455_intrinsics(64, 64), "static": d455_intrinsics(64, 48)}
    with LabEnv("lift_up_high", cameras=cams, seed_split="any") as env:
        obs = env.reset(0)
        for cam, (h, w) in (("wrist", (64, 64)), ("static", (48, 64))):
            img = obs[cam]
            assert img.shape == (h, w, 3) and img.dtype == np.uint8
            assert img.std() > 15 and len(np.unique(img.reshape(-1, 3), axis=0)) > 200  # textured, lit
        ids = env.renderer.geom_ids(env.data, "wrist")
        pads = {env.model.geom(f"gripper/{s}_pad").id for s in ("left", "right")}
        assert np.isin(ids[32:], list(pads)).sum() > 20  # both fingertips visible in the lower half
        assert np.isin(ids[:, :32], list(pads)).any() and np.isin(ids[:, 32:], list(pads)).any()



def test_ids_and_depth_of_one_render_equal_two_renders():
    """geom_ids_depth reads both from one frame: exactly what geom_ids and depth give from a render each."""
    from nerfaug.sim.env import LabEnv

    cams = {"wrist": d455_intrinsics(64, 64), "static": d455_intrinsics(64, 48)}
    with LabEnv("place_in_chest", cameras=cams, seed_split="any") as env:
        env.reset(3)
        for cam in cams:
            ids, z = env.renderer.geom_ids_depth(env.data, cam)
            want_ids, want_z = env.renderer.geom_ids(env.data, cam), env.renderer.depth(env.data, cam)
            assert len(np.unique(want_ids)) > 5 and np.ptp(want_z) > 0.05  # a scene, not a blank frame
            np.testing.assert_array_equal(ids, want_ids)
            np.testing.assert_array_equal(z, want_z)

@pytest.mark.parametrize("intr", [d455_intrinsics(64, 48), Intrinsics(64, 48, 70.0, 60.0, 28.0, 27.0)])
def test_rendered_pixels_match_project(intr):
    """A box's silhouette centroid lands where nerfaug.geometry.camera.project puts its centre."""
    T_world_obj = make_T(np.eye(3), np.array([0.1, -0.05, 0.0]))
    centre = np.array([0.1, -0.05, 0.03])
    T_world_cam = np.stack([look_at(centre + [0.3, 0.1, 0.25], centre), look_at(centre + [-0.2, 0.15, 0.1], centre + [0.02, 0, 0])])
    rgb, alpha = render_object_only("red_box", intr, T_world_cam, T_world_obj)
    for i in range(2):
        v, u = np.nonzero(alpha[i])
        assert len(u) > 15
        uv = project(intr, (inv_T(T_world_cam[i]) @ np.r_[centre, 1.0])[:3])
        # the projected centre of a convex box is close to its silhouette centroid (perspective shifts it a little)
        np.testing.assert_allclose([u.mean() + 0.5, v.mean() + 0.5], uv, atol=1.0)
        assert rgb[i][alpha[i] == 0].max() == 0 and rgb[i][alpha[i] > 0].mean() > 20
