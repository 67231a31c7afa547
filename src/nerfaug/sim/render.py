"""Offscreen rendering of MuJoCo cameras: RGB (uint8), segmentation (geom ids), posed free cameras.

`ensure_gl_backend()` picks EGL, else OSMesa, when MUJOCO_GL is unset; it must run before `import mujoco`
(nerfaug.sim's __init__ calls it).
"""

from __future__ import annotations

import ctypes
import os
import sys
import warnings

import numpy as np

from nerfaug.geometry.camera import Intrinsics
from nerfaug.geometry.se3 import R_to_quat_wxyz


def ensure_gl_backend() -> str:
    """Set MUJOCO_GL to 'egl' (or 'osmesa' when libEGL is missing) unless the user chose one. Returns it."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    if "mujoco" in sys.modules:
        warnings.warn("mujoco was imported before nerfaug.sim with MUJOCO_GL unset, so it may use a windowed GL "
                      "backend; for headless rendering set MUJOCO_GL=egl (or osmesa) before importing mujoco",
                      RuntimeWarning, stacklevel=3)
    for backend, libs in (("egl", ("libEGL.so.1", "libEGL.so")), ("osmesa", ("libOSMesa.so.8", "libOSMesa.so"))):
        for lib in libs:
            try:
                ctypes.CDLL(lib)
            except OSError:
                continue
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
    return ""


class CameraRenderer:
    """One mujoco.Renderer per image size; renders named cameras of one model. Close it (or use `with`)."""

    def __init__(self, model, intrinsics: dict[str, Intrinsics]):
        import mujoco

        self._mj = mujoco
        self.model = model
        self.intrinsics = dict(intrinsics)
        self._renderers: dict[tuple, object] = {}
        self.option = mujoco.MjvOption()
        for name, intr in self.intrinsics.items():
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
                raise ValueError(f"camera {name!r} is not in the model")
            key = (intr.height, intr.width)
            if key not in self._renderers:
                try:
                    self._renderers[key] = mujoco.Renderer(model, intr.height, intr.width)
                except Exception as e:  # GL context creation failures come as several exception types
                    raise RuntimeError(
                        f"could not create an offscreen {intr.width}x{intr.height} MuJoCo renderer "
                        f"(MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {e}. Headless Linux needs "
                        "libegl1 + libgl1-mesa-dri (MUJOCO_GL=egl) or libosmesa6 (MUJOCO_GL=osmesa), and "
                        "MUJOCO_GL must be set before mujoco is first imported"
                    ) from e

    def _renderer(self, camera: str):
        intr = self.intrinsics[camera]
        return self._renderers[(intr.height, intr.width)]

    def rgb(self, data, camera: str, option=None) -> np.ndarray:
        """uint8 [H, W, 3]."""
        r = self._renderer(camera)
        r.update_scene(data, camera, self.option if option is None else option)
        return r.render().copy()

    def _seg_renderer(self, camera: str):
        """Segmentation needs a context without multisampling (resolving samples would blend the id colours)."""
        intr = self.intrinsics[camera]
        key = ("seg", intr.height, intr.width)
        if key not in self._renderers:
            q = self.model.vis.quality
            old, q.offsamples = q.offsamples, 0
            try:
                self._renderers[key] = self._mj.Renderer(self.model, intr.height, intr.width)
            finally:
                q.offsamples = old
        return self._renderers[key]

    def _plain_render(self, data, camera: str, option, mode: str) -> np.ndarray:
        """One render of the non-multisampled context in `mode` ('segmentation' or 'depth')."""
        r = self._seg_renderer(camera)
        getattr(r, f"enable_{mode}_rendering")()
        try:
            r.update_scene(data, camera, self.option if option is None else option)
            return r.render()
        finally:
            getattr(r, f"disable_{mode}_rendering")()

    def geom_ids(self, data, camera: str, option=None) -> np.ndarray:
        """int32 [H, W]: the visible geom's id per pixel, -1 where nothing (or a non-geom) is seen."""
        seg = self._plain_render(data, camera, option, "segmentation")
        ids = seg[..., 0].astype(np.int32)
        ids[seg[..., 1] != int(self._mj.mjtObj.mjOBJ_GEOM)] = -1
        return ids

    def depth(self, data, camera: str, option=None) -> np.ndarray:
        """float32 [H, W]: camera z-depth in metres (MuJoCo's linearised depth buffer, no multisampling)."""
        return self._plain_render(data, camera, option, "depth").astype(np.float32)

    def geom_ids_depth(self, data, camera: str, option=None) -> tuple[np.ndarray, np.ndarray]:
        """(`geom_ids`, `depth`) of one render: MuJoCo's depth mode draws the segmentation colours too, so the id
        image is read back from the same frame (half the renders of asking for each)."""
        r = self._seg_renderer(camera)
        r.enable_depth_rendering()
        try:
            r.update_scene(data, camera, self.option if option is None else option)
            z = r.render().astype(np.float32)
            rgb = np.empty((r.height, r.width, 3), np.uint8)
            self._mj.mjr_readPixels(rgb, None, r._rect, r._mjr_context)  # noqa: SLF001 (mujoco.Renderer's own)
        finally:
            r.disable_depth_rendering()
        rgb = rgb[::-1] if r._gl_context else rgb  # noqa: SLF001 (EGL and OSMesa read bottom-up, as render flips)
        seg = rgb.astype(np.int32) @ np.array([1, 1 << 8, 1 << 16], np.int32)
        return _segid_to_geom(r.scene, seg, int(self._mj.mjtObj.mjOBJ_GEOM)), z

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _segid_to_geom(scene, seg: np.ndarray, geom_type: int) -> np.ndarray:
    """A segmentation-colour image (scene geom segid + 1; 0 = nothing) -> geom ids, -1 where not a geom (as
    mujoco.Renderer's segmentation mode maps it)."""
    lut = np.full(scene.ngeom + 2, -1, np.int32)
    for g in scene.geoms[:scene.ngeom]:
        if g.segid != -1 and g.objtype == geom_type:
            lut[g.segid + 1] = g.objid
    return lut[np.clip(seg, 0, len(lut) - 1)]


def set_world_camera(model, data, camera: str, T_world_cam_opencv: np.ndarray) -> None:
    """Pose a camera attached to the world body (e.g. 'aux') at an OpenCV pose, then update camera frames."""
    import mujoco

    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cid < 0 or model.cam_bodyid[cid] != 0:
        raise ValueError(f"camera {camera!r} must exist and be attached to the world body")
    T = np.asarray(T_world_cam_opencv, dtype=np.float64)
    model.cam_pos[cid] = T[:3, 3]
    model.cam_quat[cid] = R_to_quat_wxyz(T[:3, :3] @ np.diag([1.0, -1.0, -1.0]))
    mujoco.mj_camlight(model, data)


def body_of_geoms(model, ids: np.ndarray) -> np.ndarray:
    """Map a geom-id image to a body-id image (-1 stays -1)."""
    out = np.full(ids.shape, -1, dtype=np.int32)
    ok = ids >= 0
    out[ok] = model.geom_bodyid[ids[ok]]
    return out
