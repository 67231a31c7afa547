"""capture writes a transforms.json capture that nerfaug.data reads back, with an ROI and GT beside it."""

import json

import numpy as np

from nerfaug.data.capture import read_capture
from nerfaug.geometry.camera import project
from nerfaug.geometry.se3 import inv_T
from nerfaug.sim.capture import FAR_FILL, NEAR_FILL, CaptureConfig, capture
from nerfaug.sim.objects import get_object
from nerfaug.sim.scene import SUPPORT_Z


def test_capture_round_trip(tmp_path):
    out = capture(CaptureConfig(out=tmp_path / "cap", object="blue_cylinder", views=8, width=40, height=40))
    cap = read_capture(out)
    assert len(cap) == 8 and cap.images.shape == (8, 40, 40, 3) and cap.masks is None  # GT masks are not mask_path
    assert abs(cap.roi.support_z - SUPPORT_Z) < 1e-9
    gt = json.loads((out / "gt_object.json").read_text())
    T_wo = np.array(gt["T_world_obj"])
    centre = T_wo[:3, 3] + [0, 0, 0.045]
    np.testing.assert_allclose(cap.roi.T_world_obj, T_wo)  # the oriented box is in the object's own frame
    centre_obj = (inv_T(T_wo) @ np.r_[centre, 1])[:3]
    assert (cap.roi.box_min < centre_obj).all() and (centre_obj < cap.roi.box_max).all()
    import cv2

    dists = np.linalg.norm(cap.T_world_cam[:, :3, 3] - centre, axis=1)
    near, far = sorted(set(np.round(dists, 6)))  # two rings, framed by the object's size
    obj = get_object("blue_cylinder")
    radius = 0.5 * np.linalg.norm(obj.bounds_max - obj.bounds_min)
    tan_half = 20 / cap.intrinsics[0].fy  # 40 px high
    np.testing.assert_allclose([radius / (near * tan_half), radius / (far * tan_half)], [NEAR_FILL, FAR_FILL], atol=1e-5)
    assert cap.extra_meta["distances_m"] == [round(near, 4), round(far, 4)]
    for i in range(8):
        mask = cv2.imread(str(out / "gt_masks" / f"frame_{i + 1:05d}.png"), cv2.IMREAD_GRAYSCALE)
        rgba = cv2.imread(str(out / "gt_object_rgba" / f"frame_{i + 1:05d}.png"), cv2.IMREAD_UNCHANGED)
        v, u = np.nonzero(mask)
        assert len(u) > 10 and rgba.shape == (40, 40, 4) and (rgba[..., 3] > 0).sum() >= len(u)
        uv = project(cap.intrinsics[i], (inv_T(cap.T_world_cam[i]) @ np.r_[centre, 1])[:3])
        # the object is where the pose says (its centroid moves off the centre's projection when it fills the view)
        assert np.abs(uv - [u.mean() + 0.5, v.mean() + 0.5]).max() < 6
        # the object-only render is lit like the lab: it matches the capture on the object's inner pixels
        inner = cv2.erode((mask > 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        if inner.any():
            diff = np.abs(rgba[..., :3][..., ::-1].astype(int) - cap.images[i].astype(int))[inner]
            assert diff.mean() < 2.0
