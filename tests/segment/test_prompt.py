import cv2
import numpy as np
import pytest

from nerfaug.geometry import camera, se3
from nerfaug.segment.prompt import Prompt, load_prompts, roi_boxes, segment_prompt, track


def _video(T=8, H=64, W=64):
    rng = np.random.default_rng(0)
    base = (80 + rng.integers(0, 40, (H, W, 3))).astype(np.uint8)
    frames, truth = [], []
    for t in range(T):
        f, m = base.copy(), np.zeros((H, W), np.uint8)
        cv2.rectangle(m, (16 + 2 * t, 20 + t), (32 + 2 * t, 36 + t), 1, -1)  # moving object
        f[m > 0] = (220, 60, 40)
        frames.append(f)
        truth.append(m)
    return np.stack(frames), np.stack(truth)


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def test_box_prompt_then_tracking_follows_the_object():
    frames, truth = _video()
    first = segment_prompt(frames[0], Prompt((12, 16, 37, 41)))
    assert _iou(first > 0, truth[0] > 0) > 0.9
    masks = track(frames, first)
    assert min(_iou(m > 0, g > 0) for m, g in zip(masks, truth)) > 0.85


def test_point_prompt():
    frames, truth = _video()
    m = segment_prompt(frames[0], Prompt(points_xy=((24, 28), (20, 24))))
    assert _iou(m > 0, truth[0] > 0) > 0.8


def test_prompt_outside_image_names_episode_and_frame(tmp_path):
    with pytest.raises(ValueError, match="episode 3, frame 0: prompt box"):
        Prompt((10, 10, 200, 20)).check(64, 64, "episode 3, frame 0")
    with pytest.raises(ValueError, match="point"):
        Prompt(points_xy=((70, 5),)).check(64, 64, "episode 0, frame 0")
    with pytest.raises(ValueError, match="x1 > x0"):
        Prompt((10, 10, 5, 20))
    p = tmp_path / "p.json"
    p.write_text('{"2": {"box": [1, 2, 30, 40]}, "5": {"points": [[3, 4]]}}')
    got = load_prompts(p)
    assert got[2].box_xyxy == (1, 2, 30, 40) and got[5].points_xy == ((3, 4),)


def test_roi_box_projection_hand_derived():
    intr = camera.Intrinsics(100, 100, 50.0, 50.0, 50.0, 50.0)
    # camera 1 m above the object origin looking straight down; object box 0.2 m wide -> 10 px half width
    T_obj_cam = se3.make_T(se3.euler_xyz_to_R(np.array([np.pi, 0, 0])), [0, 0, 1.0])[None]
    boxes, vis = roi_boxes(intr, T_obj_cam, np.array([-0.1, -0.1, 0.0]), np.array([0.1, 0.1, 0.0]), margin_px=0)
    assert vis[0]
    np.testing.assert_allclose(boxes[0], [45, 45, 55, 55], atol=1e-6)
    behind = se3.make_T(np.eye(3), [0, 0, 1.0])[None]  # looking up, away from the box
    assert not roi_boxes(intr, behind, np.array([-0.1, -0.1, 0.0]), np.array([0.1, 0.1, 0.0]))[1][0]
