"""`nerfaug augment`: draw each novel object into every episode and write one new dataset per object.

Resumable at episode granularity (the dataset writer renames each finished episode into place), deterministic
(per-episode noise seeds), parallel over episodes in worker processes that share the cores without
oversubscribing them. The input dataset and the erase cache are only read.
"""

from __future__ import annotations

import dataclasses
import os
import time
import warnings
from concurrent.futures import as_completed
from pathlib import Path

import numpy as np
import torch

import nerfaug
from nerfaug.augment import model_info
from nerfaug.augment.config import AugmentConfig
from nerfaug.augment.render import FingerRefit, RenderOptions, episode_seed, render_episode
from nerfaug.data.atomic import write_json_atomic
from nerfaug.data.episodes import DatasetReader, DatasetWriter, Episode
from nerfaug.workers import n_workers, spawn_pool

_W: dict = {}  # per-process state: reader, cache, model (loaded once per worker)


def _open_state(cfg: AugmentConfig, model_path: str) -> dict:
    from nerfaug.augment.erase_cache import EraseCache
    from nerfaug.nerf.model import ObjectModel

    model = ObjectModel.load(model_path, device=cfg.device)
    model_info.check_scale(model, model_path)
    reader, cache = DatasetReader(cfg.dataset), EraseCache(cfg.erase_cache)
    return {"reader": reader, "cache": cache, "model": model, "name": model_info.model_name(model, model_path),
            "refit": _finger_refit(cfg, reader.meta, cache, model)}


def _finger_refit(cfg: AugmentConfig, meta, cache, model) -> FingerRefit | None:
    """Renderers of the fingers for every camera (wrist and static), when a gripper MJCF is given."""
    if cfg.gripper_mjcf is None:
        return None
    from nerfaug.segment.gripper_render import gripper_renderers

    renderers = gripper_renderers(cfg.gripper_mjcf, meta.cameras)
    background = None
    if (cache.root / "background").is_dir():
        from nerfaug.inpaint.background import BackgroundModel

        background = BackgroundModel.load(cache.root / "background", cfg.device)
    return FingerRefit(renderers, background, model, _original_model(cache, cfg.device))


def _original_model(cache, device: str):
    """The original object's model the erase cache was made with, when it is still there and unchanged."""
    from nerfaug.nerf.model import ObjectModel

    path, want = cache.meta.get("original"), cache.meta.get("key_inputs", {}).get("original_hash")
    if not path or not (Path(path) / "config.json").is_file() or model_info.file_hash(path) != want:
        return None
    return ObjectModel.load(path, device=device)


def _init_worker(cfg: AugmentConfig, model_path: str, threads: int) -> None:
    torch.set_num_threads(threads)
    _W.clear()
    _W.update(_open_state(cfg, model_path))


def _needs_grasp_but_none(events, cfg: AugmentConfig) -> bool:
    return not cfg.never_grasped and not any(_attached(e) for e in events)


def _attached(e) -> bool:
    return bool(e["attached"] if isinstance(e, dict) else e.attached)


def augment_one(i: int, out_root: str, meta, opts: RenderOptions, cfg: AugmentConfig, object_name: str) -> dict:
    """Render and write episode i; returns a small record (index, frames, seconds, or why it was skipped)."""
    reader, cache, model = _W["reader"], _W["cache"], _W["model"]
    t0 = time.perf_counter()
    ep = reader.load(i)
    entry = cache.load(i)
    if _needs_grasp_but_none(entry.get("grasp_events", []), cfg):
        return {"index": i, "skipped": "no grasp of the object detected in the gripper-opening signal"}
    info: dict = {}
    frames, masks = render_episode(model, meta, ep, entry, opts, episode_seed(cfg.noise_seed, i, object_name),
                                   _W.get("refit"), info)
    extras = dict(ep.extras)
    extras.update({f"mask_novel_{cam}": m for cam, m in masks.items()})
    if info.get("gripper_shadow_darkness") is not None:  # per step, as extras are: one value per episode
        extras["gripper_shadow_darkness"] = np.full(len(ep.actions), info["gripper_shadow_darkness"], np.float32)
    if info.get("gripper_opening_drawn") is not None:  # the redrawn fingers' opening; proprio keeps the demo's
        extras["gripper_opening_drawn"] = np.asarray(info["gripper_opening_drawn"], np.float32)
    new_ep = dataclasses.replace(ep, frames=frames, extras=extras)
    DatasetWriter(out_root, meta).add(new_ep, index=i)
    return {"index": i, "frames": int(len(ep.actions)), "seconds": time.perf_counter() - t0,
            "gripper_shadow_darkness": info.get("gripper_shadow_darkness")}


def _render_options(cfg: AugmentConfig, cache) -> RenderOptions:
    opts = cfg.render_options()
    if opts.align_grasp_height and not opts.original_height_m:  # erase measured the original from its model
        opts = dataclasses.replace(opts, original_height_m=cache.meta.get("original_height_m"))
    if cache.meta.get("occluder_depth") == "exact":  # the gripper's own depth: no bias for estimated finger planes
        opts = dataclasses.replace(opts, finger_depth_bias_m=0.0)
    return opts


def _out_meta(reader: DatasetReader, cfg: AugmentConfig, model, model_path: str, cache) -> object:
    prov = {
        "stage": "augment",
        "code_version": nerfaug.__version__,
        "source_dataset": str(Path(cfg.dataset).resolve()),
        "source_hash": reader.hash(),
        "object_model": str(Path(model_path).resolve()),
        "object_model_hash": model_info.content_hash(model_path),
        "erase_cache_key": cache.key,
        "noise_seed": cfg.noise_seed,
        "options": dataclasses.asdict(_render_options(cfg, cache)),
        "gripper_mjcf": None if cfg.gripper_mjcf is None else {
            "path": str(Path(cfg.gripper_mjcf).resolve()), "sha256": model_info.file_hash(cfg.gripper_mjcf)},
    }
    extra = dict(reader.meta.extra)
    extra["provenance"] = prov
    extra["original_object_name"] = reader.meta.object_name
    return dataclasses.replace(reader.meta, object_name=model_info.model_name(model, model_path), extra=extra)


def augment_object(cfg: AugmentConfig, model_path: str, progress=None) -> dict:
    """Augment every episode with one novel object; returns a summary dict."""
    state = _open_state(cfg, model_path)
    reader, cache, model = state["reader"], state["cache"], state["model"]
    cache.check_matches(reader)
    name = state["name"]
    meta = _out_meta(reader, cfg, model, model_path, cache)
    out_root = Path(cfg.out) / name
    writer = DatasetWriter(out_root, meta)  # validates/creates meta; resumes when it matches
    todo = [i for i in reader.indices if i not in set(writer.indices)]
    opts = _render_options(cfg, cache)
    refit = state["refit"]
    if (opts.gripper_shadow or opts.shadow) and refit is not None and \
            next(iter(refit.renderers.values())).shadow_light() is None:
        warnings.warn(f"augment: {cfg.gripper_mjcf} has no shadow-casting light in its world body, so neither the "
                      "gripper's shadow nor the novel object's is drawn (add the room's main light to it, or pass "
                      "--no-gripper-shadow --no-shadow)")
    lost = cache.meta.get("original")  # once here, not in every worker that opens the cache
    if refit is not None and lost and refit.original is None:
        warnings.warn(f"augment: the erase cache {cache.root} was made with the original object's model {lost}, which "
                      f"is {'changed since' if (Path(lost) / 'config.json').is_file() else 'not there'}: the fingers "
                      f"close to the novel object's width alone, not to the demo's opening plus the two objects' "
                      f"difference (a relative path is read from the current directory)")
    records, t_start = [], time.perf_counter()
    task = progress.add_task(f"augment {name}", total=len(reader.indices), completed=len(reader.indices) - len(todo)) if progress else None
    workers = n_workers(cfg.workers, len(todo))
    if workers <= 1:
        _W.clear()
        _W.update(state)
        torch.set_num_threads(cfg.torch_threads or max(1, os.cpu_count() or 1))
        for i in todo:
            records.append(augment_one(i, str(out_root), meta, opts, cfg, name))
            progress and progress.advance(task)
    else:
        threads = cfg.torch_threads or max(1, (os.cpu_count() or 1) // workers)
        todo.sort(key=lambda i: -reader.length(i))  # longest first: the last to finish is a short one
        with spawn_pool(workers, _init_worker, (cfg, model_path, threads)) as pool:
            futs = [pool.submit(augment_one, i, str(out_root), meta, opts, cfg, name) for i in todo]
            for f in as_completed(futs):
                records.append(f.result())
                progress and progress.advance(task)
    skipped = [r for r in records if "skipped" in r]
    if skipped:
        write_json_atomic(out_root / "skipped.json", skipped)
    done = [r for r in records if "frames" in r]
    return {
        "object": name,
        "out": str(out_root),
        "episodes_written": len(done),
        "episodes_already_done": len(reader.indices) - len(todo),
        "skipped": skipped,
        "frames": sum(r["frames"] for r in done),
        "gripper_shadow_episodes": sum(r["gripper_shadow_darkness"] is not None for r in done),
        "seconds": time.perf_counter() - t_start,
        "episode_seconds": sum(r["seconds"] for r in done),  # inside the workers: no start-up
        "workers": workers,
    }


def run_augment(cfg: AugmentConfig) -> list[dict]:
    """All novel objects of one run; they share the erase cache (computed once per task)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    cols = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*cols) as progress:
        return [augment_object(cfg, str(p), progress) for p in cfg.objects]


__all__ = ["AugmentConfig", "run_augment", "augment_object", "Episode"]
