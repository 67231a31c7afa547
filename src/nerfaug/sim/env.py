"""The gym-style lab environment: `reset(seed) -> obs`, `step(action) -> (obs, success, done)`.

Action (7,): `dpos` (3, metres, world frame), `drot` (3, rotation vector in radians, world frame, applied on the
left: R <- exp(drot) R), `gripper` (1, in [0, 1]: 0 open at 85 mm, 1 closed). Deltas move the commanded gripper
pose (the mocap target) at the control rate; the gripper follows it through a stiff weld, so contacts stay
physical. Observations: camera images (uint8 [H, W, 3]), `T_world_gripper` [4, 4] (measured TCP pose),
`gripper_opening` (metres between the pads).

Seeds: recording uses seeds < EVAL_SEED_START, evaluation seeds >= EVAL_SEED_START, so a policy is never
evaluated on an initial state it was trained on; the env refuses the wrong range.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from nerfaug.geometry.camera import Intrinsics, d455_intrinsics
from nerfaug.geometry.se3 import R_to_quat_wxyz, make_T, quat_wxyz_to_R, rotvec_to_R
from nerfaug.sim.gripper import FINGER_TRAVEL_M, MAX_OPENING_M, T_gripper_cam_default, home_pose
from nerfaug.sim.render import CameraRenderer
from nerfaug.sim.scene import COLLISION_GROUP, SUPPORT_Z, build_scene_xml
from nerfaug.sim.tasks import get_task, placements, sample_poses, success

EVAL_SEED_START = 1_000_000
MAX_DPOS_M = 0.05
MAX_DROT_RAD = 0.3
WORKSPACE = (np.array([-0.35, -0.6, SUPPORT_Z + 0.005]), np.array([0.6, 0.6, SUPPORT_Z + 0.6]))
ACTION_SPACE = "delta_ee_world: dpos_xyz_m(3) + drot_rotvec_rad(3) + gripper_close_01(1)"
GRIPPER_ACTION = 6  # index of gripper_close_01 in an action


def check_seed(seed: int, split: str) -> int:
    """Raise a clear error when a seed is outside its split ('record': < 1e6, 'eval': >= 1e6, 'any')."""
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed {seed} is negative; seeds are non-negative integers")
    if split == "record" and seed >= EVAL_SEED_START:
        raise ValueError(f"seed {seed} is an evaluation seed (>= {EVAL_SEED_START}); recording seeds must be below "
                         f"{EVAL_SEED_START} so evaluation never repeats a training initial state")
    if split == "eval" and seed < EVAL_SEED_START:
        raise ValueError(f"seed {seed} is a recording seed; evaluation seeds start at {EVAL_SEED_START} "
                         f"(e.g. {EVAL_SEED_START + seed})")
    if split not in ("record", "eval", "any"):
        raise ValueError(f"seed split must be 'record', 'eval' or 'any', got {split!r}")
    return seed


@functools.lru_cache(maxsize=8)
def _compiled(task: str, obj: str, scale: float, up: str, cams: tuple, extra_ghost: str | None):
    import mujoco

    from nerfaug.sim.objects import get_object
    from nerfaug.sim.scene import Placement

    pl = placements(get_task(task), obj, scale, up)
    if extra_ghost is not None:
        pl.append(Placement("ghost", get_object(extra_ghost), np.eye(4), "ghost"))
    xml = build_scene_xml(pl, dict(cams))
    return mujoco.MjModel.from_xml_string(xml)


class LabEnv:
    """One task with one swap object. cameras: names -> Intrinsics ('wrist', 'static').

    seed_split: which seeds `reset` accepts ('record', 'eval', 'any'). ghost: an extra object name added as a
    collision-free kinematic body "ghost" (ground-truth renders). render=False skips the GL renderer.
    """

    def __init__(self, task: str, obj: str | None = None, cameras: dict[str, Intrinsics] | None = None,
                 control_hz: int = 10, seed_split: str = "record", obj_scale: float = 1.0, obj_up: str = "z",
                 ghost: str | None = None, render: bool = True, shadows: bool = True):
        import mujoco

        self._mj = mujoco
        self.task = get_task(task)
        self.obj_name = obj or self.task.original
        if not 5 <= control_hz <= 50:
            raise ValueError(f"control_hz must be in [5, 50] (the paper's policies run at 10-20 Hz), got {control_hz}")
        self.control_hz = control_hz
        self.seed_split = seed_split
        self.cameras = dict(cameras) if cameras is not None else {"wrist": d455_intrinsics()}
        base = _compiled(task, self.obj_name, float(obj_scale), obj_up, tuple(sorted(self.cameras.items())), ghost)
        self.model = _copy_model(base)
        if not shadows:  # ~6x faster rendering on a CPU, for tests and quick looks
            self.model.light_castshadow[:] = 0
        self.data = mujoco.MjData(self.model)
        self.n_substeps = max(1, round(1.0 / (control_hz * self.model.opt.timestep)))
        from nerfaug.sim.objects import get_object

        self.swap_object = get_object(self.obj_name, float(obj_scale), obj_up)
        self.T_gripper_cam = T_gripper_cam_default()
        self.renderer = CameraRenderer(self.model, self.cameras) if render and self.cameras else None
        self._body = lambda n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, n)
        self._gripper_mocap = self.model.body_mocapid[self._body("gripper/mocap")]
        self._pads = {self.model.geom(f"gripper/{s}_pad").id for s in ("left", "right")}
        self.t = 0
        self.T_world_obj0 = None
        self.seed = None

    # ------------------------------------------------------------------------------------------ state access
    def T_world_body(self, name: str) -> np.ndarray:
        b = self.model.body(name).id
        return make_T(self.data.xmat[b].reshape(3, 3), self.data.xpos[b].copy())

    @property
    def T_world_gripper(self) -> np.ndarray:
        return self.T_world_body("gripper")

    @property
    def gripper_opening(self) -> float:
        q = self.data.joint("gripper/left_slide").qpos[0] + self.data.joint("gripper/right_slide").qpos[0]
        return float(np.clip(MAX_OPENING_M - q, 0.0, MAX_OPENING_M))

    @property
    def T_world_target(self) -> np.ndarray:
        """The commanded gripper pose (mocap target) [4, 4]."""
        return make_T(quat_wxyz_to_R(self.data.mocap_quat[self._gripper_mocap]), self.data.mocap_pos[self._gripper_mocap])

    def speed(self, name: str) -> float:
        j = self.model.body(name).jntadr[0]
        return float(np.linalg.norm(self.data.qvel[self.model.jnt_dofadr[j]: self.model.jnt_dofadr[j] + 3]))

    def held(self, name: str) -> bool:
        """Both finger pads touch the body."""
        b = self.model.body(name).id
        touching = set()
        for g1, g2 in self.data.contact.geom[: self.data.ncon]:
            for pad, other in ((g1, g2), (g2, g1)):
                if pad in self._pads and self.model.geom_bodyid[other] == b:
                    touching.add(pad)
        return len(touching) == 2

    def set_body_pose(self, name: str, T: np.ndarray) -> None:
        b = self.model.body(name).id
        q = R_to_quat_wxyz(T[:3, :3])
        mid = self.model.body_mocapid[b]
        if mid >= 0:
            self.data.mocap_pos[mid], self.data.mocap_quat[mid] = T[:3, 3], q
            return
        j = self.model.body_jntadr[b]
        if j < 0:
            raise ValueError(f"body {name!r} is fixed; it cannot be moved")
        a = self.model.jnt_qposadr[j]
        self.data.qpos[a: a + 7] = np.r_[T[:3, 3], q]
        self.data.qvel[self.model.jnt_dofadr[j]: self.model.jnt_dofadr[j] + 6] = 0

    def _rest_z(self, name: str, x: float, y: float, yaw: float) -> float:
        """z at which the body, dropped at (x, y, yaw), first touches the collision geometry below it."""
        from nerfaug.sim.objects import get_object

        obj = self.swap_object if name == "obj" else get_object(dict(self.task.others)[name])
        c, s = math.cos(yaw), math.sin(yaw)
        pts = obj.collision_points
        px, py = x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]
        groups = np.zeros(6, np.uint8)
        groups[COLLISION_GROUP] = 1
        geomid = np.zeros(1, np.int32)
        top = SUPPORT_Z + 0.6
        best = SUPPORT_Z
        exclude = self.model.body(name).id
        for i in range(0, len(pts), max(1, len(pts) // 400)):
            d = self._mj.mj_ray(self.model, self.data, np.array([px[i], py[i], top]), np.array([0, 0, -1.0]), groups,
                                1, exclude, geomid)
            if d >= 0:
                best = max(best, top - d - pts[i, 2])
        kinematic = self.model.body_mocapid[exclude] >= 0
        return best if kinematic else best + 0.001  # free bodies drop from 1 mm and settle

    # ------------------------------------------------------------------------------------------ gym API
    def reset(self, seed: int) -> dict:
        m, d = self.model, self.data
        self.seed = check_seed(seed, self.seed_split)
        rng = np.random.default_rng(self.seed)
        self._mj.mj_resetData(m, d)
        T_home = home_pose(SUPPORT_Z)
        self.set_body_pose("gripper", T_home)
        d.mocap_pos[self._gripper_mocap], d.mocap_quat[self._gripper_mocap] = T_home[:3, 3], R_to_quat_wxyz(T_home[:3, :3])
        if _has_body(m, "ghost"):
            self.set_body_pose("ghost", make_T(np.eye(3), np.array([0.0, 0.0, -5.0])))
        self._mj.mj_forward(m, d)
        poses = sample_poses(self.task, rng)
        for name in sorted(poses, key=lambda n: n != "lid"):  # the lid first: others rest on nothing it covers
            x, y, yaw, *z = poses[name]
            zz = z[0] if z else self._rest_z(name, x, y, yaw)
            self.set_body_pose(name, make_T(_rot_z(yaw), np.array([x, y, zz])))
            self._mj.mj_forward(m, d)
        d.ctrl[:] = 0.0
        for _ in range(int(0.4 / m.opt.timestep)):  # settle
            self._mj.mj_step(m, d)
        self._mj.mj_forward(m, d)
        self.t = 0
        self.T_world_obj0 = self.T_world_body("obj")
        return self.observe()

    def observe(self) -> dict:
        obs = {"T_world_gripper": self.T_world_gripper, "gripper_opening": self.gripper_opening}
        if self.renderer is not None:
            for cam in self.cameras:
                obs[cam] = self.renderer.rgb(self.data, cam)
        return obs

    def apply_action(self, action: np.ndarray) -> None:
        """Advance the physics one control step under `action` (7,), without rendering."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (7,) or not np.isfinite(a).all():
            raise ValueError(f"action must be 7 finite numbers (dpos 3, drot 3, gripper 1), got shape {a.shape}")
        dpos = np.clip(a[:3], -MAX_DPOS_M, MAX_DPOS_M)
        drot = a[3:6]
        n = np.linalg.norm(drot)
        if n > MAX_DROT_RAD:
            drot = drot * (MAX_DROT_RAD / n)
        T0 = self.T_world_target
        p1 = np.clip(T0[:3, 3] + dpos, *WORKSPACE)
        R1 = rotvec_to_R(drot) @ T0[:3, :3]
        self.data.ctrl[:] = float(np.clip(a[6], 0.0, 1.0)) * FINGER_TRAVEL_M
        mid, n = self._gripper_mocap, self.n_substeps
        s = (np.arange(n) + 1.0) / n  # the target moves smoothly over the control period
        pos = (1 - s)[:, None] * T0[:3, 3] + s[:, None] * p1
        quat = R_to_quat_wxyz(T0[:3, :3] @ rotvec_to_R(s[:, None] * _R_to_rotvec(T0[:3, :3].T @ R1)))
        m, d, mj_step = self.model, self.data, self._mj.mj_step
        for i in range(n):
            d.mocap_pos[mid] = pos[i]
            d.mocap_quat[mid] = quat[i]
            mj_step(m, d)
        self._mj.mj_forward(m, d)  # poses and contacts of the new state (mj_step leaves those of the previous one)
        self.t += 1

    def step(self, action: np.ndarray) -> tuple[dict, bool, bool]:
        self.apply_action(action)
        ok = self.success()
        return self.observe(), ok, ok or self.t >= self.task.max_steps

    def success(self) -> bool:
        return bool(success(self.task, self))

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ---------------------------------------------------------------------------------------------- helpers
def _copy_model(model):
    import copy

    return copy.copy(model)


def _has_body(model, name: str) -> bool:
    import mujoco

    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _R_to_rotvec(R: np.ndarray) -> np.ndarray:
    from nerfaug.geometry.se3 import R_to_rotvec

    return R_to_rotvec(R)


__all__ = ["LabEnv", "check_seed", "EVAL_SEED_START", "ACTION_SPACE"]
