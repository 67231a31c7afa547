"""The augment bench's diagnostics: region shares pooled over episodes, the redrawn fingers' opening error."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from nerfaug.bench.augment_bench import _finger_error_m, _pool_fingers, _shares, psnr_without


def test_shares_pool_the_squared_error_over_episodes():
    a = {"sse": {"object": 3.0, "fill": 1.0, "gripper": 0.0, "rest": 0.0}}
    b = {"sse": {"object": 1.0, "fill": 0.0, "gripper": 2.0, "rest": 3.0}}
    assert _shares([a, b]) == pytest.approx({"object": 0.4, "fill": 0.1, "gripper": 0.2, "rest": 0.3})
    zero = {"sse": dict.fromkeys(a["sse"], 0.0)}
    assert all(math.isnan(v) for v in _shares([zero]).values())  # identical frames: no share to give


def test_psnr_without_a_region_matches_the_pooled_error_left():
    err = np.r_[np.full(600, 0.05), np.full(400, 0.02)]  # region "object" is the first 600 values
    mse = lambda e: float(np.mean(e ** 2))
    psnr = -10 * np.log10(mse(err))
    shares = {"object": 600 * 0.05 ** 2 / np.sum(err ** 2), "fill": 0.0, "gripper": 1 - 600 * 0.05 ** 2 / np.sum(err ** 2),
              "rest": 0.0}
    left = np.r_[np.zeros(600), err[600:]]
    assert psnr_without(psnr, shares, ("object",)) == pytest.approx(-10 * np.log10(mse(left)))
    assert psnr_without(psnr, shares, ()) == pytest.approx(psnr)
    assert psnr_without(psnr, shares, ("object", "gripper")) == math.inf


def test_finger_error_counts_the_frames_either_moved():
    demo = np.array([0.085, 0.06, 0.06, 0.06, 0.085])
    drawn = np.array([0.085, 0.020, 0.020, 0.06, 0.085], np.float32)  # frame 3: drawn at the demo's, GT moved
    novel = np.array([0.085, 0.0195, 0.021, 0.058, 0.085])
    ep, aug, gt = SimpleNamespace(gripper_opening=demo), SimpleNamespace(extras={"gripper_opening_drawn": drawn}), \
        SimpleNamespace(extras={"gripper_opening_novel": novel})
    e = _finger_error_m(ep, aug, gt)
    np.testing.assert_allclose(e, [0.0005, 0.001, 0.002], atol=1e-6)
    p = _pool_fingers([e, np.zeros(0)])
    assert p["frames"] == 3 and p["median"] == pytest.approx(1.0, abs=1e-3) and p["max"] == pytest.approx(2.0, abs=1e-3)
    assert len(_finger_error_m(ep, SimpleNamespace(extras={}), gt)) == 0  # fingers not redrawn: nothing to compare
    assert _pool_fingers([np.zeros(0)]) is None
