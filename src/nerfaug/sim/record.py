"""Record scripted-expert demonstrations into an episode dataset (nerfaug.data.episodes, schema v1).

Per frame: one image per camera, the measured `T_world_gripper`, the gripper opening and the action taken
from that frame. Per episode: the swap object's initial pose `T_world_obj0`, success, seed. Extras (per frame)
keep the simulator's ground truth for evaluation: `T_world_obj` (the swap object's true pose), `obj_held`,
`gripper_cmd`, and the full state (`sim_qpos`, `sim_mocap`) that `groundtruth` replays.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections import deque
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from nerfaug.geometry.camera import Intrinsics, d455_intrinsics
from nerfaug.workers import n_workers, spawn_pool


@dataclasses.dataclass
class RecordConfig:
    """Record expert demonstrations of one task with one object."""

    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))]
    """Output dataset directory (created; an existing dataset with the same settings is resumed)."""
    task: str = "lift_up_high"
    """Task: remove_object, place_in_chest, serve_on_plate, cook_with_pot, lift_up_high."""
    object: str = ""
    """Swap object (registered name or a .obj/.stl path); empty = the task's original object."""
    object_scale: float = 1.0
    """Scale of a user mesh (file units -> metres); ignored for registered objects."""
    episodes: int = 10
    """Number of successful episodes to record."""
    seed: int = 0
    """First seed; episodes use consecutive seeds (all must be below 1_000_000, the evaluation range)."""
    cameras: tuple[str, ...] = ("wrist",)
    """Cameras to record: 'wrist' (on the gripper) and/or 'static' (third person)."""
    width: int = 128
    """Image width in pixels (D455-like intrinsics, 65 deg vertical field of view)."""
    height: int = 128
    """Image height in pixels."""
    control_hz: int = 10
    """Control and recording rate (Hz)."""
    keep_failures: bool = False
    """Also write episodes where the expert failed (flagged success=False); default: skip their seeds."""
    max_attempts_factor: float = 2.0
    """Give up after episodes * this many seeds if the expert keeps failing."""
    overwrite: bool = False
    """Replace an existing dataset at `out` whose settings differ."""
    workers: int = 0
    """Episodes recorded at once in spawned processes (0: one per CPU core; 1: in this process). An episode
    depends on its seed alone, so the dataset is the same; the last up to workers-1 episodes run ahead in vain."""

    def __post_init__(self) -> None:
        from nerfaug.sim.env import EVAL_SEED_START
        from nerfaug.sim.objects import check_object_name, get_object, object_names
        from nerfaug.sim.tasks import get_task

        get_task(self.task)
        if self.object:
            check_object_name(self.object)
            if self.object not in object_names():  # a user mesh: load it now so a bad file or scale fails early
                get_object(self.object, self.object_scale)
        if self.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {self.episodes}")
        last = self.seed + int(np.ceil(self.episodes * self.max_attempts_factor))
        if self.seed < 0 or last > EVAL_SEED_START:
            raise ValueError(
                f"recording seeds {self.seed}..{last - 1} overlap the evaluation seeds (>= {EVAL_SEED_START}) or are "
                f"negative; choose --seed between 0 and {EVAL_SEED_START - last + self.seed}")
        bad = set(self.cameras) - {"wrist", "static"}
        if bad or not self.cameras:
            raise ValueError(f"--cameras must be a non-empty subset of (wrist, static), got {self.cameras}")
        if not (16 <= self.width <= 1024 and 16 <= self.height <= 1024):
            raise ValueError(f"image size {self.width}x{self.height} must be within 16..1024 pixels")
        if self.max_attempts_factor < 1:
            raise ValueError("--max-attempts-factor must be >= 1")
        if self.workers < 0:
            raise ValueError(f"--workers must be >= 0 (0 = one per core), got {self.workers}")


def camera_intrinsics(cameras, width: int, height: int) -> dict[str, Intrinsics]:
    return {c: d455_intrinsics(width, height) for c in cameras}


def dataset_meta(env, fps: float):
    from nerfaug.data.episodes import CameraSpec, DatasetMeta
    from nerfaug.sim.env import ACTION_SPACE, EVAL_SEED_START
    from nerfaug.sim.scene import SUPPORT_Z, T_WORLD_STATIC_CAM

    cams = []
    for name, intr in env.cameras.items():
        if name == "wrist":
            cams.append(CameraSpec(name, intr, "wrist", T_gripper_cam=env.T_gripper_cam))
        else:
            cams.append(CameraSpec(name, intr, "static", T_world_cam=T_WORLD_STATIC_CAM))
    o, t = env.swap_object, env.task
    extra = {"sim": {
        "task_description": t.description, "object_description": o.description, "object_source": portable_source(o.source),
        "swap_role": t.swap_role, "original_object": t.original, "novel_objects": list(t.novel),
        "object_bounds_min": o.bounds_min.tolist(), "object_bounds_max": o.bounds_max.tolist(),
        "physics_dt": float(env.model.opt.timestep), "eval_seed_start": EVAL_SEED_START,
        "mocap_bodies": mocap_body_names(env.model),
        "gripper_frame": "TCP between the finger pads; z approach, y closing axis",
        "grasp_signal": "actions[:, 6] >= 0.5 commands closing; extras/obj_held is the simulator's truth",
        "extras": {"T_world_obj": "[T,4,4] true swap-object pose", "obj_held": "[T] both pads touch it",
                   "gripper_cmd": "[T] commanded closing in [0,1]", "sim_qpos": "[T,nq] MuJoCo qpos",
                   "sim_mocap": "[T,nmocap,7] mocap pos+quat_wxyz"}}}
    return DatasetMeta(t.name, env.obj_name, fps, SUPPORT_Z, cams, ACTION_SPACE, extra)


def portable_source(path: str) -> str:
    """An asset path from its package on (what follows site-packages/): the meta of a dataset must not name the
    virtualenv that recorded it, or another checkout could not resume or reuse it."""
    i = path.find("site-packages/")
    return path[i + len("site-packages/"):] if i >= 0 else path


def mocap_body_names(model) -> list[str]:
    """Names of the mocap bodies in mocap-index order (the rows of extras/sim_mocap)."""
    ids = [b for b in range(model.nbody) if model.body_mocapid[b] >= 0]
    return [model.body(b).name for b in sorted(ids, key=lambda b: model.body_mocapid[b])]


def record_episode(env, seed: int):
    """Run the expert once with rendering; returns a nerfaug.data Episode."""
    from nerfaug.data.episodes import Episode
    from nerfaug.sim.expert import run_expert

    frames = {c: [] for c in env.cameras}
    T_wg, opening, actions, T_wo, held, qpos, mocap = [], [], [], [], [], [], []

    def on_step(obs, a):
        for c in env.cameras:
            frames[c].append(obs[c])
        T_wg.append(obs["T_world_gripper"])
        opening.append(obs["gripper_opening"])
        actions.append(a)
        T_wo.append(env.T_world_body("obj"))
        held.append(env.held("obj"))
        qpos.append(env.data.qpos.copy())
        mocap.append(np.concatenate([env.data.mocap_pos, env.data.mocap_quat], axis=1))

    ok = run_expert(env, seed, on_step)
    act = np.asarray(actions, dtype=np.float32)
    return Episode(
        frames={c: np.stack(v) for c, v in frames.items()}, T_world_gripper=np.stack(T_wg),
        gripper_opening=np.asarray(opening, dtype=np.float64), actions=act, T_world_obj0=env.T_world_obj0,
        success=bool(ok), seed=int(seed),
        extras={"T_world_obj": np.stack(T_wo), "obj_held": np.asarray(held, dtype=bool),
                "gripper_cmd": act[:, 6].copy(), "sim_qpos": np.stack(qpos), "sim_mocap": np.stack(mocap)},
    )


_ENV = None  # a worker process's own LabEnv


def _make_env(cfg: RecordConfig):
    from nerfaug.sim.env import LabEnv

    return LabEnv(cfg.task, cfg.object or None, camera_intrinsics(cfg.cameras, cfg.width, cfg.height),
                  cfg.control_hz, "record", cfg.object_scale)


def _init_worker(cfg: RecordConfig) -> None:
    global _ENV
    _ENV = _make_env(cfg)


def _record_seed(seed: int):
    return record_episode(_ENV, seed)


@contextmanager
def _episodes(cfg: RecordConfig, env, seed: int, workers: int):
    """An iterator of the episodes of seeds seed, seed+1, ... in order; with workers > 1, recorded that many
    at once in spawned processes."""
    if workers <= 1:
        yield (record_episode(env, s) for s in itertools.count(seed))
        return
    with spawn_pool(workers, _init_worker, (cfg,)) as pool:
        ahead = deque(pool.submit(_record_seed, s) for s in range(seed, seed + workers))

        def ordered():
            for s in itertools.count(seed + workers):
                ep = ahead.popleft().result()
                ahead.append(pool.submit(_record_seed, s))
                yield ep
        try:
            yield ordered()
        finally:
            for f in ahead:
                f.cancel()


def record(cfg: RecordConfig) -> dict:
    """Record `cfg.episodes` expert demos; prints a progress bar; returns a summary dict."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from nerfaug.data.episodes import DatasetReader, DatasetWriter

    env = _make_env(cfg)
    writer = DatasetWriter(cfg.out, dataset_meta(env, cfg.control_hz), overwrite=cfg.overwrite)
    have = writer.indices
    seed = cfg.seed
    if have:  # resume after the last recorded seed
        seed = max(seed, (DatasetReader(cfg.out).load(have[-1]).seed or 0) + 1)
    n_ok = sum(1 for _ in have)
    attempts, failed, steps, t0 = 0, [], 0, time.perf_counter()
    max_attempts = int(np.ceil(cfg.episodes * cfg.max_attempts_factor))
    cols = (TextColumn("[bold]record[/] {task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("seed {task.fields[seed]}  fails {task.fields[fails]}"), TimeRemainingColumn())
    workers = n_workers(cfg.workers, cfg.episodes - n_ok)
    with env, Progress(*cols) as bar, _episodes(cfg, env, seed, workers) as episodes:
        job = bar.add_task(f"{cfg.task}/{env.obj_name}", total=cfg.episodes, completed=n_ok, seed=seed, fails=0)
        while n_ok < cfg.episodes and attempts < max_attempts:
            ep = next(episodes)
            attempts += 1
            steps += ep.num_steps
            if ep.success or cfg.keep_failures:
                writer.add(ep)
                n_ok += 1
            if not ep.success:
                failed.append(seed)
            seed += 1
            bar.update(job, completed=n_ok, seed=seed, fails=len(failed))
    wall = time.perf_counter() - t0
    if n_ok < cfg.episodes:
        raise RuntimeError(f"the expert failed on {len(failed)} of {attempts} seeds ({failed[:10]}...); only {n_ok} "
                           f"episodes were written to {cfg.out}. Try another object or raise --max-attempts-factor")
    return {"out": str(cfg.out), "episodes": n_ok, "attempts": attempts, "failed_seeds": failed, "steps": steps,
            "wall_s": wall, "s_per_step": wall / max(steps, 1)}
