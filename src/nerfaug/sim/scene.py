"""MJCF assembly of the lab: room, textured table, lights with shadows, fixed clutter, gripper, task objects.

World frame: x away from the robot (towards the far wall), y to the robot's left, z up; the table top (the support
plane) is at `SUPPORT_Z`. Geom groups: 0-1 visible task geometry, 2 visible lab/gripper geometry, 3 collision
(hidden), 5 hidden (used to remove an object from a render).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from nerfaug.geometry.camera import Intrinsics
from nerfaug.geometry.se3 import R_to_quat_wxyz, make_T
from nerfaug.sim import procedural as proc
from nerfaug.sim.assets import assets_root, texture_path
from nerfaug.sim.gripper import gripper_assets, gripper_xml, home_pose
from nerfaug.sim.objects import SimObject, get_object

SUPPORT_Z = 0.80
TABLE_X, TABLE_Y = (-0.4, 0.7), (-0.75, 0.75)
SHADOW_SIZE = 512  # the key light's cone covers the table: ~4 mm shadow texels; 1024 costs ~1.5x render time
HIDDEN_GROUP = 5
COLLISION_GROUP = 3


@dataclasses.dataclass
class Placement:
    """An object in a scene: body `name`, at T_world_obj [4, 4]. mode: 'free' (physics), 'static' (fixed),
    'mocap' (kinematic: posed through mocap, still collides), 'ghost' (kinematic, no collisions: for renders)."""

    name: str
    obj: SimObject
    T_world_obj: np.ndarray
    mode: str = "free"


def _attrs(d: dict) -> str:
    return " ".join(f'{k}="{v}"' for k, v in d.items())


def _pose_attrs(T: np.ndarray) -> str:
    q = R_to_quat_wxyz(T[:3, :3])
    return f'pos="{T[0, 3]:.6f} {T[1, 3]:.6f} {T[2, 3]:.6f}" quat="{q[0]:.7f} {q[1]:.7f} {q[2]:.7f} {q[3]:.7f}"'


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """OpenCV camera pose T_world_cam [4, 4] at `eye` looking at `target` with image-up towards `up`."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    return make_T(np.stack([x, np.cross(z, x), z], axis=1), eye)


T_WORLD_STATIC_CAM = look_at((-0.45, -0.55, 1.3), (0.2, 0.02, SUPPORT_Z + 0.02))  # over the robot's right shoulder


def camera_intrinsics_attrs(intr: Intrinsics) -> str:
    """MJCF camera attributes reproducing `intr` exactly (fovy when square pixels and centred)."""
    if intr.has_distortion:
        raise ValueError("the MuJoCo renderer draws undistorted pinhole images; pass intrinsics with dist=()")
    centred = abs(intr.cx - intr.width / 2) < 1e-9 and abs(intr.cy - intr.height / 2) < 1e-9
    if centred and abs(intr.fx - intr.fy) < 1e-9:
        return f'fovy="{math.degrees(2 * math.atan(0.5 * intr.height / intr.fy)):.9f}"'
    # a sensor of W x H unit pixels; MuJoCo's principal offset is centre minus principal point on both axes
    # (measured: tests/sim/test_sim_render.py renders a box and compares with nerfaug.geometry.camera.project)
    return (f'sensorsize="{intr.width} {intr.height}" resolution="{intr.width} {intr.height}" '
            f'focalpixel="{intr.fx:.9f} {intr.fy:.9f}" '
            f'principalpixel="{intr.width / 2 - intr.cx:.9f} {intr.height / 2 - intr.cy:.9f}"')


def _object_xml(p: Placement, assets: dict) -> str:
    o = p.obj
    for tag, a in o.assets:
        assets[(tag, a["name"])] = f"<{tag} {_attrs(a)}/>"
    parts = []
    for i, g in enumerate(o.visual):
        parts.append(f'<geom name="{p.name}/v{i}" {_attrs(g)} contype="0" conaffinity="0" group="1" mass="0"/>')
    if p.mode not in ("free", "static", "mocap", "ghost"):
        raise ValueError(f"placement mode must be free, static, mocap or ghost, got {p.mode!r}")
    if p.mode != "ghost":
        for i, g in enumerate(o.collision):
            parts.append(f'<geom name="{p.name}/c{i}" {_attrs(g)} group="{COLLISION_GROUP}" density="{o.density}" '
                         'friction="1.0 0.01 0.0005" condim="4" solref="0.01 1" rgba="0.5 0.5 0.5 0.3"/>')
    head = f'<body name="{p.name}" {_pose_attrs(p.T_world_obj)}' + (' mocap="true">' if p.mode in ("mocap", "ghost") else ">")
    joint = f'<freejoint name="{p.name}/free"/>' if p.mode == "free" else ""
    return head + joint + "".join(parts) + "</body>"


def _room_assets() -> str:
    t = assets_root() / "textures"
    wall = assets_root() / "scenes/wall_decoration"
    return (
        f'<texture name="lab/floor" type="2d" file="{texture_path(t / "grigia_caldera_porcelain_floor.png")}"/>'
        '<material name="lab/floor" texture="lab/floor" texrepeat="4 4" texuniform="true" specular="0.2"/>'
        f'<texture name="lab/wall" type="2d" file="{texture_path(t / "cream-plaster.png")}"/>'
        '<material name="lab/wall" texture="lab/wall" texrepeat="2 2" texuniform="true" specular="0.05"/>'
        f'<texture name="lab/wall2" type="2d" file="{texture_path(t / "new_light_gray_plaster.png")}"/>'
        '<material name="lab/wall2" texture="lab/wall2" texrepeat="2 2" texuniform="true" specular="0.05"/>'
        f'<texture name="lab/table" type="2d" file="{texture_path(t / "martin_novak_wood_table.png")}"/>'
        '<material name="lab/table" texture="lab/table" texrepeat="1.2 1.2" texuniform="true" specular="0.15"/>'
        f'<texture name="lab/poster" type="2d" file="{texture_path(wall / "wall_decoration_texture.png")}"/>'
        '<material name="lab/poster" texture="lab/poster" specular="0.1"/>'
        '<material name="lab/steel" rgba="0.3 0.31 0.33 1" specular="0.5"/>'
        '<material name="lab/pedestal" rgba="0.22 0.24 0.27 1" specular="0.3"/>'
    )


def _room_body() -> str:
    z = SUPPORT_Z
    cx, cy = np.mean(TABLE_X), np.mean(TABLE_Y)
    hx, hy = (TABLE_X[1] - TABLE_X[0]) / 2, (TABLE_Y[1] - TABLE_Y[0]) / 2
    s = ['<geom name="lab/floor" type="plane" size="4 4 1" material="lab/floor" group="2"/>',
         f'<geom name="lab/table" type="box" size="{hx} {hy} 0.025" pos="{cx} {cy} {z - 0.025}" material="lab/table" '
         'group="2" contype="0" conaffinity="0"/>',
         f'<geom name="lab/table_col" type="box" size="{hx} {hy} 0.025" pos="{cx} {cy} {z - 0.025}" '
         f'group="{COLLISION_GROUP}" friction="0.8 0.005 0.0001" rgba="0.5 0.5 0.5 0.3"/>']
    for sx in (-1, 1):
        for sy in (-1, 1):
            s.append(f'<geom name="lab/leg{sx}{sy}" type="box" size="0.025 0.025 {(z - 0.05) / 2:.3f}" '
                     f'pos="{cx + sx * (hx - 0.05):.3f} {cy + sy * (hy - 0.05):.3f} {(z - 0.05) / 2:.3f}" '
                     'material="lab/steel" contype="0" conaffinity="0" group="2"/>')
    s += ['<geom name="lab/wall_far" type="box" size="0.05 2.5 1.5" pos="1.45 0 1.5" material="lab/wall" '
          'contype="0" conaffinity="0" group="2"/>',
          '<geom name="lab/wall_back" type="box" size="0.05 2.5 1.5" pos="-1.5 0 1.5" material="lab/wall" '
          'contype="0" conaffinity="0" group="2"/>',
          '<geom name="lab/wall_right" type="box" size="3 0.05 1.5" pos="0 -1.9 1.5" material="lab/wall2" '
          'contype="0" conaffinity="0" group="2"/>',
          '<geom name="lab/wall_left" type="box" size="3 0.05 1.5" pos="0 1.9 1.5" material="lab/wall2" '
          'contype="0" conaffinity="0" group="2"/>',
          '<geom name="lab/poster_frame" type="box" size="0.006 0.27 0.33" pos="1.394 0.45 1.4" rgba="0.1 0.08 0.06 1" '
          'contype="0" conaffinity="0" group="2"/>',
          '<geom name="lab/poster" type="box" size="0.004 0.25 0.31" pos="1.388 0.45 1.4" material="lab/poster" '
          'contype="0" conaffinity="0" group="2"/>',
          f'<geom name="lab/pedestal" type="cylinder" size="0.09 {z / 2:.3f}" pos="-0.62 0 {z / 2:.3f}" '
          'material="lab/pedestal" contype="0" conaffinity="0" group="2"/>',
          '<light name="lab/key" pos="0.35 -0.45 2.3" dir="-0.15 0.2 -1" castshadow="true" cutoff="42" '
          'exponent="1" diffuse="0.75 0.73 0.7" specular="0.25 0.25 0.25" attenuation="1 0 0"/>',
          '<light name="lab/fill" directional="true" castshadow="false" pos="0 0 3" dir="0.3 0.4 -1" '
          'diffuse="0.28 0.29 0.31" specular="0.05 0.05 0.05"/>']
    return "".join(s)


def clutter() -> list[Placement]:
    """Background objects fixed across episodes, along the far edge of the table (x > 0.42)."""
    z = SUPPORT_Z
    rz = lambda yaw, x, y: make_T(np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                                            [0, 0, 1]]), np.array([x, y, z]))
    return [
        Placement("clutter/chest", get_object("chest_closed"), rz(0.1, 0.55, -0.5), "static"),
        Placement("clutter/pan", get_object("chefmate_8_frypan", far=True), rz(2.4, 0.52, 0.08), "static"),
        Placement("clutter/mug", get_object("red_coffee_mug", far=True), rz(0.6, 0.47, -0.2), "static"),
        Placement("clutter/bowl", get_object("red_bowl", far=True), rz(0.0, 0.6, 0.3), "static"),
        Placement("clutter/milk", get_object("yellow_milk", far=True), rz(0.3, 0.62, -0.28), "static"),
    ]


def _dish_rack(assets: dict) -> str:
    plate = get_object("white_plate")
    for tag, a in plate.assets:
        assets[(tag, a["name"])] = f"<{tag} {_attrs(a)}/>"
    mesh = next(a["name"] for tag, a in plate.assets if tag == "mesh")
    mat = next(a["name"] for tag, a in plate.assets if tag == "material")
    geoms = "".join(f'<geom name="clutter/rack{i}" {_attrs(g)} contype="0" conaffinity="0" group="2"/>'
                    for i, g in enumerate(proc.dish_rack_geoms(mesh, mat)))
    return f'<body name="clutter/rack" pos="0.52 0.5 {SUPPORT_Z}" euler="0 0 -0.35">{geoms}</body>'


def build_scene_xml(placements: list[Placement], cameras: dict[str, Intrinsics], with_lab: bool = True,
                    with_gripper: bool = True, T_world_gripper0: np.ndarray | None = None) -> str:
    """The whole lab as an MJCF string. cameras: 'wrist', 'static', 'aux' -> the intrinsics they render with."""
    unknown = set(cameras) - {"wrist", "static", "aux"}
    if unknown:
        raise ValueError(f"unknown camera(s) {sorted(unknown)}; the lab has 'wrist', 'static' (and 'aux', a world "
                         "camera posed at run time)")
    assets: dict = {}
    body = []
    if with_lab:
        body.append(_room_body())
        body.append(_dish_rack(assets))
        placements = clutter() + list(placements)
    body += [_object_xml(p, assets) for p in placements]
    act = eq = ""
    if with_gripper:
        fovy = 65.0
        attrs = camera_intrinsics_attrs(cameras["wrist"]) if "wrist" in cameras else ""
        g, act, eq = gripper_xml(home_pose(SUPPORT_Z) if T_world_gripper0 is None else T_world_gripper0, fovy, attrs)
        body.append(g)
    if "static" in cameras:
        T = T_WORLD_STATIC_CAM @ np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV -> MuJoCo camera axes
        body.append(f'<camera name="static" {_pose_attrs(T)} {camera_intrinsics_attrs(cameras["static"])}/>')
    if "aux" in cameras:
        body.append(f'<camera name="aux" pos="0 0 2" {camera_intrinsics_attrs(cameras["aux"])}/>')
    if not with_lab:
        body.append('<light name="lab/key" pos="0.35 -0.45 2.3" dir="-0.15 0.2 -1" castshadow="true" cutoff="42" '
                    'exponent="1" diffuse="0.75 0.73 0.7" specular="0.25 0.25 0.25" attenuation="1 0 0"/>'
                    '<light name="lab/fill" directional="true" castshadow="false" pos="0 0 3" dir="0.3 0.4 -1" '
                    'diffuse="0.28 0.29 0.31" specular="0.05 0.05 0.05"/>')
    return (
        '<mujoco model="nerfaug_lab">'
        '<compiler angle="radian" autolimits="true"/>'
        '<option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>'
        '<size memory="64M"/>'
        '<statistic extent="2" center="0 0 0.8"/>'  # fixes the clip planes (relative to extent): 4 mm to 8 m
        f'<visual><quality shadowsize="{SHADOW_SIZE}" offsamples="2"/><map znear="0.002" zfar="4"/>'
        '<headlight ambient="0.3 0.3 0.31" diffuse="0.12 0.12 0.12" specular="0 0 0"/>'
        '<global offwidth="1024" offheight="1024"/></visual>'
        f'<asset>{_room_assets() if with_lab else ""}{gripper_assets() if with_gripper else ""}'
        + "".join(assets.values()) + "</asset>"
        f'<worldbody>{"".join(body)}</worldbody>'
        f'<actuator>{act}</actuator><equality>{eq}</equality>'
        "</mujoco>"
    )
