"""`nerfaug object train|render|eval`: each takes one flat dataclass config (field docstrings are its --help)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from nerfaug.geometry.camera import intrinsics_from_fovy
from nerfaug.geometry.se3 import make_T


@dataclass
class TrainArgs:
    """Learn an object NeRF from a capture (nerfstudio transforms.json) and the object's ROI."""

    capture: Annotated[Path, tyro.conf.Positional]
    """Capture directory (or its transforms.json)."""
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))]
    """Output model directory (model.safetensors + config.json; train_state/ for resuming)."""
    roi: Path | None = None
    """ROI json (box_min, box_max, support_z in the capture world); default: the capture's roi.json."""
    steps: int = 2000
    """Maximum optimisation steps."""
    seconds: float = 60.0
    """Training time budget in seconds (0 = none)."""
    resolution: int = 0
    """Resample frames whose longer side exceeds this (0 = native)."""
    seed: int = 0
    """Seed of initialisation and ray sampling."""
    device: str = "cpu"
    """Torch device."""
    use_masks: bool = True
    """Use the capture's masks when it has them."""
    masks_from_depth: bool = True
    """An RGB-D capture without masks: take them from depth (ROI box points above the support plane)."""
    depth_mask_height_m: float = 0.002
    """Height above the support plane (metres) from which a depth point is the object."""
    pose_refine: bool = True
    """Learn per-frame camera corrections."""
    resume: bool = True
    """Continue from out/train_state when it matches this capture and these settings."""


def train(args: Annotated[TrainArgs, tyro.conf.OmitArgPrefixes]) -> Path:
    from nerfaug.data.capture import ROI, read_capture
    from nerfaug.nerf.train import ObjectTrainConfig, train_object

    capture = read_capture(args.capture)
    if args.roi is not None:
        from nerfaug.data.errors import CaptureError

        try:
            roi = json.loads(Path(args.roi).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise CaptureError(f"{args.roi}: field 'roi': unreadable ({e}), expected a roi.json") from None
        capture.roi = ROI.from_dict(roi, str(args.roi))
    if capture.roi is None:
        raise SystemExit(f"nerfaug object train: {args.capture} has no roi.json; pass --roi ROI.json")
    cfg = ObjectTrainConfig(steps=args.steps, seconds=args.seconds, resolution=args.resolution, seed=args.seed,
                            device=args.device, use_masks=args.use_masks, pose_refine=args.pose_refine,
                            masks_from_depth=args.masks_from_depth, depth_mask_height_m=args.depth_mask_height_m)
    model = train_object(capture, cfg, args.out, resume=args.resume, source=str(Path(args.capture).resolve()))
    lo, hi = model.bbox
    print(f"object model -> {args.out}  extent {np.round(hi - lo, 4).tolist()} m, "
          f"{model.provenance['train']['steps']} steps in {model.provenance['train']['seconds']:.1f} s")
    return Path(args.out)


def look_at_T(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """OpenCV T_obj_cam at `eye` looking at `target`, z up."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / max(np.linalg.norm(x), 1e-9) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0.0, 0.0])
    return make_T(np.stack([x, np.cross(z, x), z], axis=1), eye)


def turntable_poses(model, n: int, elevation_deg: float, fovy_deg: float, fill: float = 0.7) -> np.ndarray:
    lo, hi = model.bbox
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    dist = radius / math.tan(math.radians(fovy_deg) / 2) / fill
    el = math.radians(elevation_deg)
    return np.stack([look_at_T(centre + dist * np.array([math.cos(el) * math.cos(a), math.cos(el) * math.sin(a),
                                                         math.sin(el)]), centre)
                     for a in np.linspace(0, 2 * math.pi, n, endpoint=False)])


@dataclass
class RenderArgs:
    """Render a turntable preview (GIF, or MP4 when imageio-ffmpeg is installed) of an object model."""

    model: Annotated[Path, tyro.conf.Positional]
    """Object model directory."""
    turntable: Path = Path("turntable.gif")
    """Output file (.gif or .mp4)."""
    frames: int = 48
    """Frames in one turn."""
    size: int = 256
    """Image width and height (pixels)."""
    elevation_deg: float = 25.0
    """Camera elevation above the support plane (degrees)."""
    fps: int = 16
    """Playback frame rate."""
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Colour the object is composited over (eq. 4 with a constant I_bg)."""
    device: str = "cpu"
    """Torch device."""


def render(args: Annotated[RenderArgs, tyro.conf.OmitArgPrefixes]) -> Path:
    import imageio.v2 as imageio

    from nerfaug.nerf.model import ObjectModel

    model = ObjectModel.load(args.model, args.device)
    intr = intrinsics_from_fovy(args.size, args.size, 40.0)
    rgb, alpha, _ = model.render(intr, turntable_poses(model, args.frames, args.elevation_deg, 40.0))
    bg = np.asarray(args.background, dtype=np.float32)
    a = alpha.cpu().numpy()[..., None]
    frames = (np.clip(rgb.cpu().numpy() * a + bg * (1 - a), 0, 1) * 255).astype(np.uint8)
    args.turntable.parent.mkdir(parents=True, exist_ok=True)
    if args.turntable.suffix.lower() == ".gif":
        imageio.mimsave(args.turntable, list(frames), duration=1000 / args.fps, loop=0)
    else:
        imageio.mimsave(args.turntable, list(frames), fps=args.fps)
    print(f"turntable ({args.frames} frames, {args.size}x{args.size}) -> {args.turntable}")
    return args.turntable


@dataclass
class EvalArgs:
    """Score an object model on a capture's held-out views: PSNR (premultiplied RGBA), SSIM, mask IoU."""

    model: Annotated[Path, tyro.conf.Positional]
    """Object model directory."""
    capture: Annotated[Path, tyro.conf.Positional]
    """Capture directory: ground truth from gt_object_rgba/ if present, else from its masks."""
    all_frames: bool = False
    """Score every frame, not only the held-out ones."""
    out: Path | None = None
    """Also write the metrics as JSON here."""
    device: str = "cpu"
    """Torch device."""


def evaluate(args: Annotated[EvalArgs, tyro.conf.OmitArgPrefixes]) -> dict:
    from nerfaug.data.capture import read_capture
    from nerfaug.nerf.evaluate import evaluate_views, holdout_frames, load_gt_rgba
    from nerfaug.nerf.model import ObjectModel

    model = ObjectModel.load(args.model, args.device)
    capture = read_capture(args.capture)
    frames = np.arange(len(capture.images)) if args.all_frames else holdout_frames(model, capture)
    cap_dir = Path(args.capture) if Path(args.capture).is_dir() else Path(args.capture).parent
    res = evaluate_views(model, capture, frames, load_gt_rgba(cap_dir, capture.names, frames))
    summary = {k: round(res[k], 4) for k in ("psnr_rgba", "ssim", "iou", "psnr_masked", "render_fps")}
    print(json.dumps({"frames": len(frames), **summary}))
    if args.out is not None:
        from nerfaug.data.atomic import write_json_atomic

        write_json_atomic(args.out, res)
    return res


COMMANDS = {"train": train, "render": render, "eval": evaluate}
