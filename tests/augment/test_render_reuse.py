"""Render reuse: pose grouping by hand, the depth warp against hand-derived shifts."""

from __future__ import annotations

import numpy as np
import torch

from nerfaug.augment.render_reuse import repeated_poses, warp_render
from nerfaug.geometry.camera import Intrinsics
from nerfaug.geometry.se3 import make_T

INTR = Intrinsics(32, 24, 40.0, 40.0, 16.0, 12.0)


def test_repeated_poses_groups_exact_repeats_only():
    a, b = make_T(np.eye(3), [0.1, 0.0, 0.3]), make_T(np.eye(3), [0.1, 0.01, 0.3])
    T = np.stack([a, b, a, a + 1e-9, b, make_T(np.eye(3), [0.0, 0.0, 0.5])])
    groups = sorted(g.tolist() for g in repeated_poses(T))
    assert groups == [[0, 2, 3], [1, 4]]  # the last pose is alone: rendered per frame
    assert repeated_poses(T, min_frames=3)[0].tolist() == [0, 2, 3]


def _pattern():
    g = torch.Generator().manual_seed(0)
    rgb = torch.rand(INTR.height, INTR.width, 3, generator=g)
    alpha = torch.zeros(INTR.height, INTR.width)
    alpha[6:18, 8:24] = 1.0
    depth = torch.where(alpha > 0, torch.full_like(alpha, 0.5), torch.zeros_like(alpha))
    return rgb, alpha, depth


def test_identity_warp_returns_the_render():
    rgb, alpha, depth = _pattern()
    c, a, d = warp_render(rgb, alpha, depth, INTR, np.eye(4)[None])
    torch.testing.assert_close(a[0], alpha)
    torch.testing.assert_close(d[0], depth)
    m = alpha > 0
    torch.testing.assert_close(c[0][m], rgb[m])


def test_a_sideways_camera_shifts_a_plane_by_f_dx_over_z():
    """A plane at z = 0.5 m, the target camera 2.5 cm to the right of camera 0 (in camera 0's frame): the image
    moves left by f * dx / z = 40 * 0.025 / 0.5 = 2 px, exactly, so bilinear sampling lands on pixel centres."""
    rgb, alpha, depth = _pattern()
    c, a, d = warp_render(rgb, alpha, depth, INTR, make_T(np.eye(3), [0.025, 0.0, 0.0])[None])
    torch.testing.assert_close(a[0, :, :-2], alpha[:, 2:])
    torch.testing.assert_close(c[0, 6:18, 6:22], rgb[6:18, 8:24])
    torch.testing.assert_close(d[0, 6:18, 6:22], depth[6:18, 8:24])
    assert float(a[0, :, 22:].sum()) == 0.0  # what camera 0 did not render stays empty
