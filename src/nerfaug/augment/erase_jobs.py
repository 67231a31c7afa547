"""The per-episode steps of erase (first-pass masks, final masks + fill), inline or in `--workers` processes.

Each job reads its episode, computes, and writes its own atomic file, so episodes are independent and their order
does not matter; the worker state (dataset reader, object model, gripper renderers, background NeRF) is loaded
once per process. On the CPU each process computes on one thread with denormals flushed (`flush_denormals`):
two processes use two cores where one process on two threads is measured slower.
"""

from __future__ import annotations

from concurrent.futures import as_completed

import torch

from nerfaug.augment import erase_stages as S
from nerfaug.augment.erase_cache import stage_file, write_episode

_W: dict = {}  # this process's state: see load_state


def load_state(cfg, with_fill: bool) -> dict:
    """What the jobs need, loaded from cfg (a worker process's own copy); with_fill adds the task models."""
    from nerfaug.augment.erase import _check_inputs, _load_task_models, _radius
    from nerfaug.data.episodes import DatasetReader

    reader = DatasetReader(cfg.dataset)
    model, prompts, sam, robot, _ = _check_inputs(reader, cfg)
    state = {"cfg": cfg, "reader": reader, "model": model, "prompts": prompts, "sam": sam, "robot": robot,
             "radius": _radius(model) if model is not None else 0.05}
    if with_fill:
        from pathlib import Path

        root = Path(cfg.out)
        state["occluders"], state["bg"] = _load_task_models(root / "gripper.npz", root / "background", reader.meta, cfg)
    return state


def _init_worker(cfg, with_fill: bool) -> None:
    if str(cfg.device).startswith("cpu"):
        torch.set_flush_denormal(True)
        torch.set_num_threads(1)
    _W.clear()
    _W.update(load_state(cfg, with_fill))


def _episode(i: int):
    from nerfaug.augment.erase import _load_episode

    return _load_episode(_W["reader"], i)


def _masks(ep, i: int) -> dict:
    w = _W
    return S.episode_masks(w["reader"].meta, ep, i, w["cfg"], w["model"], w["radius"], w["prompts"], w["sam"],
                           w["robot"])


def masks_job(i: int) -> int:
    """First-pass masks of episode i -> its stage file. Returns i."""
    from nerfaug.augment.erase import _save_stage

    _save_stage(stage_file(_W["cfg"].out, i), _masks(_episode(i), i))
    return i


def fill_job(i: int) -> int:
    """Final masks and object-free frames of episode i -> its cache file. Returns the frames written."""
    from nerfaug.augment.erase import _stage_ok, _unpack_stage

    w, ep = _W, _episode(i)
    meta = w["reader"].meta
    st = _stage_ok(stage_file(w["cfg"].out, i))
    st = _masks(ep, i) if st is None else _unpack_stage(st, meta)  # deleted or corrupted since step 1
    write_episode(w["cfg"].out, i, S.erase_episode(meta, ep, st, w["occluders"], w["bg"], w["cfg"], w["robot"]))
    return ep.num_steps


def run_jobs(job, todo: list[int], cfg, state: dict, on_done) -> list:
    """job(i) for every episode in todo: inline on this process's `state` with one worker (or one episode), else in
    cfg.workers spawned processes (0: one per core, at most 8) that load their own state. on_done(i, result) after
    each."""
    from nerfaug.workers import n_workers, spawn_pool

    workers, results = n_workers(cfg.workers, len(todo)), []
    if workers <= 1:
        _W.clear()
        _W.update(state)
        for i in todo:
            results.append(job(i))
            on_done(i, results[-1])
        return results
    with spawn_pool(workers, _init_worker, (cfg, job is fill_job)) as pool:
        futs = {pool.submit(job, i): i for i in todo}
        for f in as_completed(futs):
            results.append(f.result())
            on_done(futs[f], results[-1])
    return results
