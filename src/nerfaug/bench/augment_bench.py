"""`nerfaug bench augment`: how close augmented demos come to the lab's ground truth, against a naive 2D
baseline, and what each stage costs (the layouts of the paper's Tables 2 and 3).

Per task: record demos of the original object -> capture + learn the original and each novel object ->
erase the original -> augment with each novel object -> ground truth (`nerfaug sim groundtruth`: the same
trajectories re-rendered with the novel object where the augmentation assumes it). Scored per task, object and
camera against that ground truth: full-frame PSNR and SSIM, PSNR inside the object's region (GT novel mask |
our mask, dilated), mask IoU (our M > 0.5 vs GT); the same for the 2D baseline (`augment.baseline2d`) and for the
unchanged demo. Every stage is cached under --out (a rerun resumes and keeps the first run's timings).

Reproduce: `nerfaug bench augment --out runs/bench/augment --tasks lift_up_high serve_on_plate --episodes 3`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from nerfaug.bench import lab, report
from nerfaug.bench.metrics import ERROR_REGIONS, error_split, frame_fidelity, psnr_from_mse

PSNR_TARGET_DB, IOU_TARGET = 30.0, 0.90
PAPER = ("per the issue's summary of the paper (A4000 GPU): erase (segmentation + inpainting) 15-32 min per task "
         "(Table 3); nerfacto object training 3-5 min, 4,000 steps (Table 3)")
PAPER_ERASE, PAPER_NERF = "15-32 min per task", "3-5 min (4,000 steps)"


@dataclasses.dataclass
class AugmentBenchConfig:
    """Fidelity of augmented demos vs lab ground truth, a 2D baseline, and time per stage."""

    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("runs/bench/augment")
    """Work and report folder (every stage cached here; a rerun resumes)."""
    tasks: tuple[str, ...] = ("remove_object", "place_in_chest", "serve_on_plate", "cook_with_pot", "lift_up_high")
    """Lab tasks to run (see `nerfaug sim list`)."""
    objects: tuple[str, ...] = ()
    """Novel objects: NAME (every task) or TASK:NAME (that task only); empty = each task's own novel objects."""
    episodes: int = 4
    """Demos per task for the fidelity figures (the 30-demo timing is extrapolated from measured per-frame rates)."""
    throughput_demos: int = 30
    """Demos per task the render + composite time is extrapolated to (the target: <= 60 s per object)."""
    nerf_seconds: float = 45.0
    """Training budget of each object NeRF (seconds; ignored when --nerf-steps is given)."""
    nerf_steps: int = 0
    """Train each object NeRF for exactly this many steps instead (0: bounded by --nerf-seconds). Steps make the
    fidelity figures independent of the machine's load; the time tables then show what those steps took."""
    views: int = 100
    """Capture views per object."""
    cameras: tuple[str, ...] = ("wrist",)
    """Cameras recorded and scored: wrist and optionally static."""
    pose_noise: bool = False
    """Augment with the per-step pose noise (eq. 3's augmentation) on; off by default, because the ground truth
    has the object at the noise-free pose, so noise would be scored as error."""
    dilate_px: int = 3
    """The object region for region PSNR is (GT mask | our mask) grown by this many pixels."""
    strip_frames: int = 6
    """Frames per row of the frame strips."""
    device: str = "cpu"
    """Torch device (cpu or cuda)."""
    threads: int = 0
    """Torch CPU threads (0: all cores)."""
    seed: int = 0
    """First recording seed."""
    fast_erase: bool = False
    """Erase with a short background fit (150 steps on every 4th frame) instead of the erase stage's defaults."""
    erase_gripper_mjcf: bool = False
    """Erase with the lab gripper's MJCF (`erase --gripper-mjcf`): the occluder masks and depth rendered from it."""
    redraw_fingers: bool = False
    """Augment with the lab gripper's MJCF (`augment --gripper-mjcf`): the fingers closed on the novel
    object (off, as in augment and bench policy by default). The ground truth has them closed on it either way
    (`sim groundtruth --close-fingers`)."""
    quick: bool = False
    """Smoke settings: at most 2 demos, 40 views, 15 s NeRFs, --fast-erase, the first novel object only unless
    --objects says otherwise."""

    def __post_init__(self) -> None:
        from nerfaug.sim.tasks import get_task

        for t in self.tasks:
            get_task(t)
        for o in self.objects:
            if ":" in o:
                get_task(o.split(":", 1)[0])
        if not self.tasks:
            raise ValueError("bench augment: give at least one --tasks")
        if self.episodes < 1 or self.throughput_demos < 1 or self.views < 8 or self.nerf_seconds <= 0 \
                or self.nerf_steps < 0:
            raise ValueError("bench augment: need --episodes >= 1, --throughput-demos >= 1, --views >= 8, "
                             "--nerf-seconds > 0, --nerf-steps >= 0")
        if not set(self.cameras) <= {"wrist", "static"} or not self.cameras:
            raise ValueError(f"bench augment: --cameras must be a non-empty subset of (wrist, static), got {self.cameras}")
        if self.dilate_px < 0 or self.strip_frames < 1:
            raise ValueError("bench augment: need --dilate-px >= 0 and --strip-frames >= 1")
        if self.quick:
            self.episodes, self.views, self.nerf_seconds = min(self.episodes, 2), min(self.views, 40), min(self.nerf_seconds, 15.0)
            self.fast_erase = True

    def novel_for(self, task: str) -> list[str]:
        return lab.novel_objects(task, self.objects, self.quick, "bench augment")


# ---------------------------------------------------------------------------------------------- stages
def _augment(cfg, task_dir: Path, model: Path, never_grasped: bool) -> dict:
    """Augment with one object (resumes); per-frame timing of the first run that wrote episodes is kept."""
    from nerfaug.augment.config import AugmentConfig
    from nerfaug.augment.pipeline import run_augment

    noise = {} if cfg.pose_noise else {"noise_t_m": 0.0, "noise_r_deg": 0.0}
    out = task_dir / ("augmented" + ("_noise" if cfg.pose_noise else "") + ("_fingers" if cfg.redraw_fingers else ""))
    lab.drop_if_stale(out / Path(model).name, task_dir / "erase", model)  # named by its folder (lab.object_model)
    grip = lab.gripper_mjcf(task_dir / "demos") if cfg.redraw_fingers else None
    r = run_augment(AugmentConfig(dataset=task_dir / "demos", objects=[model], erase_cache=task_dir / "erase", out=out,
                                  never_grasped=never_grasped, device=cfg.device, gripper_mjcf=grip, **noise))[0]
    stats = Path(r["out"]) / "bench_timing.json"
    if r["frames"]:
        keys = ("frames", "seconds", "skipped", "episode_seconds", "workers", "episodes_written")
        report.save_json(stats, {k: r[k] for k in keys})
    saved = json.loads(stats.read_text()) if stats.is_file() else {"frames": 0, "seconds": 0.0, "skipped": []}
    return {**saved, "out": r["out"]}


def extrapolate_s(aug: dict, frames_n: float, cameras: int) -> float:
    """The augment command's time on `frames_n` frames from a run on fewer: its one-off start-up (spawning and
    opening the workers: the wall clock less the episodes' own seconds shared by the workers, who ran them at once)
    plus the episodes' seconds per frame, shared by the workers. Runs saved without the episodes' seconds: the
    whole run's rate, start-up included in every frame (what this bench reported before the forty-first stop)."""
    frames = aug["frames"] * cameras
    if not frames or not aug["seconds"]:
        return float("nan")
    if not aug.get("episode_seconds") or not aug.get("workers"):
        return frames_n * aug["seconds"] / frames
    at_once = max(1, min(aug["workers"], aug.get("episodes_written") or aug["workers"]))
    start_up = max(0.0, aug["seconds"] - aug["episode_seconds"] / at_once)
    return start_up + frames_n * aug["episode_seconds"] / frames / aug["workers"]


def _erase(cfg, clock, d: Path, original: Path, static: bool, task_name: str) -> dict:
    """Run (or resume) the erase stage with lab.erase's settings (run_erase itself, for its summary). The
    per-stage seconds are the erase cache's own: what each stage took when it was computed, kept for reused stages."""
    from nerfaug.augment.erase import run_erase
    from nerfaug.augment.erase_config import EraseConfig

    kw = dict(bg_iters=150, bg_frame_stride=4) if cfg.fast_erase else {}
    t0 = time.perf_counter()
    grip = lab.gripper_mjcf(d / "demos") if cfg.erase_gripper_mjcf else None
    r = run_erase(EraseConfig(dataset=d / "demos", out=d / "erase", original=original, never_grasped=static,
                              device=cfg.device, gripper_mjcf=grip, **kw))
    t = {k: float(r[k]) for k in ("masks_s", "occluders_s", "background_s", "fill_s")}
    t.update(seconds=round(sum(t.values()), 2), wall_this_run_s=round(time.perf_counter() - t0, 2),
             resumed=bool(r["resumed"]), frames_erased_now=int(r["frames_erased_now"]), key=r["key"])
    clock.rows[f"{task_name}: erase"] = {"seconds": t["seconds"], "cached": not r["frames_erased_now"]}
    return t


def _groundtruth(cfg, task_dir: Path, novel: list[str]) -> Path:
    from nerfaug.sim.groundtruth import GroundTruthConfig, groundtruth

    gt, n = task_dir / "gt", lab.n_episodes(task_dir / "demos")
    missing = [o for o in novel if lab.n_episodes(gt / f"novel_{o}") < n or not _fingers_closed(gt / f"novel_{o}")]
    if missing or lab.n_episodes(gt / "no_object") < n:
        groundtruth(GroundTruthConfig(task_dir / "demos", gt, tuple(missing or novel[:1]), overwrite=True))
    return gt


def _fingers_closed(gt_novel: Path) -> bool:
    """Ground truth made before the pads were closed on the novel object is made again."""
    meta = json.loads((gt_novel / "meta.json").read_text()) if (gt_novel / "meta.json").is_file() else {}
    return meta.get("extra", {}).get("ground_truth", {}).get("fingers") == "closed on the novel object"


def _render_opts(cfg, task_dir: Path):
    """The augment stage's RenderOptions for this bench (AugmentConfig's defaults, pose noise per --pose-noise)."""
    from nerfaug.augment.config import AugmentConfig

    # objects= only has to exist for the config's checks; render_options() does not read it.
    opts = AugmentConfig(dataset=task_dir / "demos", objects=[task_dir / "erase"], erase_cache=task_dir / "erase",
                         out=task_dir / "unused", device=cfg.device).render_options()
    return opts if cfg.pose_noise else dataclasses.replace(opts, noise_t_m=0.0, noise_r_rad=0.0)


def _render_rate(cfg, task_dir: Path, model_path: Path, index: int, frames: int = 16, repeats: int = 3) -> float:
    """Frames/s of render + composite alone (no file I/O): `render_episode` on `frames` time steps spread evenly
    over one episode (so near and far, held and resting views all count), median of `repeats` runs."""
    import types

    import torch

    from nerfaug.augment.erase_cache import EraseCache
    from nerfaug.augment.render import render_episode
    from nerfaug.data.episodes import DatasetReader
    from nerfaug.nerf.model import ObjectModel

    reader = DatasetReader(task_dir / "demos")
    ep, entry = reader.load(index), EraseCache(task_dir / "erase").load(index)
    ts = np.unique(np.linspace(0, ep.num_steps - 1, frames).round().astype(int))
    sub_ep = types.SimpleNamespace(T_world_gripper=ep.T_world_gripper[ts])  # all render_episode reads of it
    sub = {"T_world_obj": entry["T_world_obj"][ts], "grasp_events": [],
           **{g: {c: x[ts] for c, x in entry[g].items()}
              for g in ("object_free", "mask_object", "mask_gripper", "depth_gripper", "exposure_gain")}}
    opts, model = _render_opts(cfg, task_dir), ObjectModel.load(model_path, device=cfg.device)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        with torch.no_grad():
            render_episode(model, reader.meta, sub_ep, sub, opts, 0)
        times.append(time.perf_counter() - t0)
    return len(ts) * len(reader.meta.cameras) / statistics.median(times)


# ---------------------------------------------------------------------------------------------- scoring
def _pool(parts: list[dict]) -> dict:
    """Frame-weighted means of per-episode fidelity dicts; region PSNR and pooled IoU from summed counts."""
    if not parts:
        return {k: float("nan") for k in ("psnr", "ssim", "region_psnr", "iou", "iou_pooled")} | {"frames": 0}
    f = np.array([p["frames"] for p in parts], float)
    fi = np.array([p["iou_frames"] for p in parts], float)  # = object_frames: the frames PSNR and SSIM average
    seen = [p for p in parts if p["iou_frames"]]
    n, union = sum(p["region_count"] for p in parts), sum(p["union"] for p in parts)
    return {"psnr": float(np.average([p["psnr"] for p in seen], weights=fi[fi > 0])) if seen else float("nan"),
            "ssim": float(np.average([p["ssim"] for p in seen], weights=fi[fi > 0])) if seen else float("nan"),
            "region_psnr": psnr_from_mse(sum(p["region_sse"] for p in parts) / n) if n else float("nan"),
            "iou": float(np.average([p["iou"] for p in seen], weights=fi[fi > 0])) if seen else float("nan"),
            "iou_pooled": sum(p["inter"] for p in parts) / union if union else float("nan"),
            "frames": int(f.sum()), "min_frame_psnr": float(min(min(p["per_frame_psnr"]) for p in parts))}


def _score_object(cfg, task_dir: Path, aug_dir: Path, obj: str, crops, strips: dict) -> dict:
    """Ours, the 2D baseline and the unchanged demo vs ground truth, per camera, pooled over episodes."""
    from nerfaug.augment.baseline2d import baseline_episode
    from nerfaug.augment.erase_cache import EraseCache
    from nerfaug.augment.trajectory import T_obj_cam_per_camera
    from nerfaug.data.episodes import DatasetReader

    demos, aug = DatasetReader(task_dir / "demos"), DatasetReader(aug_dir)
    gt, cache = DatasetReader(task_dir / "gt" / f"novel_{obj}"), EraseCache(task_dir / "erase")
    res = {c: {"ours": [], "baseline": [], "unchanged": [], "baseline_skipped": 0, "split": []} for c in cfg.cameras}
    fingers = []
    for k, i in enumerate(aug.indices):
        ep, a, g, entry = demos.load(i), aug.load(i), gt.load(i), cache.load(i)
        T_oc = T_obj_cam_per_camera(demos.meta, ep, entry["T_world_obj"])
        fingers.append(_finger_error_m(ep, a, g))
        for c in cfg.cameras:
            gm, am = g.extras[f"mask_novel_{c}"], a.extras[f"mask_novel_{c}"]
            res[c]["ours"].append(frame_fidelity(a.frames[c], g.frames[c], am, gm, cfg.dilate_px))
            res[c]["split"].append(error_split(a.frames[c], g.frames[c], am, gm, entry["mask_object"][c],
                                               entry["mask_gripper"][c], cfg.dilate_px))
            bf, bm, info = baseline_episode(ep.frames[c], entry["mask_object"][c], T_oc[c], crops)
            res[c]["baseline"].append(frame_fidelity(bf, g.frames[c], bm, gm, cfg.dilate_px))
            res[c]["baseline_skipped"] += len(info["skipped"])
            res[c]["unchanged"].append(frame_fidelity(ep.frames[c], g.frames[c], np.zeros_like(gm), gm, cfg.dilate_px))
            if k == 0:
                strips[c] = (ep.frames[c], a.frames[c], g.frames[c], bf)
    out = {}
    for c, r in res.items():
        out[c] = {"ours": _pool(r["ours"]), "baseline": _pool(r["baseline"]), "unchanged": _pool(r["unchanged"]),
                  "baseline_frames_skipped": r["baseline_skipped"], "baseline_mask_source": crops.mask_source,
                  "episodes": len(aug.indices), "error_share": _shares(r["split"]),
                  "finger_opening_error_mm": _pool_fingers(fingers)}
        o = out[c]["ours"]
        out[c]["pass"] = bool(o["psnr"] >= PSNR_TARGET_DB and o["iou"] >= IOU_TARGET)
    return out


def _shares(splits: list[dict]) -> dict:
    """Each region's share of the squared error summed over episodes (nan: no error anywhere)."""
    sse = {r: sum(p["sse"][r] for p in splits) for r in ERROR_REGIONS}
    total = sum(sse.values())
    return {r: sse[r] / total if total > 0 else float("nan") for r in ERROR_REGIONS}


def psnr_without(psnr_db: float, shares: dict, regions) -> float:
    """The PSNR were `regions`' share of the squared error gone: a bound on what fixing those parts alone buys.
    Exact for PSNR of the pooled error; the bench's PSNR is a mean over frames, so read it as an estimate."""
    left = 1.0 - sum(shares[r] for r in regions)
    return float(psnr_db - 10 * np.log10(left)) if left > 0 else float("inf")


def _finger_error_m(ep, aug, gt) -> np.ndarray:
    """|drawn opening - GT's| (metres) at the frames where either moved the fingers from the demo's; empty when the
    fingers were not redrawn (no extras/gripper_opening_drawn) or the GT kept the demo's."""
    drawn, novel = aug.extras.get("gripper_opening_drawn"), gt.extras.get("gripper_opening_novel")
    if drawn is None or novel is None:
        return np.zeros(0)
    demo = np.asarray(ep.gripper_opening, np.float64)
    moved = (np.abs(drawn - demo) > 1e-4) | (np.abs(novel - demo) > 1e-4)
    return np.abs(drawn - novel)[moved].astype(np.float64)


def _pool_fingers(parts: list[np.ndarray]) -> dict | None:
    e = np.concatenate(parts) * 1e3 if parts else np.zeros(0)
    return {"median": float(np.median(e)), "max": float(e.max()), "frames": int(len(e))} if len(e) else None


def _score_erase(cfg, task_dir: Path) -> dict:
    """Diagnostic: object-free frames vs GT no_object (PSNR, region PSNR), erase mask vs GT original mask (IoU)."""
    from nerfaug.augment.erase_cache import EraseCache
    from nerfaug.data.episodes import DatasetReader

    gt, cache = DatasetReader(task_dir / "gt" / "no_object"), EraseCache(task_dir / "erase")
    parts = {c: [] for c in cfg.cameras}
    for i in cache.indices:
        g, e = gt.load(i), cache.load(i)
        for c in cfg.cameras:
            parts[c].append(frame_fidelity(e["object_free"][c], g.frames[c], e["mask_object"][c],
                                           g.extras[f"mask_obj_{c}"], cfg.dilate_px))
    return {c: _pool(p) for c, p in parts.items()}


# ---------------------------------------------------------------------------------------------- pictures
def _pictures(cfg, task: str, obj: str, strips: dict) -> dict:
    files = {}
    for c, (orig, aug, gt, base) in strips.items():
        ts = np.linspace(0, len(orig) - 1, cfg.strip_frames).round().astype(int)
        grid = report.frame_strip([[x[t] for t in ts] for x in (orig, aug, gt, base)], scale=2)
        png = report.save_png(cfg.out / "pictures" / f"{task}_{obj}_{c}_strip.png", grid)
        step = max(1, len(orig) // 60)
        gif = report.save_gif(cfg.out / "pictures" / f"{task}_{obj}_{c}.gif",
                              [np.concatenate([orig[t], np.full_like(orig[t][:, :2], 255), aug[t]], 1)
                               for t in range(0, len(orig), step)], fps=10 / step)
        files[c] = {"strip": str(png.relative_to(cfg.out)), "gif": str(gif.relative_to(cfg.out))}
    return files


# ---------------------------------------------------------------------------------------------- the run
def _run_task(cfg, clock, task_name: str, crops_cache: dict) -> dict:
    from nerfaug.augment.baseline2d import capture_crops
    from nerfaug.data.capture import read_capture
    from nerfaug.data.episodes import DatasetReader
    from nerfaug.nerf.model import ObjectModel
    from nerfaug.sim.tasks import get_task

    task, d = get_task(task_name), cfg.out / task_name
    static, novel = task.swap_role == "static", cfg.novel_for(task_name)
    with clock.stage(f"{task_name}: record demos", lab.n_episodes(d / "demos") >= cfg.episodes):
        lab.record_demos(task_name, task.original, cfg.episodes, cfg.seed, d / "demos", cfg.cameras)
    seconds, steps = (0.0, cfg.nerf_steps) if cfg.nerf_steps else (cfg.nerf_seconds, 2000)
    models = {o: lab.object_model(cfg.out, clock, o, cfg.views, seconds, steps, cfg.device, lab.capture_depth(task_name))
              for o in [task.original, *novel]}
    erase_t = _erase(cfg, clock, d, models[task.original][1], static, task_name)
    with clock.stage(f"{task_name}: ground truth", False):
        _groundtruth(cfg, d, novel)
    lengths = [DatasetReader(d / "demos").length(i) for i in DatasetReader(d / "demos").indices]
    rows, pictures = {}, {}
    for o in novel:
        cap, mdl = models[o]
        aug = _augment(cfg, d, mdl, static)
        rate = _render_rate(cfg, d, mdl, DatasetReader(aug["out"]).indices[0]) if lab.n_episodes(aug["out"]) else float("nan")
        if o not in crops_cache:
            crops_cache[o] = capture_crops(read_capture(cap), ObjectModel.load(mdl, device=cfg.device))
        strips = {}
        scores = _score_object(cfg, d, Path(aug["out"]), o, crops_cache[o], strips)
        pictures[o] = _pictures(cfg, task_name, o, strips)
        frames_30 = float(np.mean(lengths)) * cfg.throughput_demos * len(cfg.cameras)
        stage_rate = aug["frames"] * len(cfg.cameras) / aug["seconds"] if aug["seconds"] else float("nan")
        rows[o] = {"scores": scores, "augment": aug, "render_fps_median3": rate, "augment_stage_fps": stage_rate,
                   "frames_for_throughput_demos": frames_30,
                   "extrapolated_s": extrapolate_s(aug, frames_30, len(cfg.cameras)),
                   "nerf_s": clock.rows.get(f"NeRF {o}", {}).get("seconds"), "nerf_steps": lab.nerf_steps(mdl)}
    return {"task": task_name, "original": task.original, "static": static, "episodes": len(lengths),
            "mean_episode_frames": float(np.mean(lengths)), "erase_timings_s": erase_t,
            "erase_s": clock.rows[f"{task_name}: erase"]["seconds"],
            "original_nerf_s": clock.rows.get(f"NeRF {task.original}", {}).get("seconds"),
            "erase_fidelity": _score_erase(cfg, d), "objects": rows, "pictures": pictures}


def run(cfg: Annotated[AugmentBenchConfig, tyro.conf.OmitArgPrefixes]) -> dict:
    """Run the benchmark, print tables, save augment_bench.json + augment_bench.md + pictures; returns the results."""
    import torch

    torch.set_num_threads(cfg.threads or max(1, os.cpu_count() or 1))
    cfg.out.mkdir(parents=True, exist_ok=True)
    clock, crops, tasks = lab.StageClock(cfg.out / "timings.json"), {}, []
    for t in cfg.tasks:
        try:
            tasks.append(_run_task(cfg, clock, t, crops))
        except Exception as e:  # a stage in flux must not hide the other tasks' figures: report it, go on
            import traceback

            tasks.append({"task": t, "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()})
    res = {"config": {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(cfg).items()},
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch "
                      f"{torch.__version__}, threads {torch.get_num_threads()}, device {cfg.device}",
           "command": _command(cfg), "paper": PAPER, "targets": {"psnr_db": PSNR_TARGET_DB, "iou": IOU_TARGET},
           "timings": clock.rows, "tasks": tasks, "created": time.strftime("%Y-%m-%d %H:%M:%S")}
    res["summary"] = _summary(res)
    report.save_json(cfg.out / "augment_bench.json", res)
    report.write_atomic(cfg.out / "augment_bench.md", _markdown(res))
    _print(res)
    return res


def _command(cfg) -> str:
    budget = f"--nerf-steps {cfg.nerf_steps}" if cfg.nerf_steps else f"--nerf-seconds {cfg.nerf_seconds:g}"
    parts = [f"nerfaug bench augment --out {cfg.out} --tasks {' '.join(cfg.tasks)} --episodes {cfg.episodes}",
             f"{budget} --views {cfg.views} --cameras {' '.join(cfg.cameras)}"]
    parts += [f"--objects {' '.join(cfg.objects)}"] * bool(cfg.objects) + ["--pose-noise"] * cfg.pose_noise
    parts += ["--erase-gripper-mjcf"] * cfg.erase_gripper_mjcf + ["--redraw-fingers"] * cfg.redraw_fingers
    parts += ["--fast-erase"] * (cfg.fast_erase and not cfg.quick) + ["--quick"] * cfg.quick + [f"--device {cfg.device}"] * (cfg.device != "cpu")
    return " ".join(parts)


# ---------------------------------------------------------------------------------------------- tables
def _f(x, nd: int = 2):
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else round(float(x), nd)


def _tables(res: dict) -> dict[str, tuple[list[str], list[list]]]:
    fid, ers, t3, t2, thr, where = [], [], [], [], [], []
    for t in res["tasks"]:
        if "error" in t:
            continue
        et = t["erase_timings_s"]
        masks_s = et.get("masks_s", 0) + et.get("occluders_s", 0) if et else None
        bg_s = et.get("background_s", 0) + et.get("fill_s", 0) if et else None
        for c, e in t["erase_fidelity"].items():
            ers.append([t["task"], c, _f(e["psnr"]), _f(e["region_psnr"]), _f(e["iou"], 3)])
        nerf = [v["nerf_s"] for v in t["objects"].values() if v["nerf_s"] is not None] + \
               [t["original_nerf_s"]] * (t["original_nerf_s"] is not None)
        rend = [v["augment"]["seconds"] for v in t["objects"].values()]
        ext = [v["extrapolated_s"] for v in t["objects"].values()]
        t3.append([t["task"], f"{t['episodes']} ({t['episodes'] * t['mean_episode_frames']:.0f} fr)", _f(masks_s, 1),
                   _f(bg_s, 1), _f(t["erase_s"], 1), _f(float(np.mean(nerf)) if nerf else None, 1),
                   _f(float(np.mean(rend)) if rend else None, 1), _f(float(np.mean(ext)) if ext else None, 1),
                   f"erase {PAPER_ERASE}; NeRF {PAPER_NERF}"])
        for o, v in t["objects"].items():
            for c, s in v["scores"].items():
                a, b, u = s["ours"], s["baseline"], s["unchanged"]
                fid.append([t["task"], o, c, s["episodes"], a["frames"], _f(a["psnr"]), _f(a["ssim"], 3),
                            _f(a["region_psnr"]), _f(a["iou"], 3), _f(b["psnr"]), _f(b["ssim"], 3),
                            _f(b["region_psnr"]), _f(b["iou"], 3), _f(u["psnr"]), _f(u["region_psnr"]),
                            "pass" if s["pass"] else "FAIL"])
                sh, fe = s.get("error_share"), s.get("finger_opening_error_mm")
                if sh is not None:  # runs saved before the forty-second stop have neither
                    where.append([t["task"], o, c, *(f"{100 * sh[r]:.0f}%" if np.isfinite(sh[r]) else "-" for r in ERROR_REGIONS),
                                  *(_f(psnr_without(a["psnr"], sh, rs)) for rs in (("object",), ("object", "gripper"))),
                                  "-" if fe is None else f"{fe['median']:.1f} ({fe['max']:.1f}), {fe['frames']} fr"])
            total = (v["nerf_s"] or 0) + v["extrapolated_s"]
            t2.append([t["task"], o, f"{_f(v['nerf_s'], 1)} ({v.get('nerf_steps', '?')} steps)", _f(v["extrapolated_s"], 1),
                       _f(total, 1),
                       _f(t["erase_s"], 1), PAPER_NERF])
            thr.append([t["task"], o, _f(v["augment_stage_fps"], 1), _f(v["render_fps_median3"], 1),
                        int(v["frames_for_throughput_demos"]), _f(v["extrapolated_s"], 1),
                        "pass" if v["extrapolated_s"] <= 60 else "FAIL"])
    n = res["config"]["throughput_demos"]
    return {
        "Fidelity vs lab ground truth (ours | 2D baseline | unchanged demo)": (
            ["task", "novel", "cam", "eps", "frames", "PSNR", "SSIM", "region PSNR", "IoU", "2D PSNR", "2D SSIM",
             "2D region", "2D IoU", "demo PSNR", "demo region", f"PSNR>={PSNR_TARGET_DB:g}, IoU>={IOU_TARGET:g}"], fid),
        "Where our error lies (diagnostic): share of the squared error by region, and the redrawn fingers' opening": (
            ["task", "novel", "cam", "novel object", "erase fill", "gripper", "elsewhere",
             "PSNR were the object exact", "... and the gripper", "opening vs GT, mm: median (max), frames"], where),
        "Erase (diagnostic): object-free frames vs GT no_object; erase mask vs GT original mask": (
            ["task", "cam", "PSNR", "region PSNR", "mask IoU"], ers),
        "Time per stage, the layout of the paper's Table 3 (seconds, this machine)": (
            ["task", "demos", "segmentation/masks", "inpainting/background", "erase total", "NeRF per object",
             "render+composite per object (these demos)", f"render+composite {n} demos (extrap.)",
             "paper (issue's summary)"], t3),
        "Time per novel object, the layout of the paper's Table 2 (seconds, this machine)": (
            ["task", "novel", "NeRF training", f"render+composite {n} demos (extrap.)", "total per novel object",
             "+ erase per task (shared)", "paper NeRF (issue's summary)"], t2),
        f"Render + composite throughput, 128x128, {n} demos per task (target <= 60 s per object)": (
            ["task", "novel", "augment stage fr/s (with I/O)", "render+composite fr/s (median of 3)",
             f"frames in {n} demos", "extrapolated s", "<= 60 s"], thr),
    }


def _summary(res: dict) -> dict:
    ok = [t for t in res["tasks"] if "error" not in t]
    scores = [s for t in ok for v in t["objects"].values() for s in v["scores"].values()]
    return {"all_pass": bool(scores) and all(s["pass"] for s in scores) and len(ok) == len(res["tasks"]),
            "min_psnr": min((s["ours"]["psnr"] for s in scores), default=float("nan")),
            "min_iou": min((s["ours"]["iou"] for s in scores), default=float("nan")),
            "failed_tasks": {t["task"]: t["error"] for t in res["tasks"] if "error" in t}}


NOTES = """Notes. PSNR and SSIM are means of whole-frame figures over the frames where the object is in view (ours or the ground truth; a frame without it is the same in both and would count 120 dB) (SSIM: 11x11 gaussian window, sigma 1.5,
valid windows); region PSNR pools the squared error of every pixel in (GT novel mask | our mask) grown by
{d} px over all frames; IoU is the mean over frames where either mask is non-empty of (our M > 0.5) vs the GT
mask (`iou_pooled` in the JSON sums pixels instead). "Where our error lies" splits the squared error of those
frames into disjoint regions, each grown by {d} px and taking what the ones before left: the novel object (either
mask), the erase fill (erase's mask of the original), the gripper (erase's occluder mask: where redrawn fingers
moved) and elsewhere (`bench.metrics.error_split`); "PSNR were ... exact" takes those shares out of the PSNR
(`psnr_without`: exact for the pooled error, an estimate for the per-frame mean), the most that fixing them alone
would buy; the opening compares the redrawn fingers' with the ground
truth's pads closed on the novel object, at the frames where either differs from the demo's. The 2D baseline pastes the nearest capture view's cut-out
(mask: {src}) into the box of the erase cache's original-object mask, over the original frame (no
inpainting). "demo" = the unchanged original demo against the same ground truth. Fidelity runs without the
per-step pose noise unless --pose-noise. Timings are single wall-clock runs on a machine shared with other
jobs (the render rate is the median of 3 runs over 16 frames spread across one episode), so they are noisy; the {n}-demo figures are extrapolated from the
augment stage's run (`bench.augment_bench.extrapolate_s`: its start-up once, plus the episodes' own seconds per frame
(file I/O included) shared by its workers), not measured on {n} demos. Paper figures:
{paper}; nothing else from the paper is quoted."""


def _markdown(res: dict) -> str:
    src = next((s["baseline_mask_source"] for t in res["tasks"] if "error" not in t for v in t["objects"].values()
                for s in v["scores"].values()), "-")
    parts = ["# nerfaug augment benchmark", f"Machine: {res['machine']}. Created {res['created']}.",
             f"Reproduce: `{res['command']}`"]
    for title, (h, rows) in _tables(res).items():
        parts += [f"## {title}", report.markdown_table(h, rows)]
    parts.append(NOTES.format(d=res["config"]["dilate_px"], src=src, n=res["config"]["throughput_demos"],
                              paper=res["paper"]).replace("\n", " "))
    for t in res["tasks"]:
        if "error" in t:
            parts.append(f"**{t['task']} failed**: `{t['error']}`")
        else:
            for o, pics in t["pictures"].items():
                for c, p in pics.items():
                    parts.append(f"### {t['task']} / {o} ({c}): rows original | augmented | ground truth | 2D "
                                 f"baseline\n\n![strip]({p['strip']}) ![episode]({p['gif']})")
    parts.append(f"Summary: {res['summary']}")
    return "\n\n".join(parts) + "\n"


def _print(res: dict) -> None:
    con = report.print_tables(_tables(res), min_width=220)
    for t in res["tasks"]:
        if "error" in t:
            con.print(f"[red]{t['task']} failed:[/] {t['error']}\n{t['traceback']}")
    con.print(f"summary: {res['summary']}\nwrote {Path(res['config']['out']) / 'augment_bench.md'}")
