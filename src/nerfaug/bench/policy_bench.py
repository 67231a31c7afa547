"""`nerfaug bench policy`: do policies trained on augmented demos handle novel objects? (the paper's Table 1)

Per task, one behaviour-cloning policy per row, each evaluated in the lab on the original object and on novel ones:

  default  the original demos only
  nerfaug  the original demos + the same demos with the novel object's NeRF drawn in (mixed; --no-mix: augmented only)
  paste2d  the original demos + the same demos with the 2D baseline's paste (augment.baseline2d), mixed likewise
  colour   the original demos, trained with colour jitter (PolicyConfig.color_jitter)
  oracle   the original demos + demos recorded with the novel object itself, mixed likewise

default and colour are one policy per task; nerfaug, paste2d and oracle one per novel object, evaluated on their
own novel object and on the original (the original column pools their trials). Every policy of a task runs the same
evaluation seeds (1_000_000 + i: disjoint from the recording seeds, which stay below 1_000_000), so rows are paired.
Cells: successes / trials = rate [95% Wilson interval]. The issue asks for >= 20 trials per cell (the default).
With --policy-seeds K every row trains K policies (training seeds 0..K-1) and each cell pools their K x trials: on
one task the training seed alone moved a Default policy from 4/20 to 17/20 (docs/benchmarks/policy_cook_bench.md),
a spread one policy's Wilson interval does not cover.

The data stages run task by task; then one pool of processes trains every task's policies and another evaluates
them, the longest first, so that the cores stay busy to the end. Every stage (demos, captures, NeRFs, erase, augment,
paste, oracle demos, policies, evaluations) is cached under --out and a rerun resumes; OUT/settings.json refuses a
rerun whose settings would mix products made differently.
Reproduce: `nerfaug bench policy --out runs/bench/policy` (all five tasks) or `nerfaug bench policy --quick`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import shutil
import time
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import tyro

from nerfaug.bench import lab, report
from nerfaug.bench.policy_report import (METHODS, PER_NOVEL, fidelity_tables, label, pooled, print_summary,
                                           write_report)
from nerfaug.workers import n_workers

ALL_TASKS = ("remove_object", "place_in_chest", "serve_on_plate", "cook_with_pot", "lift_up_high")
# The fields whose change alters a cached product (see _check_settings); trials, rows, tasks, objects may change.
PRODUCT_FIELDS = ("episodes", "cameras", "task_cameras", "views", "nerf_seconds", "nerf_steps", "policy_steps",
                  "task_policy_steps", "policy_budget_s", "image_size", "color_jitter", "mix", "fast_erase", "seed", "redraw_fingers",
                  "square_to_pads", "erase_gripper_mjcf", "refine_one_view")
# What a settings.json written before a field existed made: no per-task overrides, the demo's fingers, no turn,
# the gripper estimated from the demos in erase.
LEGACY = {"task_cameras": [], "task_policy_steps": [], "redraw_fingers": False, "square_to_pads": False,
          "erase_gripper_mjcf": False}


@dataclasses.dataclass
class PolicyBenchConfig:
    """Success of Default / NeRF-Aug / 2D paste / colour jitter / Oracle policies on novel objects (Table 1)."""

    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("runs/bench/policy")
    """Work and report folder (every stage cached here; a rerun resumes). --quick alone uses runs/bench/policy_quick."""
    tasks: tuple[str, ...] = ALL_TASKS
    """Lab tasks to run (see `nerfaug sim list`)."""
    objects: tuple[str, ...] = ()
    """Novel objects: NAME (every task) or TASK:NAME (that task only); empty = each task's own novel objects."""
    rows: tuple[str, ...] = METHODS
    """Methods (table rows) to train and evaluate, a subset of: default nerfaug paste2d colour oracle."""
    episodes: int = 20
    """Expert demos of the original object per task (and of each novel object, for Oracle)."""
    cameras: tuple[str, ...] = ("wrist",)
    """Cameras the demos are recorded with, and so what erase, augment and every policy see (wrist, static)."""
    task_cameras: tuple[str, ...] = ()
    """TASK:CAM+CAM overrides of --cameras, e.g. serve_on_plate:wrist+static."""
    trials: int = 20
    """Evaluation trials per policy and object (>= 1; the issue asks for >= 20 per cell)."""
    views: int = 100
    """Capture views per object NeRF."""
    nerf_seconds: float = 45.0
    """Training budget of each object NeRF (0: bounded by --nerf-steps only, exactly repeatable)."""
    nerf_steps: int = 2000
    """Step cap of each object NeRF."""
    policy_steps: int = 1500
    """Optimizer steps per policy."""
    task_policy_steps: tuple[str, ...] = ("cook_with_pot:9000", "place_in_chest:3000", "serve_on_plate:10000",
                                          "lift_up_high:3000")
    """TASK:STEPS overrides of --policy-steps (--policy-budget-s scales with them). With the obs skip, Default policies
    (two training seeds, 20 trials each): cook_with_pot 2/40 at 3000 steps, 37/40 at 6000 (its demos have ~2.7x
    lift_up_high's frames), on policy_s45's demos 32/40 at 6000 and 39/40 at 12000, where its NeRF-Aug policies on the
    butter go from 22/40 to 25/40 (policy_s47_bench.md); on policy_s51's data, two seeds, 9000 gave Default 38/40 on the
    soup can and NeRF-Aug 32/40 on the butter where 12000 gave NeRF-Aug 30/40 (a quarter of the task's policy time
    saved; policy_s50_bench.md); serve_on_plate's NeRF-Aug at 7500: 16/20 against 20/20 at 10000, so that stays;
    place_in_chest 29/40 at 1500, 35/40 at 3000. serve_on_plate's policy learns where the small pear lies only after
    ~5000 steps (2500: not yet; policy_cook_bench.md), and at 5000 it still closes short of a pear lying at x > 0 (28/40
    on policy_s45's demos); at 10000, 40/40 (policy_s46_bench.md). lift_up_high's NeRF-Aug policies on the blue ketchup:
    28/40 at 1500, 37/40 at 3000 (the same data)."""
    policy_seeds: int = 1
    """Policies per row, trained with seeds 0..K-1; each cell pools their trials (K x --trials). Raising it
    later reuses the policies and evaluations already made (K times the policy time)."""
    policy_budget_s: float = 300.0
    """Wall-clock cap per policy's training, per --policy-steps (0 = none): a safety net, not a schedule (trained
    two at once, a policy's steps take ~1.5x as long as alone)."""
    image_size: int = 64
    """Policy input side in pixels (frames are recorded at 128x128 and downscaled)."""
    color_jitter: float = 0.3
    """Colour-jitter strength of the colour-randomisation row (PolicyConfig.color_jitter, in (0, 1])."""
    mix: bool = True
    """Train NeRF-Aug, 2D paste and Oracle on the original demos plus their own (True) or on their own only."""
    per_novel_original: bool = True
    """Also evaluate each NeRF-Aug / 2D paste / Oracle policy on the original object (their pooled original cell);
    off saves about a third of all evaluation trials."""
    fast_erase: bool = False
    """Erase with a short background fit (150 steps on every 4th frame) instead of the erase stage's defaults."""
    redraw_fingers: bool = True
    """NeRF-Aug's augment draws the fingers closed on the novel object (`augment --gripper-mjcf` with the lab's
    gripper); off: the demo's fingers, at the original object's width. With --square-to-pads, cook_with_pot's butter
    20/20 and 20/20 (two training seeds) against 10/20 turned alone and 1/20 with neither; lift_up_high's ketchup 39/40
    against 34/40 (docs/benchmarks/policy_fingers_square_bench.md; the seventh stop's policies had lost by it)."""
    square_to_pads: bool = True
    """NeRF-Aug's augment turns the held novel object flush to the pads (`augment --square-to-pads`), as the pads
    turn a real box; off: it keeps the original's yaw in the fingers (a round original's: arbitrary)."""
    erase_gripper_mjcf: bool = True
    """Erase with the lab gripper's MJCF (`erase --gripper-mjcf`, the file --redraw-fingers gives augment): the
    whole gripper rendered at every frame's pose and opening is the occluder, where without it the fingers are
    estimated from the demos (their still pixels per opening), which also took the table in the gripper's shadow
    (serve_on_plate's finger mask: over half the wrist view, holes in the novel plate). Gripper IoU against the lab's
    0.88-1.00 with it, 0.24-0.77 without (lift_up_high, serve_on_plate; docs/benchmarks/erase_bench.md)."""
    refine_one_view: bool = True
    """Erase refines a held object's pose also over a hold the wrist camera sees from one pose (`erase
    --refine-one-view`); off: the pose chain's pose there. NeRF-Aug 18, 20, 11, 16, 17 of 20 off against 16, 20, 20,
    19, 20 on (docs/benchmarks/policy_one_view_bench.md), within the 9-20 of 20 that trainings of one policy on the
    same place_in_chest data span (policy_s36_bench.md)."""
    gripper_snap: Literal["off", "both", "close"] = "off"
    """Evaluate with the lab's gripper command snapped (`policy eval --binary-action-dims 6 --binary-snap MODE`):
    off = as regressed; both = 0 or 1 at 0.5; close = only a closing command up to 1. The evaluation files carry
    it (`__n20_snap-close.json`), so the policies are reused and only the evaluations run. On policy_s47's 70 cells
    close gave 1,101 of 1,400 trials against 1,086 regressed (docs/benchmarks/policy_close_snap.md)."""
    augment_bench_json: Path | None = None
    """Optional OUT/augment_bench.json of `nerfaug bench augment`: its fidelity and time tables join the report."""
    strip_frames: int = 6
    """Frames per row of the frame strips."""
    device: str = "cpu"
    """Torch device (cpu or cuda)."""
    threads: int = 0
    """Torch CPU threads for training and evaluation (0: all cores; split between --eval-workers)."""
    train_workers: int = 2
    """Policies trained at once (all tasks' in one pool) in this many processes, the threads split between them
    (0: one per CPU core). On 2 cores two 1-thread trainings make 1.3x the steps of one 2-thread training; each
    policy's own seconds, and so the share of --policy-budget-s it uses, grow (1.0-2.2x in the five-task run,
    docs/benchmarks/policy_bench.md)."""
    eval_workers: int = 2
    """Evaluations run in this many processes at once, all tasks' in one pool (0: one per CPU core)."""
    seed: int = 0
    """First recording seed (original and Oracle demos share it: the same initial scenes)."""
    quick: bool = False
    """Smoke settings: 2 demos, 2 trials, 40 views, 12 s NeRFs, 60-step policies, fast erase, the first task
    (unless --tasks) and its first novel object (unless --objects)."""

    def __post_init__(self) -> None:
        from nerfaug.policy.config import PolicyConfig
        from nerfaug.sim.objects import check_object_name
        from nerfaug.sim.tasks import get_task

        self.tasks, self.objects, self.rows = tuple(self.tasks), tuple(self.objects), tuple(self.rows)
        self.cameras = tuple(self.cameras)
        if not _valid_cameras(self.cameras):
            raise ValueError(f"bench policy: --cameras must be distinct names from wrist static, got {self.cameras}")
        if not self.tasks:
            raise ValueError("bench policy: give at least one --tasks")
        for t in self.tasks:
            get_task(t)  # raises naming the valid tasks
        for o in self.objects:
            if ":" in o:
                get_task(o.split(":", 1)[0])
            check_object_name(o.split(":", 1)[-1])
        bad = [r for r in self.rows if r not in METHODS]
        if bad or not self.rows or len(set(self.rows)) != len(self.rows):
            raise ValueError(f"bench policy: --rows must be distinct names from {' '.join(METHODS)}, got {self.rows}")
        checks = [("episodes", self.episodes >= 1, ">= 1"), ("trials", self.trials >= 1, ">= 1 (the issue asks >= 20)"),
                  ("views", self.views >= 8, ">= 8"), ("nerf_seconds", self.nerf_seconds >= 0, ">= 0"),
                  ("nerf_steps", self.nerf_steps >= 1, ">= 1"), ("policy_steps", self.policy_steps >= 1, ">= 1"),
                  ("policy_seeds", self.policy_seeds >= 1, ">= 1"),
                  ("policy_budget_s", self.policy_budget_s >= 0, ">= 0 (0 = none)"),
                  ("color_jitter", 0 < self.color_jitter <= 1, "in (0, 1]"), ("threads", self.threads >= 0, ">= 0"),
                  ("train_workers", self.train_workers >= 0, ">= 0 (0 = one per core)"),
                  ("eval_workers", self.eval_workers >= 0, ">= 0 (0 = one per core)"),
                  ("strip_frames", self.strip_frames >= 1, ">= 1"),
                  ("gripper_snap", self.gripper_snap in ("off", "both", "close"), "off, both or close")]
        for name, ok, want in checks:
            if not ok:
                raise ValueError(f"bench policy: --{name.replace('_', '-')} is {getattr(self, name)!r}, need {want}")
        PolicyConfig(image_size=self.image_size, color_jitter=self.color_jitter)  # its own size checks, early
        if self.augment_bench_json is not None and not Path(self.augment_bench_json).is_file():
            raise ValueError(f"bench policy: --augment-bench-json {self.augment_bench_json} does not exist; run "
                             "`nerfaug bench augment` first or leave the option out")
        self._cameras = _per_task(self.task_cameras, "--task-cameras", _camera_list)
        self._steps = _per_task(self.task_policy_steps, "--task-policy-steps", _positive_int)
        if self.quick:
            self._apply_quick()
        for t in self.tasks:
            self.novel_for(t)  # an object filter that names a task's original fails here, not hours later

    def _apply_quick(self) -> None:
        self.out = Path("runs/bench/policy_quick") if self.out == Path("runs/bench/policy") else self.out
        self.tasks = self.tasks[:1] if self.tasks == ALL_TASKS else self.tasks
        self.episodes, self.trials, self.views = min(self.episodes, 2), min(self.trials, 2), min(self.views, 40)
        self.nerf_seconds, self.policy_steps, self.policy_budget_s = 12.0, min(self.policy_steps, 60), 30.0
        self.fast_erase, self._steps = True, {}

    def cameras_for(self, task: str) -> tuple[str, ...]:
        return self._cameras.get(task, self.cameras)

    def steps_for(self, task: str) -> tuple[int, float]:
        """(optimizer steps, wall-clock cap in s) of `task`'s policies: the cap grows with an override's steps."""
        steps = self._steps.get(task, self.policy_steps)
        return steps, self.policy_budget_s * steps / self.policy_steps

    def novel_for(self, task: str) -> list[str]:
        return lab.novel_objects(task, self.objects, self.quick, "bench policy")


def _valid_cameras(cams: tuple[str, ...]) -> bool:
    return bool(cams) and len(set(cams)) == len(cams) and not set(cams) - {"wrist", "static"}


def _camera_list(value: str) -> tuple[str, ...]:
    cams = tuple(value.split("+"))
    if not _valid_cameras(cams):
        raise ValueError(f"need distinct names from wrist static joined by +, got {value!r}")
    return cams


def _positive_int(value: str) -> int:
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"need a whole number >= 1, got {value!r}")
    return int(value)


def _per_task(entries: tuple[str, ...], flag: str, parse) -> dict:
    """{task: parse(VALUE)} of TASK:VALUE entries; the error names the flag, the entry and what was expected."""
    from nerfaug.sim.tasks import get_task

    out = {}
    for e in entries:
        task, sep, value = e.partition(":")
        try:
            if not sep:
                raise ValueError("need TASK:VALUE")
            get_task(task)
            out[task] = parse(value)
        except (ValueError, KeyError) as err:
            raise ValueError(f"bench policy: {flag} {e!r}: {err}") from None
    return out


# ---------------------------------------------------------------------------------------------- stages
def _drop_stale(d: Path, product: str, method: str, novel: str, model: Path) -> None:
    """A dataset under d/product/novel made from another erase cache or model goes, with the `method` policy
    trained on it and that policy's evaluations: they would be resumed as done."""
    if lab.drop_if_stale(d / product / novel, d / "erase", model):
        for p in [d / "policies" / f"{method}_{novel}", *(d / "policies").glob(f"{method}_{novel}_seed*")]:
            shutil.rmtree(p, ignore_errors=True)  # every training seed's policy (--policy-seeds)
        for pattern in ("__*.json", "_seed*__*.json"):
            for js in (d / "evals").glob(f"{method}_{novel}{pattern}"):
                js.unlink()


def _try(errors: dict, key: str, fn):
    """One novel object's failing stage (e.g. the expert cannot grasp it) must not hide the other rows."""
    try:
        return fn()
    except Exception as e:  # noqa: BLE001 - reported in the table notes and the JSON
        errors[key] = f"{type(e).__name__}: {e}"
        return None


def _novel_data(cfg, clock, task, d: Path, novel: str, models: dict, errors: dict) -> dict:
    """The per-novel datasets the chosen rows need: augmented, pasted, Oracle demos (None where a stage failed)."""
    from nerfaug.augment.baseline2d import write_baseline_dataset

    static, n, out = task.swap_role == "static", cfg.episodes, {}
    if "nerfaug" in cfg.rows:
        aug = d / "augmented" / novel
        _drop_stale(d, "augmented", "nerfaug", novel, models[novel][1])
        done = lab.augmented_complete(aug, n)  # complete: kept as made (augment's resume would refuse newer defaults)
        with clock.stage(f"{task.name}: augment {novel}", done):
            out["nerfaug"] = aug if done else _try(errors, f"nerfaug/{novel}", lambda: lab.augment(
                d / "demos", [models[novel][1]], d / "erase", d / "augmented", static, cfg.device,
                redraw_fingers=cfg.redraw_fingers, square_to_pads=cfg.square_to_pads)[0])
    if "paste2d" in cfg.rows:
        paste = d / "paste2d" / novel
        _drop_stale(d, "paste2d", "paste2d", novel, models[novel][1])
        done = lab.n_episodes(paste) >= n  # complete: kept as made (its meta names the paths of the run that made it)
        with clock.stage(f"{task.name}: paste2d {novel}", done):
            out["paste2d"] = paste if done else _try(errors, f"paste2d/{novel}", lambda: Path(write_baseline_dataset(
                d / "demos", d / "erase", *models[novel], paste, cfg.device)["out"]))
    if "oracle" in cfg.rows:
        demos = d / "oracle_demos" / novel
        with clock.stage(f"{task.name}: record oracle {novel}", lab.n_episodes(demos) >= n):
            out["oracle"] = _try(errors, f"oracle/{novel}",
                                 lambda: lab.record_demos(task.name, novel, n, cfg.seed, demos,
                                                          cfg.cameras_for(task.name)))
    return out


def _seeded(key: str, seed: int) -> str:
    """File stem of a policy: seed 0 keeps the plain name (runs from before --policy-seeds resume as they are)."""
    return key.replace("/", "_") + (f"_seed{seed}" if seed else "")


def _policy_jobs(cfg, p: dict) -> list[tuple]:
    """(task, key, seed, path, train_many job) of every row's policies of one prepared task; key = method, or
    method/novel for the per-novel rows."""
    name, d = p["task"].name, p["dir"]
    shared = [m for m in ("default", "colour") if m in cfg.rows]
    jobs = {m: ([d / "demos"], cfg.color_jitter if m == "colour" else 0.0) for m in shared}
    for novel, per in p["data"].items():
        for m, ds in per.items():
            if ds is not None:
                jobs[f"{m}/{novel}"] = (([d / "demos"] if cfg.mix else []) + [Path(ds)], 0.0)
    (steps, budget_s), todo = cfg.steps_for(name), []
    for seed in range(cfg.policy_seeds):
        for key, (datasets, jitter) in jobs.items():
            path = d / "policies" / _seeded(key, seed)
            todo.append((name, key, seed, path, (datasets, path, steps, budget_s, cfg.image_size, jitter, seed)))
    return todo


def _label(key: str, seed: int) -> str:
    return key + (f" seed{seed}" if seed else "")


def _group(prepared: list[dict], what: str) -> str:
    """The stage name of one pool over the prepared tasks' jobs (one task: `TASK: what`)."""
    return f"{'+'.join(p['task'].name for p in prepared)}: {what}"


def _train_all(cfg, clock, prepared: list[dict]) -> None:
    """Every task's policies in one pool (p["policies"] = {key: [(seed, path)]}), longest first: per task, the
    last of its five trainings used to run alone on two threads (1.3x, not 2x) while the next task waited."""
    todo = [j for p in prepared for j in _policy_jobs(cfg, p)]
    order = pool_order([j[2] for j in todo], [job[2] for *_, job in todo])
    state = [lab.policy_state(j[3]) for j in todo]  # (finished, seconds trained) before this run
    group, workers = _group(prepared, "train policies"), n_workers(cfg.train_workers, len(todo))
    # A resumed pool also counts its policies' earlier seconds, shared by the processes that trained them; not
    # those of policies timed within another pool (of the tasks of an earlier run, which counts them).
    mine = [s for (name, key, seed, *_), (_, s) in zip(todo, state)
            if clock.rows.get(f"{name}: train {_label(key, seed)}", {}).get("within", group) == group]
    with clock.stage(group, all(done for done, _ in state), sum(mine) / workers):
        done_in_order = lab.train_many([todo[i][4] for i in order], cfg.device, workers, cfg.threads)
    results = dict(zip(order, done_in_order))
    by_task = {p["task"].name: p for p in prepared}
    for p in prepared:
        p["policies"] = {}
    for i, (name, key, seed, path, _) in enumerate(todo):
        p, r = by_task[name], results[i]
        if isinstance(r, Exception):
            p["errors"][_label(key, seed)] = f"{type(r).__name__}: {r}"
            continue
        clock.record_within(f"{name}: train {_label(key, seed)}", lab.policy_state(path)[1], state[i][0], group)
        p["policies"].setdefault(key, []).append((seed, r))


def pool_order(seeds: list[int], costs: list[float]) -> list[int]:
    """Job indices training seed by seed (a run cut short leaves every row as many seeds), within a seed the
    costliest first, ties in the given order: workers that each take the next job as they free up then end within
    about the cheapest job of each other (longest-processing-time scheduling)."""
    return sorted(range(len(costs)), key=lambda i: (seeds[i], -costs[i]))


def _summary(rs: list[dict], seeds: list[int]) -> dict:
    """One cell from the evaluations of a row's policies (one per training seed) on one object, pooled."""
    return {**pooled(rs), "seeds": [min(min(r["seeds"]) for r in rs), max(max(r["seeds"]) for r in rs)],
            "seconds": sum(r.get("seconds") or 0.0 for r in rs), "training_seeds": seeds,
            "per_training_seed": [int(r["successes"]) for r in rs]}


def _eval_jobs(cfg, p: dict) -> list[tuple]:
    """(key, object, policy path, eval JSON, seed) of one task; the JSON's name carries the trial count, so a new
    --trials re-runs."""
    task, d, jobs = p["task"], p["dir"], []
    for key, seeded in p["policies"].items():
        own = [task.original] * cfg.per_novel_original + [key.split("/", 1)[-1]]
        for obj in ([task.original, *p["novel"]] if "/" not in key else own):
            for seed, path in seeded:
                name = f"{_seeded(key, seed)}__{obj}__n{cfg.trials}{_snap_suffix(cfg.gripper_snap)}.json"
                jobs.append((key, obj, path, d / "evals" / name, seed))
    return jobs


def _snap_suffix(gripper_snap: str) -> str:
    return "" if gripper_snap == "off" else f"_snap-{gripper_snap}"


def _evaluate_all(cfg, clock, prepared: list[dict]) -> None:
    """p["evals"] = {policy key: {object: summary}} of every task, the missing evaluations in one pool of
    --eval-workers processes (a trial is single-threaded MuJoCo rendering and a small policy), the longest task's
    first (failing trials run to the task's step limit)."""
    jobs = [(p, j) for p in prepared for j in _eval_jobs(cfg, p)]
    todo = [pj for pj in jobs if not pj[1][3].is_file()]
    todo = [todo[i] for i in pool_order([j[4] for _, j in todo], [p["task"].max_steps for p, _ in todo])]
    group = _group(prepared, "evaluations")
    with clock.stage(group, not todo):
        runs = [(path, p["task"].name, obj, cfg.trials, js) for p, (_, obj, path, js, _) in todo]
        for (p, (key, obj, *_)), r in zip(todo, lab.evaluate_many(runs, cfg.device, cfg.eval_workers, cfg.threads,
                                                                     cfg.gripper_snap)):
            if isinstance(r, Exception):
                p["errors"][f"eval {key} on {obj}"] = f"{type(r).__name__}: {r}"
    ran, by_task, done = {js for _, (*_, js, _) in todo}, {p["task"].name: p for p in prepared}, {}
    for p, (key, obj, _, js, seed) in jobs:
        if js.is_file():
            r, name = json.loads(js.read_text()), p["task"].name
            row = f"{name}: evaluate {_seeded(key, seed)} on {obj}"
            if js in ran or row in clock.rows:  # one made before pools (a per-task evaluations stage) gets none
                clock.record_within(row, float(r.get("seconds") or 0.0), js not in ran, group)
            done.setdefault((name, key, obj), []).append((seed, r))
    for p in prepared:
        p["evals"] = {}
    for (name, key, obj), rs in done.items():
        by_task[name]["evals"].setdefault(key, {})[obj] = _summary([r for _, r in rs], [s for s, _ in rs])


def _prepare_task(cfg, clock, task_name: str) -> dict:
    """The data stages of one task: demos, object NeRFs, erase, and the per-novel datasets the rows need."""
    from nerfaug.sim.tasks import get_task

    task, d, novel, errors = get_task(task_name), cfg.out / task_name, cfg.novel_for(task_name), {}
    with clock.stage(f"{task_name}: record demos", lab.n_episodes(d / "demos") >= cfg.episodes):
        lab.record_demos(task_name, task.original, cfg.episodes, cfg.seed, d / "demos", cfg.cameras_for(task_name))
    models = {}
    if {"nerfaug", "paste2d"} & set(cfg.rows):  # only these need the NeRFs and the erase cache
        models = {o: lab.object_model(cfg.out, clock, o, cfg.views, cfg.nerf_seconds, cfg.nerf_steps, cfg.device,
                                      lab.capture_depth(task_name)) for o in [task.original, *novel]}
        with clock.stage(f"{task_name}: erase", False) as stage:  # resumes at once when its key is unchanged
            stage["done"] = lab.erase(d / "demos", models[task.original][1], d / "erase", task.swap_role == "static",
                                      cfg.fast_erase, cfg.device, cfg.erase_gripper_mjcf, cfg.refine_one_view)
    data = {o: _novel_data(cfg, clock, task, d, o, models, errors) for o in novel}
    return {"task": task, "dir": d, "novel": novel, "data": data, "errors": errors}


def _task_result(cfg, p: dict) -> dict:
    task, d, novel, errors = p["task"], p["dir"], p["novel"], p["errors"]
    pictures = {o: _try(errors, f"strip {o}", lambda: _strip(cfg, d, o, p["data"][o])) for o in novel}
    return {"task": task.name, "original": task.original, "novel": novel, "static": task.swap_role == "static",
            "episodes": lab.n_episodes(d / "demos"), "cameras": list(cfg.cameras_for(task.name)),
            "nerf_steps": {o: lab.nerf_steps(cfg.out / "objects" / "models" / o) for o in [task.original, *novel]},
            "policy_steps": cfg.steps_for(task.name)[0],
            "policy_steps_done": {_label(k, seed): lab.policy_steps_done(path)
                                  for k, v in p["policies"].items() for seed, path in v},
            "policies": {k: [str(path) for _, path in v] for k, v in p["policies"].items()},
            "evals": p["evals"], "errors": errors, "pictures": {o: pic for o, pic in pictures.items() if pic}}


def _strip(cfg, d: Path, novel: str, data: dict) -> dict:
    """PNG rows: original demo | NeRF-Aug | 2D paste | Oracle demo (same seed; those that exist), frames at the
    same fractions of each episode's time. Returns {png: path relative to OUT, rows: row names}."""
    from nerfaug.data.episodes import DatasetReader

    names = ["original"] + [m for m in PER_NOVEL if data.get(m) and lab.n_episodes(data[m])]
    readers = [DatasetReader(d / "demos")] + [DatasetReader(data[m]) for m in names[1:]]
    cam = readers[0].meta.cameras[0].name
    i = readers[1].indices[0] if len(readers) > 1 else readers[0].indices[0]  # augment may have left some out
    rows = []
    for r in readers:
        frames = r.load(i if i in r.indices else r.indices[0]).frames[cam]
        rows.append([frames[t] for t in np.linspace(0, len(frames) - 1, cfg.strip_frames).round().astype(int)])
    png = report.save_png(cfg.out / "pictures" / f"{d.name}_{novel}_strip.png", report.frame_strip(rows, scale=2))
    return {"png": str(png.relative_to(cfg.out)), "rows": names}


# ---------------------------------------------------------------------------------------------- the run
def _check_settings(cfg) -> None:
    lab.check_settings(cfg.out, {k: getattr(cfg, k) for k in PRODUCT_FIELDS},
                       {f.name: f.default for f in dataclasses.fields(cfg)}, LEGACY, "bench policy")


def run(cfg: Annotated[PolicyBenchConfig, tyro.conf.OmitArgPrefixes]) -> dict:
    """Train and evaluate every row on every task; print tables, write policy_bench.json/.md and report.html."""
    import torch

    torch.set_num_threads(cfg.threads or max(1, os.cpu_count() or 1))
    cfg.out.mkdir(parents=True, exist_ok=True)
    _check_settings(cfg)
    t0, clock = time.perf_counter(), lab.StageClock(cfg.out / "timings.json")
    prepared, failed = [], {}
    for t in cfg.tasks:  # every task's data first, so that one pool trains all their policies, another evaluates
        try:
            prepared.append(_prepare_task(cfg, clock, t))
        except Exception as e:  # one task's failure must not hide the others' figures: report it, go on
            import traceback

            failed[t] = {"task": t, "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
    if prepared:
        _train_all(cfg, clock, prepared)
        _evaluate_all(cfg, clock, prepared)
    done = {p["task"].name: _task_result(cfg, p) for p in prepared}
    tasks = [done.get(t) or failed[t] for t in cfg.tasks]
    res = {"config": {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(cfg).items()},
           "labels": {m: label(m, cfg) for m in METHODS}, "command": _command(cfg),
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
                      f"torch {torch.__version__}, threads {torch.get_num_threads()}, device {cfg.device}",
           "timings": clock.rows, "tasks": tasks, "wall_s_this_run": round(time.perf_counter() - t0, 1),
           "fidelity": fidelity_tables(cfg.augment_bench_json), "created": time.strftime("%Y-%m-%d %H:%M:%S")}
    write_report(res, cfg.out)
    print_summary(res)
    return res


def _command(cfg) -> str:
    parts = ["nerfaug bench policy"]
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if f.name == "quick" or v == f.default or (cfg.quick and f.name in PRODUCT_FIELDS + ("trials", "out")):
            continue  # --quick sets those itself
        flag = "--" + f.name.replace("_", "-")
        parts.append(flag if v is True else f"--no-{flag[2:]}" if v is False else
                     f"{flag} {' '.join(map(str, v))}" if isinstance(v, tuple) else f"{flag} {v}")
    return " ".join(parts + ["--quick"] * cfg.quick)
