"""Captures: write/read round trips, the OpenGL file convention, nerfstudio's key names, atomic writes."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import nerfaug.data.nerfstudio as ns
from nerfaug.data import ROI, Capture, CaptureError, read_capture, write_capture
from nerfaug.data.capture import _pose
from nerfaug.geometry.camera import Intrinsics, T_cam_opencv_to_opengl
from nerfaug.geometry.se3 import se3_exp

# nerfstudio's CAMERA_MODEL_TO_TYPE keys (nerfstudio/cameras/cameras.py) and the keys its dataparser reads.
NS_CAMERA_MODELS = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "OPENCV_FISHEYE",
                    "EQUIRECTANGULAR", "OMNIDIRECTIONALSTEREO_L", "OMNIDIRECTIONALSTEREO_R", "VR180_L", "VR180_R",
                    "ORTHOPHOTO", "FISHEYE624"}
NS_TOP_KEYS = {"camera_model", "fl_x", "fl_y", "cx", "cy", "w", "h", "k1", "k2", "k3", "k4", "p1", "p2", "frames",
               "applied_transform", "applied_scale", "ply_file_path", "orientation_override"}
NS_FRAME_KEYS = {"file_path", "transform_matrix", "mask_path", "depth_file_path",
                 "fl_x", "fl_y", "cx", "cy", "w", "h", "k1", "k2", "k3", "k4", "p1", "p2"}


def assert_same_capture(a: Capture, b: Capture, depth_exact: bool = False) -> None:
    assert np.array_equal(a.images, b.images) and b.images.dtype == np.uint8
    assert np.array_equal(a.T_world_cam, b.T_world_cam)  # exact through the OpenGL file convention
    assert a.intrinsics == b.intrinsics
    assert (a.masks is None) == (b.masks is None)
    if a.masks is not None:
        assert np.array_equal(a.masks, b.masks)
    assert (a.depths is None) == (b.depths is None)
    if a.depths is not None:
        assert b.depths.dtype == np.float32
        np.testing.assert_allclose(b.depths, a.depths, atol=0 if depth_exact else 1e-6)
    assert a.roi == b.roi and a.names == b.names


@pytest.mark.parametrize("undistort", [True, False])
def test_round_trip(tmp_path, capture, undistort):
    out = write_capture(tmp_path / "cap", capture, extra_meta={"provenance": "test"})
    assert out == tmp_path / "cap"
    got = read_capture(out, undistort=undistort)
    assert_same_capture(capture, got)
    assert got.extra_meta == {"object": "banana", "provenance": "test"}
    assert_same_capture(capture, read_capture(out / "transforms.json"))  # the json path works too


def test_round_trip_per_frame_intrinsics_and_distortion(tmp_path, make_capture):
    cap = make_capture(N=3, depths=False)
    cap.intrinsics = [Intrinsics(24, 18, 20.0 + i, 21.0, 12.0, 9.0, (0.01 * i, 0.0, 0.0, 0.001) if i else ())
                      for i in range(3)]
    cap.roi = None
    write_capture(tmp_path / "c", cap)
    d = json.loads((tmp_path / "c" / "transforms.json").read_text())
    assert d["camera_model"] == "OPENCV" and "fl_x" not in d and d["frames"][2]["fl_x"] == 22.0
    assert "nerfaug_roi" not in d and not (tmp_path / "c" / "roi.json").exists()
    got = read_capture(tmp_path / "c", undistort=False)
    assert got.intrinsics == cap.intrinsics and got.roi is None and got.depths is None
    und = read_capture(tmp_path / "c", undistort=True)
    assert all(not k.has_distortion for k in und.intrinsics)
    assert np.array_equal(und.images[0], cap.images[0])  # frame 0 has no distortion: untouched
    assert not np.array_equal(und.images[2], cap.images[2])


@settings(max_examples=200, deadline=None)
@given(xi=arrays(np.float64, 6, elements=st.floats(-3, 3)))
def test_pose_exact_through_opengl_json(xi):
    T_world_cam = se3_exp(xi)
    frame = json.loads(json.dumps({"transform_matrix": T_cam_opencv_to_opengl(T_world_cam).tolist()}))
    assert np.array_equal(_pose(frame, "f"), T_world_cam)
    # the file's camera looks down its -z (OpenGL): the same world direction as OpenCV's +z
    T_gl = np.array(frame["transform_matrix"])
    assert np.array_equal(T_gl[:3, 3], T_world_cam[:3, 3]) and np.array_equal(-T_gl[:3, 2], T_world_cam[:3, 2])


@settings(max_examples=100, deadline=None)
@given(w=st.integers(1, 4000), h=st.integers(1, 4000), f=st.floats(1e-3, 1e5), c=st.floats(-1e4, 1e4),
       dist=st.one_of(st.just(()), st.tuples(*[st.floats(-1, 1)] * 4), st.tuples(*[st.floats(-1, 1)] * 5)))
def test_intrinsics_ns_round_trip(w, h, f, c, dist):
    intr = Intrinsics(w, h, f, f * 1.01, c, -c, dist)
    d = json.loads(json.dumps({"camera_model": "OPENCV" if intr.dist else "PINHOLE", **ns.intrinsics_to_ns(intr)}))
    got = ns.intrinsics_from_ns(d, {}, "x")
    assert got == (intr if any(dist) else intr.undistorted())


def _nerfstudio_like_load(root: Path) -> dict:
    """The key accesses of nerfstudio's nerfstudio_dataparser, literally (nothing of ours)."""
    meta = json.loads((root / "transforms.json").read_text())
    assert meta["camera_model"] in NS_CAMERA_MODELS
    fixed = {k: k in meta for k in ("fl_x", "fl_y", "cx", "cy", "h", "w")}
    out = {"poses": [], "images": [], "masks": [], "depths": [], "K": []}
    fnames = [root / Path(fr["file_path"]) for fr in meta["frames"]]
    frames = [meta["frames"][i] for i in np.argsort(fnames)]  # nerfstudio sorts by file name
    for fr in frames:
        k = {key: float(meta[key]) if fixed[key] else float(fr[key]) for key in fixed}
        out["K"].append(k)
        out["images"].append(root / Path(fr["file_path"]))
        out["poses"].append(np.array(fr["transform_matrix"]))
        if "mask_path" in fr:
            out["masks"].append(root / Path(fr["mask_path"]))
        if "depth_file_path" in fr:
            out["depths"].append(root / Path(fr["depth_file_path"]))
    return out


def test_written_capture_has_nerfstudio_keys(tmp_path, capture):
    root = write_capture(tmp_path / "cap", capture)
    d = json.loads((root / "transforms.json").read_text())
    ours = {k for k in d if k.startswith("nerfaug_")} | {"depth_unit_scale_factor"}
    assert set(d) - ours <= NS_TOP_KEYS and {"camera_model", "fl_x", "fl_y", "cx", "cy", "w", "h", "frames"} <= set(d)
    assert d["camera_model"] == "PINHOLE" and d["nerfaug_roi"] == "roi.json" and d["depth_unit_scale_factor"] == 1e-3
    assert d["frames"][0] == {**d["frames"][0], "file_path": "images/frame_00001.png",
                              "mask_path": "masks/frame_00001.png", "depth_file_path": "depths/frame_00001.png"}
    assert all(set(fr) <= NS_FRAME_KEYS for fr in d["frames"])
    loaded = _nerfstudio_like_load(root)
    assert loaded["images"] == [root / f"images/frame_{i:05d}.png" for i in range(1, 5)]  # sorted = capture order
    for i, (pose, img, mask, depth) in enumerate(zip(loaded["poses"], loaded["images"], loaded["masks"], loaded["depths"])):
        assert np.array_equal(pose, T_cam_opencv_to_opengl(capture.T_world_cam[i]))
        assert loaded["K"][i] == {"fl_x": 20.0, "fl_y": 21.5, "cx": 12.25, "cy": 8.5, "h": 18.0, "w": 24.0}
        rgb = cv2.imread(str(img), cv2.IMREAD_UNCHANGED)
        assert rgb.shape == (18, 24, 3) and rgb.dtype == np.uint8
        m = cv2.imread(str(mask), cv2.IMREAD_UNCHANGED)
        assert m.shape == (18, 24) and set(np.unique(m)) <= {0, 255}  # 1 channel, 0 = ignore
        z = cv2.imread(str(depth), cv2.IMREAD_ANYDEPTH)
        assert z.dtype == np.uint16 and np.allclose(z * 1e-3, capture.depths[i], atol=1e-6)  # nerfstudio's default scale
    roi = json.loads((root / "roi.json").read_text())
    assert ROI.from_dict(roi) == capture.roi


def test_rgba_alpha_becomes_mask(tmp_path, capture):
    root = write_capture(tmp_path / "cap", capture)
    d = json.loads((root / "transforms.json").read_text())
    for i, fr in enumerate(d["frames"]):
        del fr["mask_path"]
        bgra = np.dstack([capture.images[i][..., ::-1], capture.masks[i]])
        cv2.imwrite(str(root / fr["file_path"]), bgra)
    (root / "transforms.json").write_text(json.dumps(d))
    got = read_capture(root)
    assert np.array_equal(got.images, capture.images) and np.array_equal(got.masks, capture.masks)


def test_existing_out_dir(tmp_path, capture, make_capture):
    write_capture(tmp_path / "cap", capture)
    with pytest.raises(CaptureError, match="existing path.*overwrite=True"):
        write_capture(tmp_path / "cap", capture)
    other = make_capture(N=2, seed=1)
    write_capture(tmp_path / "cap", other, overwrite=True)
    assert len(read_capture(tmp_path / "cap")) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap"]


def test_interrupted_write_leaves_nothing(tmp_path, capture, monkeypatch):
    calls = []

    def flaky(path, rgb):
        calls.append(path)
        if len(calls) == 3:
            raise KeyboardInterrupt
        cv2.imwrite(str(path), rgb)

    monkeypatch.setattr(ns, "write_rgb", flaky)
    with pytest.raises(KeyboardInterrupt):
        write_capture(tmp_path / "cap", capture)
    assert list(tmp_path.iterdir()) == []


def test_depth_files(tmp_path, capture):
    root = write_capture(tmp_path / "cap", capture)
    d = json.loads((root / "transforms.json").read_text())
    np.save(root / "d0.npy", capture.depths[0])  # float depth: metres, when no explicit factor is given
    d["frames"][0]["depth_file_path"] = "d0.npy"
    del d["depth_unit_scale_factor"]
    (root / "transforms.json").write_text(json.dumps(d))
    got = read_capture(root)
    assert np.array_equal(got.depths[0], capture.depths[0])
    d["depth_unit_scale_factor"] = 2.0  # an explicit factor applies to every file
    (root / "transforms.json").write_text(json.dumps(d))
    got = read_capture(root)
    np.testing.assert_allclose(got.depths[1], capture.depths[1] * 2000.0, rtol=1e-6)  # uint16 mm * 2
    np.testing.assert_allclose(got.depths[0], capture.depths[0] * 2.0, rtol=1e-6)


def test_capture_validation(capture):
    with pytest.raises(CaptureError, match="T_world_cam.*frame 1 is not rigid"):
        T = capture.T_world_cam.copy()
        T[1, :3, :3] *= 2
        Capture(capture.images, T, capture.intrinsics)
    with pytest.raises(CaptureError, match=r"intrinsics\[0\].*10x10.*24x18"):
        Capture(capture.images, capture.T_world_cam, [Intrinsics(10, 10, 5.0, 5.0, 5.0, 5.0)] * 4)
    with pytest.raises(CaptureError, match=r"masks.*\[4, 18, 24\]"):
        Capture(capture.images, capture.T_world_cam, capture.intrinsics, masks=capture.masks[:, :5])
    with pytest.raises(CaptureError, match="images.*uint8"):
        Capture(capture.images.astype(np.float32), capture.T_world_cam, capture.intrinsics)
    with pytest.raises(CaptureError, match="T_world_cam.*3 poses"):
        Capture(capture.images, capture.T_world_cam[:3], capture.intrinsics)


@pytest.mark.parametrize("lo, hi, match", [
    ([0, 0, 0], [1, 1, 0], r"box_max.*empty or inverted"),
    ([0, 0, 0], [1, -1, 1], r"box_max.*empty or inverted"),
    ([0, 0, np.nan], [1, 1, 1], r"box_min.*finite"),
    ([0, 0], [1, 1], r"box_min.*shape \(2,\)"),
])
def test_roi_validation(lo, hi, match):
    with pytest.raises(CaptureError, match=match):
        ROI(np.array(lo, float), np.array(hi, float), 0.0)


@settings(max_examples=50, deadline=None)
@given(lo=arrays(np.float64, 3, elements=st.floats(-10, 10)), size=arrays(np.float64, 3, elements=st.floats(1e-3, 5)),
       z=st.floats(-10, 10))
def test_roi_dict_round_trip(lo, size, z):
    roi = ROI(lo, lo + size, z)
    assert ROI.from_dict(json.loads(json.dumps(roi.to_dict()))) == roi


def test_roi_object_frame_round_trip_and_checks():
    from nerfaug.geometry.se3 import make_T, rotvec_to_R, rot_z

    T = make_T(rot_z(0.7), [0.1, -0.2, 0.05])
    roi = ROI(np.array([-0.03, -0.02, -0.01]), np.array([0.03, 0.02, 0.1]), 0.05, T)
    back = ROI.from_dict(json.loads(json.dumps(roi.to_dict())))
    assert back == roi and np.allclose(back.T_world_obj, T)
    with pytest.raises(CaptureError, match=r"ROI: field 'T_world_obj'.*z up"):
        ROI(roi.box_min, roi.box_max, 0.05, make_T(rotvec_to_R(np.array([0.1, 0, 0])), [0.1, -0.2, 0.05]))
    with pytest.raises(CaptureError, match=r"ROI: field 'T_world_obj'.*support plane z = 0.0500"):
        ROI(roi.box_min, roi.box_max, 0.05, make_T(rot_z(0.7), [0.1, -0.2, 0.09]))
    with pytest.raises(CaptureError, match=r"T_world_obj"):
        ROI(roi.box_min, roi.box_max, 0.05, np.eye(3))
