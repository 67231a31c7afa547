"""The gripper drawn from its model (MJCF) at any pose and opening, seen from a wrist or a static camera.

The demos show the fingers at the opening the *original* object left them; a narrower novel object lets them
close further (cook_with_pot: 6.0 cm on the soup can, 1.2 cm on the butter), a view the demos never hold.
With the gripper's MJCF the fingers are rendered alone for any opening (colour, z-depth, mask), and augment
draws them in place of the demo's (`augment.fingers`). Erase renders the whole gripper (every geom of the root
body's subtree: palm, wrist, forearm, fingers) in every camera, as the exact mask and depth of what may stand in
front of the object, where the demos alone give only an estimate (`segment.gripper`).

Conventions the MJCF follows (the lab's gripper does: `nerfaug sim gripper-mjcf`): a body `root_body` with a free
joint, whose frame is the gripper frame (`T_world_gripper`); the wrist camera on it under the dataset's camera
name (a static camera is added to the world at the dataset's pose and intrinsics); slide joints `finger_joints`
whose position is (max_opening - opening) / 2 each. The finger geoms are those of the bodies the slide joints
move. The lights are the MJCF's; shadows are switched off (the fingers alone cast none that the scene would show,
and a CPU renders ~6x faster without them).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from nerfaug.geometry.camera import Intrinsics
from nerfaug.geometry.se3 import R_to_quat_wxyz

OPENING_QUANTUM_M = 5e-5  # wrist views cached per 0.05 mm of opening: each pad within 0.0125 mm, ~0.01 px at 10 cm


@dataclasses.dataclass(frozen=True)
class GripperMJCF:
    path: Path
    root_body: str = "gripper"
    finger_joints: tuple[str, ...] = ("gripper/left_slide", "gripper/right_slide")
    max_opening_m: float = 0.085


class GripperRenderer:
    """`render(T_world_gripper [T, 4, 4], opening [T]) -> (mask bool, rgb uint8, depth float32)` per frame.

    mount 'wrist': `T_mount` is the dataset's T_gripper_cam, and the MJCF's camera of that name must match it;
    'static': `T_mount` is T_world_cam, and a camera with the dataset's intrinsics is added there."""

    def __init__(self, spec: GripperMJCF, camera: str, intr: Intrinsics, T_mount: np.ndarray,
                 mount: str = "wrist") -> None:
        from nerfaug.sim.render import CameraRenderer, ensure_gl_backend

        ensure_gl_backend()
        import mujoco

        if mount not in ("wrist", "static"):
            raise ValueError(f"GripperRenderer: mount must be 'wrist' or 'static', got {mount!r}")
        self._mj, self.spec = mujoco, spec
        self.camera = camera if mount == "wrist" else f"nerfaug/{camera}"
        try:
            s = mujoco.MjSpec.from_file(str(spec.path))
            if mount == "static":
                _add_world_camera(s, self.camera, intr, T_mount)
            m = s.compile()
        except Exception as e:  # mujoco raises ValueError for parse and compile errors alike
            raise ValueError(f"{spec.path}: not a loadable MJCF ({e})") from None
        self.model, self.data = m, mujoco.MjData(m)
        cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, self.camera)
        if cam < 0:
            raise ValueError(f"{spec.path}: no camera {camera!r} (the dataset's wrist camera) in the gripper MJCF")
        if mount == "wrist":
            _check_intrinsics(m, cam, intr, spec.path)
        root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.root_body)
        free = [j for j in range(m.njnt) if m.jnt_bodyid[j] == root and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        if root < 0 or not free:
            raise ValueError(f"{spec.path}: expected a body {spec.root_body!r} with a free joint (the gripper frame)")
        self._free = int(m.jnt_qposadr[free[0]])
        self._slides, self._finger_bodies = [], []
        for name in spec.finger_joints:
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0 or m.jnt_type[j] != mujoco.mjtJoint.mjJNT_SLIDE:
                raise ValueError(f"{spec.path}: expected a slide joint {name!r} (a finger)")
            self._slides.append((int(m.jnt_qposadr[j]), m.jnt_range[j].copy()))
            self._finger_bodies.append(int(m.jnt_bodyid[j]))
        parents = m.body_parentid
        under = lambda b, tops: b in tops or (b > 0 and under(int(parents[b]), tops))  # noqa: E731
        self._finger_of_geom = np.full(m.ngeom, -1, np.int8)  # which finger (slide joint) moves a geom, -1 none
        for k, b in enumerate(self._finger_bodies):
            self._finger_of_geom[[g for g in range(m.ngeom) if under(int(m.geom_bodyid[g]), {b})]] = k
        self._robot_geoms = np.array([g for g in range(m.ngeom) if under(int(m.geom_bodyid[g]), {root})])
        # geom id -> pixel label: k = the finger of slide joint k, F = another gripper geom, -1 none (the last entry
        # is geom id -1, nothing seen)
        F = len(self._finger_bodies)
        self._label_of_geom = np.full(m.ngeom + 1, -1, np.int8)
        self._label_of_geom[self._robot_geoms] = F
        fingers = np.flatnonzero(self._finger_of_geom >= 0)
        self._label_of_geom[fingers] = self._finger_of_geom[fingers]
        if mount == "wrist":
            self._pose(np.eye(4), spec.max_opening_m)
            _check_mount(self.data, cam, T_mount, spec.path)
        self._castshadow = m.light_castshadow.copy()  # the MJCF's, for shadow_light
        m.light_castshadow[:] = 0
        self._cams = CameraRenderer(m, {self.camera: intr})
        # A wrist camera in an MJCF of the gripper alone sees the same of it at the same opening, wherever it is.
        self._rigid_view = mount == "wrist" and len(self._robot_geoms) == m.ngeom
        self._seen: dict = {}  # quantised opening (rigid view) or (pose, opening) -> (labels, depth)

    def _pose(self, T_world_gripper: np.ndarray, opening: float, quat: np.ndarray | None = None) -> None:
        """quat: T_world_gripper's rotation as (w, x, y, z) where the caller has it (one vectorised call a batch)."""
        d, a = self.data, self._free
        d.qpos[a:a + 3] = T_world_gripper[:3, 3]
        d.qpos[a + 3:a + 7] = R_to_quat_wxyz(T_world_gripper[:3, :3]) if quat is None else quat
        for adr, (lo, hi) in self._slides:
            d.qpos[adr] = float(np.clip(0.5 * (self.spec.max_opening_m - opening), lo, hi))
        self._mj.mj_forward(self.model, d)

    def render(self, T_world_gripper: np.ndarray, opening: np.ndarray, colour: bool = True, depth: bool = True,
               whole: bool = False):
        """-> mask bool [T, H, W] (the finger geoms; with `whole` every geom of the gripper), rgb uint8 [T, H, W, 3]
        (zeros without `colour`), depth float32 [T, H, W] (camera z-depth in metres on the mask, 0 elsewhere and
        without `depth`)."""
        T, cams = len(opening), self._cams
        H, W = cams.intrinsics[self.camera].height, cams.intrinsics[self.camera].width
        mask, rgb, z = np.zeros((T, H, W), bool), np.zeros((T, H, W, 3), np.uint8), np.zeros((T, H, W), np.float32)
        F, quats = len(self._finger_bodies), _quats(T_world_gripper)
        for t in range(T):
            labels, zt = self._labels(T_world_gripper[t], float(opening[t]), quats[t], posed=colour)
            mask[t] = labels >= 0 if whole else (labels >= 0) & (labels < F)
            if depth:
                z[t] = np.where(mask[t], zt, 0.0)
            if colour:  # the world's lights move across it: rendered per frame
                rgb[t] = cams.rgb(self.data, self.camera)
        return mask, rgb, z

    def _labels(self, T_world_gripper: np.ndarray, opening: float, quat: np.ndarray,
                posed: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The gripper at the opening `render` draws -> (label int8 [H, W]: k = finger k, len(finger_joints) =
        another gripper geom, -1 none; camera z-depth float32 [H, W] on the gripper, 0 elsewhere), one render of
        ids and depth for both. Cached per opening in a rigid wrist view (the same pixels wherever it is), else per
        pose and opening (augment asks for one frame at the same opening up to three times). With `posed` the data is
        left posed at T_world_gripper (for a colour render or the fingers' positions; a cached frame needs no pose)."""
        T_wg, w, rigid = np.ascontiguousarray(T_world_gripper, np.float64), self._drawn(opening), self._rigid_view
        key = round(w / OPENING_QUANTUM_M) if rigid else (T_wg.tobytes(), w)
        hit, done = self._seen.get(key), False
        if hit is None:
            # A rigid view is rendered at one pose: the same pixels to the last bit whichever frame asked first
            # (another pose's round-off moves an edge pixel).
            self._pose(np.eye(4) if rigid else T_wg, w, _IDENTITY_QUAT if rigid else quat)
            ids, z = self._cams.geom_ids_depth(self.data, self.camera)
            labels = self._label_of_geom[ids]
            hit = (labels, np.where(labels >= 0, z, 0.0).astype(np.float32))
            self._seen = self._seen if len(self._seen) < 1024 else {}  # <= ~80 MB at 128 x 128
            self._seen[key], done = hit, not rigid
        if posed and not done:
            self._pose(T_wg, w, quat)
        return hit

    def _drawn(self, opening: float) -> float:
        """The opening `render` draws (quantised in a rigid wrist view, whose renders it caches)."""
        return round(opening / OPENING_QUANTUM_M) * OPENING_QUANTUM_M if self._rigid_view else opening

    def finger_parts(self, T_world_gripper: np.ndarray, opening: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """-> (which finger each pixel sees, int8 [T, H, W]: the index in `finger_joints`, -1 none; the world position
        of each finger's body [T, F, 3]), at the openings `render` draws."""
        T, intr, F = len(opening), self._cams.intrinsics[self.camera], len(self._finger_bodies)
        parts, pos = np.full((T, intr.height, intr.width), -1, np.int8), np.zeros((T, F, 3))
        quats = _quats(T_world_gripper)
        for t in range(T):
            labels, _ = self._labels(T_world_gripper[t], float(opening[t]), quats[t])
            parts[t] = np.where(labels < F, labels, -1)
            pos[t] = self.data.xpos[self._finger_bodies]
        return parts, pos

    def geom_boxes(self, T_world_gripper: np.ndarray, opening: np.ndarray):
        """Every gripper geom as a posed box per frame: (centre [T, G, 3], axes R [T, G, 3, 3], half sizes [G, 3]),
        world frame. MuJoCo's geom_aabb is each geom's box in its own frame (a cylinder's or a mesh's bounding box)."""
        m, d, g = self.model, self.data, self._robot_geoms
        aabb = m.geom_aabb[g]
        centre, R = np.zeros((len(opening), len(g), 3)), np.zeros((len(opening), len(g), 3, 3))
        quats = _quats(T_world_gripper)
        for t in range(len(opening)):
            self._pose(np.asarray(T_world_gripper[t], np.float64), float(opening[t]), quats[t])
            R[t] = d.geom_xmat[g].reshape(-1, 3, 3)
            centre[t] = d.geom_xpos[g] + np.einsum("gij,gj->gi", R[t], aabb[:, :3])
        return centre, R, aabb[:, 3:].copy()

    def shadow_light(self):
        """The MJCF's first shadow-casting light: (position [3], False) or (direction of travel [3], True) for a
        directional one, world frame; None without one. Lights hang in the world body (not on the gripper)."""
        m = self.model
        for i in range(m.nlight):
            if self._castshadow[i] and m.light_bodyid[i] == 0:
                directional = bool(m.light_type[i] == self._mj.mjtLightType.mjLIGHT_DIRECTIONAL) \
                    if hasattr(m, "light_type") else bool(m.light_directional[i])
                return (m.light_dir0[i].copy() if directional else m.light_pos0[i].copy()), directional
        return None

    def close(self) -> None:
        self._cams.close()


_IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


def _quats(T_world_gripper: np.ndarray) -> np.ndarray:
    """[T, 4, 4] -> their rotations as (w, x, y, z) [T, 4], in one vectorised call (~0.2 ms a frame one by one)."""
    return R_to_quat_wxyz(np.asarray(T_world_gripper, np.float64)[:, :3, :3]).reshape(-1, 4)


def gripper_renderers(path: Path, cameras) -> dict:
    """{camera name: GripperRenderer} of the gripper MJCF for every dataset camera (`data.schema.CameraSpec`);
    refused (ValueError) when the MJCF does not fit one of them."""
    spec = GripperMJCF(Path(path))
    return {c.name: GripperRenderer(spec, c.name, c.intrinsics,
                                    c.T_gripper_cam if c.mount == "wrist" else c.T_world_cam, c.mount)
            for c in cameras}


def _add_world_camera(s, name: str, intr: Intrinsics, T_world_cam: np.ndarray) -> None:
    """A camera fixed in the world at an OpenCV pose, imaging like `intr` (as `sim.scene.camera_intrinsics_attrs`)."""
    if intr.has_distortion:
        raise ValueError("the MuJoCo renderer draws undistorted pinhole images; the static camera has distortion")
    c = s.worldbody.add_camera(name=name)
    c.pos = np.asarray(T_world_cam[:3, 3], np.float64)
    c.quat = R_to_quat_wxyz(np.asarray(T_world_cam[:3, :3], np.float64) @ np.diag([1.0, -1.0, -1.0]))
    c.sensor_size = [intr.width, intr.height]
    c.resolution = [intr.width, intr.height]
    c.focal_pixel = [intr.fx, intr.fy]
    c.principal_pixel = [intr.width / 2 - intr.cx, intr.height / 2 - intr.cy]


def _check_intrinsics(m, cam: int, intr: Intrinsics, path) -> None:
    """The MJCF's camera must image like the dataset's (else the fingers land on other pixels)."""
    if m.cam_sensorsize[cam].any():
        fx, fy = m.cam_intrinsic[cam][:2] / m.cam_sensorsize[cam] * m.cam_resolution[cam]
    else:
        fx = fy = 0.5 * intr.height / math.tan(0.5 * math.radians(float(m.cam_fovy[cam])))
    if abs(fx - intr.fx) > 0.01 * intr.fx or abs(fy - intr.fy) > 0.01 * intr.fy:
        raise ValueError(f"{path}: its camera has focal lengths ({fx:.1f}, {fy:.1f}) px at {intr.width}x{intr.height}, "
                         f"the dataset's ({intr.fx:.1f}, {intr.fy:.1f}); write the MJCF for these intrinsics")


def _check_mount(d, cam: int, T_gripper_cam: np.ndarray, path) -> None:
    """With the gripper at the origin the camera must sit at the dataset's T_gripper_cam (OpenCV axes)."""
    R_mj = d.cam_xmat[cam].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])  # MuJoCo cameras look down -z, y up
    if np.abs(d.cam_xpos[cam] - T_gripper_cam[:3, 3]).max() > 1e-3 or np.abs(R_mj - T_gripper_cam[:3, :3]).max() > 1e-2:
        raise ValueError(f"{path}: its wrist camera sits at {np.round(d.cam_xpos[cam], 4).tolist()} in the gripper "
                         f"frame, the dataset's at {np.round(T_gripper_cam[:3, 3], 4).tolist()} (or turned otherwise)")
