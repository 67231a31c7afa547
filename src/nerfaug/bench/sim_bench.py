"""Benchmark of the MuJoCo lab: time per recorded step and per capture view, a full demo dataset's wall time,
and the scripted expert's success rate per task and object.

Reproduce: `nerfaug bench sim --out runs/bench/sim` (about 10 minutes on 2 CPU cores; `--dataset-episodes 0`
skips the dataset run). Writes `sim_bench.json` and `sim_bench.md` under --out.
"""

from __future__ import annotations

import dataclasses
import platform
import statistics
import tempfile
import time
from pathlib import Path
from typing import Annotated

import tyro

from nerfaug.bench import report


@dataclasses.dataclass
class SimBenchConfig:
    """Measure the lab: step/view timings, a dataset's wall time, expert success per task and object."""

    out: Path = Path("runs/bench/sim")
    """Directory for sim_bench.json and sim_bench.md."""
    seeds: int = 20
    """Expert episodes per task and object (seeds 0..seeds-1, the recording range)."""
    tasks: tuple[str, ...] = ()
    """Tasks to measure (default: all five)."""
    timing_episodes: int = 2
    """Rendered expert episodes used for the per-step timing (wrist camera, 128x128, shadows)."""
    capture_views: int = 100
    """Views in the timed capture (128x128)."""
    dataset_task: str = "cook_with_pot"
    """Task of the timed dataset (the longest task by default)."""
    dataset_episodes: int = 30
    """Episodes of the timed dataset (0 skips it)."""

    def __post_init__(self) -> None:
        from nerfaug.sim.tasks import get_task

        for t in (*self.tasks, self.dataset_task):
            get_task(t)
        if self.seeds < 1 or self.timing_episodes < 1 or self.capture_views < 8 or self.dataset_episodes < 0:
            raise ValueError("SimBenchConfig: need seeds >= 1, timing_episodes >= 1, capture_views >= 8, "
                             "dataset_episodes >= 0")


def _median_ms(xs: list[float]) -> float:
    return round(1000 * statistics.median(xs), 2)


def time_steps(task: str, episodes: int) -> dict:
    """Median physics and render time per control step with the wrist camera at 128x128 (shadows on)."""
    from nerfaug.geometry.camera import d455_intrinsics
    from nerfaug.sim.env import LabEnv
    from nerfaug.sim.expert import ScriptedExpert

    phys, rend, resets = [], [], []
    with LabEnv(task, cameras={"wrist": d455_intrinsics()}) as env:
        for seed in range(episodes):
            t = time.perf_counter()
            env.reset(seed)
            resets.append(time.perf_counter() - t)
            ex = ScriptedExpert(env)
            while env.t < env.task.max_steps:
                a = ex.act()
                if ex.done:
                    break
                t0 = time.perf_counter()
                env.apply_action(a)
                t1 = time.perf_counter()
                env.observe()
                rend.append(time.perf_counter() - t1)
                phys.append(t1 - t0)
    return {"task": task, "steps": len(phys), "physics_ms_per_step": _median_ms(phys),
            "render_ms_per_step": _median_ms(rend), "total_ms_per_step": _median_ms([a + b for a, b in zip(phys, rend)]),
            "reset_ms": _median_ms(resets)}


def time_capture(views: int) -> dict:
    from nerfaug.sim.capture import CaptureConfig, capture

    walls = {}
    with tempfile.TemporaryDirectory() as d:
        for n in (8, views):  # the difference removes the fixed cost (scene compile, GL contexts)
            t = time.perf_counter()
            capture(CaptureConfig(out=Path(d) / f"cap{n}", object="orange_juice", views=n))
            walls[n] = time.perf_counter() - t
    return {"views": views, "wall_s": round(walls[views], 2),
            "ms_per_view": round(1000 * (walls[views] - walls[8]) / (views - 8), 1),
            "note": "marginal cost per view: render, segmentation, ground-truth object-only render, PNG writes"}


def time_dataset(task: str, episodes: int) -> dict:
    from nerfaug.sim.record import RecordConfig, record

    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        s = record(RecordConfig(out=Path(d) / "demos", task=task, episodes=episodes))
        wall = time.perf_counter() - t
    return {"task": task, "episodes": episodes, "steps": s["steps"], "wall_s": round(wall, 1),
            "s_per_step": round(wall / s["steps"], 4), "failed_seeds": s["failed_seeds"],
            "within_10_min": wall < 600}


def expert_success(tasks, seeds: int) -> list[dict]:
    from rich.progress import track

    from nerfaug.sim.env import LabEnv
    from nerfaug.sim.expert import run_expert
    from nerfaug.sim.tasks import task_objects

    rows = []
    jobs = [(t, o) for t in tasks for o in task_objects(t)]
    for task, obj in track(jobs, description="expert success"):
        env = LabEnv(task, obj, cameras={}, render=False)
        t0, ok = time.perf_counter(), []
        for s in range(seeds):
            ok.append(run_expert(env, s))
        rows.append({"task": task, "object": obj, "original": obj == task_objects(task)[0], "successes": int(sum(ok)),
                     "trials": seeds, "rate": sum(ok) / seeds,
                     "failed_seeds": [s for s, k in enumerate(ok) if not k],
                     "s_per_episode_physics_only": round((time.perf_counter() - t0) / seeds, 3)})
    return rows


def _markdown(res: dict) -> str:
    lines = ["# nerfaug sim benchmark", "", f"Machine: {res['machine']}. Reproduce: `{res['command']}`.", "",
             "## Time per step (wrist camera 128x128, shadows, MSAA 2)", "",
             "| task | steps | physics ms | render ms | total ms | reset ms |", "|---|---|---|---|---|---|"]
    for s in res["steps"]:
        lines.append(f"| {s['task']} | {s['steps']} | {s['physics_ms_per_step']} | {s['render_ms_per_step']} | "
                     f"{s['total_ms_per_step']} | {s['reset_ms']} |")
    c = res["capture"]
    lines += ["", f"Capture: {c['views']} views at 128x128 in {c['wall_s']} s = **{c['ms_per_view']} ms/view** "
                  f"({c['note']}).", ""]
    if res.get("dataset"):
        d = res["dataset"]
        lines += [f"Dataset: {d['episodes']} demos of `{d['task']}` ({d['steps']} steps) in **{d['wall_s']} s** "
                  f"({d['s_per_step']} s/step; within 10 min: {d['within_10_min']}).", ""]
    lines += ["## Scripted expert success (seeds 0..N-1)", "", "| task | object | success | failed seeds |",
              "|---|---|---|---|"]
    for r in res["expert"]:
        name = f"{r['object']} (original)" if r["original"] else r["object"]
        lines.append(f"| {r['task']} | {name} | {r['successes']}/{r['trials']} | {r['failed_seeds'] or ''} |")
    return "\n".join(lines) + "\n"


def run(cfg: Annotated[SimBenchConfig, tyro.conf.OmitArgPrefixes]) -> dict:
    """Run the benchmark, print a table, save JSON + markdown; returns the results."""
    from rich.console import Console
    from rich.table import Table

    from nerfaug.sim.tasks import TASKS

    tasks = list(cfg.tasks) or list(TASKS)
    res = {"machine": f"{platform.processor() or platform.machine()}, {__import__('os').cpu_count()} CPUs",
           "command": f"nerfaug bench sim --seeds {cfg.seeds} --dataset-task {cfg.dataset_task} "
                      f"--dataset-episodes {cfg.dataset_episodes}"}
    res["steps"] = [time_steps(t, cfg.timing_episodes) for t in tasks]
    res["capture"] = time_capture(cfg.capture_views)
    res["dataset"] = time_dataset(cfg.dataset_task, cfg.dataset_episodes) if cfg.dataset_episodes else None
    res["expert"] = expert_success(tasks, cfg.seeds)
    tab = Table(title="scripted expert success")
    for col in ("task", "object", "success", "s/episode (physics)"):
        tab.add_column(col)
    for r in res["expert"]:
        tab.add_row(r["task"], r["object"] + (" *" if r["original"] else ""), f"{r['successes']}/{r['trials']}",
                    str(r["s_per_episode_physics_only"]))
    steps = Table(title="ms per recorded step (128x128 wrist)")
    for col in ("task", "physics", "render", "total"):
        steps.add_column(col)
    for s in res["steps"]:
        steps.add_row(s["task"], str(s["physics_ms_per_step"]), str(s["render_ms_per_step"]), str(s["total_ms_per_step"]))
    con = Console()
    con.print(steps, tab)
    con.print(f"capture: {res['capture']['ms_per_view']} ms/view")
    if res["dataset"]:
        con.print(f"dataset: {res['dataset']['episodes']} x {cfg.dataset_task} in {res['dataset']['wall_s']} s")
    cfg.out.mkdir(parents=True, exist_ok=True)
    report.save_json(cfg.out / "sim_bench.json", res)
    report.write_atomic(cfg.out / "sim_bench.md", _markdown(res))
    return res
