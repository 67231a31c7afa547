"""nerfstudio `transforms.json` pieces: camera keys <-> Intrinsics, image/mask/depth files, undistortion.

Key names follow nerfstudio's `nerfstudio_dataparser`: `camera_model`, `fl_x`, `fl_y`, `cx`, `cy`, `w`, `h`,
`k1`, `k2`, `k3`, `p1`, `p2` at the top level or per frame; `frames[i].file_path`, `transform_matrix`,
`mask_path`, `depth_file_path`. Per-frame values override the top level here (nerfstudio itself uses a
top-level value whenever one exists; files we write never have both). nerfstudio's pixel centres are at
+0.5, like ours, so cx, cy carry over unchanged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nerfaug.data.errors import CaptureError, bad
from nerfaug.geometry.camera import Intrinsics

SUPPORTED_MODELS = ("PINHOLE", "OPENCV")
NS_INTRINSIC_KEYS = ("fl_x", "fl_y", "cx", "cy", "w", "h")
NS_DIST_KEYS = ("k1", "k2", "p1", "p2", "k3")  # Intrinsics.dist order (OpenCV's)
DEFAULT_DEPTH_SCALE = 1e-3  # nerfstudio's depth_unit_scale_factor default: integer depth files are millimetres


def _get(top: dict, frame: dict, key: str):
    return frame[key] if key in frame else top.get(key)


def _number(v: object, where: str, key: str, integer: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise bad(where, key, repr(v), "a finite number", CaptureError)
    if integer and (v != int(v) or v <= 0):
        raise bad(where, key, repr(v), "a positive integer (pixels)", CaptureError)
    return int(v) if integer else float(v)


def intrinsics_from_ns(top: dict, frame: dict, where: str) -> Intrinsics:
    """The camera of one frame (frame keys override top-level ones); all-zero distortion -> dist=()."""
    model = _get(top, frame, "camera_model")
    if model is None:  # nerfstudio's default: a perspective camera with whatever distortion keys exist
        model = "OPENCV" if any(_get(top, frame, k) for k in NS_DIST_KEYS) else "PINHOLE"
    if model not in SUPPORTED_MODELS:
        raise bad(where, "camera_model", repr(model), f"one of {SUPPORTED_MODELS} (undistort or convert it first)",
                  CaptureError)
    vals = {}
    for k in NS_INTRINSIC_KEYS:
        v = _get(top, frame, k)
        if v is None:
            raise bad(where, k, "nothing (missing key, neither top-level nor in the frame)", "a number", CaptureError)
        vals[k] = _number(v, where, k, integer=k in ("w", "h"))
    dist = tuple(_number(_get(top, frame, k) or 0.0, where, k) for k in NS_DIST_KEYS)
    k4 = _get(top, frame, "k4")
    if k4:
        raise bad(where, "k4", k4, "0 (k4 is a fisheye term; OPENCV has k1, k2, p1, p2, k3)", CaptureError)
    if model == "PINHOLE" and any(dist):
        raise bad(where, "k1, k2, p1, p2, k3", list(dist), "all zero for camera_model PINHOLE (or use OPENCV)",
                  CaptureError)
    has_k3 = _get(top, frame, "k3") is not None
    try:
        return Intrinsics(vals["w"], vals["h"], vals["fl_x"], vals["fl_y"], vals["cx"], vals["cy"],
                          (dist if has_k3 else dist[:4]) if any(dist) else ())
    except ValueError as e:
        raise CaptureError(f"{where}: {e}") from None


def intrinsics_to_ns(intr: Intrinsics) -> dict:
    d = {"fl_x": intr.fx, "fl_y": intr.fy, "cx": intr.cx, "cy": intr.cy, "w": intr.width, "h": intr.height}
    if intr.has_distortion:
        d.update(zip(NS_DIST_KEYS, intr.dist))
    return d


def _imread(path: Path, where: str, what: str):
    import cv2

    if not path.is_file():
        raise bad(where, what, f"no such file {path}", f"an existing {what} file", CaptureError)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise bad(where, what, f"unreadable file {path}", "a PNG/JPEG/TIFF image OpenCV can decode", CaptureError)
    return img


def read_rgb(path: Path, where: str) -> tuple[np.ndarray, np.ndarray | None]:
    """uint8 [H, W, 3] RGB and the alpha channel [H, W] if the file has one."""
    import cv2

    img = _imread(path, where, "file_path")
    if img.dtype != np.uint8:
        raise bad(where, "file_path", f"{path} with dtype {img.dtype}", "an 8-bit image", CaptureError)
    if img.ndim == 2:
        return np.repeat(img[..., None], 3, axis=2), None
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB), img[..., 3].copy()
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB), None


def read_mask(path: Path, where: str) -> np.ndarray:
    """uint8 [H, W]: 255 where the file is non-zero (object), 0 elsewhere (nerfstudio: 0 = ignore)."""
    img = _imread(path, where, "mask_path")
    if img.ndim != 2:
        raise bad(where, "mask_path", f"{path} with shape {img.shape}", "a single-channel mask (as nerfstudio requires)",
                  CaptureError)
    return np.where(img > 0, 255, 0).astype(np.uint8)


def read_depth(path: Path, where: str, scale: float | None) -> np.ndarray:
    """float32 [H, W] metres. Integer files are scaled by `scale` (default 1e-3: millimetres, nerfstudio's
    default); float files are metres unless transforms.json sets `depth_unit_scale_factor`. 0 = no depth."""
    if path.suffix == ".npy":
        if not path.is_file():
            raise bad(where, "depth_file_path", f"no such file {path}", "an existing depth file", CaptureError)
        d = np.load(path)
    else:
        d = _imread(path, where, "depth_file_path")
    if d.ndim != 2 or d.dtype.kind not in "uif":
        raise bad(where, "depth_file_path", f"{path} with shape {d.shape}, dtype {d.dtype}",
                  "a single-channel depth image", CaptureError)
    s = scale if scale is not None else (DEFAULT_DEPTH_SCALE if d.dtype.kind in "ui" else 1.0)
    return (d.astype(np.float64) * s).astype(np.float32)


def write_rgb(path: Path, rgb: np.ndarray) -> None:
    import cv2

    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")


def write_gray(path: Path, img: np.ndarray) -> None:
    import cv2

    if not cv2.imwrite(str(path), np.ascontiguousarray(img)):
        raise OSError(f"could not write {path}")


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """float metres -> uint16 millimetres (0 where unknown, non-positive or beyond 65.535 m)."""
    d = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, 0.0)
    mm = np.round(d * 1000.0)
    return np.where(mm <= 65535, mm, 0).astype(np.uint16)


def undistort_maps(intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """For each pixel of the undistorted (same-K pinhole) image, where to sample the distorted one:
    map_x, map_y float32 [H, W] in OpenCV's pixel coordinates (integer = pixel centre), for cv2.remap.

    Our pixel centres sit at +0.5 (like nerfstudio), OpenCV's at integers, so K is shifted by -0.5 for cv2.
    """
    import cv2

    K_cv = intr.K.copy()
    K_cv[0, 2] -= 0.5
    K_cv[1, 2] -= 0.5
    return cv2.initUndistortRectifyMap(K_cv, np.asarray(intr.dist, dtype=np.float64), None, K_cv,
                                       (intr.width, intr.height), cv2.CV_32FC1)


def undistort(img: np.ndarray, intr: Intrinsics, nearest: bool = False) -> np.ndarray:
    """Resample an image [H, W(, C)] taken by `intr` to the pinhole camera `intr.undistorted()`.
    Pixels that fall outside the distorted image become 0 (black; for masks, 'ignore')."""
    import cv2

    map_x, map_y = undistort_maps(intr)
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.remap(img, map_x, map_y, interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
