"""`front_of_object`: what lies on a never-grasped object is found by colour, a shadow over it is not."""

import cv2
import numpy as np
import pytest

from nerfaug.segment.object_masks import MaskOptions, front_of_object


def _scene():
    H = W = 48
    alpha = np.zeros((1, H, W), np.float32)
    cv2.circle(alpha[0], (24, 24), 18, 1.0, -1)
    rgb = np.zeros((1, H, W, 3), np.uint8)
    rgb[alpha > 0] = (235, 235, 240)  # a white plate
    frame = np.full((1, H, W, 3), (200, 170, 120), np.uint8)  # the table
    frame[alpha > 0] = (235, 235, 240)
    shadow = (alpha[0] > 0) & (np.arange(W)[None, :] < 20)
    frame[0][shadow] = (110, 110, 113)  # the arm's shadow: a darker white (k ~ 0.47)
    pear = np.zeros((H, W), bool)
    pear[20:28, 26:34] = True
    frame[0][pear] = (120, 112, 40)  # olive
    speck = np.zeros((H, W), bool)
    speck[14:16, 22:24] = True
    frame[0][speck] = (200, 30, 30)  # 4 px: below min_px, noise
    return frame, rgb, alpha, pear, shadow, speck


def test_finds_the_pear_not_the_shadow_nor_a_speck():
    frame, rgb, alpha, pear, shadow, speck = _scene()
    front = front_of_object(frame, rgb, alpha, 0.16, 20)[0] > 0
    assert np.array_equal(front, pear)
    assert not (front & shadow).any() and not (front & speck).any()
    # the plain colour test (no shade factor) would call the whole shadow "not the plate"
    plain = np.abs(frame[0].astype(int) - rgb[0]).max(-1) > 0.16 * 255
    assert (plain & shadow).sum() == shadow.sum()


def test_a_small_or_absent_object_finds_nothing():
    frame, rgb, alpha, *_ = _scene()
    assert not front_of_object(frame, rgb, alpha, 0.16, 100).any()  # the 64-px pear is below min_px
    assert not front_of_object(rgb, rgb, alpha, 0.16, 1).any()  # the frame is the render
    empty = np.zeros_like(alpha)
    assert not front_of_object(frame, rgb, empty, 0.16, 1).any()


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="front_min_px"):
        MaskOptions(front_min_px=-1)
    with pytest.raises(ValueError, match="front_threshold"):
        MaskOptions(front_threshold=0.0)
