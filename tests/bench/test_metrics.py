"""Benchmark metrics: hand-derived PSNR, SSIM against a slow per-window reference, IoU, region PSNR, dilation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nerfaug.bench.metrics import (dilate, error_split, frame_fidelity, mask_iou, masked_sq_error, psnr, psnr_from_mse,
                                   ssim)


def _ssim_slow(a: np.ndarray, b: np.ndarray, window: int = 11, sigma: float = 1.5) -> float:
    """SSIM by its definition: a gaussian-weighted mean, variance and covariance in every valid window."""
    x = np.arange(window) - (window - 1) / 2
    g = np.exp(-x ** 2 / (2 * sigma ** 2))
    w = np.outer(g, g) / np.outer(g, g).sum()
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    H, W, C = a.shape
    vals = []
    for ch in range(C):
        for i in range(H - window + 1):
            for j in range(W - window + 1):
                pa, pb = a[i:i + window, j:j + window, ch], b[i:i + window, j:j + window, ch]
                ma, mb = (w * pa).sum(), (w * pb).sum()
                va, vb = (w * (pa - ma) ** 2).sum(), (w * (pb - mb) ** 2).sum()
                cab = (w * (pa - ma) * (pb - mb)).sum()
                vals.append((2 * ma * mb + c1) * (2 * cab + c2) / ((ma ** 2 + mb ** 2 + c1) * (va + vb + c2)))
    return float(np.mean(vals))


def test_psnr_of_a_known_mse():
    a = torch.zeros(8, 8, 3)
    b = a.clone()
    b[:2] = 0.2  # a quarter of the values off by 0.2: mse = 0.01, PSNR = 20 dB
    assert float(psnr(a, b)) == pytest.approx(20.0, abs=1e-4)
    assert psnr_from_mse(0.01) == pytest.approx(20.0)
    assert psnr_from_mse(1e-4) == pytest.approx(40.0)
    assert psnr_from_mse(0.0) == math.inf and math.isnan(psnr_from_mse(float("nan")))


def test_ssim_identity_and_against_the_slow_reference():
    rng = np.random.default_rng(0)
    a = rng.random((16, 18, 3))
    b = np.clip(a + 0.15 * rng.standard_normal(a.shape), 0, 1)
    ta, tb = torch.from_numpy(a).float(), torch.from_numpy(b).float()
    assert float(ssim(ta, ta)) == pytest.approx(1.0, abs=1e-6)
    assert float(ssim(ta, tb)) == pytest.approx(_ssim_slow(a.astype(np.float32), b.astype(np.float32)), abs=1e-5)


def test_iou_by_hand():
    a, b = np.zeros((4, 4)), np.zeros((4, 4))
    a[:, :2], b[:, 1:3] = 1, 1  # 8 and 8 pixels, 4 shared: IoU = 4 / 12
    assert float(mask_iou(torch.from_numpy(a), torch.from_numpy(b))) == pytest.approx(1 / 3)


def test_masked_sq_error_counts_only_the_region():
    a = np.zeros((2, 4, 4, 3), np.uint8)
    b = a.copy()
    b[0, 0, 0] = 51  # 0.2 in every channel of one pixel
    b[1, 3, 3] = 255  # outside the mask: must not count
    m = np.zeros((2, 4, 4), bool)
    m[0, :2, :2] = True  # 4 pixels x 3 channels
    sse, n = masked_sq_error(a, b, m)
    assert n == 12 and sse == pytest.approx(3 * 0.2 ** 2)
    assert psnr_from_mse(sse / n) == pytest.approx(10 * math.log10(1 / 0.01))
    with pytest.raises(ValueError, match="masked_sq_error"):
        masked_sq_error(a, b, m[0])


def test_dilate_grows_by_px():
    m = np.zeros((9, 9), bool)
    m[4, 4] = True
    assert dilate(m, 0).sum() == 1 and dilate(m, 2).sum() == 25 and dilate(m[None], 1).shape == (1, 9, 9)
    with pytest.raises(ValueError):
        dilate(m, -1)


def test_frame_fidelity_by_hand():
    gt = np.full((2, 16, 16, 3), 100, np.uint8)
    pred = gt.copy()
    pred[:, 4:8, 4:8] = 151  # 16 pixels off by 0.2 in every channel, both frames
    gm = np.zeros((2, 16, 16), np.uint8)
    gm[:, 4:8, 4:8] = 255
    pm = np.zeros_like(gm)
    pm[:, 4:8, 4:6] = 255  # half the GT mask: IoU 0.5
    r = frame_fidelity(pred, gt, pm, gm, dilate_px=0)
    assert r["region_psnr"] == pytest.approx(psnr_from_mse(0.04))  # the region is exactly the changed pixels
    assert r["psnr"] == pytest.approx(psnr_from_mse(0.04 * 16 / 256), abs=1e-3)
    assert r["iou"] == pytest.approx(0.5) and r["iou_frames"] == 2 and (r["inter"], r["union"]) == (16, 32)
    grown = frame_fidelity(pred, gt, pm, gm, dilate_px=1)
    assert grown["region_count"] == 2 * 36 * 3 and grown["region_psnr"] > r["region_psnr"]
    empty = frame_fidelity(gt, gt, np.zeros_like(gm), np.zeros_like(gm))
    assert math.isnan(empty["iou"]) and empty["iou_frames"] == 0 and math.isnan(empty["region_psnr"])
    assert math.isnan(empty["psnr"]) and empty["object_frames"] == 0  # nothing in view: nothing to score
    pm2, gm2 = pm.copy(), gm.copy()
    pm2[1], gm2[1] = 0, 0
    pred2 = pred.copy()
    pred2[1] = gt[1]  # frame 1: no object in view, identical (120 dB): left out of the mean
    one = frame_fidelity(pred2, gt, pm2, gm2, dilate_px=0)
    assert one["object_frames"] == 1 and one["psnr"] == pytest.approx(r["psnr"], abs=1e-3)
    assert one["ssim"] == pytest.approx(r["ssim"]) and len(one["per_frame_psnr"]) == 2
    with pytest.raises(ValueError, match="uint8"):
        frame_fidelity(pred.astype(np.float32), gt, pm, gm)


def test_error_split_by_hand():
    gt = np.full((2, 8, 8, 3), 100, np.uint8)
    pred = gt.copy()
    pred[:, 0, 0] = 151  # object: 1 px off by 0.2 a frame
    pred[:, 0, 1] = 202  # fill (also in the gripper mask: the fill comes first): 1 px off by 0.4
    pred[:, 5, 5] = 151  # gripper: 1 px
    pred[:, 7, 7] = 125  # rest: 1 px off by 25/255
    pm, om, grip = (np.zeros((2, 8, 8), np.uint8) for _ in range(3))
    gm = pm.copy()
    pm[:, 0, 0] = 255
    om[:, 0, :2] = 255  # overlaps the object: only (0, 1) is fill
    grip[:, 0, 1], grip[:, 5, 5] = 255, 255
    pm[1], gm[1] = 0, 0  # frame 1: no novel object in view, left out
    r = error_split(pred, gt, pm, gm, om, grip, dilate_px=0)
    e = 51 / 255
    assert r["sse"]["object"] == pytest.approx(3 * e ** 2) and r["count"]["object"] == 3
    assert r["sse"]["fill"] == pytest.approx(3 * (2 * e) ** 2) and r["count"]["fill"] == 3
    assert r["sse"]["gripper"] == pytest.approx(3 * e ** 2) and r["count"]["gripper"] == 3
    assert r["sse"]["rest"] == pytest.approx(3 * (25 / 255) ** 2) and r["count"]["rest"] == 3 * 61
    whole, _ = masked_sq_error(pred[:1], gt[:1], np.ones((1, 8, 8), bool))
    assert sum(r["sse"].values()) == pytest.approx(whole)  # the regions tile the frames
    grown = error_split(pred, gt, pm, gm, om, grip, dilate_px=1)  # the object now takes (0, 1) too
    assert grown["sse"]["fill"] == 0 and grown["sse"]["object"] == pytest.approx(3 * e ** 2 + 3 * (2 * e) ** 2)
    with pytest.raises(ValueError, match="four masks"):
        error_split(pred, gt, pm, gm, om[:1], grip)
