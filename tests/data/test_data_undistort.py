"""OPENCV captures undistorted to PINHOLE: a synthetic distorted checkerboard lands where pinhole projection says."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from nerfaug.data import read_capture
from nerfaug.data.nerfstudio import undistort_maps
from nerfaug.geometry.camera import Intrinsics, project
from nerfaug.geometry.se3 import euler_xyz_to_R

INTR = Intrinsics(320, 240, 210.0, 205.0, 163.5, 118.0, (-0.28, 0.07, 0.0015, -0.001, 0.0))
SQUARE, COLS, ROWS = 0.055, 9, 7  # squares; (COLS-1) x (ROWS-1) inner corners
R_cam_board = euler_xyz_to_R(np.array([0.15, -0.2, 0.05]))  # a slightly tilted board...
t_cam_board = np.array([-COLS / 2 * SQUARE, -ROWS / 2 * SQUARE, 0.5])  # ...0.5 m in front of the camera


def board_to_cam(xy: np.ndarray) -> np.ndarray:
    """Board-plane points [..., 2] (metres, board frame z = 0) -> camera frame [..., 3]."""
    return np.einsum("ij,...j->...i", R_cam_board[:, :2], xy) + t_cam_board


def invert_distortion(intr: Intrinsics, uv: np.ndarray) -> np.ndarray:
    """uv [..., 2] distorted pixels -> undistorted normalised xy, by fixed-point iteration, checked with `project`."""
    xd = (uv - [intr.cx, intr.cy]) / [intr.fx, intr.fy]
    k1, k2, p1, p2, k3 = intr.dist
    x, y = xd[..., 0].copy(), xd[..., 1].copy()
    for _ in range(20):
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
        x = (xd[..., 0] - 2 * p1 * x * y - p2 * (r2 + 2 * x * x)) / radial
        y = (xd[..., 1] - p1 * (r2 + 2 * y * y) - 2 * p2 * x * y) / radial
    xy = np.stack([x, y], axis=-1)
    back = project(intr, np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1))
    assert np.abs(back - uv).max() < 1e-6  # converged
    return xy


def render_distorted(intr: Intrinsics, ss: int = 3) -> np.ndarray:
    """The checkerboard as the distorted camera sees it, anti-aliased by ss x ss supersampling (uint8 [H, W, 3])."""
    off = (np.arange(ss) + 0.5) / ss
    u = (np.arange(intr.width)[:, None] + off[None]).reshape(-1)
    v = (np.arange(intr.height)[:, None] + off[None]).reshape(-1)
    uv = np.stack(np.meshgrid(u, v), axis=-1)  # [H*ss, W*ss, 2], our pixel convention (centres at +0.5)
    xy = invert_distortion(intr, uv)
    d = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)  # rays, z = 1
    n = R_cam_board[:, 2]
    s = (n @ t_cam_board) / (d @ n)  # ray-plane intersection
    local = np.einsum("ji,...j->...i", R_cam_board, d * s[..., None] - t_cam_board)[..., :2] / SQUARE
    inside = (local[..., 0] >= 0) & (local[..., 0] < COLS) & (local[..., 1] >= 0) & (local[..., 1] < ROWS)
    black = inside & ((np.floor(local[..., 0]) + np.floor(local[..., 1])) % 2 == 0)
    grey = np.where(black, 30.0, 225.0)
    img = grey.reshape(intr.height, ss, intr.width, ss).mean(axis=(1, 3))
    return np.repeat(np.round(img).astype(np.uint8)[..., None], 3, axis=2)


def expected_corners_pinhole() -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(1, COLS), np.arange(1, ROWS))
    pts = board_to_cam(np.stack([gx, gy], axis=-1).reshape(-1, 2) * SQUARE)
    return project(INTR.undistorted(), pts)  # [N, 2], our convention


def detect_corners(img: np.ndarray) -> np.ndarray:
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    ok, c = cv2.findChessboardCorners(gray, (COLS - 1, ROWS - 1))
    assert ok, "checkerboard not found"
    c = cv2.cornerSubPix(gray, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4))
    return c.reshape(-1, 2) + 0.5  # OpenCV's pixel centres are integers; ours are at +0.5


def nearest_error(found: np.ndarray, expected: np.ndarray) -> np.ndarray:
    return np.linalg.norm(found[:, None] - expected[None], axis=-1).min(axis=1)


@pytest.fixture(scope="module")
def distorted_capture(tmp_path_factory):
    root = tmp_path_factory.mktemp("cb")
    (root / "images").mkdir()
    img = render_distorted(INTR)
    cv2.imwrite(str(root / "images/frame_00001.png"), img[..., ::-1])
    k1, k2, p1, p2, k3 = INTR.dist
    meta = {"camera_model": "OPENCV", "fl_x": INTR.fx, "fl_y": INTR.fy, "cx": INTR.cx, "cy": INTR.cy,
            "w": INTR.width, "h": INTR.height, "k1": k1, "k2": k2, "p1": p1, "p2": p2, "k3": k3,
            "frames": [{"file_path": "images/frame_00001.png", "transform_matrix": np.eye(4).tolist()}]}
    (root / "transforms.json").write_text(json.dumps(meta))
    return root, img


def test_undistorted_checkerboard_matches_pinhole_projection(distorted_capture):
    root, raw = distorted_capture
    cap = read_capture(root, undistort=True)
    assert cap.intrinsics[0] == INTR.undistorted() and cap.images.shape == (1, 240, 320, 3)
    expected = expected_corners_pinhole()
    err = nearest_error(detect_corners(cap.images[0]), expected)
    print(f"undistorted corner error: max {err.max():.3f} px, median {np.median(err):.3f} px")
    assert len(err) == len(expected) and err.max() < 0.5, err.max()
    raw_err = nearest_error(detect_corners(raw), expected)  # the same check fails without undistortion
    assert raw_err.max() > 3.0, raw_err.max()


def test_undistort_false_keeps_the_raw_image(distorted_capture):
    root, raw = distorted_capture
    cap = read_capture(root, undistort=False)
    assert cap.intrinsics[0] == INTR and np.array_equal(cap.images[0], raw)


def test_undistort_maps_follow_the_distortion_model():
    """Each undistorted pixel centre samples the distorted image exactly where `project` puts its ray."""
    map_x, map_y = undistort_maps(INTR)
    rng = np.random.default_rng(0)
    i, j = rng.integers(0, INTR.height, 200), rng.integers(0, INTR.width, 200)
    K = INTR.undistorted()
    rays = np.stack([(j + 0.5 - K.cx) / K.fx, (i + 0.5 - K.cy) / K.fy, np.ones(200)], axis=-1)
    want = project(INTR, rays)  # our convention
    got = np.stack([map_x[i, j], map_y[i, j]], axis=-1) + 0.5
    np.testing.assert_allclose(got, want, atol=2e-3)
