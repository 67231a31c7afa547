"""`run_erase`: erase the original object from every frame of every episode, into a resumable cache.

Order (the steps are in `augment.erase_stages`): check every input -> per episode, pose chain + first-pass
masks -> finger models / static plates from all episodes -> background NeRF -> per episode, final masks and
object-free frames -> mark the cache complete. Each product is an atomic file keyed by the inputs
(`augment.erase_cache`), so a crash resumes where it stopped and other inputs rebuild the cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

import nerfaug
from nerfaug.augment import erase_stages as S
from nerfaug.augment import model_info
from nerfaug.augment.erase_cache import (FORMAT, META, VERSION, EraseCache, EraseCacheError, clear_cache_dir,
                                         events_from_json, events_to_json, read_episode, stage_file, write_json)
from nerfaug.augment.erase_config import EraseConfig
from nerfaug.augment.erase_jobs import fill_job, masks_job, run_jobs
from nerfaug.data.atomic import atomic_write
from nerfaug.data.episodes import DatasetReader

__all__ = ["EraseCache", "EraseCacheError", "EraseConfig", "run_erase", "load_original"]


def load_original(path: Path, meta, cfg: EraseConfig):
    """The original object's model, checked: loadable, metric scale, and of the dataset's object."""
    from nerfaug.nerf.model import ObjectModel

    model = ObjectModel.load(path, device=cfg.device)
    model_info.check_scale(model, path)
    name = model_info.model_name(model, path)
    if name != meta.object_name and not cfg.allow_other_object:
        raise ValueError(f"erase: the original-object model {path} is of {name!r} but the demos show "
                         f"{meta.object_name!r}; give the model of the demos' object (or --allow-other-object)")
    return model


def _check_inputs(reader: DatasetReader, cfg: EraseConfig):
    """Everything that can be checked before anything is written. Returns (model, prompts, sam, robot, hashes)."""
    meta = reader.meta
    if not len(reader):
        raise ValueError(f"erase: {reader.root} has no episodes")
    for cam in meta.cameras:
        T = cam.T_gripper_cam if cam.mount == "wrist" else cam.T_world_cam
        if T is None:
            raise ValueError(f"erase: camera {cam.name!r} ({cam.mount}) has no extrinsics "
                             f"({'T_gripper_cam' if cam.mount == 'wrist' else 'T_world_cam'})")
    model = prompts = sam = None
    hashes = {}
    if cfg.original is not None:
        model = load_original(cfg.original, meta, cfg)
        hashes["original_hash"] = model_info.file_hash(cfg.original)
    if cfg.prompts is not None:
        raw = load_prompts_per_camera(cfg.prompts, meta)
        for i, per_cam in raw.items():
            if i not in reader.indices:
                raise ValueError(f"erase: prompts file {cfg.prompts} names episode {i}, which is not in {reader.root}")
            for cam_name, p in per_cam.items():
                intr = meta.camera(cam_name).intrinsics
                p.check(intr.width, intr.height, f"episode {i}, camera {cam_name!r}, frame 0")
        prompts = raw
        hashes["prompts_hash"] = model_info.file_hash(cfg.prompts)
        if cfg.sam_checkpoint is not None:
            from nerfaug.segment.sam import SamSegmenter

            sam = SamSegmenter(cfg.sam_checkpoint, cfg.sam_model_type, cfg.device)
            hashes["sam_hash"] = model_info.file_hash(cfg.sam_checkpoint)
    robot = None
    if cfg.gripper_mjcf is not None:
        from nerfaug.segment.gripper_render import gripper_renderers

        robot = gripper_renderers(cfg.gripper_mjcf, meta.cameras)
        hashes["gripper_mjcf_hash"] = model_info.file_hash(cfg.gripper_mjcf)
    return model, prompts, sam, robot, hashes



def load_prompts_per_camera(path: Path, meta) -> dict:
    """{episode: {camera: Prompt}}; the camera level may be omitted for a one-camera dataset."""
    from nerfaug.segment.prompt import load_prompts

    raw = json.loads(Path(path).read_text())
    names = [c.name for c in meta.cameras]
    flat = all(isinstance(v, dict) and ({"box", "points"} & set(v)) for v in raw.values())
    if flat:
        if len(names) != 1:
            raise ValueError(f"prompts file {path}: give prompts per camera {names} "
                             f'({{"<episode>": {{"<camera>": {{"box": [...]}}}}}})')
        return {i: {names[0]: p} for i, p in load_prompts(path).items()}
    out = {}
    for k, per_cam in raw.items():
        unknown = set(per_cam) - set(names)
        if unknown:
            raise ValueError(f"prompts file {path}: episode {k}: unknown cameras {sorted(unknown)}; cameras are {names}")
        for cam, v in per_cam.items():
            out.setdefault(int(k), {})[cam] = _one_prompt(v, path, k)
    return out


def _one_prompt(v: dict, path, k):
    from nerfaug.segment.prompt import Prompt

    try:
        return Prompt(tuple(v["box"]) if v.get("box") else None, tuple(tuple(p) for p in v.get("points", ())))
    except (TypeError, ValueError, AttributeError) as e:
        raise ValueError(f"prompts file {path}: episode {k!r}: {e}") from None


_STAGE_FILES = {"masks": ("stage_masks",), "occluders": ("gripper.npz",), "background": ("background",),
                "final": ("episodes",)}


def _prepare_dir(root: Path, key: str, stage_keys: dict, meta_doc: dict, rebuild: bool) -> bool:
    """Create or resume the cache directory. Returns True when resuming a cache with this key.

    With another key, the stages whose own key changed are deleted with every stage after them; the earlier
    stages' files are kept (e.g. a new fill method reuses the masks)."""
    from nerfaug.augment.erase_cache import clear_paths

    root.mkdir(parents=True, exist_ok=True)
    try:
        old = json.loads((root / META).read_text())
    except (OSError, json.JSONDecodeError):
        old = None
    if old is not None and old.get("key") == key and old.get("format") == FORMAT and old.get("version") == VERSION \
            and not rebuild:
        return True
    if old is None or rebuild or old.get("format") != FORMAT or old.get("version") != VERSION:
        clear_cache_dir(root)
    else:
        stale = False
        for stage, files in _STAGE_FILES.items():
            stale = stale or old.get("stage_keys", {}).get(stage) != stage_keys[stage]
            if stale:
                clear_paths(root, files)
    write_json(root / META, meta_doc)
    return False


def _stage_ok(path: Path) -> dict | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
        d["grasp_events"] = events_from_json(json.loads(str(d.pop("grasp_events_json"))))
        d["pose_fixes"] = json.loads(str(d.pop("pose_fixes_json")))
        return d
    except (OSError, KeyError, ValueError, json.JSONDecodeError, EOFError):
        return None


def _save_stage(path: Path, st: dict) -> None:
    arrays = {"T_world_obj": st["T_world_obj"],
              "grasp_events_json": np.array(json.dumps(events_to_json(st["grasp_events"]))),
              "pose_fixes_json": np.array(json.dumps(st.get("pose_fixes", [])))}
    for cam, m in st["mask"].items():
        arrays[f"mask/{cam}"], arrays[f"front/{cam}"], arrays[f"gain/{cam}"] = m, st["front"][cam], st["gain"][cam]
        arrays[f"gain_lit/{cam}"] = st["gain_lit"][cam]
        arrays[f"depth/{cam}"], arrays[f"render_err/{cam}"] = st["depth"][cam], st["render_err"][cam]
    for cam, m in st.get("shadow", {}).items():
        arrays[f"shadow/{cam}"] = m
    for cam, m in st.get("robot", {}).items():
        arrays[f"robot/{cam}"], arrays[f"robot_depth/{cam}"] = m, st["robot_depth"][cam]
        arrays[f"robot_behind/{cam}"] = st["robot_behind"][cam]
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    atomic_write(path, write)


def _unpack_stage(d: dict, meta) -> dict:
    return {"T_world_obj": d["T_world_obj"], "grasp_events": d["grasp_events"], "pose_fixes": d["pose_fixes"],
            "mask": {c.name: d[f"mask/{c.name}"] for c in meta.cameras},
            "front": {c.name: d[f"front/{c.name}"] for c in meta.cameras},
            "gain": {c.name: d[f"gain/{c.name}"] for c in meta.cameras},
            "gain_lit": {c.name: d[f"gain_lit/{c.name}"] for c in meta.cameras},
            "depth": {c.name: d[f"depth/{c.name}"] for c in meta.cameras},
            "render_err": {c.name: d[f"render_err/{c.name}"] for c in meta.cameras},
            **{g: {c.name: d[f"{g}/{c.name}"] for c in meta.cameras if f"{g}/{c.name}" in d}
               for g in ("robot", "robot_depth", "robot_behind", "shadow")}}


def _load_episode(reader: DatasetReader, i: int):
    try:
        return reader.load(i)
    except ValueError as e:
        msg = str(e)
        raise type(e)(msg if f"episode {i}" in msg else f"episode {i}: {msg}") from None


def _radius(model) -> float:
    lo, hi = model.bbox
    return float(0.5 * np.linalg.norm(np.asarray(hi) - np.asarray(lo)))


def run_erase(cfg: EraseConfig, progress=None) -> dict:
    """Build (or resume) the erase cache at cfg.out; returns a summary (episodes, frames, seconds per step)."""
    from nerfaug.inpaint.train import flush_denormals

    with flush_denormals(single_thread=str(cfg.device).startswith("cpu")):
        return _run(cfg, progress)


def _run(cfg: EraseConfig, progress) -> dict:
    if not str(cfg.device).startswith("cpu"):
        torch.set_num_threads(cfg.threads or max(1, os.cpu_count() or 1))
    t_start = time.perf_counter()
    reader = DatasetReader(cfg.dataset)
    meta = reader.meta
    model, prompts, sam, robot, hashes = _check_inputs(reader, cfg)
    key_inputs = {"dataset_hash": reader.hash(), **hashes, "config": cfg.key_dict(), "code_version": nerfaug.__version__,
                  "cache_version": VERSION}
    key = hashlib.sha256(json.dumps(key_inputs, sort_keys=True).encode()).hexdigest()
    inputs = {k: v for k, v in key_inputs.items() if k != "config"}
    stage_keys = {stage: hashlib.sha256(json.dumps({**inputs, "config": d}, sort_keys=True).encode()).hexdigest()
                  for stage, d in cfg.stage_dicts().items()}
    root = Path(cfg.out)
    meta_doc = {"format": FORMAT, "version": VERSION, "key": key, "key_inputs": key_inputs, "complete": False,
                "stage_keys": stage_keys,
                "dataset": str(Path(cfg.dataset).resolve()), "task": meta.task, "object_name": meta.object_name,
                "cameras": [c.name for c in meta.cameras], "episodes": list(reader.indices), "fill": cfg.fill,
                "original": str(Path(cfg.original).resolve()) if cfg.original else None,  # augment may run elsewhere
                "gripper_mjcf": str(Path(cfg.gripper_mjcf).resolve()) if cfg.gripper_mjcf else None,
                # exact: the occluders' depth is the gripper's own (MJCF); estimated: the fingers' planes
                "occluder_depth": "exact" if cfg.gripper_mjcf else "finger_planes"}
    if model is not None:
        meta_doc["original_height_m"] = model_info.height_m(model)
        meta_doc["original_half_extent_xy_m"] = list(model_info.half_extent_xy_m(model))
    old_doc = _read_json(root / META)
    resumed = _prepare_dir(root, key, stage_keys, meta_doc, cfg.rebuild)
    # Seconds each stage took when it was computed (kept for the stages reused from an earlier run).
    timings = {"masks_s": 0.0, "occluders_s": 0.0, "background_s": 0.0, "fill_s": 0.0}
    if old_doc and not cfg.rebuild:
        for stage, name in zip(("masks", "occluders", "background", "final"), timings):
            if old_doc.get("stage_keys", {}).get(stage) == stage_keys[stage]:
                timings[name] = float(old_doc.get("timings_s", {}).get(name, 0.0))
    bar = progress.add_task("erase", total=3 * len(reader) + 2) if progress else None

    def tick(n: int = 1, what: str | None = None) -> None:
        if progress is not None:
            progress.advance(bar, n)
            if what:
                progress.update(bar, description=f"erase: {what}")

    state = {"cfg": cfg, "reader": reader, "model": model, "prompts": prompts, "sam": sam, "robot": robot,
             "radius": _radius(model) if model is not None else 0.05}
    # 1. first-pass masks per episode (resume: keep the readable ones)
    t0 = time.perf_counter()
    todo = [i for i in reader.indices if _stage_ok(stage_file(root, i)) is None]
    tick(len(reader) - len(todo))
    run_jobs(masks_job, todo, cfg, state, lambda i, _: tick(1, f"masks, episode {i}"))
    if todo:
        timings["masks_s"] = time.perf_counter() - t0
    # 2.+3. finger models / plates and the background NeRF, from a frame sample of all episodes
    t0 = time.perf_counter()
    occ_path, bg_path = root / "gripper.npz", root / "background"
    occluders, bg = _load_task_models(occ_path, bg_path, meta, cfg)
    if occluders is None or (cfg.fill == "nerf" and bg is None):
        samples = _collect(reader, root, meta, cfg)
        tick(len(reader), "occluder models")
        if occluders is None:
            occluders = S.fit_occluders(meta, samples, cfg)
            arrays = S.occluders_to_arrays(occluders)
            atomic_write(occ_path, lambda tmp: _savez(tmp, arrays))
            timings["occluders_s"] = time.perf_counter() - t0  # with the frame sampling
            t0 = time.perf_counter()
        if cfg.fill == "nerf" and bg is None:
            cb = (lambda s, loss: progress.update(bar, description=f"erase: background NeRF step {s}, mse {loss:.4f}")) if progress else None
            bg = S.fit_background(meta, samples, occluders, cfg, cb, robot)
            atomic_write(bg_path, lambda tmp: bg.save(tmp))
            timings["background_s"] = time.perf_counter() - t0
        del samples
    else:
        tick(len(reader))
    tick(2, "filling")
    # 4. final masks and object-free frames per episode
    t0 = time.perf_counter()
    todo = [i for i in reader.indices if not _episode_ok(root, i, meta)]
    tick(len(reader) - len(todo))
    state.update(occluders=occluders, bg=bg)
    frames = sum(run_jobs(fill_job, todo, cfg, state, lambda i, _: tick(1, f"filling, episode {i}")))
    if frames:
        timings["fill_s"] = time.perf_counter() - t0
    meta_doc["complete"] = True
    meta_doc["timings_s"] = timings
    write_json(root / META, meta_doc)
    for r in (robot or {}).values():
        r.close()
    return {"cache": str(root), "key": key, "resumed": resumed, "episodes": len(reader),
            "frames_erased_now": frames, "seconds": time.perf_counter() - t_start, **timings}


def _episode_ok(root: Path, i: int, meta) -> bool:
    try:
        read_episode(root, i, [c.name for c in meta.cameras])
        return True
    except EraseCacheError:
        return False


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _savez(tmp: Path, arrays: dict) -> None:
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def _load_task_models(occ_path: Path, bg_path: Path, meta, cfg):
    occ = bg = None
    try:
        with np.load(occ_path, allow_pickle=False) as z:
            occ = S.occluders_from_arrays({k: z[k] for k in z.files}, meta)
    except (OSError, KeyError, ValueError, EOFError):
        occ = None
    if cfg.fill == "nerf":
        try:
            from nerfaug.inpaint.background import BackgroundModel

            bg = BackgroundModel.load(bg_path, cfg.device)
        except ValueError:
            bg = None
    return occ, bg


def _collect(reader: DatasetReader, root: Path, meta, cfg, max_frames_per_cam: int = 2400) -> dict:
    """Every bg_frame_stride-th frame (fewer when there are more than max_frames_per_cam) with its masks,
    opening, camera pose and gripper pose, per camera."""
    from nerfaug.augment.trajectory import camera_poses

    total = sum(reader.length(i) for i in reader.indices)
    stride = max(cfg.bg_frame_stride, int(np.ceil(total / max_frames_per_cam)))
    samples = {c.name: {"frames": [], "opening": [], "mask": [], "front": [], "robot": [], "T_world_cam": [],
                        "T_world_gripper": []} for c in meta.cameras}
    rng = np.random.default_rng(cfg.seed)
    for i in reader.indices:
        ep = _load_episode(reader, i)
        st = _stage_ok(stage_file(root, i))
        if st is None:
            raise EraseCacheError(f"{stage_file(root, i)} (episode {i}) vanished or is corrupt; rerun `nerfaug erase`")
        st = _unpack_stage(st, meta)
        poses = camera_poses(meta, ep.T_world_gripper)
        pick = np.arange(int(rng.integers(stride)), ep.num_steps, stride)
        for c in meta.cameras:
            s = samples[c.name]
            shadow = st["shadow"].get(c.name)
            s["frames"].append(S.unshadow(ep.frames[c.name][pick], None if shadow is None else shadow[pick]))
            s["opening"].append(ep.gripper_opening[pick])
            s["mask"].append(st["mask"][c.name][pick])
            s["front"].append(st["front"][c.name][pick])
            if c.name in st["robot"]:
                s["robot"].append(st["robot"][c.name][pick])
            s["T_world_cam"].append(poses[c.name][pick])
            s["T_world_gripper"].append(ep.T_world_gripper[pick])
    return samples
