"""`nerfaug demo`: one task end to end on the built-in lab, then a report (HTML + markdown + JSON).

record demos -> capture + learn the original and the novel object -> erase the original -> augment with the
novel object -> train Default (original demos) and NeRF-Aug (original + augmented demos) policies -> evaluate
both on the original and the novel object -> report. Every stage is cached under --out, so a rerun resumes.
"""

from __future__ import annotations

import dataclasses
import html
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from nerfaug.bench import lab, report
from nerfaug.workers import n_workers

# The fields whose change alters a cached product (OUT/settings.json); trials, workers and device may change.
PRODUCT_FIELDS = ("task", "novel", "quick", "episodes", "nerf_seconds", "nerf_steps", "policy_steps",
                  "policy_budget_s", "image_size", "erase_gripper_mjcf", "redraw_fingers", "square_to_pads",
                  "refine_one_view")
# What a run folder from before settings.json made: the fingers estimated in erase, neither redrawn nor turned.
LEGACY = {"erase_gripper_mjcf": False, "redraw_fingers": False, "square_to_pads": False}


@dataclasses.dataclass
class DemoConfig:
    """Run NeRF-Aug on one lab task end to end and write OUT/report.html."""

    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("runs/demo")
    """Work and report folder (stages cached here; a rerun resumes)."""
    task: str = "lift_up_high"
    """Lab task (see `nerfaug sim list`)."""
    novel: str = ""
    """Novel object (default: the task's first novel object)."""
    quick: bool = False
    """A few-minute smoke run: 3 demos, small captures, short training, 2 trials (used by the test suite)."""
    episodes: int = 20
    """Expert demonstrations of the original object."""
    trials: int = 20
    """Evaluation trials per policy and object (seeds disjoint from recording; 10 a cell did not separate the two
    policies at the forty-second and forty-third stops)."""
    nerf_seconds: float = 45.0
    """Training budget per object NeRF (0 = none: `nerf_steps` alone bounds it)."""
    nerf_steps: int = 2000
    """Steps per object NeRF at most."""
    policy_steps: int = 6000
    """Optimizer steps per policy. Default policies on the demo's 20 carton demos, 20 trials each
    (runs/exp/s48): training seeds 0, 1, 2 at 3,000 steps 14, 18 and 15 of 20; seeds 1, 2 at 6,000 steps 20 and 20
    (30 demos at 3,000: 19 and 20)."""
    policy_budget_s: float = 720.0
    """Wall-clock cap per policy's training."""
    image_size: int = 64
    """Policy input size (frames are recorded at 128x128 and downscaled)."""
    device: str = "cpu"
    """Torch device (cpu or cuda)."""
    threads: int = 0
    """Torch CPU threads for policy training, split between the trainings at once (0: all cores)."""
    eval_workers: int = 2
    """Evaluations run in this many processes at once (0: one per CPU core)."""
    train_workers: int = 2
    """Policies trained at once (both: on 2 cores two 1-thread trainings make 1.3x the steps of one 2-thread one)."""
    erase_gripper_mjcf: bool = True
    """Erase with the lab gripper's MJCF as the occluder (`erase --gripper-mjcf`), as `bench policy` does; off: the
    fingers estimated from the demos (lift_up_high's gripper IoU against the lab's 0.24-0.77 that way, 0.88-1.00
    with it, docs/benchmarks/erase_bench.md)."""
    redraw_fingers: bool = True
    """Draw the fingers closed on the novel object (`augment --gripper-mjcf`), as `bench policy` does."""
    square_to_pads: bool = True
    """Turn the held novel object flush to the pads (`augment --square-to-pads`), as `bench policy` does."""
    refine_one_view: bool = True
    """Erase refines a held object's pose also over a hold the wrist camera sees from one pose (`erase
    --refine-one-view`); off, it keeps the pose chain's pose there: lift_up_high's held carton then stays at 0.1 mm
    from the sim's pose, where the refinement moved it 13.8 mm (docs/benchmarks/policy_one_view_bench.md)."""

    def __post_init__(self) -> None:
        from nerfaug.sim.tasks import get_task

        t = get_task(self.task)
        self.novel = self.novel or t.novel[0]
        if self.novel == t.original:
            raise ValueError(f"demo: --novel must differ from the task's original object {t.original!r}")
        if self.quick:
            self.episodes, self.trials = min(self.episodes, 3), min(self.trials, 2)
            # Step-bounded NeRFs (repeatable): a 12 s budget stopped anywhere near 30-50 steps, where an object's
            # solid part may still be a 1 mm speck that erase rightly refuses; 100 steps gave 5-13 cm objects.
            self.nerf_seconds, self.nerf_steps, self.policy_steps, self.policy_budget_s = 0.0, 100, 60, 30.0
        if self.episodes < 1 or self.trials < 1 or self.nerf_steps < 1 or min(self.eval_workers,
                                                                                  self.train_workers, self.nerf_seconds) < 0:
            raise ValueError("demo: --episodes, --trials and --nerf-steps must be >= 1; --eval-workers, "
                             "--train-workers and --nerf-seconds >= 0")


def _strip(demos: Path, aug: Path, cam: str, n: int = 6) -> np.ndarray:
    from nerfaug.data.episodes import DatasetReader

    a, b = DatasetReader(demos), DatasetReader(aug)
    i = b.indices[0]
    fa, fb = a.load(i).frames[cam], b.load(i).frames[cam]
    ts = np.linspace(0, len(fa) - 1, n).astype(int)
    return report.frame_strip([[fa[t] for t in ts], [fb[t] for t in ts]], scale=2)


def run_demo(cfg: DemoConfig) -> dict:
    from nerfaug.sim.tasks import get_task

    task, out = get_task(cfg.task), Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    lab.check_settings(out, {k: getattr(cfg, k) for k in PRODUCT_FIELDS},
                       {f.name: f.default for f in dataclasses.fields(cfg)}, LEGACY, "demo", legacy_if_unwritten=True)
    clock = lab.StageClock(out / "timings.json")
    static = task.swap_role == "static"
    p = {k: out / k for k in ("demos", "erase", "augmented", "policy_default", "policy_nerfaug")}
    views, size = (40, 128) if cfg.quick else (100, 128)

    with clock.stage("record demos", (p["demos"] / "meta.json").is_file() and lab.n_episodes(p["demos"]) >= cfg.episodes):
        lab.record_demos(cfg.task, task.original, cfg.episodes, 0, p["demos"])
    models = {}
    for role, obj in (("original", task.original), ("novel", cfg.novel)):
        cap, mdl = out / "captures" / obj, out / "models" / obj  # a model is named by its folder
        with clock.stage(f"capture {role} ({obj})", (cap / "transforms.json").is_file()):
            lab.capture_object(obj, cap, views, size, lab.capture_depth(cfg.task))
        with clock.stage(f"object NeRF {role} ({obj})", (mdl / "config.json").is_file()):
            models[role] = lab.train_model(cap, mdl, cfg.nerf_seconds, cfg.device, cfg.nerf_steps)
    with clock.stage("erase original", False) as stage:
        stage["done"] = lab.erase(p["demos"], models["original"], p["erase"], static, cfg.quick, cfg.device,
                                  cfg.erase_gripper_mjcf, cfg.refine_one_view)
    # augment resumes (and checks its inputs) either way; a complete dataset keeps the time of the run that made it
    with clock.stage("augment (render + composite)", lab.augmented_complete(p["augmented"] / cfg.novel, cfg.episodes)):
        aug = lab.augment(p["demos"], [models["novel"]], p["erase"], p["augmented"], static, cfg.device,
                          redraw_fingers=cfg.redraw_fingers, square_to_pads=cfg.square_to_pads)[0]
    _train_both(cfg, clock, [[p["demos"]], [p["demos"], aug]], [p["policy_default"], p["policy_nerfaug"]])
    cells = [(name, role, obj) for name in ("default", "nerfaug")
             for role, obj in (("original", task.original), ("novel", cfg.novel))]
    jobs = [(p[f"policy_{name}"], cfg.task, obj, cfg.trials, out / f"eval_{name}_{obj}_n{cfg.trials}.json")
            for name, _, obj in cells]  # the trial count in the name: another --trials re-runs
    with clock.stage(f"evaluate both policies on both objects ({cfg.eval_workers} processes)",
                     all(j[-1].is_file() for j in jobs)):
        evals = lab.evaluate_many(jobs, cfg.device, cfg.eval_workers, cfg.threads)
    for r in evals:
        if isinstance(r, Exception):
            raise r
    results = {(name, role): r for (name, role, _), r in zip(cells, evals)}
    return _write_report(cfg, task, out, clock, results, aug)


def _train_both(cfg: DemoConfig, clock, datasets: list[list[Path]], outs: list[Path]) -> None:
    """Default and NeRF-Aug, `train_workers` at a time; each policy's own seconds are shown within the stage."""
    states = [lab.policy_state(o) for o in outs]
    jobs = [(d, o, cfg.policy_steps, cfg.policy_budget_s, cfg.image_size, 0.0, 0) for d, o in zip(datasets, outs)]
    workers = n_workers(cfg.train_workers, len(jobs))
    group = f"train both policies ({workers} at once, wall)"
    with clock.stage(group, all(done for done, _ in states), sum(s for _, s in states) / workers):
        trained = lab.train_many(jobs, cfg.device, workers, cfg.threads)
    for name, o, r, (done, _) in zip(("train Default policy", "train NeRF-Aug policy"), outs, trained, states):
        if isinstance(r, Exception):
            raise r
        clock.record_within(name, lab.policy_state(o)[1], done, group)


def _method_note(cfg: DemoConfig) -> str:
    return (f"{cfg.episodes} demos; NeRF-Aug trained on them plus their augmented copies (mixed), Default on them "
            f"alone; {cfg.trials} trials a cell on seeds >= 1,000,000. " + lab.how_made(dataclasses.asdict(cfg)))


def _write_report(cfg, task, out: Path, clock, results: dict, aug: Path) -> dict:
    from nerfaug.data.episodes import DatasetReader

    cam = DatasetReader(out / "demos").meta.cameras[0].name
    report.save_png(out / "strip.png", _strip(out / "demos", aug, cam))
    rows, series = [], {"Default": [], "NeRF-Aug": []}
    for name, label in (("default", "Default"), ("nerfaug", "NeRF-Aug")):
        row = [label]
        for role in ("original", "novel"):
            r = results[(name, role)]
            lo, hi = r["ci95"]
            row.append(f"{r['successes']}/{r['trials']} = {r['success_rate']:.0%} [{lo:.0%}, {hi:.0%}]")
            series[label].append((r["success_rate"], lo, hi))
        rows.append(row)
    header = ["policy", f"original: {task.original}", f"novel: {cfg.novel}"]
    times = [[k, v["seconds"], lab.stage_flags(v)] for k, v in clock.rows.items()]
    svg = report.bar_chart_svg([task.original, cfg.novel], series, f"{cfg.task}: success rate (95% CI)")
    report.write_atomic(out / "success.svg", svg)
    steps_done = {label: lab.policy_steps_done(out / f"policy_{name}") for name, label in (("default", "Default"),
                                                                                           ("nerfaug", "NeRF-Aug"))}
    how = " ".join(filter(None, [_method_note(cfg), lab.short_of(steps_done, cfg.policy_steps)]))
    md = "\n\n".join([f"# nerfaug demo: {cfg.task}", how, report.markdown_table(header, rows),
                      report.markdown_table(["stage", "seconds", ""], times),
                      "![original vs augmented](strip.png)"])
    report.write_atomic(out / "report.md", md + "\n")
    page = report.html_page(f"nerfaug demo: {cfg.task} ({task.original} -> {cfg.novel})", [
        ("Success (the paper's Table 1 layout)", f"<p>{html.escape(how)}</p>" + report.html_table(header, rows) + svg),
        ("Original demo (top) and the same frames augmented with the novel object (bottom)",
         "<img src='strip.png'>"),
        ("Time per stage", report.html_table(["stage", "seconds", ""], times)),
        ("Run", f"<pre>{dataclasses.asdict(cfg)}</pre>"),
    ])
    report.write_atomic(out / "report.html", page)
    summary = {"task": cfg.task, "original": task.original, "novel": cfg.novel,
               "results": {f"{k[0]}/{k[1]}": v for k, v in results.items()}, "timings": clock.rows,
               "policy_steps": cfg.policy_steps, "policy_steps_done": steps_done,
               "report": str(out / "report.html"), "created": time.strftime("%Y-%m-%d %H:%M:%S")}
    report.save_json(out / "results.json", summary)
    return summary


def demo(cfg: Annotated[DemoConfig, tyro.conf.OmitArgPrefixes]) -> None:
    """Run NeRF-Aug on one lab task end to end and write OUT/report.html (see `--quick`)."""
    from rich.console import Console

    s = run_demo(cfg)
    Console().print(f"[bold]report:[/] {s['report']}")
    for k, v in s["results"].items():
        lo, hi = v["ci95"]
        Console().print(f"  {k:<22} {v['successes']}/{v['trials']} = {v['success_rate']:.0%}  [{lo:.0%}, {hi:.0%}]")


COMMANDS = demo
