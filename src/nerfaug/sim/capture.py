"""Capture a novel object with the wrist camera: ~100 posed views around it on the lab table.

The gripper is moved kinematically so its wrist camera (fixed `T_gripper_cam`, D455-like intrinsics) looks at
the object from a spiral over the hemisphere, alternating close and far rings. Written as a nerfstudio
`transforms.json` directory (nerfaug.data.capture) with the object's region of interest (box + support plane).

Beside it, ground truth for evaluation only (never for training a NeRF):
`gt_masks/` (the object's visible pixels), `gt_object_rgba/` (the object rendered alone, transparent
background) and `gt_object.json` (its pose T_world_obj). `render_object_only` renders the latter for any poses.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from nerfaug.geometry.camera import Intrinsics, d455_intrinsics
from nerfaug.geometry.se3 import R_to_quat_wxyz, inv_T, make_T, rot_z

CAPTURE_XY = (0.05, 0.0)  # where the object rests on the table during a capture


@dataclasses.dataclass
class CaptureConfig:
    """Capture posed wrist-camera views of one object resting on the lab table."""

    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))]
    """Output capture directory (nerfstudio transforms.json + images + roi.json)."""
    object: str = "orange_juice"
    """Object to capture: a registered name (see `nerfaug sim list`) or a path to a .obj/.stl mesh."""
    object_scale: float = 1.0
    """Scale of a user mesh (file units -> metres)."""
    views: int = 100
    """Number of views."""
    width: int = 128
    """Image width (pixels)."""
    height: int = 128
    """Image height (pixels)."""
    distance_near: float = 0.0
    """Camera-to-object-centre distance of the close ring (m); 0 = framed: the object's bounding sphere fills
    `NEAR_FILL` of the frame's height, as a user moving the wrist camera close would (the arm's views at a grasp
    see the object that close)."""
    distance_far: float = 0.0
    """Camera-to-object-centre distance of the far ring (m); 0 = framed, the sphere fills `FAR_FILL`."""
    elevation_min_deg: float = 12.0
    """Lowest camera elevation above the table plane (degrees)."""
    elevation_max_deg: float = 75.0
    """Highest camera elevation (degrees)."""
    seed: int = 0
    """Seed of the object's yaw on the table."""
    show_gripper: bool = False
    """Render the gripper's fingers too (a real wrist capture sees them; they occlude the object at times)."""
    depth: bool = False
    """Also write depth maps (the D455 is an RGB-D camera; sim depth is noise-free)."""
    overwrite: bool = False
    """Replace an existing capture at `out`."""

    def __post_init__(self) -> None:
        from nerfaug.sim.objects import check_object_name, get_object, object_names

        check_object_name(self.object)
        if self.object not in object_names():  # a user mesh: load it now so a bad file or scale fails early
            get_object(self.object, self.object_scale)
        if not 8 <= self.views <= 2000:
            raise ValueError(f"--views must be within 8..2000, got {self.views}")
        near, far = self.distance_near, self.distance_far
        if (near, far) != (0.0, 0.0) and not 0.08 <= near <= far <= 1.5:
            raise ValueError("need 0.08 <= --distance-near <= --distance-far <= 1.5 (metres), or both 0 (framed by "
                             f"the object's size), got {near}, {far}")
        if not 5 <= self.elevation_min_deg <= self.elevation_max_deg <= 89:
            raise ValueError("need 5 <= --elevation-min-deg <= --elevation-max-deg <= 89 (degrees above the table)")
        if not (16 <= self.width <= 1024 and 16 <= self.height <= 1024):
            raise ValueError(f"image size {self.width}x{self.height} must be within 16..1024 pixels")


NEAR_FILL, FAR_FILL = 0.8, 0.4  # the bounding sphere's diameter over the frame's height, near and far ring


def framed_distances(radius_m: float, intr: Intrinsics) -> tuple[float, float]:
    """Distances (m) at which a sphere of `radius_m` spans NEAR_FILL and FAR_FILL of the frame's height,
    kept within 0.08..1.5 m."""
    half = 0.5 * intr.height / intr.fy  # tan(fovy / 2)
    return tuple(float(np.clip(radius_m / (f * half), 0.08, 1.5)) for f in (NEAR_FILL, FAR_FILL))


def spiral_poses(centre: np.ndarray, n: int, d_near: float, d_far: float, el_min: float, el_max: float,
                 phase: float = 0.0) -> np.ndarray:
    """OpenCV camera poses [n, 4, 4] looking at `centre`: golden-angle azimuths, elevations sweeping from low
    to high, distances alternating near/far (so both rings cover the whole hemisphere)."""
    from nerfaug.sim.scene import look_at

    golden = math.pi * (3 - math.sqrt(5))
    out = []
    for i in range(n):
        az = phase + i * golden
        el = math.radians(el_min + (el_max - el_min) * (i + 0.5) / n)
        dist = d_near if i % 2 == 0 else d_far
        eye = centre + dist * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        out.append(look_at(eye, centre))
    return np.stack(out)


def object_roi(obj, T_world_obj: np.ndarray, margin: float = 0.01):
    """The object's box in its canonical frame (its visual bounds + margin), that frame, and the support plane:
    the simulator knows the object's pose, as a user with a marker or a turntable does."""
    from nerfaug.data.capture import ROI

    return ROI(obj.bounds_min - margin, obj.bounds_max + margin, float(T_world_obj[2, 3]), T_world_obj)


@functools.lru_cache(maxsize=4)
def _object_only_model(name: str, scale: float, intr: Intrinsics):
    import mujoco

    from nerfaug.sim.objects import get_object
    from nerfaug.sim.scene import Placement, build_scene_xml

    xml = build_scene_xml([Placement("obj", get_object(name, scale), np.eye(4), "mocap")], {"aux": intr},
                          with_lab=False, with_gripper=False)
    return mujoco.MjModel.from_xml_string(xml)


def render_object_only(obj: str, intrinsics: Intrinsics, T_world_cam: np.ndarray, T_world_obj: np.ndarray | None = None,
                       obj_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The object alone (no table, no shadows), lit like the lab, background transparent.

    obj: object name (or mesh path); T_world_cam [N, 4, 4] OpenCV poses; T_world_obj [4, 4] (default identity:
    world = the object's canonical frame). Returns rgb uint8 [N, H, W, 3] (0 where empty), alpha uint8 [N, H, W]
    (255 on the object, 0 elsewhere: exact coverage, no anti-aliasing).
    """
    import copy

    import mujoco

    from nerfaug.geometry.se3 import validate_T
    from nerfaug.sim.render import CameraRenderer, set_world_camera

    Tc = validate_T(np.asarray(T_world_cam, dtype=np.float64).reshape(-1, 4, 4), "T_world_cam")
    To = np.eye(4) if T_world_obj is None else validate_T(T_world_obj, "T_world_obj")
    m = copy.copy(_object_only_model(obj, float(obj_scale), intrinsics.undistorted()))
    d = mujoco.MjData(m)
    mid = m.body_mocapid[m.body("obj").id]
    d.mocap_pos[mid] = To[:3, 3]
    d.mocap_quat[mid] = R_to_quat_wxyz(To[:3, :3])
    mujoco.mj_forward(m, d)
    body = m.body("obj").id
    rgb = np.zeros((len(Tc), intrinsics.height, intrinsics.width, 3), np.uint8)
    alpha = np.zeros((len(Tc), intrinsics.height, intrinsics.width), np.uint8)
    with CameraRenderer(m, {"aux": intrinsics.undistorted()}) as r:
        for i, T in enumerate(Tc):
            set_world_camera(m, d, "aux", T)
            ids = r.geom_ids(d, "aux")
            a = (ids >= 0) & (m.geom_bodyid[np.maximum(ids, 0)] == body)
            rgb[i] = r.rgb(d, "aux") * a[..., None]
            alpha[i] = a * 255
    return rgb, alpha


def capture(cfg: CaptureConfig) -> Path:
    """Run the capture, write the directory, return its path."""
    import mujoco
    from rich.progress import track

    from nerfaug.data.capture import Capture, write_capture
    from nerfaug.data.nerfstudio import write_gray
    from nerfaug.sim.gripper import T_gripper_cam_default
    from nerfaug.sim.objects import get_object
    from nerfaug.sim.render import CameraRenderer
    from nerfaug.sim.scene import HIDDEN_GROUP, SUPPORT_Z, Placement, build_scene_xml

    obj = get_object(cfg.object, cfg.object_scale)
    rng = np.random.default_rng(cfg.seed)
    T_world_obj = make_T(rot_z(rng.uniform(-math.pi, math.pi)), np.array([*CAPTURE_XY, SUPPORT_Z]))
    intr = d455_intrinsics(cfg.width, cfg.height)
    xml = build_scene_xml([Placement("obj", obj, T_world_obj, "static")], {"wrist": intr})
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    T_gc = T_gripper_cam_default()
    centre = (T_world_obj @ np.r_[0.5 * (obj.bounds_min + obj.bounds_max), 1.0])[:3]
    near, far = (cfg.distance_near, cfg.distance_far) if cfg.distance_far > 0 else \
        framed_distances(0.5 * float(np.linalg.norm(obj.bounds_max - obj.bounds_min)), intr)
    poses = spiral_poses(centre, cfg.views, near, far, cfg.elevation_min_deg,
                         cfg.elevation_max_deg, phase=rng.uniform(0, 2 * math.pi))
    grip_bodies = {b for b in range(m.nbody) if m.body(b).name.startswith("gripper")}
    if not cfg.show_gripper:
        m.geom_group[np.isin(m.geom_bodyid, list(grip_bodies))] = HIDDEN_GROUP
    j = m.joint("gripper/free").qposadr[0]
    body = m.body("obj").id
    images, masks, depths = [], [], []
    with CameraRenderer(m, {"wrist": intr}) as r:
        for T_world_cam in track(poses, description=f"capture {obj.name}"):
            T_wg = T_world_cam @ inv_T(T_gc)  # move the gripper so its wrist camera sits at T_world_cam
            d.qpos[j: j + 7] = np.r_[T_wg[:3, 3], R_to_quat_wxyz(T_wg[:3, :3])]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)
            images.append(r.rgb(d, "wrist"))
            ids = r.geom_ids(d, "wrist")
            masks.append((((ids >= 0) & (m.geom_bodyid[np.maximum(ids, 0)] == body)) * 255).astype(np.uint8))
            if cfg.depth:
                depths.append(_depth(r, d))
    roi = object_roi(obj, T_world_obj)
    cap = Capture(np.stack(images), poses, [intr] * len(poses), roi=roi,
                  depths=np.stack(depths).astype(np.float32) if cfg.depth else None,
                  extra_meta={"source": "nerfaug sim capture", "object": obj.name, "camera": "wrist (D455-like)",
                              "T_gripper_cam": T_gc.tolist(), "distances_m": [round(near, 4), round(far, 4)],
                              "ground_truth": "gt_* files: evaluation only"})
    out = write_capture(cfg.out, cap, overwrite=cfg.overwrite)
    rgb, alpha = render_object_only(cfg.object, intr, poses, T_world_obj, cfg.object_scale)
    (out / "gt_masks").mkdir()
    (out / "gt_object_rgba").mkdir()
    for i in range(len(poses)):
        name = f"frame_{i + 1:05d}.png"
        write_gray(out / "gt_masks" / name, masks[i])
        _write_rgba(out / "gt_object_rgba" / name, rgb[i], alpha[i])
    (out / "gt_object.json").write_text(json.dumps({
        "note": "simulator ground truth for evaluation only; do not use it to train or segment",
        "object": obj.name, "description": obj.description, "T_world_obj": T_world_obj.tolist(),
        "canonical_bounds_min": obj.bounds_min.tolist(), "canonical_bounds_max": obj.bounds_max.tolist(),
        "gt_masks": "the object's visible pixels in images/ (255)",
        "gt_object_rgba": "the object rendered alone (no table, no shadows), alpha = coverage"}, indent=2) + "\n")
    return out


def _depth(r, d) -> np.ndarray:
    rend = r._renderer("wrist")
    rend.enable_depth_rendering()
    try:
        rend.update_scene(d, "wrist", r.option)
        return rend.render().copy()
    finally:
        rend.disable_depth_rendering()


def _write_rgba(path: Path, rgb: np.ndarray, alpha: np.ndarray) -> None:
    import cv2

    bgra = np.concatenate([rgb[..., ::-1], alpha[..., None]], axis=-1)
    if not cv2.imwrite(str(path), bgra):
        raise OSError(f"could not write {path}")
