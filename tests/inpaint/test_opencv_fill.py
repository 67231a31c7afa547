import numpy as np
import pytest

from nerfaug.inpaint.harmonise import harmonise
from nerfaug.inpaint.opencv_fill import fill_opencv, fill_video_opencv


def _smooth(H=48, W=48):
    y, x = np.mgrid[0:H, 0:W] / 47.0
    return (np.stack([60 + 120 * x, 80 + 100 * y, 150 - 60 * x * y], -1)).astype(np.uint8)


@pytest.mark.parametrize("method", ["telea", "ns"])
def test_fill_recovers_a_smooth_background(method):
    bg = _smooth()
    img = bg.copy()
    mask = np.zeros(bg.shape[:2], np.uint8)
    mask[18:30, 16:32] = 1
    img[mask > 0] = (250, 0, 250)  # the object
    out = fill_opencv(img, mask, method)
    err = np.abs(out.astype(int) - bg.astype(int))[mask > 0]
    assert err.mean() < 4.0  # a linear ramp is recovered almost exactly
    assert (out[mask == 0] == img[mask == 0]).all()
    assert np.abs(img.astype(int) - bg.astype(int))[mask > 0].mean() > 100  # the test can fail


def test_fill_input_checks():
    with pytest.raises(ValueError, match="method"):
        fill_opencv(_smooth(), np.zeros((48, 48), np.uint8), "magic")
    with pytest.raises(ValueError, match="does not match"):
        fill_opencv(_smooth(), np.zeros((4, 4), np.uint8))
    v = fill_video_opencv(np.stack([_smooth()] * 2), np.zeros((2, 48, 48), np.uint8))
    assert v.shape == (2, 48, 48, 3)


def test_harmonise_carries_a_shadow_into_the_hole():
    true = _smooth().astype(np.float32)
    true[:, 24:] *= 0.5  # a shadow edge crossing the hole
    render = _smooth()  # the background model knows no shadow
    hole = np.zeros((48, 48), bool)
    hole[16:32, 16:32] = True
    out = harmonise(true.astype(np.uint8), render, hole, ~hole)
    before = np.abs(render.astype(float) - true)[hole].mean()
    after = np.abs(out.astype(float) - true)[hole].mean()
    assert after < 0.35 * before
    assert (out[~hole] == render[~hole]).all()
