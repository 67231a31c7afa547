"""The naive 2D baseline: pastes into the original's box, scaled to fit, nothing outside it changes."""

from __future__ import annotations

import numpy as np
import pytest

from nerfaug.augment.baseline2d import CaptureCrops, EmptyMaskError, baseline_episode, paste_2d, pick_view
from nerfaug.geometry.se3 import make_T


def _scene():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (32, 40, 3), dtype=np.uint8)
    mask = np.zeros((32, 40), np.uint8)
    mask[8:24, 10:18] = 255  # box: rows 8..23, cols 10..17 (16 x 8)
    crop = np.zeros((10, 10, 3), np.uint8)
    crop[...] = (200, 30, 40)
    cmask = np.zeros((10, 10), np.uint8)
    cmask[1:9, 3:7] = 255  # tight object 8 x 4 (aspect 2:1, like the box)
    return frame, mask, crop, cmask


def test_paste_fills_the_box_and_leaves_the_rest():
    frame, mask, crop, cmask = _scene()
    out, m = paste_2d(frame, mask, crop, cmask)
    inside = np.zeros(mask.shape, bool)
    inside[8:24, 10:18] = True
    np.testing.assert_array_equal(out[~inside], frame[~inside])
    assert (m[~inside] == 0).all()
    # Same aspect ratio: the 8x4 cut-out scaled x2 covers the whole 16x8 box with the crop's colour.
    assert (m[inside] == 255).all()
    np.testing.assert_array_equal(out[inside], np.broadcast_to([200, 30, 40], (inside.sum(), 3)))
    assert out.dtype == np.uint8 and out.shape == frame.shape


def test_paste_keeps_aspect_and_centres():
    frame, mask, crop, cmask = _scene()
    sq = np.zeros((10, 10), np.uint8)
    sq[2:6, 2:6] = 255  # a square into a 16x8 box: 8x8, centred vertically (rows 12..19)
    _, m = paste_2d(frame, mask, crop, sq)
    ys, xs = np.nonzero(m > 127)
    assert (ys.min(), ys.max(), xs.min(), xs.max()) == (12, 19, 10, 17)


def test_paste_bad_input():
    frame, mask, crop, cmask = _scene()
    with pytest.raises(EmptyMaskError, match="no object pixels"):
        paste_2d(frame, np.zeros_like(mask), crop, cmask)
    with pytest.raises(EmptyMaskError, match="crop_mask"):
        paste_2d(frame, mask, crop, np.zeros_like(cmask))
    with pytest.raises(ValueError, match="uint8"):
        paste_2d(frame.astype(np.float32), mask, crop, cmask)
    with pytest.raises(ValueError, match="mask_orig"):
        paste_2d(frame, mask[:-1], crop, cmask)


def _crops():
    _, _, crop, cmask = _scene()
    blue = crop.copy()
    blue[...] = (0, 0, 255)
    dirs = np.array([[1.0, 0, 0], [0, 0, 1.0]])
    return CaptureCrops(dirs, [crop, blue], [cmask, cmask], np.array([3, 7]), np.zeros(3), "test masks")


def test_pick_view_is_the_nearest_direction():
    crops = _crops()
    assert pick_view(crops, make_T(np.eye(3), [0.3, 0.0, 0.05])) == 0
    assert pick_view(crops, make_T(np.eye(3), [0.02, 0.0, 0.4])) == 1


def test_baseline_episode_skips_frames_without_the_original():
    frame, mask, _, _ = _scene()
    frames = np.stack([frame, frame])
    masks = np.stack([mask, np.zeros_like(mask)])  # frame 1: the original is out of view
    T = np.stack([make_T(np.eye(3), [0.0, 0.0, 0.5])] * 2)
    out, m, info = baseline_episode(frames, masks, T, _crops())
    assert info["pasted"] == 1 and info["skipped"][0][0] == 1 and "no object pixels" in info["skipped"][0][1]
    assert info["views"] == [7, -1] and info["mask_source"] == "test masks"
    np.testing.assert_array_equal(out[1], frame)
    assert (m[1] == 0).all() and (out[0][8:24, 10:18] == (0, 0, 255)).all()
    with pytest.raises(ValueError, match="baseline_episode"):
        baseline_episode(frames, masks[:1], T, _crops())


class _FakeModel:
    """Canonical frame = capture world; alpha = a fixed square, so the NeRF-alpha path can be checked."""

    T_world_obj_capture = np.eye(4)
    bbox = (np.array([-0.05, -0.05, 0.0]), np.array([0.05, 0.05, 0.1]))

    def render(self, intr, T):
        import torch

        alpha = torch.zeros(len(T), intr.height, intr.width)
        alpha[:, 4:12, 6:10] = 1.0
        return torch.zeros(*alpha.shape, 3), alpha, torch.zeros_like(alpha)


def test_capture_crops_prefers_the_capture_masks_and_falls_back_to_nerf_alpha():
    from nerfaug.augment.baseline2d import capture_crops
    from nerfaug.data.capture import Capture
    from nerfaug.geometry.camera import d455_intrinsics

    intr = d455_intrinsics(16, 16)
    T = np.stack([make_T(np.eye(3), [0.0, 0.0, -0.4]), make_T(np.eye(3), [0.3, 0.0, 0.05])])
    images = np.full((2, 16, 16, 3), 90, np.uint8)
    masks = np.zeros((2, 16, 16), np.uint8)
    masks[0, 2:5, 2:9] = 255  # view 1 has an empty mask: left out
    c = capture_crops(Capture(images, T, [intr] * 2, masks=masks), _FakeModel())
    assert c.mask_source == "capture masks (mask_path)" and c.view_index.tolist() == [0]
    assert c.rgb[0].shape == (3, 7, 3) and c.mask[0].shape == (3, 7)
    np.testing.assert_allclose(c.dirs_obj[0], [0, 0, -1], atol=0.2)
    n = capture_crops(Capture(images, T, [intr] * 2), _FakeModel())
    assert n.mask_source.startswith("object NeRF alpha") and n.view_index.tolist() == [0, 1]
    assert n.mask[1].shape == (8, 4) and (n.mask[1] == 255).all()
    with pytest.raises(EmptyMaskError):
        capture_crops(Capture(images, T, [intr] * 2, masks=np.zeros_like(masks)), _FakeModel())
