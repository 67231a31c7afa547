"""Object captures: posed images of one object, as a nerfstudio `transforms.json` directory.

```
capture/
  transforms.json     nerfstudio keys (camera_model, fl_x, ..., frames[i].file_path / transform_matrix /
                      mask_path / depth_file_path) + ours, which nerfstudio ignores: "nerfaug_roi",
                      "nerfaug_meta", "depth_unit_scale_factor"
  roi.json            our region of interest (box in the capture world frame, or in the object frame
                      T_world_obj when given; metres; + support plane z)
  images/frame_00001.png   masks/frame_00001.png (1 channel, 255 = object)   depths/frame_00001.png (uint16 mm)
```
`transform_matrix` is camera-to-world in the OpenGL convention (y up, z back); in memory `T_world_cam` is
OpenCV, converted here only, by `T_cam_opencv_to_opengl`. Directories we write open in nerfstudio unchanged
(`ns-train nerfacto --data capture/`); note nerfstudio re-orients and rescales the poses for itself, and
sorts frames by file name (ours sort in capture order). With `read_capture(undistort=True)` OPENCV images,
masks and depths are resampled to a PINHOLE camera with the same K.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nerfaug.data import nerfstudio as ns
from nerfaug.data._checks import check_array, check_rigid
from nerfaug.data.atomic import atomic_write
from nerfaug.data.errors import CaptureError, bad
from nerfaug.geometry.camera import Intrinsics, T_cam_opencv_to_opengl

ROI_FILE = "roi.json"
TRANSFORMS_FILE = "transforms.json"


@dataclass(eq=False)
class ROI:
    """The object's box and the support plane's z, in the capture world frame (metres).

    `T_world_obj` (optional): the object's canonical frame when the user knows it (z up along the support
    normal, origin on the support plane; e.g. from a marker, a turntable or a simulator). Given, it *is* the
    learned model's canonical frame (so its yaw and origin match the object's, as placement needs) and the box
    is expressed in it (an oriented box). Absent, the box is axis-aligned in the world and the model's frame is
    the world's axes at the centre of the learned footprint.
    """

    box_min: np.ndarray  # [3]
    box_max: np.ndarray  # [3]
    support_z: float
    T_world_obj: np.ndarray | None = None  # [4, 4]

    def __post_init__(self) -> None:
        for key in ("box_min", "box_max"):
            v = np.array(getattr(self, key), dtype=np.float64)
            if v.shape != (3,) or not np.isfinite(v).all():
                raise bad("ROI", key, f"{v.tolist()} (shape {v.shape})", "3 finite numbers (x, y, z metres)", CaptureError)
            setattr(self, key, v)
        if not (self.box_min < self.box_max).all():
            raise bad("ROI", "box_max", f"{self.box_max.tolist()} vs box_min {self.box_min.tolist()}",
                      "box_max > box_min on every axis (the box is empty or inverted)", CaptureError)
        if isinstance(self.support_z, bool) or not np.isfinite(float(self.support_z)):
            raise bad("ROI", "support_z", repr(self.support_z), "a finite z (metres)", CaptureError)
        self.support_z = float(self.support_z)
        if self.T_world_obj is not None:
            self.T_world_obj = _check_object_frame(self.T_world_obj, self.support_z)

    def to_dict(self) -> dict:
        d = {"box_min": self.box_min.tolist(), "box_max": self.box_max.tolist(), "support_z": self.support_z,
             "frame": "capture world (the frame of T_world_cam), metres"}
        if self.T_world_obj is not None:
            d["T_world_obj"] = self.T_world_obj.tolist()
            d["frame"] = "box in the object frame T_world_obj; support_z in the capture world; metres"
        return d

    @staticmethod
    def from_dict(d: dict, where: str = "ROI") -> "ROI":
        if not isinstance(d, dict):
            raise bad(where, "(root)", type(d).__name__, "a JSON object", CaptureError)
        for key in ("box_min", "box_max", "support_z"):
            if key not in d:
                raise bad(where, key, "nothing (missing key)", f"a value for '{key}'", CaptureError)
        try:
            T = d.get("T_world_obj")
            return ROI(np.asarray(d["box_min"], dtype=np.float64), np.asarray(d["box_max"], dtype=np.float64),
                       float(d["support_z"]), None if T is None else np.asarray(T, dtype=np.float64))
        except (TypeError, ValueError) as e:
            raise CaptureError(f"{where}: {e}") from None

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ROI) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]


def _check_object_frame(T, support_z: float) -> np.ndarray:
    """A rigid 4x4 with z along the world's z and its origin on the support plane (1 mm / ~0.1 deg tolerance)."""
    T = check_rigid(T, "ROI", "T_world_obj", False, CaptureError)
    if 1.0 - T[2, 2] > 2e-6:  # 1 - cos(tilt): 2e-6 is 0.11 deg
        raise bad("ROI", "T_world_obj", f"a z axis of {np.round(T[:3, 2], 4).tolist()}",
                  "z up along the support normal [0, 0, 1] (a rotation about z only)", CaptureError)
    if abs(T[2, 3] - support_z) > 1e-3:
        raise bad("ROI", "T_world_obj", f"origin z = {T[2, 3]:.4f}", f"the support plane z = {support_z:.4f}",
                  CaptureError)
    return T


@dataclass(eq=False)
class Capture:
    """N posed images of one object. All images share one size; intrinsics may differ per frame."""

    images: np.ndarray  # uint8 [N, H, W, 3]
    T_world_cam: np.ndarray  # [N, 4, 4] OpenCV camera convention
    intrinsics: list[Intrinsics]  # len N
    masks: np.ndarray | None = None  # uint8 [N, H, W], 255 = object, 0 = background / ignore
    names: list[str] = field(default_factory=list)  # file paths relative to the capture dir; default images/frame_00001.png...
    roi: ROI | None = None
    depths: np.ndarray | None = None  # float32 [N, H, W] z-depth in metres, 0 = unknown
    extra_meta: dict = field(default_factory=dict)  # free JSON, stored as transforms.json["nerfaug_meta"]

    def __post_init__(self) -> None:
        w = "Capture"
        check_array(self.images, w, "images", 4, "u1", CaptureError)
        N, H, W, C = self.images.shape
        if N < 1 or C != 3:
            raise bad(w, "images", f"shape {self.images.shape}", "[N >= 1, H, W, 3]", CaptureError)
        self.T_world_cam = check_rigid(self.T_world_cam, w, "T_world_cam", True, CaptureError)
        if self.T_world_cam.shape[0] != N:
            raise bad(w, "T_world_cam", f"{self.T_world_cam.shape[0]} poses", f"{N} (one per image)", CaptureError)
        if len(self.intrinsics) != N or not all(isinstance(k, Intrinsics) for k in self.intrinsics):
            raise bad(w, "intrinsics", f"{len(self.intrinsics)} items", f"{N} Intrinsics (one per image)", CaptureError)
        for i, k in enumerate(self.intrinsics):
            if (k.width, k.height) != (W, H):
                raise bad(w, f"intrinsics[{i}]", f"{k.width}x{k.height}", f"{W}x{H} (the image size)", CaptureError)
        if self.masks is not None:
            check_array(self.masks, w, "masks", 3, "u1", CaptureError)
            if self.masks.shape != (N, H, W):
                raise bad(w, "masks", f"shape {self.masks.shape}", f"[{N}, {H}, {W}]", CaptureError)
        if self.depths is not None:
            check_array(self.depths, w, "depths", 3, "f", CaptureError)
            if self.depths.shape != (N, H, W):
                raise bad(w, "depths", f"shape {self.depths.shape}", f"[{N}, {H}, {W}]", CaptureError)
        if not self.names:
            self.names = [f"images/frame_{i + 1:05d}.png" for i in range(N)]
        if len(self.names) != N:
            raise bad(w, "names", f"{len(self.names)} names", f"{N} (one per image)", CaptureError)
        if self.roi is not None and not isinstance(self.roi, ROI):
            raise bad(w, "roi", type(self.roi).__name__, "a nerfaug.data.capture.ROI or None", CaptureError)

    def __len__(self) -> int:
        return int(self.images.shape[0])


def _load_json(path: Path, what: str) -> dict:
    if not path.is_file():
        raise bad(str(path), what, "no such file", f"a {path.name} file", CaptureError)
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise bad(str(path), what, f"unreadable JSON ({e})", "valid JSON", CaptureError) from None
    if not isinstance(d, dict):
        raise bad(str(path), what, type(d).__name__, "a JSON object", CaptureError)
    return d


def _pose(fr: dict, where: str) -> np.ndarray:
    """frames[i].transform_matrix (camera-to-world, OpenGL) -> T_world_cam (OpenCV)."""
    if "transform_matrix" not in fr:
        raise bad(where, "transform_matrix", "nothing (missing key)", "a 4x4 camera-to-world matrix", CaptureError)
    try:
        T = np.array(fr["transform_matrix"], dtype=np.float64)
    except (TypeError, ValueError):
        raise bad(where, "transform_matrix", repr(fr["transform_matrix"])[:80], "a 4x4 list of numbers", CaptureError) from None
    if T.shape == (3, 4):
        T = np.vstack([T, [0.0, 0.0, 0.0, 1.0]])
    return T_cam_opencv_to_opengl(check_rigid(T, where, "transform_matrix", False, CaptureError))


def _read_roi(json_path: Path, meta: dict) -> ROI | None:
    name = meta.get("nerfaug_roi")
    if name is None and not (json_path.parent / ROI_FILE).is_file():
        return None
    roi_path = json_path.parent / (name if isinstance(name, str) else ROI_FILE)
    return ROI.from_dict(_load_json(roi_path, "roi"), str(roi_path))


def _all_or_none(items: list, key: str, json_path: Path) -> bool:
    have = [x is not None for x in items]
    if any(have) and not all(have):
        i = have.index(False)
        raise bad(f"{json_path}: frames[{i}]", key, "nothing", f"'{key}' in every frame or in none (as nerfstudio requires)",
                  CaptureError)
    return all(have)


def read_capture(path: str | os.PathLike, undistort: bool = True) -> Capture:
    """Read a nerfstudio capture: `path` is its directory or its transforms.json. Validates every frame.

    Masks: any non-zero mask pixel -> 255 (object). Without mask_path, RGBA images give their alpha (> 127)
    as the mask; grayscale images are repeated to RGB. Frames keep their file order (nerfstudio sorts by name).
    With `undistort`, OPENCV frames are resampled (images bilinear; masks, alpha, depth nearest) to a PINHOLE
    camera with the same K; pixels whose source falls outside the image become 0 (black / mask 'ignore').
    """
    path = Path(path)
    json_path = path / TRANSFORMS_FILE if path.is_dir() else path
    meta = _load_json(json_path, "transforms")
    base = json_path.parent
    frames = meta.get("frames")
    if not isinstance(frames, list) or not frames:
        raise bad(str(json_path), "frames", repr(frames)[:40], "a non-empty list of frames", CaptureError)
    depth_scale = meta.get("depth_unit_scale_factor")
    images, poses, intrs, alphas, masks, depths, names = [], [], [], [], [], [], []
    for i, fr in enumerate(frames):
        where = f"{json_path}: frames[{i}]"
        if not isinstance(fr, dict) or not isinstance(fr.get("file_path"), str):
            raise bad(where, "file_path", repr(fr)[:60], "a frame object with a 'file_path' string", CaptureError)
        where = f"{where} ({fr['file_path']})"
        intr = ns.intrinsics_from_ns(meta, fr, where)
        poses.append(_pose(fr, where))
        rgb, alpha = ns.read_rgb(base / fr["file_path"], where)
        size = (intr.width, intr.height)
        if rgb.shape[1::-1] != size:
            raise bad(where, "file_path", f"an image of {rgb.shape[1]}x{rgb.shape[0]}", f"w x h = {size[0]}x{size[1]}",
                      CaptureError)
        mask = ns.read_mask(base / fr["mask_path"], where) if "mask_path" in fr else None
        depth = ns.read_depth(base / fr["depth_file_path"], where, depth_scale) if "depth_file_path" in fr else None
        for key, x in (("mask_path", mask), ("depth_file_path", depth)):
            if x is not None and x.shape[1::-1] != size:
                raise bad(where, key, f"{x.shape[1]}x{x.shape[0]}", f"{size[0]}x{size[1]} (the image size)", CaptureError)
        if undistort and intr.has_distortion:
            rgb = ns.undistort(rgb, intr)
            alpha = None if alpha is None else ns.undistort(alpha, intr, nearest=True)
            mask = None if mask is None else ns.undistort(mask, intr, nearest=True)
            depth = None if depth is None else ns.undistort(depth, intr, nearest=True)
            intr = intr.undistorted()
        if images and rgb.shape != images[0].shape:
            raise bad(where, "w, h", f"{size[0]}x{size[1]}", f"{images[0].shape[1]}x{images[0].shape[0]} like frames[0] "
                      "(one image size per capture)", CaptureError)
        images.append(rgb), intrs.append(intr), alphas.append(alpha), masks.append(mask), depths.append(depth)
        names.append(fr["file_path"])
    if _all_or_none(masks, "mask_path", json_path):
        mask_arr = np.stack(masks)
    elif all(a is not None for a in alphas):  # RGBA images (Blender, sim) without masks: alpha is the mask
        mask_arr = np.where(np.stack(alphas) > 127, 255, 0).astype(np.uint8)
    else:
        mask_arr = None
    extra = meta.get("nerfaug_meta", {})
    if not isinstance(extra, dict):
        raise bad(str(json_path), "nerfaug_meta", type(extra).__name__, "a JSON object", CaptureError)
    return Capture(
        images=np.stack(images), T_world_cam=np.stack(poses), intrinsics=intrs, masks=mask_arr, names=names,
        roi=_read_roi(json_path, meta),
        depths=np.stack(depths) if _all_or_none(depths, "depth_file_path", json_path) else None,
        extra_meta=extra,
    )


def transforms_dict(capture: Capture, extra_meta: dict | None = None) -> dict:
    """The transforms.json content `write_capture` writes (file names follow its layout)."""
    distorted = any(k.has_distortion for k in capture.intrinsics)
    shared = all(k == capture.intrinsics[0] for k in capture.intrinsics)
    out: dict = {"camera_model": "OPENCV" if distorted else "PINHOLE"}
    if shared:
        out.update(ns.intrinsics_to_ns(capture.intrinsics[0]))
    frames = []
    for i in range(len(capture)):
        name = f"frame_{i + 1:05d}.png"
        fr: dict = {"file_path": f"images/{name}",
                    "transform_matrix": T_cam_opencv_to_opengl(capture.T_world_cam[i]).tolist()}
        if capture.masks is not None:
            fr["mask_path"] = f"masks/{name}"
        if capture.depths is not None:
            fr["depth_file_path"] = f"depths/{name}"
        if not shared:
            fr.update(ns.intrinsics_to_ns(capture.intrinsics[i]))
        frames.append(fr)
    out["frames"] = frames
    if capture.depths is not None:
        out["depth_unit_scale_factor"] = ns.DEFAULT_DEPTH_SCALE
    if capture.roi is not None:
        out["nerfaug_roi"] = ROI_FILE
    merged = {**capture.extra_meta, **(extra_meta or {})}
    if merged:
        out["nerfaug_meta"] = merged
    return out


def write_capture(out_dir: str | os.PathLike, capture: Capture, extra_meta: dict | None = None,
                  overwrite: bool = False) -> Path:
    """Write `capture` as a nerfstudio directory at `out_dir` (built in a temp dir, then renamed into place,
    so a crash never leaves a half capture). Returns `out_dir`. An existing `out_dir` is an error unless
    `overwrite`. `extra_meta` (free JSON, e.g. provenance) is merged over `capture.extra_meta`."""
    out = Path(out_dir)
    if out.exists() and not overwrite:
        raise bad(str(out), "out_dir", "an existing path", "a new directory (or pass overwrite=True)", CaptureError)
    try:
        content = json.dumps(transforms_dict(capture, extra_meta), indent=2, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise bad(str(out), "extra_meta", f"non-JSON content ({e})", "plain finite JSON", CaptureError) from None

    def write(tmp: Path) -> None:
        for sub in ("images",) + ("masks",) * (capture.masks is not None) + ("depths",) * (capture.depths is not None):
            (tmp / sub).mkdir(parents=True)
        for i in range(len(capture)):
            name = f"frame_{i + 1:05d}.png"
            ns.write_rgb(tmp / "images" / name, capture.images[i])
            if capture.masks is not None:
                ns.write_gray(tmp / "masks" / name, np.where(capture.masks[i] > 0, 255, 0).astype(np.uint8))
            if capture.depths is not None:
                ns.write_gray(tmp / "depths" / name, ns.depth_to_mm(capture.depths[i]))
        (tmp / TRANSFORMS_FILE).write_text(content + "\n")
        if capture.roi is not None:
            (tmp / ROI_FILE).write_text(json.dumps(capture.roi.to_dict(), indent=2) + "\n")

    atomic_write(out, write)
    return out
