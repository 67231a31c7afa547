import numpy as np
import pytest

from nerfaug.geometry import pose_chain as pc
from nerfaug.geometry import se3


def _gripper_path():
    """Gripper descends above an object at (0.5, 0, 0), grasps at t=3, lifts and moves +y, releases at t=6."""
    R_down = se3.euler_xyz_to_R(np.array([np.pi, 0, 0]))  # z pointing down
    pos = [[0.5, 0, 0.3], [0.5, 0, 0.2], [0.5, 0, 0.12], [0.5, 0, 0.1], [0.5, 0, 0.2], [0.5, 0.1, 0.2],
           [0.5, 0.2, 0.2], [0.5, 0.2, 0.3]]
    return se3.make_T(np.repeat(R_down[None], len(pos), 0), np.array(pos))


def test_detect_grasp_intervals_with_hysteresis():
    opening = np.array([0.085, 0.085, 0.06, 0.03, 0.031, 0.029, 0.04, 0.07, 0.085, 0.02, 0.02])
    # closed below 0.035 (t=3); the 0.04 wobble at t=6 stays below open_above=0.05; reopens at t=7; closes again at t=9
    assert pc.detect_grasp_intervals(opening, 0.035, 0.05) == [(3, 7), (9, 11)]
    with pytest.raises(ValueError, match="hysteresis"):
        pc.detect_grasp_intervals(opening, 0.05, 0.05)


def test_object_trajectory_hand_derived():
    T_wg = _gripper_path()
    T_wo0 = se3.make_T(se3.rot_z(0.3), [0.5, 0, 0.0])
    T_wo, events = pc.object_trajectory(T_wg, T_wo0, [(3, 6)], attach_radius_m=0.15)
    assert events == [pc.GraspEvent(3, 6, True)]
    np.testing.assert_allclose(T_wo[:4], np.repeat(T_wo0[None], 4, 0), atol=1e-12)  # resting until the grasp
    # held at 0.1 m below the gripper origin: at t=5 the gripper is at (0.5, 0.1, 0.2) -> object at (0.5, 0.1, 0.1)
    np.testing.assert_allclose(T_wo[5, :3, 3], [0.5, 0.1, 0.1], atol=1e-12)
    np.testing.assert_allclose(T_wo[5, :3, :3], se3.rot_z(0.3), atol=1e-12)
    # released at t=6: left where it was at t=5
    np.testing.assert_allclose(T_wo[6:], np.repeat(T_wo[5][None], 2, 0), atol=1e-12)
    T_wo_s, _ = pc.object_trajectory(T_wg, T_wo0, [(3, 6)], support_z=0.0)
    np.testing.assert_allclose(T_wo_s[7, :3, 3], [0.5, 0.1, 0.0], atol=1e-12)


def test_wrist_T_obj_cam_frozen_after_grasp():
    T_wg = _gripper_path()
    T_gc = se3.make_T(se3.euler_xyz_to_R(np.array([0.2, 0, 0])), [0, -0.05, -0.08])
    T_wc = pc.T_world_cam_wrist(T_wg, T_gc)
    np.testing.assert_allclose(T_wc[2], T_wg[2] @ T_gc)
    T_wo, _ = pc.object_trajectory(T_wg, se3.make_T(np.eye(3), [0.5, 0, 0]), [(3, 6)])
    T_oc = pc.T_obj_cam(T_wo, T_wc)
    for t in (4, 5):  # eq. 3: T_obj_cam(t) = T_obj_cam(t_grasp) while held
        np.testing.assert_allclose(T_oc[t], T_oc[3], atol=1e-12)
    # hand-derived at t=0: object at (0.5,0,0) with identity rotation -> T_obj_cam = T_world_cam shifted by -0.5 in x
    expected = T_wc[0].copy()
    expected[0, 3] -= 0.5
    np.testing.assert_allclose(T_oc[0], expected, atol=1e-12)


def test_closing_far_from_object_does_not_attach():
    T_wg = _gripper_path()
    T_wo0 = se3.make_T(np.eye(3), [0.9, 0.5, 0.0])
    T_wo, events = pc.object_trajectory(T_wg, T_wo0, [(3, 6)], attach_radius_m=0.1)
    assert not events[0].attached
    np.testing.assert_allclose(T_wo, np.repeat(T_wo0[None], len(T_wg), 0))


def test_estimate_T_world_obj0_from_grasp():
    T_wg = se3.make_T(se3.rot_z(0.7) @ se3.euler_xyz_to_R(np.array([np.pi, 0, 0])), [0.4, -0.2, 0.11])
    T_wo = pc.estimate_T_world_obj0(T_wg, support_z=0.02)
    np.testing.assert_allclose(T_wo[:3, 3], [0.4, -0.2, 0.02])
    np.testing.assert_allclose(T_wo[:3, :3], se3.rot_z(0.7), atol=1e-12)
    with pytest.raises(ValueError, match="vertical"):
        pc.estimate_T_world_obj0(T_wg, 0.0, yaw_axis=2)


def test_pose_noise_is_seeded_and_small():
    T = np.repeat(np.eye(4)[None], 50, 0)
    a = pc.add_pose_noise(T, np.random.default_rng(3), 0.002, 0.01)
    b = pc.add_pose_noise(T, np.random.default_rng(3), 0.002, 0.01)
    np.testing.assert_array_equal(a, b)
    assert 0 < np.abs(a[:, :3, 3]).max() < 0.02


def test_bad_interval_and_bad_pose():
    T_wg = _gripper_path()
    with pytest.raises(ValueError, match="outside"):
        pc.object_trajectory(T_wg, np.eye(4), [(5, 99)])
    bad = T_wg.copy()
    bad[2, 0, 0] = 3.0
    with pytest.raises(ValueError, match="T_world_gripper: matrix 2"):
        pc.object_trajectory(bad, np.eye(4), [])
