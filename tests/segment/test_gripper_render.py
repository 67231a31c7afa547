"""The fingers rendered from the gripper's MJCF against the lab's own renders of its gripper."""

from pathlib import Path

import numpy as np
import pytest

from nerfaug.geometry.camera import d455_intrinsics, intrinsics_from_fovy
from nerfaug.segment.gripper_render import GripperMJCF, GripperRenderer
from nerfaug.sim.gripper import MAX_OPENING_M, T_gripper_cam_default
from nerfaug.sim.scene import build_scene_xml

SIZE = 64
FINGER_GEOMS = [f"gripper/{s}_{p}" for s in ("left", "right") for p in ("pad", "link", "knuckle")]


@pytest.fixture(scope="module")
def mjcf(tmp_path_factory):
    p = tmp_path_factory.mktemp("grip") / "gripper.xml"
    p.write_text(build_scene_xml([], {"wrist": d455_intrinsics(SIZE, SIZE)}, with_lab=False))
    return p


def _lab_fingers(env, opening: float) -> np.ndarray:
    """The lab's wrist view with the fingers set to `opening`: pixels whose visible geom is a finger's."""
    for s in ("left", "right"):
        env.data.joint(f"gripper/{s}_slide").qpos[0] = 0.5 * (MAX_OPENING_M - opening)
    env._mj.mj_forward(env.model, env.data)
    ids = env.renderer.geom_ids(env.data, "wrist")
    return np.isin(ids, [env.model.geom(n).id for n in FINGER_GEOMS])


def test_rendered_fingers_cover_the_labs_fingers_at_every_opening(mjcf):
    from nerfaug.sim.env import LabEnv

    intr = d455_intrinsics(SIZE, SIZE)
    env = LabEnv("lift_up_high", cameras={"wrist": intr}, shadows=False)
    env.reset(0)
    r = GripperRenderer(GripperMJCF(mjcf), "wrist", intr, T_gripper_cam_default())
    openings = np.array([0.085, 0.06, 0.03, 0.012])
    T = np.repeat(env.T_world_gripper[None], len(openings), 0)
    mask, rgb, depth = r.render(T, openings)
    centre = []
    for k, w in enumerate(openings):
        want = _lab_fingers(env, float(w))
        iou = (mask[k] & want).sum() / (mask[k] | want).sum()
        assert iou > 0.95, (w, iou)
        assert (depth[k][mask[k]] > 0.03).all() and (depth[k][mask[k]] < 0.3).all() and (depth[k][~mask[k]] == 0).all()
        assert rgb[k][mask[k]].mean() > 5  # lit, not black
        centre.append(np.abs(np.nonzero(mask[k])[1] + 0.5 - intr.cx).mean())
    assert all(a > b for a, b in zip(centre, centre[1:]))  # closing brings the fingers to the image's centre column
    r.close()
    env.close()


def test_an_mjcf_that_does_not_fit_the_dataset_is_refused(mjcf, tmp_path):
    intr, T_gc = d455_intrinsics(SIZE, SIZE), T_gripper_cam_default()
    with pytest.raises(ValueError, match="no camera 'static'"):
        GripperRenderer(GripperMJCF(mjcf), "static", intr, T_gc)
    with pytest.raises(ValueError, match="focal lengths"):
        GripperRenderer(GripperMJCF(mjcf), "wrist", intrinsics_from_fovy(SIZE, SIZE, 40.0), T_gc)
    moved = T_gc.copy()
    moved[0, 3] += 0.01
    with pytest.raises(ValueError, match="wrist camera sits at"):
        GripperRenderer(GripperMJCF(mjcf), "wrist", intr, moved)
    with pytest.raises(ValueError, match="slide joint 'nope'"):
        GripperRenderer(GripperMJCF(mjcf, finger_joints=("nope",)), "wrist", intr, T_gc)
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='x'>")
    with pytest.raises(ValueError, match="not a loadable MJCF"):
        GripperRenderer(GripperMJCF(bad), "wrist", intr, T_gc)


def test_the_whole_gripper_seen_from_a_static_camera_matches_the_labs(mjcf):
    from nerfaug.sim.env import LabEnv
    from nerfaug.sim.scene import T_WORLD_STATIC_CAM

    intr = d455_intrinsics(SIZE, SIZE)
    env = LabEnv("lift_up_high", cameras={"wrist": intr, "static": intr}, shadows=False)
    env.reset(0)
    r = GripperRenderer(GripperMJCF(mjcf), "static", intr, T_WORLD_STATIC_CAM, mount="static")
    m = env.model
    root = m.body("gripper").id
    robot = [g for g in range(m.ngeom) if root in (m.geom_bodyid[g], m.body_parentid[m.geom_bodyid[g]])]
    for w in (0.085, 0.02):
        for s in ("left", "right"):
            env.data.joint(f"gripper/{s}_slide").qpos[0] = 0.5 * (MAX_OPENING_M - w)
        env._mj.mj_forward(m, env.data)
        want = np.isin(env.renderer.geom_ids(env.data, "static"), robot)
        mask, _, depth = r.render(env.T_world_gripper[None], np.array([w]), colour=False, whole=True)
        assert want.sum() > 30 and (mask[0] & want).sum() / (mask[0] | want).sum() > 0.95, w
        lab_depth = env.renderer.depth(env.data, "static")
        both = mask[0] & want
        assert np.median(np.abs(depth[0][both] - lab_depth[both])) < 0.005
        fingers, _, _ = r.render(env.T_world_gripper[None], np.array([w]), colour=False, depth=False)
        assert 0 < fingers.sum() < mask.sum()  # the default mask is the fingers alone
    with pytest.raises(ValueError, match="mount must be"):
        GripperRenderer(GripperMJCF(mjcf), "static", intr, T_WORLD_STATIC_CAM, mount="ceiling")
    r.close()
    env.close()


def test_a_wrist_view_is_reused_across_poses_at_one_opening(mjcf):
    """The wrist camera rides on the gripper: its view of the gripper at one opening is the same anywhere, so it is
    rendered once (at one pose); reused elsewhere it must equal a fresh render there to the last bit, whichever pose
    asked first, and the finger parts come from the same render."""
    from nerfaug.geometry.se3 import make_T, rot_z

    intr, T_gc = d455_intrinsics(SIZE, SIZE), T_gripper_cam_default()
    A = make_T(rot_z(0.3), np.array([0.1, 0.0, 0.3]))
    B = make_T(rot_z(-1.2) @ np.diag([1.0, -1.0, -1.0]), np.array([-0.2, 0.15, 0.12]))
    w = np.array([0.03])  # a multiple of the opening quantum: the fresh render is at the same opening
    cached = GripperRenderer(GripperMJCF(mjcf), "wrist", intr, T_gc)
    assert cached._rigid_view  # the MJCF holds the gripper alone
    cached.render(A[None], w, colour=False, whole=True)
    mask, _, depth = cached.render(B[None], w, colour=False, whole=True)
    fresh = GripperRenderer(GripperMJCF(mjcf), "wrist", intr, T_gc)
    want_mask, _, want_depth = fresh.render(B[None], w, colour=False, whole=True)
    assert want_mask.sum() > 100
    np.testing.assert_array_equal(mask, want_mask)
    np.testing.assert_array_equal(depth, want_depth)
    parts, _ = cached.finger_parts(A[None], w)
    want_parts, _ = fresh.finger_parts(A[None], w)
    np.testing.assert_array_equal(parts, want_parts)
    fingers, _, _ = fresh.render(A[None], w, colour=False)
    np.testing.assert_array_equal(parts[0] >= 0, fingers[0])
    other, _, _ = cached.render(B[None], np.array([0.06]), colour=False, depth=False)
    assert (other[0] != mask[0][None]).any()  # another opening is another view (fingers only, not the cache's)
    cached.close()
    fresh.close()


def test_finger_parts_split_the_rendered_fingers_and_slide_them_by_half_the_opening(mjcf):
    """Each pixel of the finger mask belongs to one finger (left / right halves of the wrist view), and from one
    opening to another each finger's body moves (w1 - w2) / 2 along the closing axis, the two in opposite ways."""
    intr, T_gc = d455_intrinsics(SIZE, SIZE), T_gripper_cam_default()
    r = GripperRenderer(GripperMJCF(mjcf), "wrist", intr, T_gc)
    T = np.repeat(np.eye(4)[None], 2, 0)
    w = np.array([0.06, 0.03])
    mask, _, _ = r.render(T, w, colour=False, depth=False)
    parts, pos = r.finger_parts(T, w)
    assert ((parts >= 0) == mask).all() and set(np.unique(parts)) == {-1, 0, 1}
    for f in (0, 1):  # a finger keeps to its side of the image's centre column
        cols = np.nonzero(parts[0] == f)[1] + 0.5 - intr.cx
        assert (np.sign(cols) == np.sign(np.median(cols))).mean() > 0.99
    move = pos[1] - pos[0]
    np.testing.assert_allclose(np.linalg.norm(move, axis=-1), [0.015, 0.015], atol=1e-9)
    np.testing.assert_allclose(move[0], -move[1], atol=1e-9)
    r.close()
