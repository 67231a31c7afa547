"""A Robotiq-2F-85-like parallel-jaw gripper on a mocap weld, with a D455-like wrist camera.

Gripper frame (what `T_world_gripper` means everywhere in nerfaug's sim): origin at the tool centre point, midway
between the finger pads at the pads' centre; +z is the approach direction (out of the palm, along the fingers);
+y is the closing axis (the left finger sits at +y); x = y cross z. The two fingers slide along y (a parallel
approximation of the 2F-85 linkage), each driven by a force-limited position servo; the opening is the
distance between the pad faces, 0 to 85 mm.

The wrist camera is rigid on the gripper at `T_gripper_cam` (OpenCV axes): on the front face of the palm (-x side),
looking along the fingers and tilted 15 deg towards them, image-down towards the gripper axis; the fingertips
appear at the bottom left and right, the grasp region at the bottom centre, the table ahead above.
"""

from __future__ import annotations

import math

import numpy as np

from nerfaug.geometry.se3 import R_to_quat_wxyz, make_T

MAX_OPENING_M = 0.085
FINGER_TRAVEL_M = MAX_OPENING_M / 2
PAD_HALF = (0.011, 0.004, 0.019)  # pad half sizes: width (x), thickness (y), height along the approach (z)
FINGERTIP_Z = PAD_HALF[2]  # fingertips sit this far beyond the TCP along +z
GRIP_FORCE_N = 25.0

# Wrist camera: 7.2 cm in front of the palm centre, 12 cm back from the TCP, axis tilted 15 deg towards the fingers.
CAM_POS_GRIPPER = np.array([-0.072, 0.0, -0.12])
CAM_TILT_RAD = math.radians(15.0)


def T_gripper_cam_default() -> np.ndarray:
    """The wrist camera pose in the gripper frame, OpenCV axes (x right, y down, z forward). [4, 4]."""
    c, s = math.cos(CAM_TILT_RAD), math.sin(CAM_TILT_RAD)
    z_cv = np.array([s, 0.0, c])
    y_cv = np.array([c, 0.0, -s])
    x_cv = np.cross(y_cv, z_cv)
    return make_T(np.stack([x_cv, y_cv, z_cv], axis=1), CAM_POS_GRIPPER)


def opencv_to_mujoco_cam_quat(R_parent_cam_opencv: np.ndarray) -> np.ndarray:
    """MuJoCo cameras look down -z with y up: R_mujoco = R_opencv @ diag(1, -1, -1). Returns quat_wxyz."""
    return R_to_quat_wxyz(R_parent_cam_opencv @ np.diag([1.0, -1.0, -1.0]))


def _box(name, size, pos, rgba=None, material=None, collide=False, friction=None, condim=None) -> str:
    a = f'name="{name}" type="box" size="{size[0]} {size[1]} {size[2]}" pos="{pos[0]} {pos[1]} {pos[2]}"'
    if material:
        a += f' material="{material}"'
    if rgba:
        a += f' rgba="{rgba}"'
    if collide:
        a += ' contype="1" conaffinity="1" group="3"' if not (rgba or material) else ' contype="1" conaffinity="1"'
        if friction:
            a += f' friction="{friction}"'
        if condim:
            a += f' condim="{condim}"'
    else:
        a += ' contype="0" conaffinity="0" group="2" mass="0"'
    return f"<geom {a}/>"


def _finger(side: int) -> str:
    """side +1: left finger at +y (axis -y closes); -1: right finger."""
    name = "left" if side > 0 else "right"
    py = side * (FINGER_TRAVEL_M + PAD_HALF[1])
    link_y = side * (FINGER_TRAVEL_M + 2 * PAD_HALF[1] + 0.006)
    parts = [
        _box(f"gripper/{name}_pad", PAD_HALF, (0, py, 0), rgba="0.12 0.12 0.13 1", collide=True,
             friction="1.5 0.02 0.0005", condim=4),
        _box(f"gripper/{name}_link", (0.012, 0.006, 0.031), (0, link_y, -0.05), material="gripper/metal",
             collide=True),
        _box(f"gripper/{name}_knuckle", (0.013, 0.01, 0.01), (0, link_y - side * 0.002, -0.079),
             material="gripper/black"),
    ]
    return (f'<body name="gripper/{name}_finger" gravcomp="1">'
            f'<joint name="gripper/{name}_slide" type="slide" axis="0 {-side} 0" range="0 {FINGER_TRAVEL_M}" '
            f'damping="60" armature="0.01" limited="true"/>'
            f'<inertial pos="0 {py} -0.02" mass="0.05" diaginertia="2e-5 2e-5 2e-5"/>' + "".join(parts) + "</body>")


def gripper_assets() -> str:
    return ('<material name="gripper/black" rgba="0.08 0.08 0.09 1" specular="0.4" shininess="0.4"/>'
            '<material name="gripper/metal" rgba="0.55 0.56 0.58 1" specular="0.6" shininess="0.6"/>'
            '<material name="gripper/ur" rgba="0.42 0.55 0.68 1" specular="0.3"/>'
            '<material name="gripper/d455" rgba="0.18 0.18 0.2 1" specular="0.3"/>')


def gripper_xml(T_world_gripper0: np.ndarray, fovy_deg: float, cam_attrs: str = "") -> tuple[str, str, str]:
    """(worldbody xml, actuator xml, equality xml) for the gripper at T_world_gripper0 and its wrist camera.

    cam_attrs: extra intrinsics attributes for the wrist camera (focalpixel/principalpixel/sensorsize/resolution);
    fovy is used when empty.
    """
    p = T_world_gripper0[:3, 3]
    q = R_to_quat_wxyz(T_world_gripper0[:3, :3])
    pq = f'pos="{p[0]:.6f} {p[1]:.6f} {p[2]:.6f}" quat="{q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[3]:.6f}"'
    T_gc = T_gripper_cam_default()
    cq = opencv_to_mujoco_cam_quat(T_gc[:3, :3])
    cp = T_gc[:3, 3]
    # camera housing: a D455-sized box just behind the lens, on a bracket to the coupling
    housing_c = cp - 0.018 * T_gc[:3, 2]
    hq = R_to_quat_wxyz(T_gc[:3, :3])
    cam_intr = cam_attrs if cam_attrs else f'fovy="{fovy_deg:.6f}"'
    body = (
        f'<body name="gripper/mocap" mocap="true" {pq}/>'
        f'<body name="gripper" {pq} gravcomp="1">'
        '<freejoint name="gripper/free"/>'
        '<inertial pos="0 0 -0.12" mass="1.0" diaginertia="0.004 0.004 0.003"/>'
        + _box("gripper/palm", (0.03, 0.045, 0.03), (0, 0, -0.105), material="gripper/black", collide=True)
        + _box("gripper/palm_plate", (0.031, 0.03, 0.004), (0, 0, -0.073), material="gripper/metal")
        + '<geom name="gripper/coupling" type="cylinder" size="0.038 0.012" pos="0 0 -0.147" '
          'material="gripper/metal" contype="0" conaffinity="0" group="2" mass="0"/>'
        + '<geom name="gripper/wrist" type="cylinder" size="0.045 0.06" pos="0 0 -0.22" material="gripper/ur" '
          'contype="0" conaffinity="0" group="2" mass="0"/>'
        + '<geom name="gripper/forearm" type="capsule" size="0.04 0.2" pos="0.0 0 -0.48" material="gripper/ur" '
          'contype="0" conaffinity="0" group="2" mass="0"/>'
        + f'<geom name="gripper/cam_bracket" type="box" size="0.022 0.02 0.004" pos="{cp[0] / 2 - 0.005:.4f} 0 '
          f'{cp[2] - 0.022:.4f}" material="gripper/metal" contype="0" conaffinity="0" group="2" mass="0"/>'
        + f'<geom name="gripper/d455" type="box" size="0.062 0.013 0.012" pos="{housing_c[0]:.5f} 0 {housing_c[2]:.5f}" '
          f'quat="{hq[0]:.6f} {hq[1]:.6f} {hq[2]:.6f} {hq[3]:.6f}" material="gripper/d455" contype="0" '
          'conaffinity="0" group="2" mass="0"/>'
        + f'<camera name="wrist" pos="{cp[0]:.6f} {cp[1]:.6f} {cp[2]:.6f}" '
          f'quat="{cq[0]:.6f} {cq[1]:.6f} {cq[2]:.6f} {cq[3]:.6f}" {cam_intr}/>'
        + '<site name="gripper/tcp" pos="0 0 0" size="0.002" rgba="1 0 0 0"/>'
        + _finger(+1) + _finger(-1) + "</body>"
    )
    act = "".join(
        f'<position name="gripper/{n}" joint="gripper/{n}_slide" kp="2000" ctrlrange="0 {FINGER_TRAVEL_M}" '
        f'forcerange="{-GRIP_FORCE_N} {GRIP_FORCE_N}"/>' for n in ("left", "right")
    )
    eq = '<weld name="gripper/weld" body1="gripper/mocap" body2="gripper" solref="0.01 1" solimp="0.95 0.99 0.001"/>'
    return body, act, eq


def home_pose(support_z: float) -> np.ndarray:
    """Gripper pointing straight down above the workspace, closing axis along world y. [4, 4]."""
    R = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])  # columns: x=-X, y=+Y, z=-Z
    return make_T(R, np.array([-0.06, 0.0, support_z + 0.32]))


def top_down_R(yaw: float) -> np.ndarray:
    """Pointing down (z = -Z) with the closing axis y at angle `yaw` in the world xy plane."""
    y = np.array([math.cos(yaw + math.pi / 2), math.sin(yaw + math.pi / 2), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.stack([np.cross(y, z), y, z], axis=1)
