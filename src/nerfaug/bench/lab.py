"""The whole method on the built-in lab, stage by stage, each cached on disk and timed.

Used by `nerfaug demo` and the benchmarks. Every stage writes its own versioned output (dataset, capture,
model, erase cache, policy) and is skipped when that output is already complete, so a rerun after a crash or
Ctrl-C resumes; the record/erase/augment stages also resume inside themselves, episode by episode.
"""

from __future__ import annotations

import json
import os
import time
from contextlib import contextmanager
from pathlib import Path

from nerfaug.augment.trajectory import GraspConfig
from nerfaug.data.atomic import write_json_atomic
from nerfaug.workers import n_workers


class StageClock:
    """Seconds per stage, `cached: true` for stages whose output already existed; saved as timings.json."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.rows: dict[str, dict] = json.loads(self.path.read_text()) if self.path.is_file() else {}

    @contextmanager
    def stage(self, name: str, done: bool, seconds_before: float = 0.0):
        """`seconds_before`: what earlier, interrupted runs of a resumable stage spent (a policy's checkpoint
        saved mid-training knows it), added so a resumed stage is not timed by its last part alone. A stage found
        done that has no row gets none: its time is not known here (e.g. a pool of tasks whose jobs earlier runs
        made, each timed within its own pool)."""
        t0 = time.perf_counter()
        found = {"done": bool(done)}
        yield found  # the stage may correct `done` once it knows (an erase whose inputs changed reruns)
        done = found["done"]
        if done and name not in self.rows:
            return
        if done:
            self.rows[name] = {**self.rows[name], "cached": True}
        else:
            self.rows[name] = {"seconds": round(seconds_before + time.perf_counter() - t0, 2), "cached": bool(done)}
        write_json_atomic(self.path, self.rows)

    def record_within(self, name: str, seconds: float, done: bool, within: str) -> None:
        """A job's own seconds inside the stage `within`, which ran it alongside others: shown per job, left out
        of the totals (`within`'s wall clock counts them once)."""
        if not (done and name in self.rows):
            self.rows[name] = {"seconds": round(seconds, 2), "cached": bool(done), "within": within}
        else:
            self.rows[name] = {**self.rows[name], "cached": True}
        write_json_atomic(self.path, self.rows)


def stage_flags(row: dict) -> str:
    """A StageClock row's notes for a time table: cached, and the stage it ran within."""
    return ", ".join((["cached"] if row.get("cached") else []) + ([f"within {row['within']}"] if "within" in row else []))


def how_made(c: dict) -> str:
    """The sentences a report gives on how its NeRF-Aug data was made (keys redraw_fingers, square_to_pads,
    erase_gripper_mjcf, refine_one_view of a benchmark's or the demo's config)."""
    return (("NeRF-Aug's wrist views show the fingers closed on the novel object (augment --gripper-mjcf)."
             if c.get("redraw_fingers") else "NeRF-Aug's wrist views keep the demo's fingers (at the original's width).")
            + (" The held novel object is turned flush to the pads (augment --square-to-pads)." if c.get("square_to_pads")
               else " The held novel object keeps the original's yaw in the fingers.")
            + (" Erase took the gripper from its MJCF (erase --gripper-mjcf)." if c.get("erase_gripper_mjcf")
               else " Erase estimated the fingers from the demos.")
            + ("" if c.get("refine_one_view", True) else " Erase kept a held object at the pose chain's pose over a"
               " hold its cameras saw from one pose (erase --no-refine-one-view)."))


def check_settings(out: Path, now: dict, defaults: dict, legacy: dict, who: str, legacy_if_unwritten: bool = False) -> None:
    """Refuse a rerun into `out` whose product settings differ from those its cached stages were made with
    (OUT/settings.json), else write them. A field added since the file was written counts as its `legacy` value,
    else its default. legacy_if_unwritten: a folder with timings.json but no settings.json (from before it was
    kept) was made with the `legacy` values of those fields."""
    path, now = Path(out) / "settings.json", json.loads(json.dumps(now))  # tuples compare as JSON lists
    if path.is_file():
        old = json.loads(path.read_text())
    else:  # unwritten: the same settings, or (legacy_if_unwritten, a run folder) the legacy ones for those fields
        old = {**now, **legacy} if legacy_if_unwritten and (Path(out) / "timings.json").is_file() else now
    missing = {k: legacy[k] if k in legacy else json.loads(json.dumps(defaults[k])) for k in now if k not in old}
    old = {**old, **missing}
    diff = {k: (old[k], v) for k, v in now.items() if old[k] != v}
    if diff:
        raise ValueError(f"{who}: {out} holds products made with other settings {diff} (old, new); "
                         "use another --out, or delete it to start afresh")
    write_json_atomic(path, now)


def record_demos(task: str, obj: str, n: int, seed: int, out: Path, cameras=("wrist",), size: int = 128) -> Path:
    from nerfaug.sim.record import RecordConfig, record

    record(RecordConfig(out=out, task=task, object=obj, episodes=n, seed=seed, cameras=tuple(cameras),
                        width=size, height=size))
    return out


def capture_object(obj: str, out: Path, views: int = 100, size: int = 128, depth: bool = False) -> Path:
    from nerfaug.sim.capture import CaptureConfig, capture

    if not (out / "transforms.json").is_file():
        capture(CaptureConfig(out=out, object=obj, views=views, width=size, height=size, overwrite=True, depth=depth))
    return out


def train_model(capture_dir: Path, out: Path, seconds: float, device: str = "cpu", steps: int = 2000) -> Path:
    """seconds=0 with a small `steps`: a step-bounded, exactly repeatable run (tests)."""
    from nerfaug.data.capture import read_capture
    from nerfaug.nerf.train import ObjectTrainConfig, train_object

    if not (out / "config.json").is_file():
        cfg = ObjectTrainConfig(seconds=seconds, steps=steps, device=device)
        train_object(read_capture(capture_dir), cfg, out_dir=out)
    return out


def novel_objects(task: str, objects, quick: bool, who: str) -> list[str]:
    """The novel objects a benchmark runs on `task`: filters NAME (every task) or TASK:NAME (that task only),
    else the task's own novel objects (only the first with `quick`); the original is refused."""
    from nerfaug.sim.tasks import get_task

    t = get_task(task)
    picked = [o.split(":", 1)[-1] for o in objects if ":" not in o or o.split(":", 1)[0] == task]
    picked = list(dict.fromkeys(picked or (t.novel[:1] if quick else t.novel)))
    if t.original in picked:
        raise ValueError(f"{who}: {task}: a novel object must differ from the original {t.original!r}")
    return picked


def capture_depth(task: str) -> bool:
    """Whether the benchmarks capture `task`'s objects RGB-D (training then takes their masks from depth): for the
    never-grasped objects (plates, a pan, a bowl), which sit flat on the table and which colour alone does not
    separate from it (the white plate). The other captures stay RGB."""
    from nerfaug.sim.tasks import get_task

    return get_task(task).swap_role == "static"


def object_model(out: Path, clock: StageClock, obj: str, views: int, seconds: float, steps: int,
                 device: str = "cpu", depth: bool = False) -> tuple[Path, Path]:
    """Capture and learn `obj` once under out/objects (cached): (capture dir, model dir). The model is named by
    its folder, which is what augment names its output after. depth: an RGB-D capture (see capture_depth)."""
    cap, mdl = out / "objects" / "captures" / obj, out / "objects" / "models" / obj
    with clock.stage(f"capture {obj}", (cap / "transforms.json").is_file()):
        capture_object(obj, cap, views, 128, depth)
    with clock.stage(f"NeRF {obj}", (mdl / "config.json").is_file()):
        train_model(cap, mdl, seconds, device, steps)
    return cap, mdl


def nerf_steps(model_dir: Path) -> int | None:
    """The optimiser steps an object NeRF made (a time budget makes as many as the machine's load allows)."""
    cfg = Path(model_dir) / "config.json"
    return json.loads(cfg.read_text()).get("provenance", {}).get("train", {}).get("steps") if cfg.is_file() else None


def drop_if_stale(dataset: Path, erase_cache: Path, model: Path) -> bool:
    """Delete a benchmark's derived dataset (augmented or pasted) whose provenance names another erase cache or
    object model than these (a rerun would resume it as done, or refuse its meta). -> True when deleted."""
    import shutil

    from nerfaug.augment import model_info
    from nerfaug.augment.erase_cache import EraseCache

    meta = Path(dataset) / "meta.json"
    if not meta.is_file():
        return False
    prov = json.loads(meta.read_text()).get("extra", {}).get("provenance", {})
    if (prov.get("erase_cache_key"), prov.get("object_model_hash")) == \
            (EraseCache(erase_cache).key, model_info.content_hash(model)):
        return False
    shutil.rmtree(dataset)
    return True


def erase(demos: Path, original_model: Path, out: Path, never_grasped: bool, quick: bool = False,
          device: str = "cpu", with_gripper_mjcf: bool = False, refine_one_view: bool = True) -> bool:
    """Build or resume the erase cache at `out`; with_gripper_mjcf: the lab gripper's MJCF is the occluder (erase
    --gripper-mjcf) instead of finger masks estimated from the demos; refine_one_view off: erase
    --no-refine-one-view. -> True when it was complete for these inputs (nothing redone)."""
    from nerfaug.augment.erase import run_erase
    from nerfaug.augment.erase_config import EraseConfig

    kw = dict(bg_iters=150, bg_frame_stride=4) if quick else {}
    res = run_erase(EraseConfig(dataset=demos, out=out, original=original_model, never_grasped=never_grasped,
                                device=device, gripper_mjcf=gripper_mjcf(demos) if with_gripper_mjcf else None,
                                refine_one_view=refine_one_view, **kw))
    return bool(res["resumed"] and not res["frames_erased_now"])


def gripper_mjcf(demos: Path) -> Path:
    """The lab gripper's MJCF for these demos' wrist camera, written beside them once (DEMOS/../gripper.xml)."""
    from nerfaug.sim.commands import write_gripper_mjcf

    path = Path(demos).parent / "gripper.xml"
    return path if path.is_file() else write_gripper_mjcf(demos, path)


def augment(demos: Path, models: list[Path], cache: Path, out: Path, never_grasped: bool, device: str = "cpu",
            workers: int = 0, redraw_fingers: bool = False, square_to_pads: bool = False) -> list[Path]:
    """redraw_fingers: the fingers closed on the novel object in every camera (augment --gripper-mjcf, the lab's);
    square_to_pads: the held novel object turned flush to the pads (augment --square-to-pads)."""
    from nerfaug.augment.config import AugmentConfig
    from nerfaug.augment.pipeline import run_augment

    res = run_augment(AugmentConfig(dataset=demos, objects=list(models), erase_cache=cache, out=out,
                                    never_grasped=never_grasped, device=device, workers=workers,
                                    square_to_pads=square_to_pads,
                                    gripper_mjcf=gripper_mjcf(demos) if redraw_fingers else None))
    return [Path(r["out"]) for r in res]


def n_episodes(path: Path) -> int:
    """Episode files written in a dataset folder (0 where there is none)."""
    return len(list(Path(path).glob("episode_*.hdf5"))) if Path(path).is_dir() else 0


def augmented_complete(path: Path, n: int) -> bool:
    """An augmented dataset holds all `n` episodes; augment leaves out those without a detected grasp (skipped.json)."""
    path = Path(path)
    skipped = json.loads((path / "skipped.json").read_text()) if (path / "skipped.json").is_file() else []
    return (path / "meta.json").is_file() and n_episodes(path) + len(skipped) >= n


def train_policy(datasets: list[Path], out: Path, steps: int, budget_s: float, image_size: int, device: str = "cpu",
                 color_jitter: float = 0.0, threads: int = 0, seed: int = 0) -> Path:
    from nerfaug.policy.config import PolicyConfig
    from nerfaug.policy.train import TrainConfig, train

    if not policy_done(out):  # a checkpoint saved mid-training (save_every) is resumed, not taken as done
        train(TrainConfig(datasets=tuple(datasets), output=out, steps=steps, time_budget_s=budget_s, device=device,
                          threads=threads, seed=seed, log_every=0, resume=(out / "config.json").is_file(),
                          policy=PolicyConfig(image_size=image_size, color_jitter=color_jitter)))
    return out


def policy_state(out: Path) -> tuple[bool, float]:
    """(finished, seconds trained so far) of a policy folder: a StageClock.stage's `done` and `seconds_before`."""
    from nerfaug.policy.train import seconds_trained

    return policy_done(out), seconds_trained(out)


def policy_steps_done(out: Path) -> int | None:
    """The optimiser steps a policy checkpoint holds (None: none there); a time budget stops short of the steps
    asked on a slow machine (the demo's 6,000-step policies at 720 s: ~4,000 on an AVX2-only 2-core CPU)."""
    from nerfaug.policy import checkpoint as ckpt

    try:
        return int(ckpt.read_config(out)["step"])
    except ckpt.CheckpointError:
        return None


def short_of(steps_done: dict[str, int | None], steps: int) -> str:
    """'' or a sentence naming the policies that stopped before `steps` ({name: steps made})."""
    short = {k: n for k, n in steps_done.items() if n is not None and n < steps}
    if not short:
        return ""
    return (f"Stopped by the time budget before {steps:,} steps: "
            + ", ".join(f"{k} at {n:,}" for k, n in short.items()) + ".")


def policy_done(out: Path) -> bool:
    """A finished policy: only the final save records `train_seconds` (periodic saves lack it)."""
    cfg = Path(out) / "config.json"
    return cfg.is_file() and "train_seconds" in json.loads(cfg.read_text()).get("provenance", {})


def evaluate_policy(policy: Path, task: str, obj: str, trials: int, out_json: Path, device: str = "cpu",
                    seed_offset: int = 0, threads: int = 0, gripper_snap: str = "off") -> dict:
    """Success over `trials` evaluation seeds (disjoint from recording seeds), cached as JSON. gripper_snap: off
    (the command as regressed), both or close (`PolicyConfig.binary_snap` on the lab's gripper command)."""
    if out_json.is_file():
        return json.loads(out_json.read_text())
    from nerfaug.policy.commands import EvalConfig, run_eval
    from nerfaug.sim.env import GRIPPER_ACTION

    snap = {} if gripper_snap == "off" else {"binary_action_dims": (GRIPPER_ACTION,), "binary_snap": gripper_snap}
    out_json.parent.mkdir(parents=True, exist_ok=True)
    return run_eval(EvalConfig(policy=policy, task=task, object=obj, trials=trials, device=device,
                               seed_offset=seed_offset, threads=threads, output=out_json, **snap))


def _eval_job(policy: Path, task: str, obj: str, trials: int, out_json: Path, device: str, threads: int,
              gripper_snap: str) -> dict:
    return evaluate_policy(policy, task, obj, trials, out_json, device, threads=threads, gripper_snap=gripper_snap)


def evaluate_many(jobs: list[tuple[Path, str, str, int, Path]], device: str = "cpu", workers: int = 2,
                  threads: int = 0, gripper_snap: str = "off") -> list[dict | Exception]:
    """evaluate_policy for each (policy, task, object, trials, out_json), `workers` at a time in spawned processes
    (a trial is single-threaded MuJoCo rendering plus a small policy: two processes use two cores). Returns each
    job's result, or the exception it raised, in order; finished JSON files are not rerun."""
    workers, total = n_workers(workers, len(jobs)), threads or os.cpu_count() or 1
    return run_many(_eval_job, [(*j, device, max(1, total // workers), gripper_snap) for j in jobs], workers)


def train_many(jobs: list[tuple], device: str = "cpu", workers: int = 2, threads: int = 0) -> list[Path | Exception]:
    """train_policy for each (datasets, out, steps, budget_s, image_size, color_jitter, seed), `workers` at a time
    in spawned processes, each on threads // workers threads. Small convs scale poorly over threads: on 2 cores two
    1-thread trainings make 1.3x the steps of one 2-thread training. The count is fixed per job because a policy's
    weights depend on it (1 and 2 threads give different weights, each repeatable): the pool used to hand a
    training both threads while it ran alone, so a policy's weights hung on its place in the pool (policy_s52's
    serve_on_plate Default). Finished policies are not retrained."""
    workers, total = n_workers(workers, len(jobs)), threads or os.cpu_count() or 1
    each = max(1, total // workers)
    args = [(*j[:5], device, j[5], each, j[6]) for j in jobs]
    # OpenMP's default spin, not passive waits (nerfaug.workers: alone, spinning is faster)
    return run_many(train_policy, args, workers, passive=False)


def run_many(fn, args: list[tuple], workers: int, passive: bool = True) -> list:
    """fn(*a) for each a, `workers` at a time in spawned processes (1: in this one); each job's result or the
    exception it raised, in order. `passive`: see nerfaug.workers.spawn_pool."""
    from nerfaug.workers import spawn_pool

    if workers <= 1:
        out = []
        for a in args:
            try:
                out.append(fn(*a))
            except Exception as e:  # noqa: BLE001 - the caller reports it per job
                out.append(e)
        return out
    with spawn_pool(workers, passive=passive) as pool:
        futures = [pool.submit(fn, *a) for a in args]
        return [f.exception() or f.result() for f in futures]


def grasp_config_for(task: str) -> GraspConfig:
    from nerfaug.sim.tasks import get_task

    return GraspConfig(never_grasped=get_task(task).swap_role == "static")
