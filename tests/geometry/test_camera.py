import numpy as np
import pytest

from nerfaug.geometry import camera, se3


def test_d455_fov_and_centre():
    intr = camera.d455_intrinsics(128, 128)
    assert intr.cx == 64 and intr.cy == 64
    np.testing.assert_allclose(2 * np.degrees(np.arctan(64 / intr.fy)), 65.0)


def test_pixel_centre_convention():
    intr = camera.Intrinsics(4, 2, 10.0, 10.0, 2.0, 1.0)
    uv = camera.pixel_centers(intr)
    np.testing.assert_array_equal(uv[0, 0], [0.5, 0.5])
    np.testing.assert_array_equal(uv[1, 3], [3.5, 1.5])
    d = camera.rays_cam(intr)
    np.testing.assert_allclose(d[0, 0], [-0.15, -0.05, 1.0])  # (0.5 - 2) / 10, (0.5 - 1) / 10


@pytest.mark.parametrize("dist", [(), (0.1, -0.05, 0.001, -0.002), (-0.2, 0.05, 0.0, 0.001, 0.01)])
def test_project_unproject_round_trip(dist):
    intr = camera.Intrinsics(128, 96, 100.0, 101.0, 63.2, 48.7, dist)
    rng = np.random.default_rng(1)
    p = np.stack([rng.uniform(-0.3, 0.3, 200), rng.uniform(-0.2, 0.2, 200), rng.uniform(0.3, 2.0, 200)], axis=1)
    uv = camera.project(intr, p)
    np.testing.assert_allclose(camera.unproject(intr, uv, p[:, 2]), p, atol=1e-7)


def test_rays_hit_the_projected_pixel():
    intr = camera.d455_intrinsics(32, 24)
    T_world_cam = se3.make_T(se3.euler_xyz_to_R(np.array([2.5, 0.2, -0.4])), [0.3, -0.1, 0.8])
    o, d = camera.rays_world(intr, T_world_cam)
    pts_world = o + 0.7 * d  # z-depth 0.7 along every pixel ray
    p_cam = (se3.inv_T(T_world_cam) @ np.concatenate([pts_world, np.ones(pts_world.shape[:-1] + (1,))], -1)[..., None])[..., :3, 0]
    np.testing.assert_allclose(camera.project(intr, p_cam), camera.pixel_centers(intr), atol=1e-9)
    np.testing.assert_allclose(p_cam[..., 2], 0.7)


def test_opencv_opengl_involution_and_axes():
    T = se3.se3_exp(np.array([0.1, 0.2, 0.3, 0.4, -0.5, 0.6]))
    T_gl = camera.T_cam_opencv_to_opengl(T)
    np.testing.assert_allclose(camera.T_cam_opencv_to_opengl(T_gl), T, atol=1e-15)
    np.testing.assert_allclose(T_gl[:3, 2], -T[:3, 2])  # OpenGL looks down its -z
    np.testing.assert_allclose(T_gl[:3, 1], -T[:3, 1])
    np.testing.assert_allclose(T_gl[:3, 3], T[:3, 3])


def test_intrinsics_scaled_and_dict_round_trip():
    intr = camera.Intrinsics(640, 480, 500.0, 500.0, 320.0, 240.0, (0.1, 0.0, 0.0, 0.0))
    s = intr.scaled(128, 96)
    assert (s.fx, s.cx, s.cy) == (100.0, 64.0, 48.0)
    assert camera.Intrinsics.from_dict(intr.to_dict()) == intr


@pytest.mark.parametrize(
    "kw, msg",
    [(dict(width=0), "positive"), (dict(fx=-1.0), "focal"), (dict(dist=(0.1, 0.2)), "dist"), (dict(cx=float("nan")), "finite")],
)
def test_intrinsics_bad_input(kw, msg):
    base = dict(width=8, height=8, fx=5.0, fy=5.0, cx=4.0, cy=4.0, dist=())
    with pytest.raises(ValueError, match=msg):
        camera.Intrinsics(**{**base, **kw})
