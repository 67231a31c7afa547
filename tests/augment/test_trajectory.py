import numpy as np
import pytest

from nerfaug.augment import trajectory as tr
from nerfaug.data.schema import CameraSpec, DatasetMeta, Episode
from nerfaug.geometry import camera, se3


def _meta():
    intr = camera.d455_intrinsics(16, 16)
    T_gc = se3.make_T(np.eye(3), [0.0, 0.05, -0.1])
    T_wc = se3.make_T(se3.euler_xyz_to_R(np.array([np.pi, 0, 0])), [0.5, 0.0, 1.0])
    cams = [CameraSpec("wrist", intr, "wrist", T_gripper_cam=T_gc), CameraSpec("front", intr, "static", T_world_cam=T_wc)]
    return DatasetMeta(task="t", object_name="o", fps=10.0, support_z=0.0, cameras=cams)


def _episode(with_obj0=True):
    R = np.repeat(se3.euler_xyz_to_R(np.array([np.pi, 0, 0]))[None], 6, 0)
    pos = np.array([[0.5, 0, 0.3], [0.5, 0, 0.1], [0.5, 0, 0.1], [0.5, 0, 0.3], [0.4, 0.1, 0.3], [0.4, 0.1, 0.35]])
    T_wg = se3.make_T(R, pos)
    opening = np.array([0.085, 0.085, 0.05, 0.05, 0.05, 0.085])
    T_wo0 = se3.make_T(np.eye(3), [0.5, 0, 0.0]) if with_obj0 else None
    actions = np.zeros((6, 7), np.float32)
    actions[2:5, 6] = 1.0  # the closing command, as the opening signal shows
    frames = {c: np.zeros((6, 16, 16, 3), np.uint8) for c in ("wrist", "front")}
    return Episode(frames=frames, T_world_gripper=T_wg, gripper_opening=opening, actions=actions, T_world_obj0=T_wo0)


@pytest.mark.parametrize("signal", ["command", "opening"])
def test_object_follows_gripper_and_settles(signal):
    meta, ep = _meta(), _episode()
    T_wo, events = tr.object_trajectory(meta, ep, tr.GraspConfig(signal=signal))
    assert [(e.t_grasp, e.t_release, e.attached) for e in events] == [(2, 5, True)]
    np.testing.assert_allclose(T_wo[4, :3, 3], [0.4, 0.1, 0.2], atol=1e-12)  # held 0.1 m below the gripper
    np.testing.assert_allclose(T_wo[5, :3, 3], [0.4, 0.1, 0.0], atol=1e-12)  # released, settled on the plane
    T_oc = tr.T_obj_cam_per_camera(meta, ep, T_wo)
    np.testing.assert_allclose(T_oc["wrist"][3], T_oc["wrist"][2], atol=1e-12)  # frozen while held (eq. 3)
    np.testing.assert_allclose(T_oc["front"][0][:3, 3], [0.0, 0.0, 1.0], atol=1e-12)


def test_estimated_initial_pose_and_static_objects():
    meta = _meta()
    T_wo, _ = tr.object_trajectory(meta, _episode(with_obj0=False), tr.GraspConfig())
    np.testing.assert_allclose(T_wo[0, :3, 3], [0.5, 0, 0.0], atol=1e-12)
    T_wo, events = tr.object_trajectory(meta, _episode(), tr.GraspConfig(never_grasped=True))
    assert events == [] and np.allclose(T_wo, T_wo[0])


def test_command_and_opening_signals_differ_when_they_disagree():
    meta, ep = _meta(), _episode()
    ep.gripper_opening[:] = 0.07  # a wide object: the opening never drops below close_below_m
    assert tr.grasp_intervals(meta, ep, tr.GraspConfig(close_below_m=0.06, open_above_m=0.08, signal="opening")) == []
    assert tr.grasp_intervals(meta, ep, tr.GraspConfig(signal="command")) == [(2, 5)]


def test_no_pose_and_no_grasp_is_a_clear_error():
    ep = _episode(with_obj0=False)
    ep.gripper_opening[:] = 0.085
    ep.actions[:, 6] = 0.0
    with pytest.raises(ValueError, match="episode 7: no initial object pose"):
        tr.object_trajectory(_meta(), ep, tr.GraspConfig(), where="episode 7")
    with pytest.raises(ValueError, match="close_below_m < open_above_m"):
        tr.GraspConfig(close_below_m=0.09)


def test_the_novel_object_rests_where_erase_found_the_original_came_to_rest():
    from nerfaug.augment.render import rest_poses
    from nerfaug.geometry.pose_chain import object_trajectory

    ep = _episode()
    T_wo, _ = object_trajectory(ep.T_world_gripper, ep.T_world_obj0, [(2, 5)], support_z=0.0)
    turned = T_wo.copy()
    turned[5, :3, :3] = se3.rot_z(np.pi / 2)  # a fix is in the object's frame: x of a turned object is world y
    fixes = [{"t0": 2, "t1": 5, "held": True, "delta_m": [0.0, 0.0, -0.01]},  # the original slipping in the grasp
             {"t0": 5, "t1": 6, "held": False, "delta_m": [0.004, 0.0, 0.012]}]  # it landed on a 12 mm floor
    out = rest_poses(turned, fixes)
    np.testing.assert_allclose(out[:5], turned[:5])  # the hold stays rigid in the gripper (eq. 3)
    np.testing.assert_allclose(out[5, :3, 3], turned[5, :3, 3] + [0.0, 0.004, 0.012], atol=1e-12)
    np.testing.assert_allclose(out[5, :3, :3], turned[5, :3, :3])
    np.testing.assert_allclose(rest_poses(turned, []), turned)
