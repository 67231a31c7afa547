"""Pinhole cameras with OpenCV distortion, in the OpenCV convention (x right, y down, z forward).

Pixel (row i, col j) has its centre at (u, v) = (j + 0.5, i + 0.5), so a centred camera has cx = W / 2
(nerfstudio and MuJoCo agree). OpenGL/Blender/nerfstudio poses (y up, z backward) are converted only at
file boundaries, by `T_cam_opencv_to_opengl`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

# Right-multiplying a camera pose by this flips the camera's y and z axes: OpenCV <-> OpenGL. It is its own inverse.
_FLIP_YZ = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels plus OpenCV distortion (k1, k2, p1, p2[, k3]); empty dist = none."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"Intrinsics: width and height must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0 and math.isfinite(self.fx) and math.isfinite(self.fy)):
            raise ValueError(f"Intrinsics: focal lengths must be positive and finite, got fx={self.fx}, fy={self.fy}")
        if not all(math.isfinite(v) for v in (self.cx, self.cy, *self.dist)):
            raise ValueError(f"Intrinsics: cx, cy and dist must be finite, got cx={self.cx}, cy={self.cy}, dist={self.dist}")
        if len(self.dist) not in (0, 4, 5):
            raise ValueError(f"Intrinsics: dist must be () or (k1, k2, p1, p2[, k3]), got {len(self.dist)} values")
        object.__setattr__(self, "dist", tuple(float(d) for d in self.dist))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(d != 0 for d in self.dist)

    def scaled(self, width: int, height: int) -> "Intrinsics":
        """The same camera resampled to width x height (pixel-centre convention preserved)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, self.dist)

    def undistorted(self) -> "Intrinsics":
        return dataclasses.replace(self, dist=())

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}

    @staticmethod
    def from_dict(d: dict) -> "Intrinsics":
        return Intrinsics(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]),
                          float(d["cx"]), float(d["cy"]), tuple(d.get("dist", ())))


def intrinsics_from_fovy(width: int, height: int, fovy_deg: float) -> Intrinsics:
    """Square pixels, centred principal point, vertical field of view in degrees (MuJoCo's `fovy`)."""
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    return Intrinsics(width, height, f, f, width / 2, height / 2)


def d455_intrinsics(width: int = 128, height: int = 128) -> Intrinsics:
    """RealSense D455 colour camera, about 90 x 65 degrees at 16:9; the vertical FOV is kept for any size."""
    return intrinsics_from_fovy(width, height, 65.0)


def _distortion_terms(intr: Intrinsics, xn: np.ndarray, yn: np.ndarray):
    """OpenCV's model on normalised coordinates: x_d = x * radial + dx, y_d = y * radial + dy."""
    k1, k2, p1, p2, k3 = (list(intr.dist) + [0.0] * 5)[:5]
    r2 = xn * xn + yn * yn
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    dx = 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
    dy = p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
    return radial, dx, dy


def project(intr: Intrinsics, p_cam: np.ndarray) -> np.ndarray:
    """p_cam [..., 3] (OpenCV camera frame, z > 0 in front) -> uv [..., 2] in pixels, distortion applied."""
    p = np.asarray(p_cam, dtype=np.float64)
    z = p[..., 2]
    xn, yn = p[..., 0] / z, p[..., 1] / z
    if intr.has_distortion:
        radial, dx, dy = _distortion_terms(intr, xn, yn)
        xn, yn = xn * radial + dx, yn * radial + dy
    return np.stack([intr.fx * xn + intr.cx, intr.fy * yn + intr.cy], axis=-1)


def undistort_normalized(intr: Intrinsics, uv: np.ndarray) -> np.ndarray:
    """uv [..., 2] pixels -> undistorted normalised coordinates [..., 2] (x/z, y/z)."""
    uv = np.asarray(uv, dtype=np.float64)
    xd = (uv[..., 0] - intr.cx) / intr.fx
    yd = (uv[..., 1] - intr.cy) / intr.fy
    if not intr.has_distortion:
        return np.stack([xd, yd], axis=-1)
    # Fixed-point iteration x <- (x_d - tangential(x)) / radial(x), as OpenCV does, run to convergence
    # (OpenCV's default 5 iterations leave ~1e-3 px of error for strong distortion).
    xn, yn = xd.copy(), yd.copy()
    for _ in range(100):
        radial, dx, dy = _distortion_terms(intr, xn, yn)
        xn_new, yn_new = (xd - dx) / radial, (yd - dy) / radial
        done = max(np.abs(xn_new - xn).max(initial=0), np.abs(yn_new - yn).max(initial=0)) < 1e-14
        xn, yn = xn_new, yn_new
        if done:
            break
    return np.stack([xn, yn], axis=-1)


def unproject(intr: Intrinsics, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """uv [..., 2] pixels and z-depth [...] -> points [..., 3] in the OpenCV camera frame."""
    xy = undistort_normalized(intr, uv)
    d = np.asarray(depth, dtype=np.float64)
    return np.stack([xy[..., 0] * d, xy[..., 1] * d, d], axis=-1)


def pixel_centers(intr: Intrinsics) -> np.ndarray:
    """uv [H, W, 2] of every pixel centre."""
    u, v = np.meshgrid(np.arange(intr.width) + 0.5, np.arange(intr.height) + 0.5)
    return np.stack([u, v], axis=-1)


def rays_cam(intr: Intrinsics) -> np.ndarray:
    """Ray directions [H, W, 3] through pixel centres in the camera frame, scaled so z = 1 (depth = t)."""
    xy = undistort_normalized(intr, pixel_centers(intr))
    return np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)


def rays_world(intr: Intrinsics, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel rays for poses T_world_cam [..., 4, 4] -> origins, dirs [..., H, W, 3] (dirs have z_cam = 1)."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    d_cam = rays_cam(intr)
    R = T[..., None, None, :3, :3]
    dirs = np.einsum("...ij,...j->...i", R, d_cam)
    origins = np.broadcast_to(T[..., None, None, :3, 3], dirs.shape)
    return origins, dirs


def T_cam_opencv_to_opengl(T_world_cam: np.ndarray) -> np.ndarray:
    """Swap a camera pose between OpenCV (y down, z forward) and OpenGL (y up, z back); its own inverse."""
    return np.asarray(T_world_cam, dtype=np.float64) @ _FLIP_YZ
