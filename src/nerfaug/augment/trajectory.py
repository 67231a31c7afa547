"""Per-episode pose chain: camera poses, the object's trajectory and T_obj_cam for every camera (eq. 1-3).

Shared by erase (where the original object is) and augment (where the novel object goes): both must agree,
or the novel object would be drawn where the original was not erased.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from nerfaug.geometry import pose_chain
from nerfaug.geometry.se3 import validate_T


@dataclasses.dataclass(frozen=True)
class GraspConfig:
    """How grasps are read from the gripper-opening signal."""

    close_below_m: float = 0.075
    """The gripper counts as closed once the opening (metres between the pads) drops below this."""
    open_above_m: float = 0.08
    """...and as open again once it rises above this (hysteresis)."""
    attach_radius_m: float = 0.12
    """A closing grasps the object only if the gripper origin is this close to the object's origin."""
    settle_on_release: bool = True
    """Drop a released object upright onto the support plane (a NeRF has no physics)."""
    never_grasped: bool = False
    """The object is static for the whole episode (e.g. the plate in serve_on_plate)."""
    signal: str = "command"
    """'command': closed while the commanded gripper action (last action column) is >= 0.5, when the dataset's
    action space ends in '+gripper'; 'opening': the measured opening with the thresholds above. The command
    does not depend on the object's width (a can leaves a 6.6 cm opening, a thin box 2 cm)."""

    def __post_init__(self) -> None:
        if self.signal not in ("command", "opening"):
            raise ValueError(f"GraspConfig: signal must be 'command' or 'opening', got {self.signal!r}")
        if not 0 < self.close_below_m < self.open_above_m:
            raise ValueError(
                f"GraspConfig: need 0 < close_below_m < open_above_m, got {self.close_below_m}, {self.open_above_m}"
            )


def camera_poses(meta, T_world_gripper: np.ndarray) -> dict[str, np.ndarray]:
    """T_world_cam [T, 4, 4] for every camera of a dataset (eq. 1 for wrist cameras; fixed for static ones)."""
    out = {}
    for cam in meta.cameras:
        if cam.mount == "wrist":
            out[cam.name] = pose_chain.T_world_cam_wrist(T_world_gripper, cam.T_gripper_cam)
        elif cam.mount == "static":
            out[cam.name] = np.repeat(np.asarray(cam.T_world_cam, dtype=np.float64)[None], len(T_world_gripper), 0)
        else:
            raise ValueError(f"camera {cam.name!r}: unknown mount {cam.mount!r}, expected 'wrist' or 'static'")
    return out


def grasp_intervals(meta, episode, cfg: GraspConfig) -> list[tuple[int, int]]:
    """[t_grasp, t_release) intervals from the gripper command or the measured opening (see GraspConfig)."""
    if cfg.signal == "command" and meta.action_space.endswith("+gripper"):
        # A binary command has no jitter to hysterese: closed strictly above 0.5, open at or below it.
        not_closing = 1.0 - np.asarray(episode.actions[:, -1], dtype=np.float64)
        return pose_chain.detect_grasp_intervals(not_closing, 0.5, 0.5 + 1e-9)
    return pose_chain.detect_grasp_intervals(episode.gripper_opening, cfg.close_below_m, cfg.open_above_m)


def object_trajectory(meta, episode, cfg: GraspConfig, where: str = "episode"):
    """T_world_obj [T, 4, 4] and the grasp events of one episode.

    The initial pose comes from the dataset when recorded; otherwise it is estimated at the first grasp from
    the gripper pose (the paper's suggestion), which needs a grasp.
    """
    T_wg = validate_T(episode.T_world_gripper, f"{where}: T_world_gripper")
    intervals = [] if cfg.never_grasped else grasp_intervals(meta, episode, cfg)
    T_wo0 = episode.T_world_obj0
    if T_wo0 is None:
        if not intervals:
            raise ValueError(
                f"{where}: no initial object pose in the dataset (T_world_obj0) and no grasp to estimate it from "
                f"(grasp signal {cfg.signal!r} never closed); record T_world_obj0 or check the gripper signal"
            )
        T_wo0 = pose_chain.estimate_T_world_obj0(T_wg[intervals[0][0]], meta.support_z)
    T_wo, events = pose_chain.object_trajectory(
        T_wg, T_wo0, intervals,
        support_z=meta.support_z if cfg.settle_on_release else None,
        attach_radius_m=cfg.attach_radius_m,
    )
    return T_wo, events


def T_obj_cam_per_camera(meta, episode, T_world_obj: np.ndarray) -> dict[str, np.ndarray]:
    """Eq. 2 for every camera: {camera name: T_obj_cam [T, 4, 4]}."""
    return {name: pose_chain.T_obj_cam(T_world_obj, T_wc) for name, T_wc in camera_poses(meta, episode.T_world_gripper).items()}
