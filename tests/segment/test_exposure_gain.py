"""exposure_gain: the observed / rendered brightness of the original object, robust to fingers and gaps."""

import numpy as np
import pytest

from nerfaug.segment.object_masks import GAIN_RANGE, exposure_gain


def _scene(T=7, H=24, W=24):
    rgb = np.zeros((T, H, W, 3), np.uint8)
    rgb[:, 6:18, 6:18] = [200, 150, 100]
    alpha = np.zeros((T, H, W), np.float32)
    alpha[:, 6:18, 6:18] = 1.0
    return rgb, alpha


def test_gain_is_the_brightness_ratio_despite_fingers():
    rgb, alpha = _scene()
    frames = (rgb.astype(np.float32) * 0.5).astype(np.uint8)  # the object in the gripper's shadow: half as bright
    frames[:, 6:18, 6:10] = 0  # a black finger over a third of it
    y = 0.299 * 200 + 0.587 * 150 + 0.114 * 100
    expect = (0.299 * 100 + 0.587 * 75 + 0.114 * 50 + 1) / (y + 1)  # hand-derived: medians see unoccluded pixels
    np.testing.assert_allclose(exposure_gain(frames, rgb, alpha), expect, rtol=1e-3)


def test_frames_without_the_object_take_the_nearest_gain_and_flicker_is_removed():
    rgb, alpha = _scene()
    frames = rgb.copy()
    frames[4:] = (rgb[4:] * 0.8).astype(np.uint8)
    alpha[2] = 0  # object out of view in frame 2
    frames[3] = (rgb[3] * 0.3).astype(np.uint8)  # one frame of flicker
    g = exposure_gain(frames, rgb, alpha, window=3)
    assert abs(g[0] - 1) < 0.01 and abs(g[2] - 1) < 0.01  # frame 2 borrows frame 1's gain
    assert abs(g[3] - 0.8) < 0.01  # the running median (of 1, 0.3, 0.8) removes the lone dark frame
    assert abs(g[-1] - 0.8) < 0.01


@pytest.mark.parametrize("scale,expected", [(0.05, GAIN_RANGE[0]), (None, 1.0)])
def test_gain_is_clamped_and_defaults_to_one(scale, expected):
    rgb, alpha = _scene()
    if scale is None:
        alpha[:] = 0  # never visible: no information, no change
        frames = rgb
    else:
        frames = (rgb * scale).astype(np.uint8)
    np.testing.assert_allclose(exposure_gain(frames, rgb, alpha), expected)
