import cv2
import numpy as np
import pytest
import torch

from nerfaug.policy import image_aug


def rgb_to_hsv(img: torch.Tensor) -> torch.Tensor:
    """The slow reference: img [..., 3, H, W] RGB in [0, 1] -> HSV in [0, 1] (hue in turns)."""
    r, g, b = img.unbind(-3)
    maxc, _ = img.max(dim=-3)
    minc, _ = img.min(dim=-3)
    delta = maxc - minc
    s = torch.where(maxc > 0, delta / maxc.clamp_min(1e-12), torch.zeros_like(maxc))
    d = delta.clamp_min(1e-12)
    rc, gc, bc = (maxc - r) / d, (maxc - g) / d, (maxc - b) / d
    h = torch.where(maxc == r, bc - gc, torch.where(maxc == g, 2.0 + rc - bc, 4.0 + gc - rc))
    h = torch.where(delta > 0, (h / 6.0) % 1.0, torch.zeros_like(h))
    return torch.stack([h, s, maxc], dim=-3)


def hsv_to_rgb(hsv: torch.Tensor) -> torch.Tensor:
    """The slow reference: hsv [..., 3, H, W] in [0, 1] -> RGB in [0, 1], sextant by sextant."""
    h, s, v = hsv.unbind(-3)
    h6 = (h % 1.0) * 6.0
    i = torch.floor(h6)
    f = h6 - i
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    i = i.long() % 6
    sel = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)]
    out = [torch.zeros_like(v) for _ in range(3)]
    for k, (rk, gk, bk) in enumerate(sel):
        m = i == k
        out = [torch.where(m, c_new, c_old) for c_new, c_old in zip((rk, gk, bk), out)]
    return torch.stack(out, dim=-3)


def _images(seed=0, shape=(4, 3, 16, 16)):
    return torch.rand(shape, generator=torch.Generator().manual_seed(seed))


def test_hsv_matches_opencv_and_round_trips():
    img = _images(1, (2, 3, 8, 8))
    img[0, :, 0, 0] = torch.tensor([0.5, 0.5, 0.5])  # grey: hue 0, saturation 0
    img[0, :, 0, 1] = 0.0  # black
    hsv = rgb_to_hsv(img)
    ref = cv2.cvtColor(img[1].permute(1, 2, 0).numpy().astype(np.float32), cv2.COLOR_RGB2HSV)
    np.testing.assert_allclose(hsv[1, 0].numpy() * 360.0, ref[..., 0], atol=2e-2)
    np.testing.assert_allclose(hsv[1, 1].numpy(), ref[..., 1], atol=1e-5)
    np.testing.assert_allclose(hsv[1, 2].numpy(), ref[..., 2], atol=1e-6)
    assert hsv[0, 1, 0, 0] == 0 and hsv[0, 0, 0, 0] == 0
    torch.testing.assert_close(hsv_to_rgb(hsv), img, atol=1e-5, rtol=0)


def test_shift_hue_matches_hsv_round_trip():
    img = _images(4, (3, 5, 3, 12, 12))
    img[0, 0, :, 0, 0] = 0.5  # grey
    img[0, 0, :, 0, 1] = 0.0  # black
    img[0, 0, :, 0, 2] = torch.tensor([0.7, 0.7, 0.2])  # max shared by R and G
    img[0, 0, :, 0, 3] = torch.tensor([0.3, 0.8, 0.8])  # max shared by G and B
    img[0, 0, :, 0, 4] = torch.tensor([1.0, 0.0, 0.0])  # pure red, hue 0
    turns = torch.rand((3, 5), generator=torch.Generator().manual_seed(5)) * 2 - 1
    turns[0, 0], turns[0, 1] = 0.0, 1 / 3
    hsv = rgb_to_hsv(img)
    ref = hsv_to_rgb(torch.stack([(hsv[..., 0, :, :] + turns[..., None, None]) % 1.0, hsv[..., 1, :, :],
                                  hsv[..., 2, :, :]], dim=-3))
    out = image_aug.shift_hue(img, turns)
    torch.testing.assert_close(out, ref, atol=2e-6, rtol=0)
    torch.testing.assert_close(out[0, 0], img[0, 0], atol=2e-6, rtol=0)  # no turn
    torch.testing.assert_close(out[0, 1], img[0, 1][[2, 0, 1]], atol=2e-6, rtol=0)  # a third: R <- B, G <- R, B <- G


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
