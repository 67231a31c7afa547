"""`nerfaug bench object`: object NeRFs on lab captures of real scanned objects, scored against the lab's
object-only ground truth on the held-out views (every 8th).

Per object: a clean run (held-out PSNR/SSIM/IoU vs training time, render fps, peak memory), and the same run with
the training cameras perturbed by 5 mm / 1 degree (RMS of the translation and rotation norms; per-axis sigmas
5/sqrt(3) mm and 1/sqrt(3) degree), with and without pose refinement. Held-out cameras stay exact, so a run that does not fix its cameras
shows it. PSNR is over the whole 128x128 frame on premultiplied colour (both images composited over black).
"""

from __future__ import annotations

import dataclasses
import math
import resource
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from nerfaug.bench.report import markdown_table, save_json, save_png, write_atomic
from nerfaug.geometry.se3 import R_to_rotvec, inv_T, sample_pose_noise, se3_exp

HEADER = ["object", "run", "PSNR dB", "SSIM", "IoU", "PSNR in mask", "t(30 dB) s", "steps", "train s", "fps",
          "pose err mm/deg"]


@dataclass
class ObjectBenchConfig:
    """Object NeRF benchmark on the MuJoCo lab."""

    out: Path = Path("runs/bench/object")
    """Output directory (captures are cached under out/captures)."""
    objects: tuple[str, ...] = ("orange_juice", "blue_ketchup", "popcorn")
    """Lab objects (real HOPE scans) to capture and learn."""
    views: int = 100
    """Views per capture."""
    size: int = 128
    """Image width and height."""
    seconds: float = 60.0
    """Training budget per run (seconds of optimisation)."""
    noise_t_mm: float = 5.0
    """Translation noise of the noisy-pose runs (RMS norm, mm)."""
    noise_r_deg: float = 1.0
    """Rotation noise of the noisy-pose runs (RMS angle, degrees)."""
    noisy: bool = True
    """Also run with noisy poses (with and without refinement)."""
    curve_every_s: float = 5.0
    """Evaluate the held-out views every this many seconds of training (for the PSNR-vs-time curve)."""
    threads: int = 2
    """torch CPU threads."""
    device: str = "cpu"
    """Torch device."""
    seed: int = 0
    """Seed of training and of the pose noise."""


def _capture(cfg: ObjectBenchConfig, name: str):
    from nerfaug.data.capture import read_capture
    from nerfaug.sim.capture import CaptureConfig, capture

    path = cfg.out / "captures" / name
    if not (path / "transforms.json").is_file():
        capture(CaptureConfig(out=path, object=name, views=cfg.views, width=cfg.size, height=cfg.size,
                              overwrite=True))
    return path, read_capture(path)


def _noisy(capture, train_idx: np.ndarray, cfg: ObjectBenchConfig):
    rng = np.random.default_rng(cfg.seed + 1)
    noise = sample_pose_noise(rng, len(train_idx), cfg.noise_t_mm / 1000 / math.sqrt(3),
                              math.radians(cfg.noise_r_deg) / math.sqrt(3))
    T = capture.T_world_cam.copy()
    T[train_idx] = T[train_idx] @ noise
    return dataclasses.replace(capture, T_world_cam=T, names=list(capture.names))


def _pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Mean camera-centre error (mm) and rotation error (deg)."""
    dt = np.linalg.norm(T_est[:, :3, 3] - T_true[:, :3, 3], axis=1).mean() * 1000
    dr = np.degrees(np.linalg.norm(R_to_rotvec(np.swapaxes(T_est[:, :3, :3], 1, 2) @ T_true[:, :3, :3]), axis=1))
    return float(dt), float(dr.mean())


def _one_run(cfg, name, run, train_cap, eval_cap, gt, frames, pose_refine):
    from nerfaug.nerf.evaluate import evaluate_views
    from nerfaug.nerf.train import ObjectTrainConfig, train_object

    curve = []

    def on_eval(step, seconds, model):
        r = evaluate_views(model, eval_cap, frames, gt)
        curve.append({"seconds": round(seconds, 2), "step": step, "psnr_rgba": r["psnr_rgba"], "iou": r["iou"]})

    tcfg = ObjectTrainConfig(steps=100000, seconds=cfg.seconds, seed=cfg.seed, device=cfg.device,
                             pose_refine=pose_refine, progress=False)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    model = train_object(train_cap, tcfg, None, callback=on_eval, callback_every_s=cfg.curve_every_s)
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    res = evaluate_views(model, eval_cap, frames, gt)
    tr = model.provenance["train"]
    curve.append({"seconds": tr["seconds"], "step": tr["steps"], "psnr_rgba": res["psnr_rgba"], "iou": res["iou"]})
    fps = _render_fps(model, eval_cap, frames)
    out = {"object": name, "run": run, "psnr_rgba": res["psnr_rgba"], "ssim": res["ssim"], "iou": res["iou"],
           "psnr_masked": res["psnr_masked"], "steps": tr["steps"], "train_seconds": tr["seconds"],
           "render_fps": fps, "peak_rss_mb": rss1 / 1024, "rss_growth_mb": (rss1 - rss0) / 1024,
           "seconds_to_30db": next((c["seconds"] for c in curve if c["psnr_rgba"] >= 30), None),
           "curve": curve, "extent_m": model.extent.tolist(), "per_frame": res["per_frame"]}
    if pose_refine and train_cap is not eval_cap and tr["pose_corrections"].get("enabled"):
        xi = np.asarray(tr["pose_corrections"]["xi_camera_frame"])
        tidx = np.asarray(model.provenance["capture"]["train_frames"])
        out["pose_error_before"] = _pose_error(train_cap.T_world_cam[tidx], eval_cap.T_world_cam[tidx])
        out["pose_error_after"] = _pose_error(train_cap.T_world_cam[tidx] @ se3_exp(xi), eval_cap.T_world_cam[tidx])
    elif train_cap is not eval_cap:
        tidx = np.asarray(model.provenance["capture"]["train_frames"])
        out["pose_error_before"] = out["pose_error_after"] = _pose_error(train_cap.T_world_cam[tidx],
                                                                          eval_cap.T_world_cam[tidx])
    return out, model


def _render_fps(model, capture, frames, repeats: int = 3) -> float:
    """Frames per second rendering the held-out views as one batch (median of `repeats`)."""
    T = inv_T(model.T_world_obj_capture) @ capture.T_world_cam[frames]
    model.render(capture.intrinsics[0], T[:1])  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.render(capture.intrinsics[0], T)
        times.append(time.perf_counter() - t0)
    return len(frames) / float(np.median(times))


def _curve_png(path: Path, runs: list[dict], seconds: float) -> None:
    """PSNR (dB) against training time (s), one polyline per run, drawn with OpenCV."""
    import cv2

    W, H, m = 720, 420, 50
    img = np.full((H, W, 3), 255, np.uint8)
    lo, hi = 10.0, 40.0
    x = lambda s: int(m + (W - 2 * m) * min(s, seconds * 1.05) / (seconds * 1.05))  # noqa: E731
    y = lambda p: int(H - m - (H - 2 * m) * (np.clip(p, lo, hi) - lo) / (hi - lo))  # noqa: E731
    cv2.rectangle(img, (m, m), (W - m, H - m), (0, 0, 0), 1)
    for p in range(int(lo), int(hi) + 1, 5):
        cv2.line(img, (m, y(p)), (W - m, y(p)), (225, 225, 225) if p != 30 else (120, 120, 255), 1)
        cv2.putText(img, f"{p}", (8, y(p) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    for s in range(0, int(seconds) + 1, 10):
        cv2.putText(img, f"{s}s", (x(s) - 8, H - m + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    colours = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
               (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
    for k, r in enumerate(runs):
        c = colours[k % len(colours)][::-1]
        pts = np.array([[x(p["seconds"]), y(p["psnr_rgba"])] for p in r["curve"]], np.int32)
        cv2.polylines(img, [pts], False, c, 2)
        cv2.putText(img, f"{r['object']} {r['run']}", (W - m - 200, m + 16 + 16 * k), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4, c, 1)
    cv2.putText(img, "held-out RGBA PSNR (dB) vs training time", (m, m - 15), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (0, 0, 0), 1)
    save_png(path, img)


def run(cfg: ObjectBenchConfig) -> dict:
    from rich.console import Console
    from rich.table import Table

    from nerfaug.nerf.evaluate import load_gt_rgba
    from nerfaug.nerf.train import split_frames

    torch.set_num_threads(cfg.threads)
    cfg.out.mkdir(parents=True, exist_ok=True)
    rows, runs = [], []
    for name in cfg.objects:
        path, cap = _capture(cfg, name)
        train_idx, frames = split_frames(len(cap.images), 8)
        gt = load_gt_rgba(path, cap.names, frames)
        if gt is None:
            raise FileNotFoundError(f"{path}: no gt_object_rgba/ ground truth (re-capture with `nerfaug sim capture`)")
        plan = [("clean", cap, True)] + ([("clean, no refine", cap, False)] if name == cfg.objects[0] else [])
        if cfg.noisy:
            noisy = _noisy(cap, train_idx, cfg)
            plan += [("noisy+refine", noisy, True), ("noisy, no refine", noisy, False)]
        for run_name, train_cap, refine in plan:
            r, model = _one_run(cfg, name, run_name, train_cap, cap, gt, frames, refine)
            runs.append(r)
            if run_name == "clean":
                model.save(cfg.out / "models" / name)
            err = r.get("pose_error_after")
            rows.append([name, run_name, r["psnr_rgba"], r["ssim"], r["iou"], r["psnr_masked"],
                         "-" if r["seconds_to_30db"] is None else r["seconds_to_30db"], r["steps"],
                         r["train_seconds"], r["render_fps"],
                         "-" if err is None else f"{r['pose_error_before'][0]:.1f}/{r['pose_error_before'][1]:.2f}"
                                                 f" -> {err[0]:.1f}/{err[1]:.2f}"])
            print(f"{name} {run_name}: psnr {r['psnr_rgba']:.2f} iou {r['iou']:.3f} fps {r['render_fps']:.0f}",
                  flush=True)
    clean = [r for r in runs if r["run"] == "clean"]
    summary = {"mean_psnr_clean": float(np.mean([r["psnr_rgba"] for r in clean])),
               "min_psnr_clean": float(np.min([r["psnr_rgba"] for r in clean])),
               "min_iou_clean": float(np.min([r["iou"] for r in clean])),
               "min_render_fps": float(np.min([r["render_fps"] for r in runs])),
               "peak_rss_mb": float(max(r["peak_rss_mb"] for r in runs))}
    result = {"config": {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(cfg).items()},
              "device": cfg.device, "threads": cfg.threads, "summary": summary, "runs": runs,
              "metric": "PSNR over the whole frame of premultiplied colour (both over black) vs the lab's "
                        "object-only render; IoU of alpha > 0.5; held-out views = every 8th frame"}
    save_json(cfg.out / "object_bench.json", result)
    md = markdown_table(HEADER, rows)
    write_atomic(cfg.out / "object_bench.md", f"# Object NeRF benchmark\n\n{result['metric']}.\n\n{md}\n\n"
                 f"Summary: {summary}\n\nReproduce: `nerfaug bench object --out {cfg.out}`\n")
    _curve_png(cfg.out / "psnr_vs_time.png", runs, cfg.seconds)
    table = Table(title="object NeRF (held-out views)")
    for h in HEADER:
        table.add_column(h)
    for r in rows:
        table.add_row(*[f"{v:.3g}" if isinstance(v, float) else str(v) for v in r])
    Console().print(table)
    return result
