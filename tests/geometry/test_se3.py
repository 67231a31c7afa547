import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nerfaug.geometry import se3

vec3 = arrays(np.float64, 3, elements=st.floats(-3.0, 3.0))
vec6 = arrays(np.float64, 6, elements=st.floats(-2.0, 2.0))


def test_rotvec_hand_derived():
    R = se3.rotvec_to_R(np.array([0, 0, np.pi / 2]))
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(se3.R_to_quat_wxyz(R), [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)


def test_quat_order_helpers():
    q_wxyz = np.array([0.5, 0.5, -0.5, 0.5])
    np.testing.assert_array_equal(se3.quat_wxyz_to_xyzw(q_wxyz), [0.5, -0.5, 0.5, 0.5])
    np.testing.assert_array_equal(se3.quat_xyzw_to_wxyz(se3.quat_wxyz_to_xyzw(q_wxyz)), q_wxyz)


def test_euler_matches_composition():
    rpy = np.array([0.3, -0.7, 1.9])
    Rx = se3.rotvec_to_R(np.array([rpy[0], 0, 0]))
    Ry = se3.rotvec_to_R(np.array([0, rpy[1], 0]))
    Rz = se3.rotvec_to_R(np.array([0, 0, rpy[2]]))
    np.testing.assert_allclose(se3.euler_xyz_to_R(rpy), Rz @ Ry @ Rx, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(vec3)
def test_rotvec_round_trip(v):
    if np.linalg.norm(v) > np.pi - 1e-3:  # the log's range is angle <= pi
        v = v / np.linalg.norm(v) * (np.pi - 1e-3)
    R = se3.rotvec_to_R(v)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(se3.R_to_rotvec(R), v, atol=1e-8)
    np.testing.assert_allclose(se3.quat_wxyz_to_R(se3.R_to_quat_wxyz(R)), R, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(vec6, vec6)
def test_se3_group_laws(a, b):
    Ta, Tb = se3.se3_exp(a), se3.se3_exp(b)
    np.testing.assert_allclose(se3.inv_T(Ta) @ Ta, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(se3.inv_T(Ta @ Tb), se3.inv_T(Tb) @ se3.inv_T(Ta), atol=1e-10)
    np.testing.assert_allclose(se3.se3_exp(se3.se3_log(Ta)), Ta, atol=1e-9)
    se3.validate_T(Ta @ Tb, "product")


def test_se3_exp_pure_translation_and_rotation():
    T = se3.se3_exp(np.array([0.1, -0.2, 0.3, 0, 0, 0]))
    np.testing.assert_allclose(T[:3, 3], [0.1, -0.2, 0.3])
    T = se3.se3_exp(np.array([1.0, 0, 0, 0, 0, np.pi]))  # screw: half turn while moving along x
    np.testing.assert_allclose(T[:3, 3], [0, 2 / np.pi, 0], atol=1e-12)


def test_interpolate_endpoints_and_midpoint():
    T0 = se3.make_T(np.eye(3), [0, 0, 0])
    T1 = se3.make_T(se3.rot_z(np.pi / 2), [1, 2, 3])
    np.testing.assert_allclose(se3.interpolate_T(T0, T1, 0.0), T0, atol=1e-12)
    np.testing.assert_allclose(se3.interpolate_T(T0, T1, 1.0), T1, atol=1e-12)
    mid = se3.interpolate_T(T0, T1, 0.5)
    np.testing.assert_allclose(mid[:3, :3], se3.rot_z(np.pi / 4), atol=1e-12)
    np.testing.assert_allclose(mid[:3, 3], [0.5, 1, 1.5])


def test_pose_noise_statistics():
    rng = np.random.default_rng(0)
    N = se3.sample_pose_noise(rng, 4000, 0.005, np.deg2rad(1.0))
    xi = se3.se3_log(N)
    np.testing.assert_allclose(xi[:, :3].std(axis=0), 0.005, rtol=0.1)
    np.testing.assert_allclose(xi[:, 3:].std(axis=0), np.deg2rad(1.0), rtol=0.1)
    assert np.all(np.abs(xi.mean(axis=0)) < 5e-4)
    with pytest.raises(ValueError, match="sigma"):
        se3.sample_pose_noise(rng, 3, -1.0, 0.0)


@pytest.mark.parametrize(
    "bad, msg",
    [
        (np.eye(3), "4x4"),
        (np.diag([2.0, 1, 1, 1]), "not rigid"),
        (np.diag([1.0, 1, -1, 1]), "det"),
        (np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]), "last row"),
        (np.full((4, 4), np.nan), "NaN"),
    ],
)
def test_validate_T_rejects(bad, msg):
    with pytest.raises(ValueError, match=msg):
        se3.validate_T(bad, "T_test")
