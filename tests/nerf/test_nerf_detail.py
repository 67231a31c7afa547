"""Detail-limited rendering: hand-derived factors, the capture's pixel size, and renders against full resolution."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from nerf_synthetic import look_at

from nerfaug.geometry.camera import intrinsics_from_fovy
from nerfaug.geometry.se3 import make_T
from nerfaug.nerf.detail import (_upsample, capture_pixel_m, downscale_factors, model_pixel_m,
                                 render_detail_limited)
from nerfaug.nerf.metrics import psnr


def test_capture_pixel_m_hand_derived():
    T = np.stack([make_T(np.eye(3), [d, 0.0, 0.0]) for d in np.linspace(0.2, 0.4, 11)])
    # distances 0.2, 0.22, ... 0.4 from the origin at fx = 100: the 10th percentile is 0.22 m -> 2.2 mm/px
    assert capture_pixel_m(T, np.full(11, 100.0), np.zeros(3)) == pytest.approx(0.0022)


def test_downscale_factors_hand_derived():
    # pixel_m * fx = 0.2 m: a frame 0.25 m away keeps full resolution, 0.1 m halves it, 0.04 m quarters it
    T = torch.stack([torch.tensor(make_T(np.eye(3), [0.0, 0.0, z]), dtype=torch.float32) for z in (0.25, 0.1, 0.04)])
    f = downscale_factors(T, torch.zeros(3), fx=100.0, pixel_m=0.002)
    assert f.tolist() == [1, 2, 4]
    assert downscale_factors(T, torch.zeros(3), 100.0, 0.002, max_factor=2).tolist() == [1, 2, 2]


def test_upsample_is_premultiplied_no_dark_fringe():
    rgb = torch.zeros(1, 2, 2, 3)
    rgb[..., 0] = 1.0  # red where there is anything
    alpha = torch.tensor([[[1.0, 0.0], [1.0, 0.0]]])
    depth = torch.tensor([[[0.5, 0.0], [0.5, 0.0]]])
    c, a, d = _upsample(rgb, alpha, depth, 4, 4)
    seen = a > 1e-3
    assert torch.allclose(c[seen][:, 0], torch.ones(int(seen.sum())))  # straight colour stays red at the edge
    assert torch.allclose(d[seen], torch.full_like(d[seen], 0.5))
    assert float(a[0, 0, 0]) == 1.0 and float(a[0, 0, 3]) == 0.0 and 0 < float(a[0, 0, 1]) < 1


def test_trained_model_keeps_its_capture_pixel_size(capture, trained):
    model, _ = trained
    lo, hi = model.bbox
    centre = (model.T_world_obj_capture @ np.append(0.5 * (lo + hi), 1.0))[:3]
    train = model.provenance["capture"]["train_frames"]
    want = capture_pixel_m(capture.T_world_cam[train], np.array([capture.intrinsics[i].fx for i in train]), centre)
    assert model_pixel_m(model) == pytest.approx(want)
    assert model_pixel_m(type("M", (), {"provenance": {}})()) is None


def test_near_frames_render_coarser_and_agree_with_full_resolution(trained):
    model, _ = trained
    intr = intrinsics_from_fovy(64, 64, 60.0)
    lo, hi = model.bbox
    centre = 0.5 * (lo + hi)
    T_far = look_at(centre + np.array([0.0, -0.5, 0.3]), centre)
    T_near = look_at(centre + np.array([0.0, -0.10, 0.05]), centre)
    T = torch.tensor(np.stack([T_far, T_near]), dtype=torch.float32)
    pixel_m = 0.25 / intr.fx  # as if the capture had seen it from 0.25 m: the near view (0.112 m) halves
    f = downscale_factors(T, torch.tensor(centre, dtype=torch.float32), intr.fx, pixel_m)
    assert f.tolist() == [1, 2]
    rgb, alpha, depth = render_detail_limited(model, intr, T, pixel_m)
    ref_rgb, ref_alpha, ref_depth = model.render(intr, T)
    # the far frame is the full-resolution render (alone: a batch's splat kernel follows its nearest frame)
    far_rgb, far_alpha, _ = model.render(intr, T[:1])
    assert torch.equal(rgb[0], far_rgb[0]) and torch.equal(alpha[0], far_alpha[0])
    comp = lambda c, a: c * a[..., None]  # noqa: E731
    assert float(psnr(comp(rgb[1], alpha[1]), comp(ref_rgb[1], ref_alpha[1]))) > 24.0
    inter = ((alpha[1] > 0.5) & (ref_alpha[1] > 0.5)).sum()
    union = ((alpha[1] > 0.5) | (ref_alpha[1] > 0.5)).sum()
    assert float(inter / union) > 0.95
    both = (alpha[1] > 0.5) & (ref_alpha[1] > 0.5)
    assert float((depth[1][both] - ref_depth[1][both]).abs().median()) < 2e-3
    same = render_detail_limited(model, intr, T, None)
    assert torch.equal(same[0], ref_rgb)
