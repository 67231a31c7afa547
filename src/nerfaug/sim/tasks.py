"""The paper's five tasks: fixtures, which object is swapped, seeded initial poses, success from simulator state.

Each task names the *swap object* (body "obj"): the one NeRF-Aug replaces. Its role is 'grasped' (picked up and
moved) or 'static' (never grasped: the plate of serve_on_plate). Poses are sampled from a seed: a few cm of
position noise and some yaw about nominal positions; z is found by the environment (resting on what is below).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from nerfaug.geometry.se3 import make_T, rot_z
from nerfaug.sim.objects import UnknownNameError, get_object
from nerfaug.sim.scene import SUPPORT_Z, Placement

LIFT_HEIGHT_M = 0.15  # lift_up_high: the object's base must rise this far above the table


def T_xy_yaw(x: float, y: float, yaw: float, z: float = SUPPORT_Z) -> np.ndarray:
    return make_T(rot_z(yaw), np.array([x, y, z]))


def yaw_of(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    name: str
    description: str
    original: str  # the object in the recorded demos
    novel: tuple[str, ...]  # objects a policy must handle without demos (Oracle demos use them directly)
    swap_role: str  # 'grasped' or 'static'
    max_steps: int  # rollout horizon at 10 Hz
    # movable bodies besides "obj": name -> object name
    others: tuple[tuple[str, str], ...] = ()
    fixtures: tuple[tuple[str, str, float, float, float], ...] = ()  # (body, object, x, y, yaw), static
    nominal: tuple[float, float, float] = (0.0, 0.0, 0.0)  # swap object's nominal x, y, yaw
    jitter_xy_m: float = 0.025
    jitter_yaw_rad: float = 0.35


TASKS: dict[str, TaskSpec] = {
    t.name: t
    for t in [
        TaskSpec("remove_object", "lift the elongated object out of the pan and drop it to the left of the pan",
                 "butter", ("popcorn", "red_alphabet_soup"), "grasped", 160,
                 fixtures=(("pan", "chefmate_8_frypan", 0.08, -0.04, -math.pi / 2),), nominal=(0.08, -0.04, 0.0),
                 jitter_xy_m=0.02, jitter_yaw_rad=0.3),
        TaskSpec("place_in_chest", "grasp the bottle and place it into the open chest",
                 "white_bottle", ("wine_bottle", "orange_juice", "red_alphabet_soup"), "grasped", 180,
                 fixtures=(("chest", "chest", 0.2, -0.17, 0.0),), nominal=(0.0, 0.14, 0.0), jitter_yaw_rad=math.pi),
        TaskSpec("serve_on_plate", "put the pear onto the plate (the plate is the swapped, never-grasped object)",
                 "white_plate", ("chefmate_8_frypan", "red_bowl", "blue_plate"), "static", 160,
                 others=(("item", "pear"),), nominal=(0.14, -0.13, -math.pi / 2), jitter_yaw_rad=0.3),
        TaskSpec("cook_with_pot", "take the lid off the pot and set it down, then put the item into the pot",
                 "red_alphabet_soup", ("butter", "yellow_milk"), "grasped", 300,
                 others=(("lid", "pot_lid"),), fixtures=(("pot", "pot", 0.16, -0.09, 0.0),), nominal=(0.0, 0.17, 0.0),
                 jitter_xy_m=0.02, jitter_yaw_rad=0.3),
        TaskSpec("lift_up_high", f"grasp the object and lift it {LIFT_HEIGHT_M * 100:.0f} cm above the table",
                 "orange_juice", ("yellow_book", "popcorn", "blue_ketchup"), "grasped", 100,
                 nominal=(0.03, 0.0, 0.0), jitter_xy_m=0.03, jitter_yaw_rad=0.5),
    ]
}


def get_task(name: str) -> TaskSpec:
    if name not in TASKS:
        raise UnknownNameError(f"unknown task {name!r}; choose one of: {', '.join(TASKS)}")
    return TASKS[name]


def task_objects(task: str) -> list[str]:
    t = get_task(task)
    return [t.original, *t.novel]


def placements(task: TaskSpec, obj_name: str, scale: float = 1.0, up: str = "z") -> list[Placement]:
    """Nominal placements (poses are re-sampled at every reset): fixtures, other movables, then "obj"."""
    out = [Placement(b, get_object(o), T_xy_yaw(x, y, yaw), "static") for b, o, x, y, yaw in task.fixtures]
    x, y, yaw = task.nominal
    for b, o in task.others:
        out.append(Placement(b, get_object(o), T_xy_yaw(x, y + 0.3, 0.0), "free"))
    mode = "free" if task.swap_role == "grasped" else "mocap"
    out.append(Placement("obj", get_object(obj_name, scale, up), T_xy_yaw(x, y, yaw), mode))
    return out


def sample_poses(task: TaskSpec, rng: np.random.Generator) -> dict[str, tuple]:
    """Initial (x, y, yaw[, z]) of every movable body for one seed; without z, the env rests it on what is below."""
    x, y, yaw = task.nominal
    j = task.jitter_xy_m
    poses = {"obj": (x + rng.uniform(-j, j), y + rng.uniform(-j, j), yaw + rng.uniform(-1, 1) * task.jitter_yaw_rad)}
    if task.name == "serve_on_plate":
        poses["item"] = (-0.01 + rng.uniform(-0.02, 0.02), 0.15 + rng.uniform(-0.02, 0.02), rng.uniform(-math.pi, math.pi))
    if task.name == "cook_with_pot":
        px, py = task.fixtures[0][2], task.fixtures[0][3]
        poses["lid"] = (px, py, rng.uniform(-math.pi, math.pi), SUPPORT_Z + 0.088)  # resting on the rim
    return poses


# ----------------------------------------------------------------------------------------------- success
def _inside_xy(T_world_a: np.ndarray, T_world_b: np.ndarray, radius: float) -> bool:
    return float(np.linalg.norm(T_world_a[:2, 3] - T_world_b[:2, 3])) <= radius


def success(task: TaskSpec, env) -> bool:
    """The task's success predicate from simulator state. env: a LabEnv (poses, contacts)."""
    T_obj = env.T_world_body("obj")
    z_rel = T_obj[2, 3] - SUPPORT_Z
    if task.name == "lift_up_high":
        return z_rel > LIFT_HEIGHT_M
    if task.name == "remove_object":
        T_pan = env.T_world_body("pan")
        d = T_obj[:2, 3] - T_pan[:2, 3]
        return bool(np.linalg.norm(d) > 0.13 and d[1] > 0.09 and z_rel < 0.03 and not env.held("obj"))
    if task.name == "place_in_chest":
        T_chest = env.T_world_body("chest")
        p = (np.linalg.inv(T_chest) @ T_obj[:, 3])[:3]
        return bool(abs(p[0]) < 0.115 and abs(p[1]) < 0.085 and p[2] < 0.06 and not env.held("obj"))
    if task.name == "serve_on_plate":
        T_item, r = env.T_world_body("item"), env.swap_object.receptacle_radius or 0.05
        on = _inside_xy(T_item, T_obj, r) and T_item[2, 3] - SUPPORT_Z < 0.08
        return bool(on and not env.held("item") and env.speed("item") < 0.05)
    if task.name == "cook_with_pot":
        T_pot, T_lid = env.T_world_body("pot"), env.T_world_body("lid")
        lid_off = not _inside_xy(T_lid, T_pot, 0.14) and T_lid[2, 3] - SUPPORT_Z < 0.03 and not env.held("lid")
        item_in = _inside_xy(T_obj, T_pot, 0.07) and z_rel < 0.06 and not env.held("obj")
        return bool(lid_off and item_in)
    raise KeyError(task.name)
