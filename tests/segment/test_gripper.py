import numpy as np

from nerfaug.segment.gripper import GripperMaskConfig, GripperModel, estimate_gripper_model, fill_holes


def _episode(rng, T=60, H=32, W=32, finger_shift=0):
    """A moving random world with a fixed dark overlay (palm + two fingers) whose fingers move inwards
    by finger_shift px when the gripper closes (opening < 0.05)."""
    frames = (rng.random((T, H, W, 3)) * 255).astype(np.uint8)
    opening = np.where(np.arange(T) < T // 2, 0.085, 0.04)
    truth = np.zeros((T, H, W), bool)
    for t in range(T):
        s = finger_shift if opening[t] < 0.05 else 0
        truth[t, 26:, :] = True  # palm along the bottom border
        truth[t, 14:26, 4 + s:8 + s] = True
        truth[t, 14:26, 24 - s:28 - s] = True
    frames[truth] = (30, 30, 34)
    return frames, opening, truth


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def test_fixed_overlay_is_found_per_opening():
    rng = np.random.default_rng(0)
    eps = [_episode(rng, finger_shift=3) for _ in range(3)]
    model = estimate_gripper_model([e[0] for e in eps], [e[1] for e in eps], GripperMaskConfig(n_bins=2, grow_px=0))
    for frames, opening, truth in eps:
        est = model.masks_for(opening) > 0
        assert _iou(est[0], truth[0]) > 0.95  # open
        assert _iou(est[-1], truth[-1]) > 0.95  # closed: fingers moved
    arr = GripperModel.from_arrays(model.to_arrays())
    np.testing.assert_array_equal(arr.masks_for(eps[0][1]), model.masks_for(eps[0][1]))
    for field in ("hidden", "medians", "bin_opening"):  # the finger layer travels too (segment.fingers)
        np.testing.assert_array_equal(getattr(arr, field), getattr(model, field))
    np.testing.assert_allclose(sorted(model.bin_opening), [0.04, 0.085])


def test_a_still_object_is_not_gripper():
    rng = np.random.default_rng(1)
    frames, opening, truth = _episode(rng, finger_shift=0)
    held = np.zeros(frames.shape[:3], np.uint8)
    held[:, 0:10, 12:20] = 255  # a held object: as still as the fingers (and touching the border)
    frames[held > 0] = (200, 40, 40)
    cfg = GripperMaskConfig(n_bins=1, grow_px=0, min_frames_per_bin=10)
    without = estimate_gripper_model([frames], [opening], cfg).masks_for(opening) > 0
    assert without[0, 5, 15]  # by stillness alone it would be gripper
    est = estimate_gripper_model([frames], [opening], cfg, objects=[held]).masks_for(opening) > 0
    assert not est[0, 0:10, 12:20].any()
    assert _iou(est[0], truth[0]) > 0.95


def test_fill_holes():
    m = np.zeros((9, 9), bool)
    m[2:7, 2:7] = True
    m[4, 4] = False
    assert fill_holes(m)[4, 4]
    m2 = m.copy()
    m2[4, 2:5] = False  # a channel to the outside: not a hole any more
    assert not fill_holes(m2)[4, 4]


def test_something_held_at_a_narrower_opening_is_not_taken_over_as_gripper():
    """cook_with_pot: the lid held at 31 mm is as still as the fingers and outside the can's masks, so it is
    'gripper' in its bin; where the held can's bin is ambiguous (the can's mask) and shows the same colour, the
    lid's pixels must not become gripper there (they kept the can's label in the erase). The palm, hidden by the
    can's mask too, is still taken over from the open bin."""
    rng = np.random.default_rng(2)
    T, H, W = 60, 32, 32
    frames = (rng.random((3 * T, H, W, 3)) * 255).astype(np.uint8)
    opening = np.repeat([0.085, 0.06, 0.03], T)  # open | the can held | the lid held
    frames[:, 26:, :] = (30, 30, 34)  # the palm along the bottom border
    frames[T:2 * T, 8:26, 10:22] = (40, 60, 40)  # the held can, in front of the palm's top row too
    frames[T:2 * T, 26, 10:22] = (30, 30, 34)
    frames[2 * T:, 0:20, 10:22] = (40, 60, 40)  # the lid, held: as still, the same dark colour
    objects = np.zeros(frames.shape[:3], np.uint8)
    objects[T:2 * T, 8:27, 10:22] = 255  # the can's masks (they cover the palm's top row)
    cfg = GripperMaskConfig(n_bins=3, grow_px=0, min_frames_per_bin=10)
    m = estimate_gripper_model([frames], [opening], cfg, objects=[objects])
    can = m.masks_for(np.array([0.06]))[0] > 0
    assert not can[8:26, 10:22].any()  # the can's pixels are not gripper
    assert can[26, 10:22].all()  # the palm under the can's masks: from the open bin
    assert m.masks_for(np.array([0.03]))[0][5, 15] > 0  # the lid's own bin keeps it (nothing tells it apart)
