import cv2
import numpy as np
import pytest
import torch

from nerfaug.policy import image_aug


def _images(seed=0, shape=(4, 3, 16, 16)):
    return torch.rand(shape, generator=torch.Generator().manual_seed(seed))


def test_hsv_matches_opencv_and_round_trips():
    img = _images(1, (2, 3, 8, 8))
    img[0, :, 0, 0] = torch.tensor([0.5, 0.5, 0.5])  # grey: hue 0, saturation 0
    img[0, :, 0, 1] = 0.0  # black
    hsv = image_aug.rgb_to_hsv(img)
    ref = cv2.cvtColor(img[1].permute(1, 2, 0).numpy().astype(np.float32), cv2.COLOR_RGB2HSV)
    np.testing.assert_allclose(hsv[1, 0].numpy() * 360.0, ref[..., 0], atol=2e-2)
    np.testing.assert_allclose(hsv[1, 1].numpy(), ref[..., 1], atol=1e-5)
    np.testing.assert_allclose(hsv[1, 2].numpy(), ref[..., 2], atol=1e-6)
    assert hsv[0, 1, 0, 0] == 0 and hsv[0, 0, 0, 0] == 0
    torch.testing.assert_close(image_aug.hsv_to_rgb(hsv), img, atol=1e-5, rtol=0)


def test_zero_strength_is_identity():
    img = _images()
    f = image_aug.sample_color_jitter((4,), 0.0, "cpu")
    assert torch.equal(image_aug.color_jitter(img, **f), img)


@pytest.mark.parametrize("strength", [0.3, 1.0])
def test_jitter_stays_in_range_and_changes_the_image(strength):
    img = _images(2, (6, 2, 3, 16, 16))
    f = image_aug.sample_color_jitter((6, 2), strength, "cpu", torch.Generator().manual_seed(0))
    out = image_aug.color_jitter(img, **f)
    assert out.shape == img.shape and out.min() >= 0 and out.max() <= 1
    assert (out - img).abs().mean() > 0.01


def test_jitter_hand_values():
    img = torch.tensor([0.2, 0.4, 0.6]).reshape(1, 3, 1, 1).expand(1, 3, 2, 2).clone()
    one, zero = torch.ones(1), torch.zeros(1)
    out = image_aug.color_jitter(img, brightness=torch.tensor([2.0]), contrast=one, saturation=one, hue=zero)
    torch.testing.assert_close(out[0, :, 0, 0], torch.tensor([0.4, 0.8, 1.0]))  # 1.2 clamps to 1
    gray = 0.299 * 0.2 + 0.587 * 0.4 + 0.114 * 0.6
    out = image_aug.color_jitter(img, brightness=one, contrast=one, saturation=zero, hue=zero)
    torch.testing.assert_close(out[0, :, 0, 0], torch.full((3,), gray))
    out = image_aug.color_jitter(img, brightness=one, contrast=one, saturation=one, hue=torch.tensor([1 / 3]))
    torch.testing.assert_close(out[0, :, 0, 0], torch.tensor([0.6, 0.2, 0.4]), atol=1e-6, rtol=0)  # a 120 degree hue turn permutes the channels


def _shift_reference(img: np.ndarray, pad: int, dy: int, dx: int) -> np.ndarray:
    C, H, W = img.shape
    rows = np.clip(np.arange(H) + dy - pad, 0, H - 1)
    cols = np.clip(np.arange(W) + dx - pad, 0, W - 1)
    return img[:, rows][:, :, cols]


def test_shift_crop_against_reference():
    img = _images(3, (5, 6, 10, 12))
    offsets = torch.tensor([[4, 4], [0, 0], [8, 8], [0, 8], [3, 6]])
    out = image_aug.shift_crop(img, 4, offsets)
    for m in range(5):
        ref = _shift_reference(img[m].numpy(), 4, *offsets[m].tolist())
        np.testing.assert_array_equal(out[m].numpy(), ref)
    assert torch.equal(out[0], img[0])  # offset (pad, pad) is the identity
    assert torch.equal(image_aug.shift_crop(img, 0, offsets), img)
    s = image_aug.sample_shift(1000, 2, "cpu", torch.Generator().manual_seed(0))
    assert s.min() == 0 and s.max() == 4
