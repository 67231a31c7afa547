"""Objects of the lab: scanned meshes (libero-pro assets), user OBJ files, procedural shapes, in canonical frames.

Every `SimObject` is expressed in its canonical frame: origin at the centre of its base (the footprint of its
lowest points) on the support plane, z up. Scanned assets are rotated upright, then shifted so the lowest
collision point sits at z = 0 (the object rests exactly there under physics). Geoms are XML attribute dicts
whose asset names are namespaced by the object's name, so a scene can hold several objects without clashes.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from nerfaug.geometry.se3 import R_to_quat_wxyz, euler_xyz_to_R, quat_wxyz_to_R
from nerfaug.sim import procedural as proc
from nerfaug.sim.assets import (AssetError, assets_root, brushed_metal, decimated_msh, procedural_texture, rim_pattern,
                                speckled, texture_path)

MIN_SIZE_M, MAX_SIZE_M = 0.01, 0.6  # plausible largest extent of a tabletop object
MESH_CELL_M = 0.004  # decimation cell for scanned meshes (0 keeps the full scans)
FAR_CELL_M = 0.008  # the coarser copy drawn as clutter at the far edge of the table (below the static view's ~1 cm pixel)


class UnknownNameError(KeyError, ValueError):
    """An unknown task or object name; the message lists the valid ones."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


@dataclasses.dataclass(frozen=True)
class SimObject:
    """An object ready to place in a scene. Geometry in the canonical frame; `assets` are (tag, attrs) pairs."""

    name: str
    description: str
    assets: tuple
    visual: tuple  # geom attribute dicts (rendered, no collision)
    collision: tuple  # geom attribute dicts (collide, invisible by default)
    bounds_min: np.ndarray  # [3] visual bounds in the canonical frame (m)
    bounds_max: np.ndarray
    collision_points: np.ndarray  # [P, 3] points on the collision geometry (canonical frame), for grasp planning
    source: str
    density: float = 250.0
    receptacle_radius: float | None = None  # for objects others are put on/into (plates, pans, pots)
    grasp_z: float | None = None  # override of the grasp height above the base (m)

    @property
    def height(self) -> float:
        return float(self.bounds_max[2] - self.bounds_min[2])

    @property
    def extent(self) -> np.ndarray:
        return self.bounds_max - self.bounds_min


# ----------------------------------------------------------------------------------------------- transforms
def _attr_R(g: dict) -> np.ndarray:
    if "quat" in g:
        return quat_wxyz_to_R(np.array([float(x) for x in g["quat"].split()]))
    if "euler" in g:
        return euler_xyz_to_R(np.array([float(x) for x in g["euler"].split()]))
    return np.eye(3)


def _fmt(v) -> str:
    return " ".join(f"{float(x):.6f}" for x in np.ravel(v))


def transform_geom(g: dict, R: np.ndarray, t: np.ndarray) -> dict:
    """Re-express geom attrs g (in frame a) in frame b given x_b = R x_a + t."""
    out = {k: v for k, v in g.items() if k not in ("pos", "quat", "euler", "axisangle")}
    p = np.array([float(x) for x in g.get("pos", "0 0 0").split()])
    out["pos"] = _fmt(R @ p + t)
    out["quat"] = _fmt(R_to_quat_wxyz(R @ _attr_R(g)))
    return out


def _geom_points(g: dict, n: int = 12) -> np.ndarray:
    """Sample points on a primitive geom (in its parent frame) for bounds and grasp planning."""
    typ, size = g.get("type", "sphere"), [float(x) for x in g.get("size", "0").split()]
    if typ == "box":
        s = np.array(size[:3])
        lin = np.linspace(-1, 1, 5)
        pts = np.array([[a, b, c] for a in lin for b in lin for c in lin]) * s
    elif typ in ("cylinder", "capsule"):
        r, h = size[0], size[1]
        a = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
        disk = np.concatenate([np.stack([f * r * np.cos(a), f * r * np.sin(a)], 1) for f in np.linspace(0, 1, 11)])
        zs = [-h, 0.0, h] if typ == "cylinder" else [-h - r, -h, 0.0, h, h + r]
        pts = np.concatenate([np.c_[disk, np.full(len(disk), z)] for z in zs])
    elif typ in ("sphere", "ellipsoid"):
        radii = np.array(size[:3] if typ == "ellipsoid" else size[:1] * 3)
        u = np.random.default_rng(0).normal(size=(64, 3))
        pts = u / np.linalg.norm(u, axis=1, keepdims=True) * radii
    else:
        raise ValueError(f"no point sampler for geom type {typ!r}")
    p = np.array([float(x) for x in g.get("pos", "0 0 0").split()])
    return pts @ _attr_R(g).T + p


# ----------------------------------------------------------------------------------------------- mesh bounds
def _mesh_vertices(assets: list[tuple[str, dict]], geoms: list[dict]) -> np.ndarray:
    """Vertices [V, 3] of the mesh geoms in their parent frame, by compiling them alone (no textures)."""
    import mujoco

    meshes = [a for tag, a in assets if tag == "mesh"]
    if not any(g.get("type") == "mesh" for g in geoms):
        return np.zeros((0, 3))
    xml = "<mujoco><compiler inertiafromgeom='false'/><asset>" + "".join(
        "<mesh " + " ".join(f'{k}="{v}"' for k, v in m.items() if k != "inertia") + "/>" for m in meshes
    ) + "</asset><worldbody>" + "".join(
        f'<geom type="mesh" mesh="{g["mesh"]}" pos="{g.get("pos", "0 0 0")}" quat="{_fmt(R_to_quat_wxyz(_attr_R(g)))}"/>'
        for g in geoms if g.get("type") == "mesh"
    ) + "</worldbody></mujoco>"
    try:
        m = mujoco.MjModel.from_xml_string(xml)
    except ValueError as e:
        files = ", ".join(m.get("file", m["name"]) for m in meshes)
        raise AssetError(f"could not load mesh {files}: {e}. MuJoCo reads .obj, .stl and .msh files; "
                         "check that the file exists and is a valid triangle mesh") from e
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    out = []
    for gi in range(m.ngeom):
        mid = m.geom_dataid[gi]
        v = m.mesh_vert[m.mesh_vertadr[mid]: m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
        out.append(v @ d.geom_xmat[gi].reshape(3, 3).T + d.geom_xpos[gi])
    return np.concatenate(out)


def canonicalize(name: str, description: str, assets: list, visual: list, collision: list, R_up: np.ndarray,
                 source: str, **kw) -> SimObject:
    """Rotate asset-frame geometry upright by R_up, put the base centre at the origin, check the size."""
    vis_pts = _mesh_vertices(assets, visual)
    prim_vis = [g for g in visual if g.get("type", "sphere") != "mesh"]
    if prim_vis:
        vis_pts = np.concatenate([vis_pts] + [_geom_points(g) for g in prim_vis])
    col_mesh = [g for g in collision if g.get("type") == "mesh"]
    col_pts = np.concatenate([_mesh_vertices(assets, col_mesh)] +
                             [_geom_points(g) for g in collision if g.get("type") != "mesh"])
    vis_pts, col_pts = vis_pts @ R_up.T, col_pts @ R_up.T
    if len(vis_pts) == 0:
        vis_pts = col_pts
    ext = vis_pts.max(0) - vis_pts.min(0)
    if not (MIN_SIZE_M <= ext.max() <= MAX_SIZE_M):
        raise AssetError(
            f"object {name!r} would be {ext.max():.4g} m across (extent {np.round(ext, 4).tolist()} m); a tabletop "
            f"object must be {MIN_SIZE_M}-{MAX_SIZE_M} m. Fix the scale: OBJ files in millimetres need 0.001, "
            "in centimetres 0.01"
        )
    z0 = col_pts[:, 2].min()
    base = col_pts[col_pts[:, 2] < z0 + max(0.004, 0.03 * ext[2])]
    cxy = 0.5 * (base[:, :2].min(0) + base[:, :2].max(0))
    t = -np.array([cxy[0], cxy[1], z0])
    vis_geoms = tuple(transform_geom(g, R_up, t) for g in visual)
    col_geoms = tuple(transform_geom(g, R_up, t) for g in collision)
    return SimObject(name, description, tuple(assets), vis_geoms, col_geoms, vis_pts.min(0) + t, vis_pts.max(0) + t,
                     col_pts + t, source, **kw)


# ----------------------------------------------------------------------------------------------- libero assets
def _parse_libero_xml(name: str, xml_path: Path, far: bool = False) -> tuple[list, list, list]:
    root = ET.parse(xml_path).getroot()
    base = xml_path.parent
    assets, ren = [], {}
    asset_el = root.find("asset")
    for el in (asset_el if asset_el is not None else []):
        a = dict(el.attrib)
        new = f"{name}/{a['name']}" + ("@far" if far and el.tag == "mesh" else "")  # beside the full copy
        ren[a["name"]] = new
        a["name"] = new
        if el.tag == "texture":
            a["file"] = texture_path(base / a["file"])
        elif el.tag == "mesh":
            a["file"] = str(base / a["file"])
            if a["file"].endswith(".msh") and MESH_CELL_M > 0:  # scans are far denser than a 128 px camera resolves
                scale = float(a.get("scale", "1").split()[0])
                a["file"] = (decimated_msh(a["file"], scale, FAR_CELL_M, min_faces=1000) if far
                             else decimated_msh(a["file"], scale, MESH_CELL_M))
        elif el.tag == "material":
            a.pop("reflectance", None)  # planar reflections are slow on a software renderer and wrong on meshes
            a.setdefault("specular", "0.3")
            a.setdefault("shininess", "0.3")
        assets.append((el.tag, a))
    for _, a in assets:
        if "texture" in a:
            a["texture"] = ren[a["texture"]]
    visual, collision = [], []
    for g in root.iter("geom"):
        a = {k: v for k, v in g.attrib.items() if k in ("type", "size", "pos", "quat", "mesh", "material", "rgba")}
        for k in ("mesh", "material"):
            if k in a:
                a[k] = ren[a[k]]
        is_visual = g.get("contype") == "0" or g.get("group") == "1"
        if is_visual:
            visual.append(a)
        else:
            a.pop("rgba", None)
            a.pop("material", None)
            collision.append(a)
    return assets, visual, collision


_R_HOPE = euler_xyz_to_R(np.array([math.pi / 2, 0.0, 0.0]))  # HOPE scans have +y up
_LIBERO = {
    # name: (folder, upright rotation, description, extra fields)
    "blue_ketchup": ("stable_hope_objects/blue_ketchup", _R_HOPE, "blue squeeze bottle, 15 cm tall", {}),
    "butter": ("stable_hope_objects/butter", _R_HOPE, "butter box on its edge, 8 x 2 x 4 cm", {}),
    "green_butter": ("stable_hope_objects/green_butter", _R_HOPE, "green butter box on its edge, 8 x 2 x 4 cm", {}),
    "orange_juice": ("stable_hope_objects/orange_juice", _R_HOPE, "orange juice carton, 14 cm tall", {}),
    "popcorn": ("stable_hope_objects/popcorn", _R_HOPE, "popcorn box on its edge, 6 x 2 x 4 cm", {}),
    "red_alphabet_soup": ("stable_hope_objects/red_alphabet_soup", _R_HOPE, "red soup can, 7 cm wide", {}),
    "yellow_milk": ("stable_hope_objects/yellow_milk", _R_HOPE, "yellow milk carton, 14 cm tall", {}),
    "chefmate_8_frypan": ("stable_scanned_objects/chefmate_8_frypan", np.eye(3), "black frying pan, 20 cm",
                          {"receptacle_radius": 0.085}),
    "red_bowl": ("stable_scanned_objects/red_bowl", np.eye(3), "grey ceramic bowl, 8 cm", {"receptacle_radius": 0.035}),
    "red_coffee_mug": ("turbosquid_objects/red_coffee_mug", np.eye(3), "red coffee mug", {}),
    "white_bottle": ("turbosquid_objects/white_bottle", np.eye(3), "green glass bottle, 16 cm tall", {}),
    "wine_bottle": ("turbosquid_objects/wine_bottle", np.eye(3), "dark wine bottle, 16 cm tall", {}),
    "yellow_book": ("turbosquid_objects/yellow_book", np.eye(3), "pale hardcover book standing, 12 cm tall", {}),
}


def _libero_object(name: str, far: bool = False) -> SimObject:
    folder, R_up, desc, extra = _LIBERO[name]
    d = assets_root() / folder
    xml = d / f"{name}.xml"
    assets, visual, collision = _parse_libero_xml(name, xml, far)
    return canonicalize(name, desc, assets, visual, collision, R_up, str(xml), **extra)


# ----------------------------------------------------------------------------------------------- procedural
def _lathe_object(name, desc, profile, tex_name, make_tex, collision, segments=40, **kw) -> SimObject:
    v, f, tc = proc.lathe(profile, segments)
    tex = procedural_texture(tex_name, make_tex)
    assets = [("texture", {"name": f"{name}/tex", "type": "2d", "file": tex}),
              ("material", {"name": f"{name}/mat", "texture": f"{name}/tex", "specular": "0.4", "shininess": "0.5"}),
              ("mesh", proc.mesh_attrs(f"{name}/mesh", v, f, tc))]
    visual = [{"type": "mesh", "mesh": f"{name}/mesh", "material": f"{name}/mat"}]
    return canonicalize(name, desc, assets, visual, collision, np.eye(3), "procedural", **kw)


def _pear() -> SimObject:
    col = [{"type": "cylinder", "size": "0.012 0.002", "pos": "0 0 0.002"},
           {"type": "sphere", "size": "0.031", "pos": "0 0 0.033"},
           {"type": "sphere", "size": "0.019", "pos": "0 0 0.067"}]
    obj = _lathe_object("pear", "yellow-green pear, 9 cm tall", proc.pear_profile(), "pear_v1",
                        lambda: speckled((190, 200, 70), (110, 90, 40), 1, blush_rgb=(200, 120, 60)), col)
    stem = {"type": "cylinder", "size": "0.0025 0.008", "pos": "0 0.002 0.094", "euler": "0.2 0 0",
            "rgba": "0.35 0.25 0.12 1"}
    return dataclasses.replace(obj, visual=obj.visual + (stem,))


def _plate(name: str, radius: float, base, rim, seed: int, desc: str) -> SimObject:
    col = [{"type": "cylinder", "size": f"{radius * 0.97:.4f} 0.004", "pos": "0 0 0.004"}]
    col += proc.ring_boxes(radius * 0.9, 0.004, 0.004, 0.014, n=16)
    return _lathe_object(name, desc, proc.plate_profile(radius), f"{name}_v1",
                         lambda: rim_pattern(base, rim, seed), col, segments=48, receptacle_radius=radius * 0.6,
                         density=2000.0)


def _pot() -> SimObject:
    col = [{"type": "cylinder", "size": "0.088 0.003", "pos": "0 0 0.003"}] + proc.ring_boxes(0.086, 0.003, 0.0, 0.094)
    obj = _lathe_object("pot", "steel cooking pot, 18 cm", proc.pot_profile(), "pot_v1", lambda: brushed_metal(3), col,
                        segments=48, receptacle_radius=0.06, density=3000.0)
    handles = tuple({"type": "box", "size": "0.018 0.03 0.006", "pos": f"{s * 0.104} 0 0.082", "rgba": "0.1 0.1 0.1 1"}
                    for s in (-1, 1))
    return dataclasses.replace(obj, visual=obj.visual + handles)


def _lid() -> SimObject:
    col = [{"type": "cylinder", "size": "0.079 0.003", "pos": "0 0 0.003"},
           {"type": "cylinder", "size": "0.094 0.0025", "pos": "0 0 0.0085"},
           {"type": "cylinder", "size": "0.05 0.008", "pos": "0 0 0.017"},
           {"type": "cylinder", "size": "0.017 0.015", "pos": "0 0 0.04"}]
    return _lathe_object("pot_lid", "steel pot lid with a knob", proc.lid_profile(), "lid_v1",
                         lambda: brushed_metal(4, tint=(160, 162, 170)), col, segments=48, grasp_z=0.047,
                         density=800.0)


def _primitive(name: str, desc: str, geom: dict, rgb, spot) -> SimObject:
    tex = procedural_texture(f"{name}_v1", lambda: speckled(rgb, spot, sum(map(ord, name)), size=128))
    assets = [("texture", {"name": f"{name}/tex", "type": "cube", "file": tex}),
              ("material", {"name": f"{name}/mat", "texture": f"{name}/tex", "specular": "0.2"})]
    vis = dict(geom, material=f"{name}/mat")
    return canonicalize(name, desc, assets, [vis], [dict(geom)], np.eye(3), "procedural")


def _chest(name: str, lid_open: bool) -> SimObject:
    col, trim = proc.chest_geoms(lid_open=lid_open)
    tex = texture_path(assets_root() / "turbosquid_objects/wooden_cabinet_base/dark_fine_wood.png")
    assets = [("texture", {"name": f"{name}/tex", "type": "2d", "file": tex}),
              ("material", {"name": f"{name}/mat", "texture": f"{name}/tex", "texrepeat": "3 3", "texuniform": "true",
                            "specular": "0.1"})]
    vis = [dict(g, material=f"{name}/mat") for g in col] + trim
    desc = "open wooden chest, 26 x 20 cm" if lid_open else "closed wooden chest"
    return canonicalize(name, desc, assets, vis, col, np.eye(3), "procedural", receptacle_radius=0.07, density=600.0)


_PROCEDURAL = {
    "pear": _pear,
    "white_plate": lambda: _plate("white_plate", 0.075, (236, 236, 230), (40, 70, 150), 5, "white plate, 15 cm"),
    "blue_plate": lambda: _plate("blue_plate", 0.095, (70, 110, 190), (240, 240, 240), 6, "blue plate, 19 cm"),
    "pot": _pot,
    "pot_lid": _lid,
    "chest": lambda: _chest("chest", True),
    "chest_closed": lambda: _chest("chest_closed", False),
    "red_box": lambda: _primitive("red_box", "red box 4 x 4 x 6 cm",
                                  {"type": "box", "size": "0.02 0.02 0.03"}, (200, 40, 35), (250, 220, 200)),
    "blue_cylinder": lambda: _primitive("blue_cylinder", "blue cylinder 5 cm wide, 9 cm tall",
                                        {"type": "cylinder", "size": "0.025 0.045"}, (40, 70, 190), (230, 230, 250)),
    "green_box": lambda: _primitive("green_box", "green box 3 x 6 x 5 cm",
                                    {"type": "box", "size": "0.015 0.03 0.025"}, (50, 160, 60), (20, 60, 20)),
}


# ----------------------------------------------------------------------------------------------- user meshes
def _obj_texture(obj_path: Path) -> Path | None:
    mtl = obj_path.with_suffix(".mtl")
    if mtl.is_file():
        m = re.search(r"^\s*map_Kd\s+(.+?)\s*$", mtl.read_text(errors="replace"), re.M)
        if m and (obj_path.parent / m.group(1)).is_file():
            return obj_path.parent / m.group(1)
    for cand in sorted(obj_path.parent.glob("*.png")) + sorted(obj_path.parent.glob("*.jpg")):
        return cand
    return None


def mesh_object(path: str | Path, scale: float, up: str = "z") -> SimObject:
    """A user mesh (.obj with an optional texture from its .mtl, .stl) at `scale` (file units -> metres).

    Collision is the mesh's convex hull (MuJoCo's default for mesh collisions): good for grasping boxes, bottles
    and fruit; concave receptacles need primitives. up: which file axis is up ('z' or 'y').
    """
    path = Path(path)
    if path.suffix.lower() not in (".obj", ".stl", ".msh"):
        raise AssetError(f"mesh {path}: expected a .obj, .stl or .msh file")
    if not path.is_file():
        raise AssetError(f"mesh file {path} does not exist; pass a registered object name or a path to a mesh")
    if not (math.isfinite(scale) and 1e-5 <= scale <= 100):
        raise AssetError(f"mesh scale {scale} is absurd; use 1 for metres, 0.01 for centimetres, 0.001 for millimetres")
    if up not in ("z", "y"):
        raise AssetError(f"mesh up axis must be 'z' or 'y', got {up!r}")
    name = re.sub(r"[^A-Za-z0-9_]", "_", path.stem)
    s = f"{scale:g} {scale:g} {scale:g}"
    assets = [("mesh", {"name": f"{name}/vis", "file": str(path.resolve()), "scale": s, "inertia": "shell"}),
              ("mesh", {"name": f"{name}/col", "file": str(path.resolve()), "scale": s, "inertia": "convex"})]
    tex = _obj_texture(path) if path.suffix.lower() == ".obj" else None
    vis = {"type": "mesh", "mesh": f"{name}/vis"}
    if tex is not None:
        assets += [("texture", {"name": f"{name}/tex", "type": "2d", "file": texture_path(tex)}),
                   ("material", {"name": f"{name}/mat", "texture": f"{name}/tex", "specular": "0.3"})]
        vis["material"] = f"{name}/mat"
    else:
        vis["rgba"] = "0.7 0.7 0.7 1"
    R_up = np.eye(3) if up == "z" else _R_HOPE
    return canonicalize(name, f"user mesh {path.name}", assets, [vis], [{"type": "mesh", "mesh": f"{name}/col"}],
                        R_up, str(path))


# ----------------------------------------------------------------------------------------------- registry
def object_names() -> list[str]:
    return sorted(_LIBERO) + sorted(_PROCEDURAL)


def _is_mesh_path(name: str) -> bool:
    return name.lower().endswith((".obj", ".stl", ".msh")) or "/" in name


def check_object_name(name: str) -> str:
    """Fail fast (without loading anything) on a name that is neither registered nor a mesh path."""
    if name in _LIBERO or name in _PROCEDURAL or _is_mesh_path(name):
        return name
    raise UnknownNameError(f"unknown object {name!r}; choose one of: {', '.join(object_names())}, "
                           "or pass a path to a .obj/.stl mesh (with --object-scale)")


@functools.lru_cache(maxsize=64)
def get_object(name: str, scale: float = 1.0, up: str = "z", far: bool = False) -> SimObject:
    """A registered object by name, or a user mesh when `name` is a path to a .obj/.stl/.msh (with scale, up).
    far: scanned meshes decimated to FAR_CELL_M, for clutter no camera sees close (the software rasteriser's time
    goes with the triangle count, not the pixels: the full scans of four clutter objects doubled each render)."""
    if name in _LIBERO:
        return _libero_object(name, far)
    if name in _PROCEDURAL:
        return _PROCEDURAL[name]()
    check_object_name(name)
    return mesh_object(name, scale, up)
