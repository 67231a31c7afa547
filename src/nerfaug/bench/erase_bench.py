"""`nerfaug bench erase`: erase the original object from lab demos and score it against the lab's ground truth.

Per task: record demos (or reuse), render ground truth (empty scene, object and gripper masks), capture the
original object and train its NeRF (or reuse / take --original), run `nerfaug erase` with the background NeRF,
then fill the same masks with OpenCV (Telea, Navier-Stokes) for the baseline. Figures per camera:

- mask IoU of the original object (visible pixels), mean and worst episode;
- leftover: ground-truth object pixels outside the erased region, as a fraction of the object's area;
- PSNR inside the ground-truth object mask (fingers excluded) of the object-free frames vs the empty scene,
  background NeRF vs OpenCV; gripper-mask IoU;
- seconds per stage, and the time for 30 demos extrapolated from the per-episode costs.

Saves `erase_bench.json`, `erase_bench.md` and a strip `<task>_strip.png` (original | mask | object-free |
ground-truth empty scene) under --out. Uses the simulator (`nerfaug.sim`): a benchmark, not library code.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
import tyro


@dataclasses.dataclass
class EraseBenchConfig:
    """Score the erase stage against the lab's ground truth."""

    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("runs/bench_erase")
    """Output folder (demos, ground truth, models and caches are kept there and reused)."""
    tasks: tuple[str, ...] = ("lift_up_high",)
    """Lab tasks to score."""
    episodes: int = 8
    """Demos recorded per task."""
    cameras: tuple[str, ...] = ("wrist", "static")
    """Cameras recorded."""
    original: Path | None = None
    """A trained model of the original object (one task only); default: capture it and train one here."""
    object_train_seconds: float = 150.0
    """Training budget of the original object's NeRF when the benchmark trains it."""
    bg_iters: int = 800
    """Background NeRF steps (see `nerfaug erase --help`)."""
    static_plate: bool = False
    """Static cameras fill from their background plate (else from the background NeRF)."""
    gripper_mjcf: bool = False
    """Give erase the lab gripper's MJCF (`nerfaug sim gripper-mjcf`): occluder masks and depth rendered from it."""
    threads: int = 2
    """Torch threads."""
    workers: int = 0
    """Erase's worker processes for its per-episode steps (0: one per core)."""
    seed: int = 0
    """First recording seed."""

    def __post_init__(self) -> None:
        if self.episodes < 1 or not self.tasks:
            raise ValueError("bench erase: need --episodes >= 1 and at least one task")
        if self.original is not None and len(self.tasks) != 1:
            raise ValueError("bench erase: --original is the model of one task's object; give exactly one task")


def _ensure_demos(cfg: EraseBenchConfig, task: str, root: Path) -> Path:
    from nerfaug.sim.record import RecordConfig, record

    demos = root / "demos"
    record(RecordConfig(out=demos, task=task, episodes=cfg.episodes, cameras=cfg.cameras, seed=cfg.seed))
    return demos


def _ensure_gt(demos: Path, root: Path, task: str) -> Path:
    from nerfaug.data.episodes import DatasetReader
    from nerfaug.sim.groundtruth import GroundTruthConfig, groundtruth
    from nerfaug.sim.tasks import get_task

    gt = root / "gt"
    have = DatasetReader(gt / "no_object").indices if (gt / "no_object" / "meta.json").is_file() else []
    want = DatasetReader(demos).indices
    missing = tuple(i for i in want if i not in have)
    if missing:
        groundtruth(GroundTruthConfig(demos=demos, out=gt, novel=(get_task(task).novel[0],), episodes=missing))
    return gt / "no_object"


def _ensure_model(cfg: EraseBenchConfig, object_name: str, root: Path, depth: bool) -> tuple[Path, float]:
    """The original object's NeRF, named after the object (so erase accepts it); returns (path, train seconds).
    depth: capture RGB-D (see lab.capture_depth)."""
    if cfg.original is not None:
        return cfg.original, 0.0
    path = root / "models" / object_name
    if (path / "model.safetensors").is_file():
        return path, 0.0
    from nerfaug.bench.lab import capture_object
    from nerfaug.data.capture import read_capture
    from nerfaug.nerf.model import ObjectModel
    from nerfaug.nerf.train import ObjectTrainConfig, train_object

    cap = capture_object(object_name, root / "capture", depth=depth)
    from nerfaug.inpaint.train import flush_denormals

    t0 = time.perf_counter()
    with flush_denormals():  # measured several times faster on the 2-core CPU (see flush_denormals)
        model = train_object(read_capture(cap), ObjectTrainConfig(seconds=cfg.object_train_seconds, steps=100000),
                             root / "models" / "train_state_dir")
    model.provenance["object_name"] = object_name
    model.save(path)
    assert isinstance(model, ObjectModel)
    return path, time.perf_counter() - t0


def _erase_region(mask_object: np.ndarray, mask_gripper: np.ndarray, grow_px: int) -> np.ndarray:
    from nerfaug.segment.refine import _disk

    k = _disk(grow_px) if grow_px > 0 else np.ones((1, 1), np.uint8)
    reg = np.stack([cv2.dilate((m > 127).astype(np.uint8), k) for m in mask_object]) > 0
    return reg & (mask_gripper <= 127)


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    if a.size == 0:
        return float("nan")
    mse = float(((a.astype(np.float64) - b.astype(np.float64)) ** 2).mean())
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def _score_episode(entry: dict, gt_ep, src_ep, cfg_erase, opencv: dict) -> dict:
    out = {}
    for cam in entry["object_free"]:
        g_obj = gt_ep.extras[f"mask_obj_{cam}"] > 127
        g_grip = gt_ep.extras[f"mask_gripper_{cam}"] > 127
        m = entry["mask_object"][cam] > 127
        mg = entry["mask_gripper"][cam] > 127
        region = _erase_region(entry["mask_object"][cam], entry["mask_gripper"][cam], cfg_erase.fill_grow_px)
        inside = g_obj & ~g_grip
        # Frames where the object rests: what it hides is the static scene. While it is held it also hides
        # gripper parts behind it (the inner finger pads), which no model of the static scene can show.
        held = np.asarray(src_ep.extras.get("obj_held", np.zeros(len(inside), bool)), bool)
        resting = inside & ~held[:, None, None]
        empty = gt_ep.frames[cam]
        r = {"iou": float((m & g_obj).sum() / max((m | g_obj).sum(), 1)),
             "leftover": float((g_obj & ~region).sum() / max(g_obj.sum(), 1)),
             "gripper_iou": float((mg & g_grip).sum() / max((mg | g_grip).sum(), 1)) if g_grip.any() else float("nan"),
             "psnr_nerf": _psnr(entry["object_free"][cam][inside], empty[inside]),
             "psnr_input": _psnr(src_ep.frames[cam][inside], empty[inside]),
             "object_px": int(g_obj.sum())}
        r["psnr_nerf_resting"] = _psnr(entry["object_free"][cam][resting], empty[resting])
        for name, frames in opencv.items():
            r[f"psnr_{name}"] = _psnr(frames[cam][inside], empty[inside])
            r[f"psnr_{name}_resting"] = _psnr(frames[cam][resting], empty[resting])
        out[cam] = r
    return out


def _opencv_fill(entry: dict, src_ep, method: str, grow_px: int) -> dict:
    from nerfaug.inpaint.opencv_fill import fill_opencv
    from nerfaug.segment.refine import feather

    out = {}
    for cam, frames in src_ep.frames.items():
        region = _erase_region(entry["mask_object"][cam], entry["mask_gripper"][cam], grow_px)
        w = feather(region).astype(np.float32)[..., None] / 255.0
        w[entry["mask_gripper"][cam] > 127] = 0
        fill = np.stack([fill_opencv(f, (ww[..., 0] > 0).astype(np.uint8), method) for f, ww in zip(frames, w)])
        out[cam] = (frames * (1 - w) + fill * w + 0.5).clip(0, 255).astype(np.uint8)
    return out


def _strip(src_ep, entry: dict, gt_ep, path: Path, n: int = 6) -> None:
    rows = []
    for cam in entry["object_free"]:
        T = len(src_ep.actions)
        idx = np.linspace(0, T - 1, n).astype(int)
        grey = lambda x: np.repeat(x[..., None], 3, -1)  # noqa: E731
        for t in idx:
            rows.append(np.concatenate([src_ep.frames[cam][t], grey(entry["mask_object"][cam][t]),
                                        entry["object_free"][cam][t], gt_ep.frames[cam][t]], 1))
    import imageio.v3 as iio

    iio.imwrite(path, np.concatenate(rows, 0))


def _median(x: list[float]) -> float:
    return float(np.median(x)) if x else float("nan")


def _summary(per_ep: list[dict]) -> dict:
    cams = per_ep[0].keys()
    out = {}
    for cam in cams:
        rows = [e[cam] for e in per_ep]
        s = {k: float(np.nanmean([r[k] for r in rows])) for k in rows[0] if k != "object_px"}
        s["iou_worst"] = float(min(r["iou"] for r in rows))
        s["leftover_worst"] = float(max(r["leftover"] for r in rows))
        out[cam] = s
    return out


def _pose_errors(entry: dict, src_ep) -> tuple[list[float], list[float]]:
    """The original's position error (mm) against the sim's, per frame of the spans the chain guessed (holds, rests
    after releases): the chain's, and after erase's render-and-compare fixes."""
    from nerfaug.segment.pose_refine import apply_fixes, segments

    true = src_ep.extras.get("T_world_obj")
    if true is None:
        return [], []
    chain = np.asarray(entry["T_world_obj"])
    fixed = apply_fixes(chain, entry.get("pose_fixes", []))
    ts = [t for t0, t1, _ in segments(entry["grasp_events"], len(chain)) for t in range(t0, t1)]
    err = lambda T: (1000 * np.linalg.norm(T[ts, :3, 3] - true[ts, :3, 3], axis=1)).tolist()
    return err(chain), err(fixed)


def run_task(cfg: EraseBenchConfig, task: str) -> dict:
    from nerfaug.augment.erase import EraseCache, EraseConfig, run_erase
    from nerfaug.bench import lab
    from nerfaug.data.episodes import DatasetReader
    from nerfaug.sim.tasks import get_task

    root = Path(cfg.out) / task
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    demos = _ensure_demos(cfg, task, root)
    gt_root = _ensure_gt(demos, root, task)
    reader = DatasetReader(demos)
    model, train_s = _ensure_model(cfg, reader.meta.object_name, root, lab.capture_depth(task))
    prep_s = time.perf_counter() - t0
    ecfg = EraseConfig(dataset=demos, out=root / "cache", original=model, bg_iters=cfg.bg_iters, threads=cfg.threads,
                       workers=cfg.workers, seed=cfg.seed, static_plate=cfg.static_plate,
                       never_grasped=get_task(task).swap_role == "static",
                       gripper_mjcf=lab.gripper_mjcf(demos) if cfg.gripper_mjcf else None)
    res = run_erase(ecfg)
    cache = EraseCache(root / "cache")
    cache.check_matches(reader)
    gt = DatasetReader(gt_root)
    per_ep, opencv_s, pose_err, fixes = [], {"telea": 0.0, "ns": 0.0}, ([], []), []
    for i in reader.indices:
        src, entry, g = reader.load(i), cache.load(i), gt.load(i)
        for acc, e in zip(pose_err, _pose_errors(entry, src)):
            acc.extend(e)
        fixes += entry["pose_fixes"]
        fills = {}
        for method in opencv_s:
            t1 = time.perf_counter()
            fills[method] = _opencv_fill(entry, src, method, ecfg.fill_grow_px)
            opencv_s[method] += time.perf_counter() - t1
        per_ep.append(_score_episode(entry, g, src, ecfg, fills))
        if i == reader.indices[0]:
            _strip(src, entry, g, Path(cfg.out) / f"{task}_strip.png")
    n = len(reader)
    timings = cache.meta.get("timings_s", {})
    per_episode = (timings.get("masks_s", 0) + timings.get("fill_s", 0)) / n
    fixed = timings.get("occluders_s", 0) + timings.get("background_s", 0)
    return {"task": task, "object": reader.meta.object_name, "episodes": n, "frames": sum(reader.length(i) for i in reader.indices),
            "cameras": list(cache.cameras), "summary": _summary(per_ep), "per_episode": per_ep,
            "erase_timings_s": timings, "erase_resumed": res["resumed"],
            "pose_err_mm": {"chain": _median(pose_err[0]), "fixed": _median(pose_err[1]),
                            "fixed_segments": sum(any(f["delta_m"]) for f in fixes), "segments": len(fixes)},
            "erase_30_demos_s_extrapolated": fixed + 30 * per_episode, "opencv_fill_s": opencv_s,
            "object_nerf_train_s": train_s, "prep_s": prep_s}


def _markdown(results: list[dict], cmd: str) -> str:
    lines = ["# erase benchmark", "", f"`{cmd}`", "",
             "| task | camera | episodes | IoU mean | IoU worst | leftover | PSNR NeRF | PSNR Telea | PSNR NS | PSNR input "
             "| resting: NeRF | resting: Telea | gripper IoU |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        for cam, s in r["summary"].items():
            lines.append(f"| {r['task']} | {cam} | {r['episodes']} | {s['iou']:.3f} | {s['iou_worst']:.3f} | "
                         f"{100 * s['leftover']:.2f} % | {s['psnr_nerf']:.2f} | {s['psnr_telea']:.2f} | "
                         f"{s['psnr_ns']:.2f} | {s['psnr_input']:.2f} | {s['psnr_nerf_resting']:.2f} | "
                         f"{s['psnr_telea_resting']:.2f} | {s['gripper_iou']:.3f} |")
    lines += ["", "| task | masks s | fingers/plates s | background NeRF s | fill s | 30 demos (extrapolated) s "
              "| pose error chain / fixed mm | spans fixed |", "|---|---|---|---|---|---|---|---|"]
    for r in results:
        t, pe = r["erase_timings_s"], r["pose_err_mm"]
        lines.append(f"| {r['task']} | {t.get('masks_s', 0):.1f} | {t.get('occluders_s', 0):.1f} | "
                     f"{t.get('background_s', 0):.1f} | {t.get('fill_s', 0):.1f} | "
                     f"{r['erase_30_demos_s_extrapolated']:.0f} | {pe['chain']:.1f} / {pe['fixed']:.1f} | "
                     f"{pe['fixed_segments']} of {pe['segments']} |")
    lines += ["", "PSNR (dB) inside the ground-truth object mask, fingers excluded, against the empty-scene render; "
              "'resting': frames where the object is not held (held, it hides finger pads that the empty scene shows).",
              "Leftover: ground-truth object pixels outside the erased region.",
              "Pose error: median distance (mm) of the original's position from the sim's over the frames the pose "
              "chain guesses (holds, rests after releases), as the chain puts it and after erase's render-and-compare "
              "fixes (`segment.pose_refine`); spans fixed: those it moved."]
    return "\n".join(lines) + "\n"


def run(cfg: EraseBenchConfig) -> dict:
    """Score mask IoU, leftover pixels and fill PSNR (background NeRF vs OpenCV) per task; print and save."""
    import os

    import torch
    from rich.console import Console
    from rich.table import Table

    os.environ.setdefault("MUJOCO_GL", "egl")
    torch.set_num_threads(cfg.threads)
    Path(cfg.out).mkdir(parents=True, exist_ok=True)
    results = [run_task(cfg, t) for t in cfg.tasks]
    cmd = (f"nerfaug bench erase --out {cfg.out} --tasks {' '.join(cfg.tasks)} --episodes {cfg.episodes} "
           f"--cameras {' '.join(cfg.cameras)} --bg-iters {cfg.bg_iters}"
           + (" --static-plate" if cfg.static_plate else "") + (" --gripper-mjcf" if cfg.gripper_mjcf else ""))
    table = Table(title="erase vs lab ground truth")
    for col in ("task", "cam", "IoU", "worst", "leftover", "PSNR NeRF", "Telea", "NS", "input", "rest NeRF",
                "rest Telea", "grip IoU"):
        table.add_column(col)
    for r in results:
        for cam, s in r["summary"].items():
            table.add_row(r["task"], cam, f"{s['iou']:.3f}", f"{s['iou_worst']:.3f}", f"{100 * s['leftover']:.2f}%",
                          f"{s['psnr_nerf']:.2f}", f"{s['psnr_telea']:.2f}", f"{s['psnr_ns']:.2f}",
                          f"{s['psnr_input']:.2f}", f"{s['psnr_nerf_resting']:.2f}", f"{s['psnr_telea_resting']:.2f}",
                          f"{s['gripper_iou']:.3f}")
    Console().print(table)
    doc = {"command": cmd, "config": {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(cfg).items()},
           "results": results}
    (Path(cfg.out) / "erase_bench.json").write_text(json.dumps(doc, indent=2, default=str))
    (Path(cfg.out) / "erase_bench.md").write_text(_markdown(results, cmd))
    return doc
