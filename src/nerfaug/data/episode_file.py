"""One episode <-> one HDF5 file, in a robomimic-like layout robomimic/LIBERO users recognise:

```
/                         attrs: schema_version=1, nerfaug_format="episode"
/data                     attrs: total=T
/data/demo_0              attrs: num_samples=T, success (bool), seed (int; absent = None)
/data/demo_0/actions                 float32 [T, A]
/data/demo_0/obs/<cam>_image         uint8 [T, H, W, 3], one chunk per frame, gzip
/data/demo_0/obs/T_world_gripper     float64 [T, 4, 4]
/data/demo_0/obs/gripper_opening     float64 [T] (metres between the finger pads)
/data/demo_0/T_world_obj0            float64 [4, 4] (optional)
/data/demo_0/extras/<name>           [T, ...] (optional)
```
gzip (not lzf) so any HDF5 tool, not only h5py, can read the images.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import h5py
import numpy as np

from nerfaug.data._checks import check_finite
from nerfaug.data.errors import DatasetError, bad
from nerfaug.data.schema import SCHEMA_VERSION, CameraSpec, DatasetMeta, Episode, validate_episode

FILE_FORMAT = "episode"
DEMO = "data/demo_0"
_POSE, _GRIP = "obs/T_world_gripper", "obs/gripper_opening"


def image_key(cam: str) -> str:
    return f"obs/{cam}_image"


GZIP_LEVEL = 1
"""Level 1: an augmented cook_with_pot episode (374 frames of 128 px, its masks and extras) writes in 0.34 s, against
0.51 s at level 4 (medians of 7 interleaved writes), for 6 % more bytes (9.29 against 8.74 MB); reading takes the
same. The write was about a tenth of augment's time an episode (docs/benchmarks/augment_bench.md)."""


def _per_frame(x: np.ndarray, always: bool = False) -> dict:
    """Chunk and compress (big) per-step arrays one time step per chunk (fast random frame access)."""
    if x.ndim >= 2 and (always or x.size >= 4096):
        return {"chunks": (1,) + x.shape[1:], "compression": "gzip", "compression_opts": GZIP_LEVEL}
    return {}


def write_episode_file(path: Path, ep: Episode, meta: DatasetMeta) -> None:
    """Write a validated episode to `path` (not atomic by itself; DatasetWriter renames it into place)."""
    with h5py.File(path, "w") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["nerfaug_format"] = FILE_FORMAT
        data = f.create_group("data")
        data.attrs["total"] = ep.num_steps
        write_demo(data.create_group("demo_0"), ep, meta)


def write_demo(g: h5py.Group, ep: Episode, meta: DatasetMeta) -> None:
    """Fill a robomimic-style demo group (shared by the episode files and `export_robomimic`)."""
    T = ep.num_steps
    g.attrs["num_samples"] = T
    g.attrs["success"] = bool(ep.success)
    if ep.seed is not None:
        g.attrs["seed"] = int(ep.seed)
    g.create_dataset("actions", data=ep.actions)
    for cam in meta.cameras:
        x = ep.frames[cam.name]
        g.create_dataset(image_key(cam.name), data=x, **_per_frame(x, always=True))
    g.create_dataset(_POSE, data=np.asarray(ep.T_world_gripper, dtype=np.float64))
    g.create_dataset(_GRIP, data=np.asarray(ep.gripper_opening, dtype=np.float64))
    if ep.T_world_obj0 is not None:
        g.create_dataset("T_world_obj0", data=np.asarray(ep.T_world_obj0, dtype=np.float64))
    for name, x in ep.extras.items():
        g.create_dataset(f"extras/{name}", data=x, **_per_frame(x))


@contextmanager
def open_episode(path: Path, where: str) -> Iterator[h5py.Group]:
    """Open read-only and yield `data/demo_0` after checking the root attributes."""
    if not path.is_file():
        raise bad(where, "file", "no such file", f"an episode file at {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise bad(where, "file", f"an unreadable file ({e})", "a complete HDF5 episode file") from None
    with f:
        version = _plain(f.attrs.get("schema_version"))
        if version != SCHEMA_VERSION:
            raise bad(where, "/.attrs['schema_version']", repr(version),
                      f"{SCHEMA_VERSION} (this nerfaug reads episode schema v{SCHEMA_VERSION} only)")
        fmt = _plain(f.attrs.get("nerfaug_format"))
        if fmt != FILE_FORMAT:
            raise bad(where, "/.attrs['nerfaug_format']", repr(fmt), repr(FILE_FORMAT))
        if DEMO not in f or not isinstance(f[DEMO], h5py.Group):
            raise bad(where, DEMO, "nothing", "the group holding the episode")
        yield f[DEMO]


def _plain(v: object) -> object:
    """numpy scalars from HDF5 attrs -> Python values (for comparisons and readable messages)."""
    return v.item() if isinstance(v, np.generic) else v


def _dataset(g: h5py.Group, key: str, where: str) -> h5py.Dataset:
    if key not in g or not isinstance(g[key], h5py.Dataset):
        raise bad(where, f"{DEMO}/{key}", "nothing (missing dataset)", "a dataset")
    return g[key]


def num_samples(g: h5py.Group, where: str) -> int:
    """T from the attrs, cross-checked against the actions' length."""
    if "num_samples" not in g.attrs:
        raise bad(where, f"{DEMO}.attrs['num_samples']", "nothing", "the episode length T")
    T = int(g.attrs["num_samples"])
    n = _dataset(g, "actions", where).shape[0]
    if n != T:
        raise bad(where, "lengths", f"num_samples={T}, actions={n}", "equal lengths")
    return T


def frames_dataset(g: h5py.Group, cam: CameraSpec, where: str) -> h5py.Dataset:
    """The lazy image dataset of one camera, its dtype and shape checked without loading pixels."""
    ds = _dataset(g, image_key(cam.name), where)
    T, h, w = num_samples(g, where), cam.intrinsics.height, cam.intrinsics.width
    if ds.dtype != np.uint8:
        raise bad(where, f"{DEMO}/{image_key(cam.name)}", f"dtype {ds.dtype}", "uint8")
    if ds.shape != (T, h, w, 3):
        raise bad(where, f"{DEMO}/{image_key(cam.name)}", f"shape {ds.shape}", f"[{T}, {h}, {w}, 3] (num_samples, intrinsics)")
    return ds


def gripper_state(g: h5py.Group, where: str) -> tuple[np.ndarray, np.ndarray]:
    """T_world_gripper [T, 4, 4] and gripper_opening [T] of an open episode, shapes and finiteness checked."""
    T = num_samples(g, where)
    pose, opening = _dataset(g, _POSE, where)[()], _dataset(g, _GRIP, where)[()]
    for key, x, shape in ((_POSE, pose, (T, 4, 4)), (_GRIP, opening, (T,))):
        if x.shape != shape:
            raise bad(where, f"{DEMO}/{key}", f"shape {x.shape}", f"{list(shape)} (num_samples={T})")
        check_finite(x, where, f"{DEMO}/{key}")
    return pose, opening


def read_episode_file(path: Path, meta: DatasetMeta, where: str) -> Episode:
    """Load and validate one episode file against `meta`."""
    with open_episode(path, where) as g:
        T = num_samples(g, where)
        expected = {image_key(c.name) for c in meta.cameras} | {_POSE, _GRIP}
        found = {f"obs/{k}" for k in _dataset_keys(g, "obs")}
        if found != expected:
            raise bad(where, f"{DEMO}/obs", f"keys {sorted(found)}", f"exactly {sorted(expected)} (cameras of meta.json)")
        frames = {c.name: frames_dataset(g, c, where)[()] for c in meta.cameras}
        extras = {k: _dataset(g, f"extras/{k}", where)[()] for k in _dataset_keys(g, "extras")}
        obj0 = _dataset(g, "T_world_obj0", where)[()] if "T_world_obj0" in g else None
        seed = g.attrs.get("seed")
        ep = Episode(
            frames=frames,
            T_world_gripper=_dataset(g, _POSE, where)[()],
            gripper_opening=_dataset(g, _GRIP, where)[()],
            actions=_dataset(g, "actions", where)[()],
            T_world_obj0=obj0,
            success=bool(g.attrs.get("success", False)),
            seed=None if seed is None else int(seed),
            extras=extras,
        )
    validate_episode(ep, meta, where)
    if ep.num_steps != T:  # pragma: no cover - num_samples() already cross-checks
        raise DatasetError(f"{where}: num_samples={T} but actions has {ep.num_steps} steps")
    return ep


def _dataset_keys(g: h5py.Group, sub: str) -> list[str]:
    if sub not in g:
        return []
    return sorted(k for k, v in g[sub].items() if isinstance(v, h5py.Dataset))
