"""The naive 2D baseline NeRF-Aug is compared with: paste a capture photo of the novel object over the original.

Per frame: take the capture view whose direction (object centre -> camera, in the object's frame) is closest
to the frame's `T_obj_cam`, cut the object out of that photo with a mask, scale the cut-out to fit the
bounding box of the original object's mask (aspect kept, centred) and alpha-blend it over the *original* frame.
No inpainting (what the cut-out does not cover still shows the original object), no 3D pose (the view is the
nearest of the capture's, its in-plane roll and perspective are the capture camera's), no finger occlusion.

Which mask cuts the object out: the capture's own masks (`mask_path` in transforms.json) when it has them,
otherwise the object NeRF's alpha rendered at that capture view; `CaptureCrops.mask_source` says which. The
lab's `gt_masks/` are ground truth for evaluation and are never used here.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from nerfaug.geometry.se3 import inv_T


class EmptyMaskError(ValueError):
    """A mask that should locate an object has no object pixels."""


@dataclasses.dataclass
class CaptureCrops:
    """Cut-outs of the novel object from its capture views (views with an empty mask are left out)."""

    dirs_obj: np.ndarray
    """[N, 3] unit vectors from the object's centre to each capture camera, in the object's canonical frame."""
    rgb: list[np.ndarray]
    """N tight crops, uint8 [h, w, 3] (the capture's photo pixels)."""
    mask: list[np.ndarray]
    """N masks of the crops, uint8 [h, w] (255 = object, soft edges where the NeRF's alpha is soft)."""
    view_index: np.ndarray
    """[N] index of each crop's frame in the capture."""
    centre_obj: np.ndarray
    """[3] the object's centre (its box centre) in its canonical frame, metres."""
    mask_source: str
    """'capture masks (mask_path)' or 'object NeRF alpha at the capture view'."""


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(y0, y1, x0, x1), end exclusive, of mask > 0; None when empty."""
    ys, xs = np.nonzero(mask)
    if not len(ys):
        return None
    return int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1


def capture_crops(capture, model, batch: int = 16) -> CaptureCrops:
    """Cut the object out of every capture view. capture: nerfaug.data.capture.Capture; model: the object's
    ObjectModel (its canonical frame `T_world_obj_capture`, and its alpha when the capture has no masks)."""
    import torch

    T_obj_cam = inv_T(model.T_world_obj_capture) @ np.asarray(capture.T_world_cam, dtype=np.float64)
    lo, hi = model.bbox
    centre = 0.5 * (np.asarray(lo) + np.asarray(hi))
    if capture.masks is not None:
        masks, source = np.asarray(capture.masks, dtype=np.uint8), "capture masks (mask_path)"
    else:
        source, masks = "object NeRF alpha at the capture view", np.zeros(capture.images.shape[:3], np.uint8)
        for s in range(0, len(T_obj_cam), batch):
            idx = list(range(s, min(s + batch, len(T_obj_cam))))
            groups = [idx] if all(capture.intrinsics[i] == capture.intrinsics[idx[0]] for i in idx) else [[i] for i in idx]
            for g in groups:
                with torch.no_grad():
                    _, alpha, _ = model.render(capture.intrinsics[g[0]], T_obj_cam[g])
                masks[g] = (alpha.clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)
    dirs, rgbs, ms, keep = [], [], [], []
    for i in range(len(T_obj_cam)):
        box = _bbox(masks[i] > 127)
        if box is None:
            continue
        y0, y1, x0, x1 = box
        d = T_obj_cam[i, :3, 3] - centre
        dirs.append(d / max(np.linalg.norm(d), 1e-12))
        rgbs.append(np.ascontiguousarray(capture.images[i, y0:y1, x0:x1]))
        ms.append(np.ascontiguousarray(masks[i, y0:y1, x0:x1]))
        keep.append(i)
    if not keep:
        raise EmptyMaskError(f"capture_crops: no capture view has object pixels in its mask ({source}); check the "
                             "capture's masks or the object model")
    return CaptureCrops(np.stack(dirs), rgbs, ms, np.asarray(keep), centre, source)


def pick_view(crops: CaptureCrops, T_obj_cam: np.ndarray) -> int:
    """Index into `crops` of the view whose direction is closest (largest cosine) to the camera of T_obj_cam [4, 4]."""
    d = np.asarray(T_obj_cam, dtype=np.float64)[:3, 3] - crops.centre_obj
    return int(np.argmax(crops.dirs_obj @ (d / max(np.linalg.norm(d), 1e-12))))


def paste_2d(frame: np.ndarray, mask_orig: np.ndarray, crop_rgb: np.ndarray, crop_mask: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Paste a cut-out into the bounding box of the original object's mask, scaled to fit (aspect kept, centred).

    frame: uint8 [H, W, 3]; mask_orig: uint8 [H, W] (> 127 = original object) or bool; crop_rgb: uint8
    [h, w, 3]; crop_mask: uint8 [h, w] (255 = object; soft values blend). Returns (new frame uint8 [H, W, 3],
    the pasted object's mask uint8 [H, W]). Pixels outside the box are never changed. Raises EmptyMaskError
    when mask_orig or crop_mask has no object pixels, ValueError on bad shapes or dtypes.
    """
    import cv2

    frame, mask_orig = np.asarray(frame), np.asarray(mask_orig)
    crop_rgb, crop_mask = np.asarray(crop_rgb), np.asarray(crop_mask)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"paste_2d: frame must be uint8 [H, W, 3], got {frame.dtype} {frame.shape}")
    if mask_orig.shape != frame.shape[:2]:
        raise ValueError(f"paste_2d: mask_orig must be [H, W] = {frame.shape[:2]}, got {mask_orig.shape}")
    if crop_rgb.ndim != 3 or crop_rgb.shape[2] != 3 or crop_rgb.dtype != np.uint8 or crop_mask.shape != crop_rgb.shape[:2]:
        raise ValueError(f"paste_2d: need crop_rgb uint8 [h, w, 3] and crop_mask [h, w], got {crop_rgb.dtype} "
                         f"{crop_rgb.shape} and {crop_mask.shape}")
    box = _bbox(mask_orig if mask_orig.dtype == bool else mask_orig > 127)
    if box is None:
        raise EmptyMaskError("paste_2d: mask_orig has no object pixels (the original object is not visible in this "
                             "frame), so there is no box to paste into")
    tight = _bbox(crop_mask > 0)
    if tight is None:
        raise EmptyMaskError("paste_2d: crop_mask has no object pixels; nothing to paste")
    y0, y1, x0, x1 = box
    cy0, cy1, cx0, cx1 = tight
    rgb = crop_rgb[cy0:cy1, cx0:cx1].astype(np.float32)
    alpha = crop_mask[cy0:cy1, cx0:cx1].astype(np.float32) / 255.0
    bh, bw, ch, cw = y1 - y0, x1 - x0, cy1 - cy0, cx1 - cx0
    s = min(bw / cw, bh / ch)
    nw, nh = min(bw, max(1, round(cw * s))), min(bh, max(1, round(ch * s)))
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    rgb = cv2.resize(rgb, (nw, nh), interpolation=interp).reshape(nh, nw, 3)
    alpha = np.clip(cv2.resize(alpha, (nw, nh), interpolation=interp).reshape(nh, nw), 0.0, 1.0)
    oy, ox = y0 + (bh - nh) // 2, x0 + (bw - nw) // 2
    out = frame.copy()
    under = out[oy:oy + nh, ox:ox + nw].astype(np.float32)
    a = alpha[..., None]
    out[oy:oy + nh, ox:ox + nw] = np.clip(rgb * a + under * (1 - a) + 0.5, 0, 255).astype(np.uint8)
    mask = np.zeros(frame.shape[:2], np.uint8)
    mask[oy:oy + nh, ox:ox + nw] = (alpha * 255 + 0.5).astype(np.uint8)
    return out, mask


def baseline_episode(frames: np.ndarray, mask_object: np.ndarray, T_obj_cam: np.ndarray, crops: CaptureCrops
                     ) -> tuple[np.ndarray, np.ndarray, dict]:
    """The 2D baseline for one camera of one episode.

    frames: uint8 [T, H, W, 3] (the original demo); mask_object: uint8 [T, H, W] (the original object's mask,
    e.g. the erase cache's); T_obj_cam: [T, 4, 4]. Frames where the original is not visible are left as they are
    (nothing to paste into) and listed in info["skipped"]. Returns (frames, masks uint8 [T, H, W], info with
    'pasted' (count), 'skipped' [(t, reason)], 'views' (capture frame index per frame, -1 when skipped),
    'mask_source').
    """
    frames, mask_object = np.asarray(frames), np.asarray(mask_object)
    if frames.ndim != 4 or mask_object.shape != frames.shape[:3] or len(T_obj_cam) != len(frames):
        raise ValueError(f"baseline_episode: frames {frames.shape}, mask_object {mask_object.shape} and T_obj_cam "
                         f"{np.shape(T_obj_cam)} must be [T, H, W, 3], [T, H, W], [T, 4, 4]")
    out, masks = frames.copy(), np.zeros(frames.shape[:3], np.uint8)
    views, skipped = np.full(len(frames), -1), []
    for t in range(len(frames)):
        k = pick_view(crops, T_obj_cam[t])
        try:
            out[t], masks[t] = paste_2d(frames[t], mask_object[t], crops.rgb[k], crops.mask[k])
        except EmptyMaskError as e:
            skipped.append((t, str(e).split(" (")[0]))
            continue
        views[t] = int(crops.view_index[k])
    return out, masks, {"pasted": int(len(frames) - len(skipped)), "skipped": skipped, "views": views.tolist(),
                        "mask_source": crops.mask_source}


def _baseline_meta(reader, cache, model, model_path, capture_dir, mask_source: str):
    """The source dataset's meta with the novel object's name and a provenance record (like the augment stage's),
    so resuming into a dataset made from other inputs fails in DatasetWriter instead of mixing them."""
    import nerfaug
    from nerfaug.augment import model_info

    prov = {"stage": "baseline2d", "code_version": nerfaug.__version__,
            "source_dataset": str(Path(reader.root).resolve()), "source_hash": reader.hash(),
            "object_model": str(Path(model_path).resolve()), "object_model_hash": model_info.content_hash(model_path),
            "capture": str(Path(capture_dir).resolve()), "erase_cache_key": cache.key, "mask_source": mask_source}
    extra = {**reader.meta.extra, "provenance": prov, "original_object_name": reader.meta.object_name}
    return dataclasses.replace(reader.meta, object_name=model_info.model_name(model, model_path), extra=extra)


def write_baseline_dataset(demos, erase_cache, capture, model, out, device: str = "cpu") -> dict:
    """The 2D baseline as an episode dataset, in the augment stage's format (see augment.pipeline).

    demos: dataset directory; erase_cache: its erase cache (the original's masks and T_world_obj); capture: the
    novel object's capture directory; model: its ObjectModel directory (canonical frame; alpha when the capture
    has no masks); out: the new dataset's directory. Every episode keeps its actions, proprio, poses and extras;
    each camera's frames become `baseline_episode`'s and its mask is stored as `mask_novel_<cam>` (the name the
    augment stage uses). One atomic file per episode (DatasetWriter), so a rerun resumes; the inputs are only
    read. Returns {out, episodes_written, episodes_already_done, frames_pasted, frames_skipped, seconds}.
    """
    import time

    from nerfaug.augment import model_info
    from nerfaug.augment.erase_cache import EraseCache
    from nerfaug.augment.trajectory import T_obj_cam_per_camera
    from nerfaug.data.capture import read_capture
    from nerfaug.data.episodes import DatasetReader, DatasetWriter
    from nerfaug.nerf.model import ObjectModel

    t0 = time.perf_counter()
    reader, cache = DatasetReader(demos), EraseCache(erase_cache)
    cache.check_matches(reader)
    missing = sorted({c.name for c in reader.meta.cameras} - set(cache.cameras))
    if missing:
        raise ValueError(f"write_baseline_dataset: the erase cache {erase_cache} has no masks for cameras {missing}; "
                         "erase those cameras too (or record the demos without them)")
    obj = ObjectModel.load(model, device=device)
    model_info.check_scale(obj, model)
    crops = capture_crops(read_capture(capture), obj)
    writer = DatasetWriter(out, _baseline_meta(reader, cache, obj, model, capture, crops.mask_source))
    todo = [i for i in reader.indices if i not in set(writer.indices)]
    pasted = skipped = 0
    for i in todo:
        ep, entry = reader.load(i), cache.load(i)
        T_obj_cam = T_obj_cam_per_camera(reader.meta, ep, entry["T_world_obj"])
        frames, extras = {}, dict(ep.extras)
        for cam in ep.frames:
            frames[cam], extras[f"mask_novel_{cam}"], info = baseline_episode(
                ep.frames[cam], entry["mask_object"][cam], T_obj_cam[cam], crops)
            pasted, skipped = pasted + info["pasted"], skipped + len(info["skipped"])
        writer.add(dataclasses.replace(ep, frames=frames, extras=extras), index=i)
    return {"out": str(out), "episodes_written": len(todo), "episodes_already_done": len(reader.indices) - len(todo),
            "frames_pasted": pasted, "frames_skipped": skipped, "seconds": time.perf_counter() - t0}
