"""The paper's pose chain over whole trajectories, vectorised (NeRF-Aug eq. 1-3).

1. `T_world_cam(t) = T_world_gripper(t) @ T_gripper_cam` for a wrist camera; a static camera keeps `T_world_cam`.
2. `T_obj_cam(t) = inv(T_world_obj(t)) @ T_world_cam(t)`.
3. `T_world_obj(t)`: resting at `T_world_obj0` until a grasp, rigid in the gripper from the grasp
   (`T_gripper_obj` frozen at `t_grasp`, hence `T_obj_cam(t) = T_obj_cam(t_grasp)` for a wrist camera), left where
   it was released (optionally settled onto the support plane), grasped again if the gripper closes on it again.
   Objects that are never grasped stay static. Small per-step noise is added before rendering.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from nerfaug.geometry.se3 import inv_T, make_T, rot_z, sample_pose_noise, validate_T


def T_world_cam_wrist(T_world_gripper: np.ndarray, T_gripper_cam: np.ndarray) -> np.ndarray:
    """Eq. 1: T_world_gripper [T, 4, 4], T_gripper_cam [4, 4] -> T_world_cam [T, 4, 4]."""
    return np.asarray(T_world_gripper, dtype=np.float64) @ np.asarray(T_gripper_cam, dtype=np.float64)


def T_obj_cam(T_world_obj: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """Eq. 2: T_world_obj [T, 4, 4], T_world_cam [T, 4, 4] or [4, 4] -> T_obj_cam [T, 4, 4]."""
    return inv_T(T_world_obj) @ np.asarray(T_world_cam, dtype=np.float64)


def detect_grasp_intervals(opening: np.ndarray, close_below: float, open_above: float) -> list[tuple[int, int]]:
    """Closed intervals [t_grasp, t_release) of a gripper-opening signal [T] (metres), with hysteresis.

    The gripper counts as closed from the first step with opening < close_below until the first later step
    with opening > open_above; `t_release = T` when it never reopens. The gap between the two thresholds
    keeps sensor jitter from splitting one grasp into many.
    """
    opening = np.asarray(opening, dtype=np.float64)
    if opening.ndim != 1 or not np.isfinite(opening).all():
        raise ValueError(f"gripper opening: expected a finite [T] signal, got shape {opening.shape}")
    if not close_below < open_above:
        raise ValueError(f"grasp hysteresis needs close_below < open_above, got {close_below} >= {open_above}")
    intervals, closed, start = [], False, 0
    for t, w in enumerate(opening):
        if not closed and w < close_below:
            closed, start = True, t
        elif closed and w > open_above:
            closed = False
            intervals.append((start, t))
    if closed:
        intervals.append((start, len(opening)))
    return intervals


def settle_on_plane(T_world_obj: np.ndarray, support_z: float) -> np.ndarray:
    """Drop an object upright onto the support plane: keep x, y and yaw, set roll = pitch = 0 and z = support_z.

    The canonical frame has its origin at the centre of the base, so z = support_z means resting on the plane.
    """
    T = np.asarray(T_world_obj, dtype=np.float64)
    x_axis = T[..., :3, 0]
    yaw = np.arctan2(x_axis[..., 1], x_axis[..., 0])
    t = T[..., :3, 3].copy()
    t[..., 2] = support_z
    return make_T(rot_z(yaw), t)


@dataclasses.dataclass(frozen=True)
class GraspEvent:
    t_grasp: int
    t_release: int  # exclusive; equals T when the object is never released
    attached: bool  # False when the gripper closed too far from the object (no grasp of this object)


def object_trajectory(
    T_world_gripper: np.ndarray,
    T_world_obj0: np.ndarray,
    intervals: list[tuple[int, int]],
    support_z: float | None = None,
    attach_radius_m: float | None = None,
) -> tuple[np.ndarray, list[GraspEvent]]:
    """Eq. 3: the object's pose T_world_obj [T, 4, 4] given gripper poses and closed intervals.

    attach_radius_m: a closing counts as a grasp of this object only if the gripper origin is within this
    distance of the object's origin at t_grasp (None: every closing grasps). support_z: when given, a released
    object is settled upright onto the plane (the sim's physics would do the same; a NeRF has no physics).
    """
    T_wg = validate_T(T_world_gripper, "T_world_gripper")
    T_wo = np.repeat(validate_T(T_world_obj0, "T_world_obj0")[None], len(T_wg), axis=0)
    events = []
    for t0, t1 in intervals:
        if not 0 <= t0 < t1 <= len(T_wg):
            raise ValueError(f"grasp interval ({t0}, {t1}) is outside the trajectory of {len(T_wg)} steps")
        dist = np.linalg.norm(T_wg[t0, :3, 3] - T_wo[t0, :3, 3])
        attached = attach_radius_m is None or dist <= attach_radius_m
        events.append(GraspEvent(t0, t1, bool(attached)))
        if not attached:
            continue
        T_gripper_obj = inv_T(T_wg[t0]) @ T_wo[t0]  # frozen at the grasp
        T_wo[t0:t1] = T_wg[t0:t1] @ T_gripper_obj
        if t1 < len(T_wg):
            rest = T_wo[t1 - 1] if support_z is None else settle_on_plane(T_wo[t1 - 1], support_z)
            T_wo[t1:] = rest
    return T_wo, events


def estimate_T_world_obj0(T_world_gripper_grasp: np.ndarray, support_z: float, yaw_axis: int = 0) -> np.ndarray:
    """The paper's fallback when the object pose is unknown: at the grasp, the object's origin lies on the
    support plane below the gripper origin, and its yaw follows the gripper's `yaw_axis` column projected
    onto the plane. Returns T_world_obj0 [4, 4]."""
    T = validate_T(T_world_gripper_grasp, "T_world_gripper at the grasp")
    axis = T[:3, yaw_axis]
    if np.hypot(axis[0], axis[1]) < 1e-6:
        raise ValueError(f"gripper axis {yaw_axis} is vertical at the grasp; choose another yaw_axis")
    yaw = np.arctan2(axis[1], axis[0])
    return make_T(rot_z(yaw), np.array([T[0, 3], T[1, 3], support_z]))


def add_pose_noise(
    T_obj_cam: np.ndarray, rng: np.random.Generator, sigma_t_m: float, sigma_r_rad: float
) -> np.ndarray:
    """Per-time-step noise as the paper adds before rendering: T_obj_cam [T, 4, 4] -> perturbed copy.

    The perturbation acts in the object frame (left multiplication), so sigma_t is a displacement of the
    object in metres, independent of how far away the camera is.
    """
    T = np.asarray(T_obj_cam, dtype=np.float64)
    noise = sample_pose_noise(rng, len(T), sigma_t_m, sigma_r_rad)
    return noise @ T
