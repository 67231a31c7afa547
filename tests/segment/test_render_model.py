"""The original object's render in erase: each distinct pose once, copied to the frames that share it."""

import numpy as np
import torch

from nerfaug.geometry import camera, se3
from nerfaug.segment.object_masks import render_model


class PoseColour:
    """A model whose render encodes its pose (so a frame given another frame's render would show), counting calls."""

    def __init__(self):
        self.rendered = 0

    def render(self, intr, T_obj_cam):
        self.rendered += len(T_obj_cam)
        B = len(T_obj_cam)
        t = T_obj_cam[:, :3, 3]
        rgb = (t[:, None, None, :] * 0.5 + 0.5).expand(B, intr.height, intr.width, 3)
        alpha = torch.full((B, intr.height, intr.width), 0.5) + 0.1 * t[:, :1, None]
        return rgb.clamp(0, 1), alpha, alpha * 2


def test_each_distinct_pose_is_rendered_once():
    intr = camera.Intrinsics(6, 4, 5.0, 5.0, 3.0, 2.0)
    poses = [se3.make_T(np.eye(3), [x, 0.1, 0.4]) for x in (0.0, 0.2, -0.3)]
    T = np.stack([poses[i] for i in (0, 0, 1, 0, 2, 2, 1)])
    m = PoseColour()
    rgb, alpha, depth = render_model(m, intr, T, chunk=2)
    assert m.rendered == 3
    ref = PoseColour()
    for t in range(len(T)):
        r1, a1, d1 = render_model(ref, intr, T[t:t + 1], chunk=1)
        np.testing.assert_array_equal(rgb[t], r1[0])
        np.testing.assert_array_equal(alpha[t], a1[0])
        np.testing.assert_array_equal(depth[t], d1[0])
    assert len(np.unique(alpha[:, 0, 0])) == 3
    empty = render_model(m, intr, T[:0], chunk=2)
    assert [a.shape[0] for a in empty] == [0, 0, 0]
