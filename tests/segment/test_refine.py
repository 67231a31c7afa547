import cv2
import numpy as np
import pytest

from nerfaug.geometry.camera import d455_intrinsics
from nerfaug.segment.refine import feather, refine_mask, trimap_from_alpha, uncertainty_radius_px


def _scene(shift=(0, 0), H=64, W=64):
    """A green disk on a textured grey-blue background; returns image and the true mask."""
    rng = np.random.default_rng(0)
    img = np.zeros((H, W, 3), np.uint8)
    img[..., 0] = 90 + rng.integers(0, 25, (H, W))
    img[..., 1] = 100 + rng.integers(0, 25, (H, W))
    img[..., 2] = 140 + rng.integers(0, 25, (H, W))
    true = np.zeros((H, W), np.uint8)
    cv2.circle(true, (32 + shift[0], 30 + shift[1]), 12, 1, -1)
    img[true > 0] = (40, 200, 60)
    return img, true


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def test_grabcut_recovers_a_shifted_render():
    img, true = _scene(shift=(4, 3))
    alpha = np.zeros(true.shape, np.float32)
    cv2.circle(alpha, (32, 30), 12, 1.0, -1)  # the render, off by 5 px (pose error)
    assert _iou(alpha > 0.5, true > 0) < 0.65
    out = refine_mask(img, alpha, radius_px=7)
    assert _iou(out > 0, true > 0) > 0.95


def test_band_too_narrow_cannot_absorb_the_error():
    # The band is what lets GrabCut move the boundary: with 1 px it cannot follow a 5 px shift.
    img, true = _scene(shift=(4, 3))
    alpha = np.zeros(true.shape, np.float32)
    cv2.circle(alpha, (32, 30), 12, 1.0, -1)
    assert _iou(refine_mask(img, alpha, radius_px=1) > 0, true > 0) < 0.8


def test_occluder_is_never_object_and_trimap_labels():
    img, true = _scene()
    alpha = true.astype(np.float32)
    occ = np.zeros_like(true)
    occ[25:35, 25:40] = 1  # a finger in front of the object
    tri = trimap_from_alpha(alpha, 3, occluder=occ)
    assert (tri[occ > 0] == cv2.GC_BGD).all()
    assert tri[30, 20] in (cv2.GC_FGD, cv2.GC_PR_FGD) and tri[0, 0] == cv2.GC_BGD
    out = refine_mask(img, alpha, 3, occluder=occ)
    assert out[occ > 0].sum() == 0


def test_uncertainty_radius_hand_derived():
    intr = d455_intrinsics(128, 128)  # f = 100.46 px
    r = uncertainty_radius_px(intr, 0.5, 0.003, 0.0, 0.05, n_sigma=2.0, min_px=0, max_px=100)
    assert r == pytest.approx(2 * 100.4599 * 0.003 / 0.5, rel=1e-4)
    # rotation adds in quadrature: sigma_r * radius = 0.004 m -> hypot(3, 4) mm = 5 mm
    r2 = uncertainty_radius_px(intr, 0.5, 0.003, 0.08, 0.05, n_sigma=2.0, min_px=0, max_px=100)
    assert r2 == pytest.approx(2 * 100.4599 * 0.005 / 0.5, rel=1e-4)
    assert uncertainty_radius_px(intr, 0.01, 0.01, 0, 0, max_px=16) == 16


def test_feather_keeps_interior_and_softens_edges():
    m = np.zeros((1, 16, 16), np.uint8)
    m[0, 4:12, 4:12] = 1
    f = feather(m)
    assert f.dtype == np.uint8 and f[0, 8, 8] == 255 and f[0, 0, 0] == 0
    assert 0 < f[0, 3, 8] < 128 <= f[0, 4, 8]
