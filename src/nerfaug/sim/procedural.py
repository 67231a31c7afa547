"""Procedural geometry in canonical frames (origin at the centre of the base, z up): lathe meshes and XML snippets.

A lathe turns a 2D profile [(r, z), ...] about the z axis into a UV-mapped mesh (u: angle, v: along the
profile), which gives plates, pots, lids and fruit photo-like textures without any scanned asset.
"""

from __future__ import annotations

import math

import numpy as np


def lathe(profile: list[tuple[float, float]], segments: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Surface of revolution of profile [(r, z)] (r >= 0) -> vertices [V, 3], faces [F, 3] int, texcoords [V, 2].

    Points with r == 0 collapse to one vertex (a pole). Walking the profile from the bottom centre outwards and
    up gives outward-facing triangles (normal = d(angle) x d(profile)).
    """
    prof = np.asarray(profile, dtype=np.float64)
    if prof.ndim != 2 or prof.shape[1] != 2 or len(prof) < 2 or (prof[:, 0] < 0).any():
        raise ValueError("lathe profile must be >= 2 points (r >= 0, z)")
    seg_len = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(prof, axis=0), axis=1))]
    v_coord = seg_len / max(seg_len[-1], 1e-9)
    verts, tcs, rings = [], [], []
    for (r, z), v in zip(prof, v_coord):
        if r < 1e-9:
            rings.append([len(verts)])
            verts.append((0.0, 0.0, z))
            tcs.append((0.5, v))
            continue
        ring = []
        for j in range(segments + 1):  # duplicated seam vertex so u runs 0..1 without wrapping
            a = 2 * math.pi * j / segments
            ring.append(len(verts))
            verts.append((r * math.cos(a), r * math.sin(a), z))
            tcs.append((j / segments, v))
        rings.append(ring)
    faces = []
    for lo, hi in zip(rings[:-1], rings[1:]):
        if len(lo) == 1 and len(hi) == 1:
            continue
        for j in range(segments):
            if len(lo) == 1:
                faces.append((lo[0], hi[j + 1], hi[j]))
            elif len(hi) == 1:
                faces.append((lo[j], lo[j + 1], hi[0]))
            else:
                faces.append((lo[j], lo[j + 1], hi[j + 1]))
                faces.append((lo[j], hi[j + 1], hi[j]))
    return np.asarray(verts), np.asarray(faces, dtype=np.int64), np.asarray(tcs)


def mesh_attrs(name: str, verts: np.ndarray, faces: np.ndarray, texcoords: np.ndarray | None = None) -> dict:
    """XML attributes of an inline <mesh> (inertia='shell' so open or thin surfaces compile)."""
    d = {
        "name": name,
        "vertex": " ".join(f"{x:.5f}" for x in np.asarray(verts).ravel()),
        "face": " ".join(str(int(i)) for i in np.asarray(faces).ravel()),
        "inertia": "shell",
    }
    if texcoords is not None:
        d["texcoord"] = " ".join(f"{x:.5f}" for x in np.asarray(texcoords, dtype=np.float64).ravel())
    return d


def pear_profile() -> list[tuple[float, float]]:
    """A pear about 9.5 cm tall: a 6.4 cm bulb, a 3.8 cm neck, a flat 2.4 cm base."""
    pts = [(0.0, 0.0), (0.012, 0.0)]
    for z in np.linspace(0.002, 0.088, 30):
        bulb = math.sqrt(max(0.0, 0.032**2 - (z - 0.033) ** 2))
        neck = math.sqrt(max(0.0, 0.0195**2 - (z - 0.068) ** 2))
        blend = 1 / (1 + math.exp(-(z - 0.055) / 0.006))
        r = max(bulb, neck) * (1 - blend) + neck * blend if z > 0.045 else max(bulb, 0.012)
        pts.append((max(r, 0.0015), float(z)))
    pts.append((0.0, 0.0885))
    return pts


def plate_profile(radius: float) -> list[tuple[float, float]]:
    """A dinner-plate cross-section: flat well, sloped rim, 1.8 cm tall overall for radius 0.075."""
    k = radius / 0.075
    return [(0.0, 0.0), (0.05 * k, 0.0), (0.052 * k, 0.003), (0.072 * k, 0.015), (radius, 0.018),
            (radius - 0.003, 0.0185), (0.07 * k, 0.0165), (0.05 * k, 0.0065), (0.0, 0.0065)]


def pot_profile(radius: float = 0.088, height: float = 0.09, wall: float = 0.004) -> list[tuple[float, float]]:
    return [(0.0, 0.0), (radius - 0.004, 0.0), (radius, 0.004), (radius, height), (radius + 0.003, height + 0.004),
            (radius - wall, height + 0.004), (radius - wall, 0.006), (0.0, 0.006)]


def lid_profile(radius: float = 0.094) -> list[tuple[float, float]]:
    return [(0.0, 0.0), (radius - 0.015, 0.0), (radius - 0.015, 0.006), (radius, 0.006), (radius, 0.011),
            (0.06, 0.022), (0.016, 0.027), (0.014, 0.045), (0.019, 0.05), (0.019, 0.056), (0.0, 0.057)]


def ring_boxes(radius: float, half_thick: float, z0: float, z1: float, n: int = 20) -> list[dict]:
    """Collision boxes approximating a cylindrical wall of mid radius `radius` from z0 to z1."""
    out = []
    half_len = radius * math.tan(math.pi / n) * 1.05
    for i in range(n):
        a = 2 * math.pi * i / n
        out.append({
            "type": "box",
            "size": f"{half_thick:.4f} {half_len:.4f} {(z1 - z0) / 2:.4f}",
            "pos": f"{radius * math.cos(a):.5f} {radius * math.sin(a):.5f} {(z0 + z1) / 2:.5f}",
            "euler": f"0 0 {a:.6f}",
        })
    return out


def chest_geoms(size=(0.26, 0.20, 0.12), wall: float = 0.012, lid_open: bool = True) -> tuple[list[dict], list[dict]]:
    """A wooden chest (box with walls and a lid on a hinge at the far +x side): (collision, visual-only) geoms.

    The interior is open above when lid_open; the lid then stands almost upright behind the far wall.
    """
    lx, ly, lz = (s / 2 for s in size)
    w = wall / 2
    col = [
        {"type": "box", "size": f"{lx:.4f} {ly:.4f} {w:.4f}", "pos": f"0 0 {w:.4f}"},
        {"type": "box", "size": f"{w:.4f} {ly:.4f} {lz:.4f}", "pos": f"{lx - w:.4f} 0 {lz:.4f}"},
        {"type": "box", "size": f"{w:.4f} {ly:.4f} {lz:.4f}", "pos": f"{-lx + w:.4f} 0 {lz:.4f}"},
        {"type": "box", "size": f"{lx:.4f} {w:.4f} {lz:.4f}", "pos": f"0 {ly - w:.4f} {lz:.4f}"},
        {"type": "box", "size": f"{lx:.4f} {w:.4f} {lz:.4f}", "pos": f"0 {-ly + w:.4f} {lz:.4f}"},
    ]
    if lid_open:
        tilt = math.radians(12)  # leaning back past vertical
        cx = lx + math.sin(tilt) * lx + w
        lid = {"type": "box", "size": f"{lx:.4f} {ly:.4f} {w:.4f}",
               "pos": f"{cx:.4f} 0 {2 * lz + math.cos(tilt) * lx:.4f}", "euler": f"0 {math.pi / 2 - tilt:.5f} 0"}
    else:
        lid = {"type": "box", "size": f"{lx + 0.004:.4f} {ly + 0.004:.4f} {w:.4f}", "pos": f"0 0 {2 * lz + w:.4f}"}
    trim = []
    for sx in (-1, 1):  # dark metal corner bands, visual only
        trim.append({"type": "box", "size": f"0.006 {ly + 0.002:.4f} {lz * 0.9:.4f}",
                     "pos": f"{sx * (lx - 0.03):.4f} 0 {lz:.4f}", "rgba": "0.15 0.12 0.1 1"})
    return col + [lid], trim


def dish_rack_geoms(plate_mesh: str, plate_material: str) -> list[dict]:
    """Visual-only dish rack: a tray, a grid of wires and three plates standing in it (local frame, base at z=0)."""
    g = [{"type": "box", "size": "0.2 0.13 0.01", "pos": "0 0 0.01", "rgba": "0.85 0.86 0.88 1"}]
    for i in range(9):
        x = -0.16 + 0.04 * i
        for y in (-0.09, 0.09):
            g.append({"type": "box", "size": "0.003 0.003 0.05", "pos": f"{x:.3f} {y} 0.07", "rgba": "0.7 0.72 0.75 1"})
    for y in (-0.09, 0.09):
        g.append({"type": "box", "size": "0.18 0.003 0.003", "pos": f"0 {y} 0.12", "rgba": "0.7 0.72 0.75 1"})
    for i, x in enumerate((-0.1, -0.02, 0.06)):
        g.append({"type": "mesh", "mesh": plate_mesh, "material": plate_material,
                  "pos": f"{x:.3f} 0.0 0.095", "euler": f"0 {1.5708 - 0.08 * i:.4f} 0"})
    return g
