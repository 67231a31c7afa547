"""What augment needs to know about an object model beyond rendering: name, size, identity, sanity."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

# A tabletop object a parallel gripper handles, in metres. Outside this the checkpoint is almost surely in
# another unit (mm, or nerfstudio's normalised scene scale), and rendering it would silently be wrong.
MIN_EXTENT_M, MAX_EXTENT_M = 0.01, 1.0


def model_name(model, model_path: str | Path) -> str:
    prov = getattr(model, "provenance", {}) or {}
    return str(prov.get("object_name") or prov.get("object") or Path(model_path).resolve().name)


def height_m(model) -> float:
    """Height of the occupied space above the base (the canonical origin sits on the base)."""
    return float(model.bbox[1][2])


def half_extent_xy_m(model) -> tuple[float, float]:
    lo, hi = model.bbox
    return float(max(-lo[0], hi[0])), float(max(-lo[1], hi[1]))


def content_hash(model_path: str | Path) -> str:
    h = hashlib.sha256()
    for name in ("config.json", "model.safetensors"):
        h.update((Path(model_path) / name).read_bytes())
    return h.hexdigest()[:16]


def file_hash(path: str | Path) -> str:
    """A file's, or every file's under a directory (names and bytes, sorted), sha256; 16 hex digits."""
    h = hashlib.sha256()
    files = sorted(p for p in Path(path).rglob("*") if p.is_file()) if Path(path).is_dir() else [Path(path)]
    for p in files:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def check_scale(model, model_path: str | Path) -> None:
    ext = np.asarray(model.extent, dtype=np.float64)
    if not (np.isfinite(ext).all() and MIN_EXTENT_M <= ext.max() <= MAX_EXTENT_M):
        raise ValueError(
            f"{model_path}: object extent {np.round(ext, 4).tolist()} m is outside [{MIN_EXTENT_M}, {MAX_EXTENT_M}] m; "
            f"the checkpoint is probably in another unit or a normalised scene scale. Re-train it from a capture "
            f"in metres (nerfaug object train) or rescale the capture's poses."
        )
