"""The erase cache: object-free frames, masks and the background model, computed once per task.

```
CACHE/
  erase.json                 format, version, key, key_inputs (dataset hash, original model hash, config),
                             cameras, episode indices, original object size, complete (bool)
  stage_masks/episode_NNNNNN.npz   first-pass object masks + pose chain of one episode (resume point)
  gripper.npz                finger models of wrist cameras, plates of static cameras
  background/                background NeRF (safetensors + json), when fill = nerf
  episodes/episode_NNNNNN.h5 the product: object_free, mask_object, mask_gripper, depth_gripper, exposure_gain,
                             exposure_gain_lit per camera, T_world_obj, grasp_events (JSON attribute)
```
Every file is written under a temporary name and renamed into place, so a crash leaves complete files only;
a rerun with the same key resumes, a different key (other demos, model or config) rebuilds, and a file that
fails to read is recomputed. Only the names above are ever deleted.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import h5py
import numpy as np

from nerfaug.data.atomic import atomic_write, write_json_atomic

from nerfaug.geometry.pose_chain import GraspEvent

FORMAT = "nerfaug-erase-cache"
VERSION = 8  # 2: exposure_gain per camera; 3: finger layer in gripper.npz, fingers restored; 4: depth_gripper;
# 5: stage masks hold `front` (pixels in front of a never-grasped object), mask_gripper includes them;
# 6: stage masks hold the original's rendered depth and render error; static cameras' hidden pixels are occluders;
# 7: stage masks hold the pose fixes (`segment.pose_refine`), the masks are made at the fixed poses;
# 8: exposure_gain_lit (the gain with the gripper's cast shadow divided out) in the product and the stage masks,
# the original's cast shadow lifted from the object-free frames (stage masks hold it)
META = "erase.json"
_OURS = (META, "stage_masks", "gripper.npz", "background", "episodes")


class EraseCacheError(ValueError):
    """The erase cache is missing, incomplete, corrupt, or made from other inputs."""


def episode_file(root: Path, i: int) -> Path:
    return Path(root) / "episodes" / f"episode_{i:06d}.h5"


def stage_file(root: Path, i: int) -> Path:
    return Path(root) / "stage_masks" / f"episode_{i:06d}.npz"


def write_json(path: Path, obj: dict) -> None:
    write_json_atomic(path, obj, allow_nan=False)


def clear_paths(root: Path, names) -> None:
    for name in names:
        p = root / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def clear_cache_dir(root: Path) -> None:
    """Delete this cache's own files (and stray temp files of them), nothing else."""
    clear_paths(root, _OURS)
    for p in root.glob(".*.tmp"):
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)


def events_to_json(events: list[GraspEvent]) -> list[dict]:
    return [{"t_grasp": int(e.t_grasp), "t_release": int(e.t_release), "attached": bool(e.attached)} for e in events]


def events_from_json(d: list[dict]) -> list[GraspEvent]:
    return [GraspEvent(int(e["t_grasp"]), int(e["t_release"]), bool(e["attached"])) for e in d]


def write_episode(root: Path, i: int, entry: dict) -> None:
    """entry: object_free / mask_object / mask_gripper / depth_gripper {cam: array}, exposure_gain and
    exposure_gain_lit {cam: [T]},
    T_world_obj [T, 4, 4] (the pose chain's; augment puts the novel object there, the rests after a release moved by
    their fix), grasp_events, pose_fixes (the segments `segment.pose_refine` moved the original by to make its masks)."""
    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"], f.attrs["version"], f.attrs["episode"] = FORMAT, VERSION, i
            f.attrs["grasp_events"] = json.dumps(events_to_json(entry["grasp_events"]))
            f.attrs["pose_fixes"] = json.dumps(entry.get("pose_fixes", []))
            f.create_dataset("T_world_obj", data=np.asarray(entry["T_world_obj"], np.float64))
            for group in ("object_free", "mask_object", "mask_gripper", "depth_gripper"):
                for cam, x in entry[group].items():
                    chunks = (1,) + x.shape[1:] if len(x) else None
                    f.create_dataset(f"{group}/{cam}", data=x, chunks=chunks, compression="gzip", compression_opts=3)
            for group in ("exposure_gain", "exposure_gain_lit"):
                for cam, g in entry[group].items():
                    f.create_dataset(f"{group}/{cam}", data=np.asarray(g, np.float32))
    atomic_write(episode_file(root, i), write)


def read_episode(root: Path, i: int, cameras: list[str] | None = None) -> dict:
    """Read and check one product file; raise EraseCacheError naming it when it is unreadable or inconsistent."""
    path = episode_file(root, i)
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT or int(f.attrs.get("version", -1)) != VERSION:
                raise ValueError(f"format {f.attrs.get('format')!r} v{f.attrs.get('version')}")
            T_wo = f["T_world_obj"][()]
            out = {"T_world_obj": T_wo, "grasp_events": events_from_json(json.loads(f.attrs["grasp_events"])),
                   "pose_fixes": json.loads(f.attrs["pose_fixes"])}
            cams = cameras if cameras is not None else list(f["object_free"].keys())
            for group in ("object_free", "mask_object", "mask_gripper", "depth_gripper", "exposure_gain",
                          "exposure_gain_lit"):
                out[group] = {c: f[f"{group}/{c}"][()] for c in cams}
    except (OSError, KeyError, ValueError, json.JSONDecodeError) as e:
        raise EraseCacheError(f"{path} (episode {i}): unreadable or incomplete erase-cache file ({e}); rerun "
                              f"`nerfaug erase` to recompute it") from None
    T = len(out["T_world_obj"])
    for c in out["object_free"]:
        shapes = (out["object_free"][c].shape[:3], out["mask_object"][c].shape, out["mask_gripper"][c].shape,
                  out["depth_gripper"][c].shape)
        if shapes[0][0] != T or len(set(shapes)) != 1 or {out[g][c].shape for g in ("exposure_gain",
                                                                                    "exposure_gain_lit")} != {(T,)}:
            raise EraseCacheError(f"{path} (episode {i}), camera {c!r}: array shapes {shapes} disagree with the "
                                  f"{T} poses; rerun `nerfaug erase` to recompute it")
    return out


class EraseCache:
    """Read-only view of a finished erase cache: `EraseCache(path).load(i)` for episode index i."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.root = Path(path)
        meta_path = self.root / META
        try:
            self.meta: dict = json.loads(meta_path.read_text())
        except FileNotFoundError:
            raise EraseCacheError(f"{self.root}: no erase cache here ({META} is missing); make one with "
                                  f"`nerfaug erase DEMOS --original MODEL -o {self.root}`") from None
        except (OSError, json.JSONDecodeError) as e:
            raise EraseCacheError(f"{meta_path}: unreadable ({e}); rerun `nerfaug erase` to rebuild it") from None
        if self.meta.get("format") != FORMAT or self.meta.get("version") != VERSION:
            raise EraseCacheError(f"{meta_path}: format {self.meta.get('format')!r} v{self.meta.get('version')}, "
                                  f"expected {FORMAT!r} v{VERSION}; rerun `nerfaug erase` to rebuild it")
        if not self.meta.get("complete"):
            raise EraseCacheError(f"{self.root}: the erase cache is incomplete (the run stopped); rerun the same "
                                  f"`nerfaug erase` command to finish it")

    @property
    def key(self) -> str:
        return str(self.meta["key"])

    @property
    def indices(self) -> list[int]:
        return [int(i) for i in self.meta["episodes"]]

    @property
    def cameras(self) -> list[str]:
        return list(self.meta["cameras"])

    def __len__(self) -> int:
        return len(self.indices)

    def load(self, i: int) -> dict:
        """-> dict(object_free={cam: uint8 [T, H, W, 3]}, mask_object={cam: uint8 [T, H, W]} (soft, 255 = object),
        mask_gripper={cam: uint8 [T, H, W]} (255 = in front of the object), exposure_gain={cam: float32 [T]} (how
        much brighter the original looked than its model renders it), exposure_gain_lit (the same with the
        gripper's cast shadow divided out), T_world_obj [T, 4, 4], grasp_events)."""
        if i not in self.indices:
            raise EraseCacheError(f"{self.root}: episode {i} is not in the erase cache (it has {len(self)} episodes: "
                                  f"{self.indices[:5]}{'...' if len(self) > 5 else ''})")
        return read_episode(self.root, i, self.cameras)

    def check_matches(self, dataset_reader) -> None:
        """Refuse (EraseCacheError) a cache made from other demonstrations than `dataset_reader`'s."""
        want = self.meta["key_inputs"]["dataset_hash"]
        have = dataset_reader.hash()
        if have != want:
            raise EraseCacheError(
                f"{self.root}: this erase cache was made from other demonstrations (dataset hash {want[:12]}..., "
                f"{self.meta.get('dataset', '?')}) than {dataset_reader.root} (hash {have[:12]}...); run "
                f"`nerfaug erase {dataset_reader.root} ... -o NEW_CACHE` for these demos")
        missing = sorted(set(dataset_reader.indices) - set(self.indices))
        if missing:
            raise EraseCacheError(f"{self.root}: episodes {missing[:5]} of {dataset_reader.root} are not in the cache")

    def __repr__(self) -> str:
        return f"EraseCache({str(self.root)!r}, key={self.key[:12]}, episodes={len(self)})"
