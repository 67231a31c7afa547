"""Each bad capture gets a clear CaptureError naming the file, the frame, the field, found vs expected."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from nerfaug.data import CaptureError, DatasetError, read_capture, write_capture


def _edit(fn):
    def corrupt(root: Path) -> None:
        p = root / "transforms.json"
        d = json.loads(p.read_text())
        fn(d)
        p.write_text(json.dumps(d))  # json writes NaN literally, as a careless tool would
    return corrupt


def _set_pose(i, r, c, v):
    return _edit(lambda d: d["frames"][i]["transform_matrix"][r].__setitem__(c, v))


def _roi(box_min, box_max):
    def corrupt(root: Path) -> None:
        (root / "roi.json").write_text(json.dumps({"box_min": box_min, "box_max": box_max, "support_z": 0.0}))
    return corrupt


def _scale_pose(d):
    T = np.array(d["frames"][2]["transform_matrix"])
    T[:3, :3] *= 1.2
    d["frames"][2]["transform_matrix"] = T.tolist()


F1 = r"frames\[1\] \(images/frame_00002.png\)"
CASES = {
    "no frames": (_edit(lambda d: d.update(frames=[])), r"field 'frames': found \[\], expected a non-empty list"),
    "frames missing": (_edit(lambda d: d.pop("frames")), r"field 'frames': found None"),
    "no file_path": (_edit(lambda d: d["frames"][3].pop("file_path")), r"frames\[3\]: field 'file_path'"),
    "non-rigid matrix": (_edit(_scale_pose), r"frames\[2\] \(images/frame_00003.png\): field 'transform_matrix' is not rigid"),
    "NaN in matrix": (_set_pose(1, 0, 3, float("nan")), F1 + r": field 'transform_matrix' has NaN"),
    "bad last row": (_set_pose(1, 3, 3, 2.0), F1 + r": field 'transform_matrix' last row is \[0.0, 0.0, 0.0, 2.0\]"),
    "matrix wrong shape": (_edit(lambda d: d["frames"][1].update(transform_matrix=[[1, 0], [0, 1]])),
                           F1 + r": field 'transform_matrix': found shape \(2, 2\)"),
    "missing pose": (_edit(lambda d: d["frames"][1].pop("transform_matrix")), F1 + r": field 'transform_matrix': found nothing"),
    "missing image": (lambda root: (root / "images/frame_00002.png").unlink(),
                      F1 + r": field 'file_path': found no such file .*frame_00002.png"),
    "unreadable image": (lambda root: (root / "images/frame_00002.png").write_bytes(b"not a png"),
                         F1 + r": field 'file_path': found unreadable file"),
    "image size vs w/h": (_edit(lambda d: d.update(w=25)), r"frames\[0\].*field 'file_path': found an image of 24x18, expected w x h = 25x18"),
    "frame w override": (_edit(lambda d: d["frames"][1].update(h=20)), F1 + r".*found an image of 24x18, expected w x h = 24x20"),
    "mask of another size": (lambda root: cv2.imwrite(str(root / "masks/frame_00002.png"), np.zeros((9, 12), np.uint8)),
                             F1 + r": field 'mask_path': found 12x9, expected 24x18"),
    "mask with 3 channels": (lambda root: cv2.imwrite(str(root / "masks/frame_00002.png"), np.zeros((18, 24, 3), np.uint8)),
                             F1 + r": field 'mask_path': .*shape \(18, 24, 3\), expected a single-channel mask"),
    "missing mask": (lambda root: (root / "masks/frame_00002.png").unlink(), F1 + r": field 'mask_path': found no such file"),
    "mask in some frames": (_edit(lambda d: d["frames"][2].pop("mask_path")),
                            r"frames\[2\]: field 'mask_path': found nothing, expected 'mask_path' in every frame or in none"),
    "depth of another size": (lambda root: cv2.imwrite(str(root / "depths/frame_00002.png"), np.zeros((4, 4), np.uint16)),
                              F1 + r": field 'depth_file_path': found 4x4, expected 24x18"),
    "unknown camera model": (_edit(lambda d: d.update(camera_model="OPENCV_FISHEYE")),
                             r"frames\[0\].*field 'camera_model': found 'OPENCV_FISHEYE', expected one of \('PINHOLE', 'OPENCV'\)"),
    "per-frame unknown model": (_edit(lambda d: d["frames"][1].update(camera_model="EQUIRECTANGULAR")),
                                F1 + r": field 'camera_model': found 'EQUIRECTANGULAR'"),
    "pinhole with k1": (_edit(lambda d: d.update(k1=0.1)), r"field 'k1, k2, p1, p2, k3': found \[0.1, 0.0, 0.0, 0.0, 0.0\]"),
    "fisheye k4": (_edit(lambda d: d.update(camera_model="OPENCV", k4=0.1)), r"field 'k4': found 0.1"),
    "missing fl_x": (_edit(lambda d: d.pop("fl_x")), r"frames\[0\].*field 'fl_x': found nothing"),
    "string focal": (_edit(lambda d: d.update(fl_y="21.5")), r"field 'fl_y': found '21.5', expected a finite number"),
    "negative focal": (_edit(lambda d: d.update(fl_x=-3.0)), r"frames\[0\].*focal lengths must be positive"),
    "fractional width": (_edit(lambda d: d.update(w=24.5)), r"field 'w': found 24.5, expected a positive integer"),
    "empty ROI": (_roi([0, 0, 0], [0.1, 0.1, 0.0]), r"roi.json: ROI: field 'box_max'.*empty or inverted"),
    "inverted ROI": (_roi([0, 0, 0], [-0.1, 0.1, 0.1]), r"roi.json: ROI: field 'box_max'.*empty or inverted"),
    "ROI NaN": (_roi([0, float("nan"), 0], [0.1, 0.1, 0.1]), r"roi.json: ROI: field 'box_min'.*finite"),
    "ROI missing key": (lambda root: (root / "roi.json").write_text('{"box_min": [0, 0, 0]}'), r"roi.json: field 'box_max': found nothing"),
    "ROI file missing": (lambda root: (root / "roi.json").unlink(), r"roi.json: field 'roi': found no such file"),
    "no transforms.json": (lambda root: (root / "transforms.json").unlink(), r"transforms.json: field 'transforms': found no such file"),
    "bad json": (lambda root: (root / "transforms.json").write_text("{"), r"transforms.json: .*unreadable JSON"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_capture(tmp_path, capture, case):
    root = write_capture(tmp_path / "cap", capture)
    read_capture(root)  # valid before
    corrupt, match = CASES[case]
    corrupt(root)
    with pytest.raises(CaptureError, match=match) as e:
        read_capture(root)
    assert isinstance(e.value, DatasetError) and isinstance(e.value, ValueError)
    assert str(root) in str(e.value)  # names the file


def test_mixed_image_sizes(tmp_path, capture):
    root = write_capture(tmp_path / "cap", capture)
    d = json.loads((root / "transforms.json").read_text())
    cv2.imwrite(str(root / "images/frame_00004.png"), np.zeros((10, 12, 3), np.uint8))
    for key in ("mask_path", "depth_file_path"):
        for fr in d["frames"]:
            fr.pop(key)
    d["frames"][3].update(w=12, h=10)
    (root / "transforms.json").write_text(json.dumps(d))
    with pytest.raises(CaptureError, match=r"frames\[3\].*field 'w, h': found 12x10, expected 24x18 like frames\[0\]"):
        read_capture(root)
