"""Object masks from an RGB-D capture: a hand-built depth map, and the lab's white plate on its wooden table."""

from __future__ import annotations

import numpy as np
import pytest

from nerfaug.data.capture import ROI, Capture
from nerfaug.data.errors import CaptureError
from nerfaug.geometry.camera import Intrinsics
from nerfaug.geometry.se3 import make_T
from nerfaug.nerf.prepare import masks_from_depth


def _top_down(depth: np.ndarray, roi: ROI) -> Capture:
    H, W = depth.shape
    T = make_T(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.5])  # 0.5 m above the table, looking straight down
    intr = Intrinsics(W, H, 20.0, 20.0, W / 2, H / 2)
    return Capture(np.zeros((1, H, W, 3), np.uint8), T[None], [intr], roi=roi, depths=depth[None].astype(np.float32))


def test_hand_built_depth_map():
    depth = np.full((20, 20), 0.5)  # the table, at z = 0
    depth[8:12, 8:12] = 0.49  # a 1 cm tall box in the middle
    depth[9, 9] = 0.0  # unknown depth is not the object
    depth[8:12, 0:2] = 0.45  # something tall outside the ROI (x < -0.05 m)
    depth[0:2, 8:12] = 0.4995  # 0.5 mm proud: under the height threshold (a table texture's relief)
    roi = ROI(np.array([-0.05, -0.05, 0.0]), np.array([0.05, 0.05, 0.1]), support_z=0.0)
    want = np.zeros((20, 20), bool)
    want[8:12, 8:12] = True
    want[9, 9] = False
    got = masks_from_depth(_top_down(depth, roi), 0.002, grow_px=0)[0] > 0
    np.testing.assert_array_equal(got, want)
    grown = masks_from_depth(_top_down(depth, roi), 0.002, grow_px=1)[0] > 0
    assert grown[7:13, 7:13].all() and grown.sum() == 36


def test_needs_depths_and_an_roi():
    roi = ROI(np.array([-0.05, -0.05, 0.0]), np.array([0.05, 0.05, 0.1]), support_z=0.0)
    cap = _top_down(np.full((8, 8), 0.5), roi)
    with pytest.raises(CaptureError, match="depths"):
        masks_from_depth(Capture(cap.images, cap.T_world_cam, cap.intrinsics, roi=roi))


def test_depth_masks_match_the_true_masks_and_reach_training(capture):
    import nerf_synthetic as S
    from conftest import tiny_config

    from nerfaug.nerf.evaluate import evaluate_views
    from nerfaug.nerf.train import train_object

    rgbd = S.make_capture(n=24, size=40, seed=0, masks=False, depths=True)
    m = masks_from_depth(rgbd, 0.002, grow_px=0) > 0
    gt = capture.masks > 0
    assert (m & gt).sum() / (m | gt).sum() > 0.9
    model = train_object(rgbd, tiny_config())
    prov = model.provenance["capture"]
    assert prov["masks_from_depth"] and prov["used_masks"]
    frames = prov["holdout_frames"]
    res = evaluate_views(model, capture, frames, tuple(np.stack(x).astype(np.float32) for x in zip(
        *(S.render_object(capture.T_world_cam[i], capture.intrinsics[i]) for i in frames))))
    assert res["iou"] > 0.8, res
    off = train_object(rgbd, tiny_config(masks_from_depth=False, steps=2))
    assert not off.provenance["capture"]["masks_from_depth"] and not off.provenance["capture"]["used_masks"]


def test_lab_white_plate_masks_from_depth_match_its_true_pixels(tmp_path):
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import cv2

    from nerfaug.data.capture import read_capture
    from nerfaug.sim.capture import CaptureConfig, capture

    out = capture(CaptureConfig(out=tmp_path / "cap", object="white_plate", views=8, width=64, height=64, depth=True))
    cap = read_capture(out)
    masks = masks_from_depth(cap, 0.002, grow_px=0) > 0
    ious = []
    for i in range(len(cap)):
        gt = cv2.imread(str(out / "gt_masks" / f"frame_{i + 1:05d}.png"), cv2.IMREAD_GRAYSCALE) > 0
        ious.append((masks[i] & gt).sum() / max(1, (masks[i] | gt).sum()))
    assert min(ious) > 0.85, ious
