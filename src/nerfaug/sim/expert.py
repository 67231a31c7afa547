"""Scripted experts: grasps planned from each object's collision geometry, waypoints per task stage.

The expert is closed-loop between stages: each stage (grasp, place, ...) is planned from the simulator state when
it starts, so a place uses the object's actual pose in the hand. Within a stage it drives the commanded gripper
pose towards waypoints at a bounded speed and emits the 7-D delta actions the env takes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from nerfaug.geometry.se3 import R_to_rotvec, make_T
from nerfaug.sim.gripper import FINGERTIP_Z, MAX_OPENING_M, top_down_R
from nerfaug.sim.objects import SimObject
from nerfaug.sim.scene import COLLISION_GROUP, SUPPORT_Z
from nerfaug.sim.tasks import LIFT_HEIGHT_M

FAST_M, SLOW_M, ROT_RAD = 0.025, 0.01, 0.12  # per control step at 10 Hz: 25 cm/s, 10 cm/s, 1.2 rad/s
MAX_GRASP_WIDTH_M = 0.078
ROUND_MAX_RATIO = 1.15  # round slices measured 1.01-1.08 widest/narrowest (pear, can, bottles, lid); boxes >= 1.4


@dataclasses.dataclass
class Waypoint:
    T: np.ndarray  # commanded gripper pose [4, 4]
    grip: float  # 0 open, 1 closed
    speed: float = FAST_M
    hold: int = 0  # control steps to wait once reached (gripper motion)


def plan_grasp(obj: SimObject, T_world_obj: np.ndarray, yaw_ref: float = 0.0) -> tuple[np.ndarray, float]:
    """Top-down grasp from the object's collision geometry: (T_world_gripper at the grasp, width at the grasp m).

    Height: `obj.grasp_z` or 45% of the height (kept so the fingertips clear the support and the pads cover
    the top). Closing axis: the narrower horizontal extent of the collision slice at that height; the
    gripper yaw closest to `yaw_ref` is used (the wrist camera stays on the same side). A slice that is round
    (`is_round`: the pear, a can, a bottle) is grasped at `yaw_ref` itself: any closing axis fits it, and one taken
    from its axes would turn the wrist with the object's random rest yaw, which the wrist view cannot see.
    """
    h = float(obj.bounds_max[2])
    zg = obj.grasp_z if obj.grasp_z is not None else float(np.clip(0.45 * h, FINGERTIP_Z + 0.006, max(h - 0.012, FINGERTIP_Z + 0.006)))
    pts = obj.collision_points
    sl = pts[np.abs(pts[:, 2] - zg) < 0.012]
    if len(sl) < 4:
        sl = pts
    lo, hi = sl[:, :2].min(0), sl[:, :2].max(0)
    ext = hi - lo
    axis = int(np.argmin(ext))
    d = T_world_obj[:3, :3] @ np.eye(3)[axis]
    yaw = math.atan2(-d[0], d[1])
    yaw = (yaw - yaw_ref + math.pi / 2) % math.pi - math.pi / 2 + yaw_ref  # closing axis is symmetric
    width = float(ext[axis])
    if is_round(sl[:, :2]):
        yaw = yaw_ref
        u = T_world_obj[:3, :3].T @ top_down_R(yaw)[:, 1]  # the closing axis in the object frame
        width = float(np.ptp(sl[:, :2] @ u[:2]))
    if width > MAX_GRASP_WIDTH_M:
        raise ValueError(f"object {obj.name!r} is {width * 100:.1f} cm wide at its grasp height {zg * 100:.1f} cm; "
                         f"the gripper opens {MAX_OPENING_M * 100:.1f} cm: choose a narrower object")
    centre = np.array([*(0.5 * (lo + hi)), zg, 1.0])
    p = (T_world_obj @ centre)[:3]
    return make_T(top_down_R(yaw), p), width


def is_round(xy: np.ndarray, max_ratio: float = ROUND_MAX_RATIO) -> bool:
    """Whether points [N, 2] span about the same width in every horizontal direction (1 deg steps)."""
    a = np.deg2rad(np.arange(0.0, 180.0, 1.0))
    proj = xy @ np.stack([np.cos(a), np.sin(a)])
    w = proj.max(0) - proj.min(0)
    return bool(w.max() <= max_ratio * w.min())


def surface_z(env, x: float, y: float, exclude_body: str | None) -> float:
    """Height of the collision geometry under (x, y), ignoring one body (e.g. the object in the hand)."""
    import mujoco

    groups = np.zeros(6, np.uint8)
    groups[COLLISION_GROUP] = 1
    top = SUPPORT_Z + 0.6
    ex = env.model.body(exclude_body).id if exclude_body else -1
    d = mujoco.mj_ray(env.model, env.data, np.array([x, y, top]), np.array([0, 0, -1.0]), groups, 1, ex,
                      np.zeros(1, np.int32))
    return top - d if d >= 0 else SUPPORT_Z


def _lifted(T: np.ndarray, dz: float) -> np.ndarray:
    T = T.copy()
    T[2, 3] += dz
    return T


def grasp_stage(env, body: str, obj: SimObject, lift_to_base_z: float) -> list[Waypoint]:
    T_obj = env.T_world_body(body)
    T_g, _ = plan_grasp(obj, T_obj)
    tcp_above_base = T_g[2, 3] - T_obj[2, 3]
    T_lift = _lifted(T_g, max(0.0, lift_to_base_z + tcp_above_base - T_g[2, 3]))
    return [Waypoint(_lifted(T_g, 0.1), 0.0), Waypoint(T_g, 0.0, SLOW_M, hold=1), Waypoint(T_g, 1.0, SLOW_M, hold=6),
            Waypoint(T_lift, 1.0, SLOW_M)]


def place_stage(env, body: str, xy: tuple[float, float], base_z: float, carry_base_z: float) -> list[Waypoint]:
    """Carry the held `body` at carry height, put its canonical origin over xy, lower to base_z, release."""
    T_tcp, T_obj = env.T_world_target, env.T_world_body(body)
    off = T_obj[:3, 3] - env.T_world_gripper[:3, 3]
    T_carry = T_tcp.copy()
    T_carry[2, 3] = max(T_tcp[2, 3], carry_base_z - off[2])
    T_over = T_carry.copy()
    T_over[:2, 3] = np.asarray(xy) - off[:2]
    T_down = T_over.copy()
    T_down[2, 3] = base_z - off[2]
    return [Waypoint(T_carry, 1.0), Waypoint(T_over, 1.0), Waypoint(T_down, 1.0, SLOW_M, hold=1),
            Waypoint(T_down, 0.0, SLOW_M, hold=5), Waypoint(_lifted(T_down, 0.1), 0.0, SLOW_M)]


def stages(env):
    """Yield waypoint lists, one per stage, each planned when the previous one is done."""
    task, obj, S = env.task.name, env.swap_object, SUPPORT_Z
    if task == "lift_up_high":
        yield grasp_stage(env, "obj", obj, S + LIFT_HEIGHT_M + 0.06)
        yield [Waypoint(env.T_world_target, 1.0, hold=5)]
    elif task == "remove_object":
        yield grasp_stage(env, "obj", obj, S + 0.12)
        pan = env.T_world_body("pan")[:3, 3]
        yield place_stage(env, "obj", (pan[0], pan[1] + 0.2), S + 0.015, S + 0.12)
    elif task == "place_in_chest":
        yield grasp_stage(env, "obj", obj, S + 0.17)
        c = env.T_world_body("chest")[:3, 3]
        yield place_stage(env, "obj", (c[0], c[1]), S + 0.012 + 0.012, S + 0.17)
    elif task == "serve_on_plate":
        from nerfaug.sim.objects import get_object

        yield grasp_stage(env, "item", get_object("pear"), S + 0.13)
        p = env.T_world_body("obj")[:3, 3]
        yield place_stage(env, "item", (p[0], p[1]), surface_z(env, p[0], p[1], "item") + 0.012, S + 0.13)
    elif task == "cook_with_pot":
        from nerfaug.sim.objects import get_object

        yield grasp_stage(env, "lid", get_object("pot_lid"), S + 0.16)
        yield place_stage(env, "lid", (0.0, -0.34), S + 0.01, S + 0.16)
        pot = env.T_world_body("pot")[:3, 3]
        yield grasp_stage(env, "obj", obj, S + 0.16)
        yield place_stage(env, "obj", (pot[0], pot[1]), S + 0.006 + 0.012, S + 0.16)
    else:
        raise KeyError(task)


class ScriptedExpert:
    """`act() -> action (7,)` until `done`. Uses privileged simulator state (an Oracle)."""

    def __init__(self, env, settle_steps: int = 4):
        self.env = env
        self._stages = stages(env)
        self._queue: list[Waypoint] = []
        self._hold = 0
        self._settle = settle_steps
        self.done = False

    def _next(self) -> Waypoint | None:
        while not self._queue:
            try:
                self._queue = list(next(self._stages))
            except StopIteration:
                return None
        return self._queue[0]

    def act(self) -> np.ndarray:
        w = self._next()
        T0 = self.env.T_world_target
        if w is None:
            self._settle -= 1
            self.done = self._settle <= 0
            return np.r_[np.zeros(6), self._last_grip]
        dp = w.T[:3, 3] - T0[:3, 3]
        n = np.linalg.norm(dp)
        if n > w.speed:
            dp *= w.speed / n
        dr = R_to_rotvec(w.T[:3, :3] @ T0[:3, :3].T)
        nr = np.linalg.norm(dr)
        if nr > ROT_RAD:
            dr *= ROT_RAD / nr
        if n <= w.speed + 1e-9 and nr <= ROT_RAD + 1e-9:  # reaches the waypoint with this action
            if self._hold >= w.hold:
                self._queue.pop(0)
                self._hold = 0
            else:
                self._hold += 1
        self._last_grip = w.grip
        return np.r_[dp, dr, w.grip]

    _last_grip = 0.0


def run_expert(env, seed: int, on_step=None) -> bool:
    """Reset `env` with `seed`, run the expert until done or the task horizon; returns success.

    on_step(obs, action) is called before every step with the observation the action was chosen from.
    """
    obs = env.reset(seed)
    expert = ScriptedExpert(env)
    while env.t < env.task.max_steps:
        a = expert.act()
        if expert.done:
            break
        if on_step is None:
            env.apply_action(a)
            continue
        on_step(obs, a)
        obs, _, _ = env.step(a)
    return env.success()
