"""Bad captures and configs get clear errors, through `train_object` and through `nerfaug object train`."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from conftest import tiny_config
from nerfaug.data.capture import ROI, write_capture
from nerfaug.data.errors import CaptureError
from nerfaug.nerf.commands import TrainArgs, train
from nerfaug.nerf.train import ObjectTrainConfig, train_object


@pytest.fixture()
def written(capture, tmp_path):
    small = dataclasses.replace(capture, images=capture.images[:4], T_world_cam=capture.T_world_cam[:4],
                                intrinsics=capture.intrinsics[:4], masks=capture.masks[:4], names=[])
    return write_capture(tmp_path / "cap", small)


def _edit(path, fn):
    meta = json.loads((path / "transforms.json").read_text())
    fn(meta)
    (path / "transforms.json").write_text(json.dumps(meta))


def _train_cmd(path, tmp_path):
    return train(TrainArgs(capture=path, out=tmp_path / "model", steps=2, seconds=0))


def test_no_frames(written, tmp_path):
    _edit(written, lambda m: m.update(frames=[]))
    with pytest.raises(CaptureError, match="frames"):
        _train_cmd(written, tmp_path)


def test_non_rigid_matrix(written, tmp_path):
    def shear(m):
        m["frames"][1]["transform_matrix"][0][1] += 0.3

    _edit(written, shear)
    with pytest.raises(CaptureError, match="rigid"):
        _train_cmd(written, tmp_path)


def test_missing_image(written, tmp_path):
    (written / "images" / "frame_00002.png").unlink()
    with pytest.raises(CaptureError, match="frame_00002.png"):
        _train_cmd(written, tmp_path)


def test_size_mismatch(written, tmp_path):
    _edit(written, lambda m: m.update(w=41))
    with pytest.raises(CaptureError, match="41"):
        _train_cmd(written, tmp_path)


def test_missing_roi(written, tmp_path):
    (written / "roi.json").unlink()
    _edit(written, lambda m: m.pop("nerfaug_roi", None))
    with pytest.raises(SystemExit, match="roi"):
        _train_cmd(written, tmp_path)


def test_empty_roi(capture, tmp_path):
    with pytest.raises(CaptureError, match="box_max"):
        ROI([0, 0, 0], [0.1, -0.1, 0.1], 0.0)
    below = dataclasses.replace(capture, roi=ROI([-0.1, -0.1, -0.2], [0.1, 0.1, -0.05], 0.0))
    with pytest.raises(CaptureError, match="empty"):
        train_object(below, tiny_config(steps=1))
    elsewhere = dataclasses.replace(capture, roi=ROI([5.0, 5.0, 0.0], [5.1, 5.1, 0.1], 0.0))
    with pytest.raises(ValueError, match="no training pixel sees the ROI"):
        train_object(elsewhere, tiny_config(steps=1))


def test_roi_override_file_is_used(written, tmp_path):
    (tmp_path / "roi_bad.json").write_text(json.dumps({"box_min": [0, 0, -1], "box_max": [1, 1, -0.5],
                                                       "support_z": 0.0}))
    with pytest.raises(CaptureError, match="empty"):
        train(TrainArgs(capture=written, out=tmp_path / "m", roi=tmp_path / "roi_bad.json", steps=2, seconds=0))


@pytest.mark.parametrize("kw,match", [({"steps": 0}, "steps"), ({"holdout_every": 1}, "holdout_every"),
                                      ({"batch_points": 10}, "batch_points"), ({"sh_degree": 3}, "sh_degree"),
                                      ({"device": "nonsense"}, "nonsense"),
                                      ({"depth_mask_height_m": -0.001}, "depth_mask_height_m")])
def test_bad_config(kw, match):
    with pytest.raises((ValueError, RuntimeError), match=match):
        ObjectTrainConfig(**kw)


def test_in_memory_capture_with_bad_pose_is_rejected(capture):
    bad = dataclasses.replace(capture)
    bad.T_world_cam = capture.T_world_cam.copy()
    bad.T_world_cam[2, :3, :3] *= 1.1
    with pytest.raises(CaptureError, match="rigid"):
        train_object(bad, tiny_config(steps=1))
    assert np.isfinite(capture.T_world_cam).all()
