"""The erase stage's steps, each a function of arrays and models (the order lives in `augment.erase`).

1. `episode_masks`: pose chain (eq. 1-3) and first-pass object masks of one episode, every camera; with the
   gripper's MJCF also the gripper rendered in every camera (what of it stands in front of the object, and its depth).
2. `fit_occluders`: finger masks of wrist cameras (still pixels not explained by the object) and background
   plates of static cameras, from frames of all episodes (without the MJCF these are also the occluder masks).
3. `fit_background`: the background NeRF on all frames with object and gripper pixels left out; with the MJCF's
   shadow-casting light, on the table lit (the gripper's moving shadow divided out where a ray test finds it).
4. `erase_episode`: final masks and object-free frames of one episode (a lit background's fill takes each frame's
   gripper shadow back: `shadow_fill`).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from nerfaug.augment import trajectory
from nerfaug.geometry.pose_chain import T_obj_cam as chain_T_obj_cam
from nerfaug.inpaint.background import BackgroundModel, auto_box, render_rays_fast
from nerfaug.inpaint.harmonise import harmonise
from nerfaug.inpaint.opencv_fill import fill_opencv
from nerfaug.inpaint.plate import estimate_plate
from nerfaug.inpaint.train import RayGroup, RaySet, train_background, unit_rays_cam
from nerfaug.segment.fingers import finger_layers
from nerfaug.segment.gripper import GripperModel, estimate_gripper_model, robot_masks
from nerfaug.segment.object_masks import masks_from_model, nearer_plate, plate_error, shows_plate
from nerfaug.segment.pose_refine import refine_trajectory
from nerfaug.segment.prompt import roi_boxes, segment_prompt, track
from nerfaug.segment.refine import _disk, feather


_RING_PX = 3  # harmonise's ring around the hole


def held_mask(events, T: int) -> np.ndarray:
    held = np.zeros(T, bool)
    for e in events:
        if e.attached:
            held[e.t_grasp:e.t_release] = True
    return held


def episode_masks(meta, ep, i: int, cfg, model=None, radius_m: float = 0.05, prompts: dict | None = None,
                  sam=None, robot: dict | None = None) -> dict:
    """-> {"T_world_obj", "grasp_events", "mask": {cam: uint8 soft}, "front": {cam: uint8 {0, 1}} (in front of the
    object: `front_of_object`, never-grasped objects only),
    "gain": {cam: float32 [T]} (the original's exposure gain; 1 without its model), "gain_lit" (the same with the
    gripper's shadow divided out; = gain without the gripper's MJCF or its light), "shadow": {cam: uint8 [T, H, W]}
    (the original's cast shadow on the table; empty without the MJCF's light): `original_light`,
    "depth": {cam: float16 [T, H, W]} (the original's rendered z-depth on its silhouette, metres; 0 off it and
    without its model), "render_err": {cam: uint8 [T, H, W]} (`ModelMasks.render_err`; 255 without the model),
    "robot": {cam: uint8 {0, 255}}, "robot_depth": {cam: float16 metres}, "robot_behind": {cam: uint8 [T, H, W, 3]}
    (with `robot`, {cam: GripperRenderer}: the gripper's pixels in front of the object (`in_front`; all of them
    without the object's model), their z-depth, and its rendered colour where the object hid it (0 elsewhere:
    what the object-free frame shows there); empty without)}."""
    where = f"episode {i}"
    T_wo, events = trajectory.object_trajectory(meta, ep, cfg.grasp(), where)
    poses = trajectory.camera_poses(meta, ep.T_world_gripper)
    held = held_mask(events, len(T_wo))
    rendered = {c.name: robot[c.name].render(ep.T_world_gripper, ep.gripper_opening, colour=cfg.restore_fingers,
                                              whole=True) for c in meta.cameras} if robot is not None else {}
    T_seen, fixes = T_wo, []
    if model is not None and cfg.refine_pose_m > 0:
        cams = [(c.intrinsics, ep.frames[c.name], poses[c.name], rendered[c.name][0] if rendered else None)
                for c in meta.cameras]
        T_seen, fixes = refine_trajectory(model, cams, T_wo, events, cfg.refine_options(), device=cfg.device)
    out = {"T_world_obj": T_wo, "grasp_events": events, "pose_fixes": fixes, "mask": {}, "front": {}, "gain": {},
           "gain_lit": {}, "depth": {}, "render_err": {}, "robot": {}, "robot_depth": {}, "robot_behind": {}}
    renders = {}
    for cam in meta.cameras:
        frames, intr = ep.frames[cam.name], cam.intrinsics
        T_oc = chain_T_obj_cam(T_seen, poses[cam.name])
        occ = occ_depth = None
        if robot is not None:
            whole, rgb, occ_depth = rendered[cam.name]
            occ = whole.astype(np.uint8) * 255
        if model is not None:
            mm = renders[cam.name] = masks_from_model(model, intr, frames, T_oc, held, radius_m, cfg.mask_options(),
                                                      occluders=occ, device=cfg.device, occluder_depth=occ_depth)
            m, front, gain, occ, depth, render_err = mm.mask, mm.front, mm.gain, mm.occluders, mm.depth, mm.render_err
        else:
            gain = np.ones(len(frames), np.float32)
            m = _prompt_masks(frames, intr, T_oc, cfg, (prompts or {}).get(i, {}).get(cam.name), sam,
                              f"{where}, camera {cam.name!r}")
            front, depth = np.zeros(m.shape, np.uint8), np.zeros(m.shape, np.float32)
            render_err = np.full(m.shape, 255, np.uint8)
        out["mask"][cam.name], out["front"][cam.name], out["gain"][cam.name] = m, front, gain
        out["depth"][cam.name], out["render_err"][cam.name] = depth.astype(np.float16), render_err
        if occ is not None:
            out["robot"][cam.name] = occ
            out["robot_depth"][cam.name] = np.where(occ > 0, occ_depth, 0).astype(np.float16)
            out["robot_behind"][cam.name] = np.where((whole & (occ == 0))[..., None], rgb, 0).astype(np.uint8)
    out["gain_lit"], out["shadow"] = dict(out["gain"]), {}
    if renders and robot is not None:
        whole = {c: rendered[c][0] for c in rendered}
        lit = original_light(meta, ep, robot, model, renders, out, poses, T_seen, whole)
        if lit is not None:
            out["gain_lit"].update(lit[0])
            out["shadow"] = lit[1]
    return out


def original_light(meta, ep, robot: dict, model, renders: dict, stage: dict, poses: dict, T_world_obj,
                   gripper_whole: dict) -> tuple[dict, dict] | None:
    """What the MJCF's shadow-casting light did to the original and around it -> ({cam: float32 [T]} the exposure
    gain with the gripper's shadow on the original divided out, {cam: uint8 [T, H, W]} the share of the light the
    original's own shadow takes from the table, 255 = all), or None (no such light, or its darkness not measurable).

    `exposure_gain` compares the frame with the model's render: in the lab's wrist view the gripper's shadow on a
    held carton makes that 0.65, and augment, which shades the novel object with the gripper's shadow itself
    (`augment.gripper_shadow`), would count the shadow twice; here the render is shaded first, as augment shades
    the novel object (the demo's opening, the darkness measured on this episode's table), so the gain keeps only
    what the shadow does not explain. The original's cast shadow (`augment.object_shadow.cast_on_plane`, where the
    gripper's does not already darken the table) is no part of an object-free frame: `unshadow` lifts it, before
    the background is learnt and the hole filled, and augment draws the novel object's own."""
    from nerfaug.augment import gripper_shadow as GS
    from nerfaug.augment import object_shadow as OS
    from nerfaug.geometry.camera import rays_cam
    from nerfaug.segment.object_masks import exposure_gain

    r = next(iter(robot.values()))
    light = r.shadow_light()
    if light is None:
        return None
    cams = list(renders)
    T_wo = np.asarray(T_world_obj, np.float64)
    T_wg, w = np.asarray(ep.T_world_gripper, np.float64), np.asarray(ep.gripper_opening, np.float64)
    boxes = r.geom_boxes(T_wg, w)
    share, dev = {}, model.device  # the shadow is traced through the model's density, on its device
    for c in cams:
        intr = meta.camera(c).intrinsics
        share[c] = OS.cast_on_plane(model, torch.as_tensor(T_wo, device=dev),
                                    torch.as_tensor(np.linalg.inv(intr.K), device=dev),
                                    torch.as_tensor(poses[c], dtype=torch.float64, device=dev), intr.height, intr.width,
                                    meta.support_z, light, boxes).cpu().numpy()
    # The table samples leave out the original, the gripper and the original's own shadow (lit by neither test).
    exclude = {c: GS.exclusion(stage["mask"][c], stage["robot"].get(c)) | (share[c] > 0.05) for c in cams}
    k = GS.episode_darkness(r, {c: ep.frames[c] for c in cams}, exclude, {c: poses[c] for c in cams},
                            {c.name: c.intrinsics.K for c in meta.cameras}, T_wo, T_wg, w, meta.support_z, light)
    if k is None:
        return None
    gains, shadows = {}, {}
    for c in cams:
        mm, intr = renders[c], meta.camera(c).intrinsics
        rays = torch.as_tensor(rays_cam(intr).reshape(-1, 3), dtype=torch.float32)
        T_wc = torch.as_tensor(poses[c], dtype=torch.float32)
        s = GS.shade(torch.as_tensor(mm.depth), torch.as_tensor(mm.alpha), T_wc, rays, light, boxes, k).numpy()
        gains[c] = exposure_gain(ep.frames[c], mm.rgb.astype(np.float32) * s[..., None], mm.alpha)
        # Not where the gripper or the original itself (its render, whatever is in front of it) stands: the table
        # behind the original is in its shadow but unseen (serve_on_plate's held pear over the plate is no table).
        behind = gripper_whole[c] | (stage["mask"][c] > 0) | (mm.alpha > 0.02)
        taken = np.where(behind, 0.0, (1.0 - k) * share[c])
        shadows[c] = (taken * 255 + 0.5).astype(np.uint8)
    return gains, shadows


def unshadow(frames: np.ndarray, shadow: np.ndarray | None) -> np.ndarray:
    """frames uint8 [T, H, W, 3] with the original's cast shadow lifted (shadow: `original_light`'s share taken,
    uint8; None: as they are): each pixel divided by the light left to it."""
    if shadow is None or not shadow.any():
        return frames
    left = 1.0 - shadow.astype(np.float32) / 255.0
    return (frames.astype(np.float32) / left[..., None] + 0.5).clip(0, 255).astype(np.uint8)


def _prompt_masks(frames, intr, T_oc, cfg, prompt, sam, where: str) -> np.ndarray:
    boxes = visible = None
    if cfg.roi_min is not None:
        boxes, visible = roi_boxes(intr, T_oc, np.array(cfg.roi_min), np.array(cfg.roi_max))
    if prompt is not None:
        prompt.check(intr.width, intr.height, f"{where}, frame 0")
        first = sam(frames[0], prompt) if sam is not None else segment_prompt(frames[0], prompt)
    elif boxes is not None:
        if not visible[0]:
            first = np.zeros(frames.shape[1:3], np.uint8)
        else:
            from nerfaug.segment.prompt import Prompt

            first = segment_prompt(frames[0], Prompt(tuple(float(v) for v in boxes[0])))
    else:
        raise ValueError(f"{where}: no prompt for this episode and camera in the prompts file, and no "
                         f"--roi-min/--roi-max box; give one of them")
    return feather(track(frames, first, boxes=boxes, visible=visible))


def fit_occluders(meta, samples: dict, cfg) -> dict:
    """samples {cam: {"frames": [uint8 [n, H, W, 3]], "opening": [[n]], "mask": [uint8], "front": [uint8]}}
    -> {cam: GripperModel (wrist) or (plate uint8 [H, W, 3], valid bool [H, W]) (static)}."""
    out = {}
    for cam in meta.cameras:
        s = samples[cam.name]
        if cam.mount == "wrist":
            world = (cam.intrinsics, s["T_world_cam"], meta.support_z)
            out[cam.name] = estimate_gripper_model(s["frames"], s["opening"], cfg.gripper_options(),
                                                   objects=s["mask"], rng_seed=cfg.seed, world=world)
        else:
            frames = np.concatenate(s["frames"])
            obj = np.concatenate(s["mask"]) > 0
            obj = np.stack([cv2.dilate(m.astype(np.uint8), _disk(3)) > 0 for m in obj]) if len(obj) else obj
            if s.get("robot"):
                obj |= np.concatenate(s["robot"]) > 0
            out[cam.name] = estimate_plate(frames, obj)
    return out


def occluder_masks(cam, occ, frames: np.ndarray, opening: np.ndarray, mask_obj: np.ndarray, cfg,
                   robot: np.ndarray | None = None) -> np.ndarray:
    """uint8 [T, H, W] {0, 255}: fingers (wrist) or the moving robot (static) in front of the scene; the gripper
    rendered from its MJCF (`robot`, from `episode_masks`) when there is one."""
    if robot is not None:
        return robot
    if cam.mount == "wrist":
        return occ.masks_for(opening)
    plate, valid = occ
    return robot_masks(frames, plate, valid, cfg.gripper_change_threshold, exclude=(mask_obj > 0).astype(np.uint8))


def fit_background(meta, samples: dict, occluders: dict, cfg, progress=None, renderers: dict | None = None) -> BackgroundModel:
    """Train the background NeRF on the sampled frames with object (grown 3 px) and occluder pixels left out; with
    the gripper's renderers (MJCF) and cfg.shadow_fill, on the table lit (`_gripper_shadow_lift`)."""
    groups, box_poses, dirs, used = [], [], {}, {}
    for cam in meta.cameras:
        s = samples[cam.name]
        frames = np.concatenate(s["frames"])
        if not len(frames):
            continue
        mask = np.concatenate(s["mask"])
        opening = np.concatenate(s["opening"])
        robot = np.concatenate(s["robot"]) if s.get("robot") else None
        occ = occluder_masks(cam, occluders[cam.name], frames, opening, mask, cfg, robot)
        bad = np.stack([cv2.dilate((m > 0).astype(np.uint8), _disk(3)) for m in mask]) | (occ > 0)
        bad |= np.concatenate(s["front"]) > 0  # things in front of the object come and go (a pear carried over it)
        used[cam.name] = (frames, bad)
    lift = _gripper_shadow_lift(meta, samples, used, renderers) if cfg.shadow_fill and renderers else None
    for cam in meta.cameras:
        if cam.name not in used:
            continue
        (frames, bad), s = used[cam.name], samples[cam.name]
        d = unit_rays_cam(cam.intrinsics)
        dirs[cam.name] = d
        T_wc = np.concatenate(s["T_world_cam"])
        groups.append(RayGroup(torch.from_numpy(d), torch.from_numpy(frames), torch.from_numpy(bad == 0),
                               torch.tensor(T_wc, dtype=torch.float32)))
        if cam.mount == "wrist" or not any(c.mount == "wrist" for c in meta.cameras):
            box_poses.append((T_wc, d))
    T_all = np.concatenate([p for p, _ in box_poses])
    d_few = box_poses[0][1][::8, ::8].reshape(-1, 3)
    lo, hi = auto_box(T_all, d_few, meta.support_z, cfg.bg_height_m, cfg.bg_max_extent_m)
    opts = cfg.background_options()
    # the lift waits for a first occupancy grid, which says which pixels show the plane (`floor_shadowed`)
    k = []
    at = (min(opts.iters - 1, max(opts.occ_warmup, opts.iters // 3)), lambda m: k.append(lift(m))) if lift else None
    bg = train_background(RaySet(groups), lo, hi, opts, cfg.device, progress, at_step=at)
    bg.shadow_darkness = k[0] if k else None
    return bg


def _gripper_shadow_lift(meta, samples: dict, used: dict, renderers: dict):
    """lift(model), called during training with the model's first occupancy grid (which leaves out pixels that show
    no plane: a chest's floor, a pot's inside): measure the gripper shadow's darkness on the table, pooled over every
    sampled frame (one light, one room), and divide the table pixels in the shadow by it in place (used {cam:
    (frames, bad)}, the training rays' own memory), so the background NeRF learns the table lit and not the moving
    shadow averaged in (the fill puts each frame's shadow back: `shadow_fill`). -> lift, which returns the darkness,
    or None (no shadow-casting light; from lift: too little table in and out of the shadow to measure it)."""
    from nerfaug.augment import gripper_shadow as GS

    r = next(iter(renderers.values()))
    light = r.shadow_light()
    if light is None:
        return None
    cams = [c for c in meta.cameras if c.name in used]
    T_wg = {c.name: np.concatenate(samples[c.name]["T_world_gripper"]) for c in cams}
    T_wc = {c.name: np.concatenate(samples[c.name]["T_world_cam"]) for c in cams}
    boxes = {c.name: r.geom_boxes(T_wg[c.name], np.concatenate(samples[c.name]["opening"])) for c in cams}

    def lift(model: BackgroundModel) -> float | None:
        model.update_occupancy()
        shaded, lit = [], []
        for c in cams:
            frames, bad = used[c.name]
            sh, li = GS.table_samples(frames, bad, T_wc[c.name], np.linalg.inv(c.intrinsics.K), T_wg[c.name][:, :2, 3],
                                      meta.support_z, light, boxes[c.name], occupied=model.occupied)
            shaded.append(sh)
            lit.append(li)
        k = GS.darkness(torch.cat(shaded), torch.cat(lit)) if shaded else None
        if k is None:
            return None
        for c in cams:
            frames, bad = used[c.name]
            _, H, W = bad.shape
            hit = GS.floor_shadowed(np.linalg.inv(c.intrinsics.K), T_wc[c.name], H, W, meta.support_z, light,
                                    boxes[c.name], ~bad, model.occupied)
            frames[hit] = np.clip(frames[hit].astype(np.float32) / k + 0.5, 0, 255).astype(np.uint8)
        return k

    return lift


def shadow_fill(fill: np.ndarray, where: np.ndarray, bg: BackgroundModel, renderer, cam, T_world_gripper: np.ndarray,
                opening: np.ndarray, T_world_cam: np.ndarray, support_z: float) -> np.ndarray:
    """A background trained lit (bg.shadow_darkness set) -> its render `fill` uint8 [T, H, W, 3] darkened at the
    pixels of `where` (bool [T, H, W]) that the gripper, posed at T_world_gripper [T, 4, 4] and opening [T], shades;
    unchanged otherwise (no darkness, no renderer, no light)."""
    from nerfaug.augment import gripper_shadow as GS

    k = getattr(bg, "shadow_darkness", None)
    light = renderer.shadow_light() if renderer is not None and k is not None else None
    if light is None or not where.any():
        return fill
    ts = np.flatnonzero(where.any(axis=(1, 2)))
    _, H, W = where.shape
    hit = np.zeros(where.shape, bool)
    hit[ts] = GS.floor_shadowed(np.linalg.inv(cam.intrinsics.K), T_world_cam[ts], H, W, support_z, light,
                                renderer.geom_boxes(T_world_gripper[ts], opening[ts]), where[ts], bg.occupied)
    out = fill.copy()
    out[hit] = (fill[hit].astype(np.float32) * k + 0.5).astype(np.uint8)
    return out


def render_background(bg: BackgroundModel, intr, T_world_cam: np.ndarray, region: np.ndarray, dirs: np.ndarray,
               device: str, chunk: int = 1 << 15) -> np.ndarray:
    """Render the background model at the region's pixels of every frame -> uint8 [T, H, W, 3] (0 elsewhere).

    A pixel is rendered once per distinct camera pose (a static camera has one; a wrist camera repeats its pose
    while the arm stands still) and copied to every frame that asks for it: the same ray, the same colour."""
    T, H, W = region.shape
    out = np.zeros((T, H, W, 3), np.uint8)
    f, v, u = np.nonzero(region)
    if not len(f):
        return out
    _, first, pose_id = np.unique(np.asarray(T_world_cam, np.float32).reshape(T, -1), axis=0,
                                  return_index=True, return_inverse=True)  # first: a frame of each pose
    ray, back = np.unique((pose_id.reshape(-1)[f] * H + v) * W + u, return_inverse=True)
    g, rv, ru = first[ray // (H * W)], (ray // W) % H, ray % W
    R = torch.tensor(T_world_cam[g, :3, :3], dtype=torch.float32)
    d = torch.einsum("nij,nj->ni", R, torch.from_numpy(dirs[rv, ru]))
    o = torch.tensor(T_world_cam[g, :3, 3], dtype=torch.float32)
    rgb = torch.cat([render_rays_fast(bg, o[s:s + chunk].to(device), d[s:s + chunk].to(device)).cpu()
                     for s in range(0, len(o), chunk)])
    out[f, v, u] = (rgb.clamp(0, 1) * 255 + 0.5).to(torch.uint8).numpy()[back.reshape(-1)]
    return out


def erase_episode(meta, ep, stage: dict, occluders: dict, bg: BackgroundModel | None, cfg,
                  renderers: dict | None = None) -> dict:
    """-> the cache entry of one episode: object_free, mask_object, mask_gripper (everything in front of the object:
    fingers or robot, the stage's `front` pixels, and in static cameras the still scene where it hides the object:
    `_hidden_by_scene`, `_grow_scene`), depth_gripper (z-depth in metres of the visible fingers, of the whole
    gripper when rendered from its MJCF; 0 where not known and where the still scene hides the object: always in
    front), exposure_gain and exposure_gain_lit (`original_light`) per camera, pose chain and its fixes. The frames
    are the demo's with the original's cast shadow lifted (`unshadow`)."""
    poses = trajectory.camera_poses(meta, ep.T_world_gripper)
    entry = {"T_world_obj": stage["T_world_obj"], "grasp_events": stage["grasp_events"],
             "pose_fixes": stage.get("pose_fixes", []), "object_free": {}, "mask_object": {}, "mask_gripper": {},
             "depth_gripper": {}, "exposure_gain": stage["gain"], "exposure_gain_lit": stage["gain_lit"]}
    for cam in meta.cameras:
        frames = unshadow(ep.frames[cam.name], stage.get("shadow", {}).get(cam.name))
        robot = stage.get("robot", {}).get(cam.name)
        occ = occluder_masks(cam, occluders[cam.name], frames, ep.gripper_opening, stage["mask"][cam.name], cfg, robot)
        front = stage["front"][cam.name] > 0
        occ = np.where(front, 255, occ).astype(np.uint8)
        not_obj, by_scene = _hidden_by_scene(cam, frames, stage, occluders, cfg)
        by_scene &= (stage["mask"][cam.name] > 0) & (occ == 0)
        if by_scene.any() and cfg.scene_grow_px > 0:
            by_scene = _grow_scene(by_scene, frames, occluders[cam.name], occ > 0, cfg)
        occ[by_scene] = 255
        mask = np.where((occ > 0) | not_obj, 0, stage["mask"][cam.name]).astype(np.uint8)
        k = _disk(cfg.fill_grow_px) if cfg.fill_grow_px > 0 else np.ones((1, 1), np.uint8)
        region = np.stack([cv2.dilate((m > 127).astype(np.uint8), k) for m in mask]) & (occ == 0)
        w = feather(region).astype(np.float32) / 255.0
        w[occ > 0] = 0.0
        if cfg.fill == "nerf":
            hole, known = w > 0, (mask == 0) & (occ == 0)
            need = hole  # and, to harmonise, the known ring harmonise measures the frame's shading on
            if cfg.harmonise:
                need = hole | (np.stack([cv2.dilate(h.astype(np.uint8), _disk(_RING_PX)) > 0 for h in hole]) & known)
            fill = render_background(bg, cam.intrinsics, poses[cam.name], need, unit_rays_cam(cam.intrinsics),
                                     cfg.device)
            fill = shadow_fill(fill, need, bg, (renderers or {}).get(cam.name), cam, ep.T_world_gripper,
                               ep.gripper_opening, poses[cam.name], meta.support_z)
            if cam.mount == "static" and cfg.static_plate:
                plate, valid = occluders[cam.name]
                fill = np.where(valid[None, ..., None], plate[None], fill)
            if cfg.harmonise:
                fill = np.stack([harmonise(f, r, h, k, _RING_PX) for f, r, h, k in zip(frames, fill, hole, known)])
        else:
            fill = np.stack([fill_opencv(f, m, cfg.fill) for f, m in zip(frames, (w > 0).astype(np.uint8))])
        depth = np.zeros(frames.shape[:3], np.float32)
        if robot is not None:  # the gripper's model says where it is, how far, and what the object hid of it
            depth = stage["robot_depth"][cam.name].astype(np.float32)
            hidden = stage.get("robot_behind", {}).get(cam.name)
            if cfg.restore_fingers and hidden is not None:  # lit: never (0, 0, 0) where the gripper is
                fill = np.where(hidden.any(-1, keepdims=True), hidden, fill)
        elif cam.mount == "wrist" and cfg.restore_fingers:
            fingers, colour, depth = finger_layers(occluders[cam.name], ep.gripper_opening, cam.intrinsics,
                                                   cam.T_gripper_cam, cfg.finger_plane_offset_m)
            fill = np.where(fingers[..., None], colour, fill)
        if by_scene.any():  # always in front (depth 0)
            depth = np.where(by_scene, 0.0, depth)
        free = frames.astype(np.float32) * (1 - w[..., None]) + fill.astype(np.float32) * w[..., None]
        entry["object_free"][cam.name] = (free + 0.5).clip(0, 255).astype(np.uint8)
        entry["mask_object"][cam.name] = mask
        entry["mask_gripper"][cam.name] = occ.astype(np.uint8)
        entry["depth_gripper"][cam.name] = np.where((occ > 0) & ~front, depth, 0.0).astype(np.float16)
    return entry


def _hidden_by_scene(cam, frames, stage: dict, occluders: dict, cfg):
    """Static cameras with --scene-occlusion -> (not object, hidden by the still scene), bool [T, H, W] each. Not
    object: the frame shows the background plate (`shows_plate`: GrabCut spill, a shadow edge, what hides the
    object). Hidden: those of them inside the original's silhouette (eroded a pixel: its rim is pose error as often
    as occlusion): the still scene stands in front of the object there (a chest's wall, a pot's rim) and hides a
    novel object put in its place too, so they are stored as always in front. The original's depth is only a bound
    on the wall's (it is nearer), and a wider can's front came out before it, drawn over the chest's wall. With
    --scene-edge the hidden pixels take their neighbours in the silhouette that are nearer the plate than the
    render but not within --plate-threshold of it."""
    shape = frames.shape[:3]
    if not (cfg.scene_occlusion and cam.mount == "static" and "depth" in stage):
        return np.zeros(shape, bool), np.zeros(shape, bool)
    obj_z = stage["depth"][cam.name].astype(np.float32)
    plate, valid = occluders[cam.name]
    render_err = stage["render_err"][cam.name]
    seen = shows_plate(frames, render_err, plate, valid, cfg.plate_threshold)
    k3 = np.ones((3, 3), np.uint8)
    hid = seen & np.stack([cv2.erode((z > 0).astype(np.uint8), k3) > 0 for z in obj_z]).reshape(shape)
    if cfg.scene_edge:  # the wall's edge: a thin rim's pixel blends it with what is behind, so it is no plate
        edge = nearer_plate(plate_error(frames, plate), render_err, valid) & ~seen & (obj_z > 0)
        hid |= np.stack([cv2.dilate(h.astype(np.uint8), k3) > 0 for h in hid]) & edge
    return seen, hid


def _grow_scene(hidden: np.ndarray, frames: np.ndarray, occluder, taken: np.ndarray, cfg) -> np.ndarray:
    """The still scene's hidden pixels bool [T, H, W] grown, a pixel per step for up to cfg.scene_grow_px steps,
    into pixels the same wall covers: the frame shows the plate there (within plate_threshold), the plate is valid
    and of the hidden pixels' median plate colour (within scene_grow_tol), and nothing else (taken) is there. On
    place_in_chest the wall in front of a can wider than the bottle it replaces: static IoU 0.835 -> 0.912."""
    plate, valid = occluder
    p16 = plate.astype(np.int16)
    shows = (np.abs(frames.astype(np.int16) - p16[None]).max(-1) <= cfg.plate_threshold * 255) & valid[None] & ~taken
    out = hidden.copy()
    k3 = np.ones((3, 3), np.uint8)
    for t in np.flatnonzero(hidden.any((1, 2))):
        ref = np.median(p16[hidden[t]], axis=0)
        like = shows[t] & (np.abs(p16 - ref).max(-1) <= cfg.scene_grow_tol * 255)
        cur = hidden[t]
        for _ in range(cfg.scene_grow_px):
            cur = cur | ((cv2.dilate(cur.astype(np.uint8), k3) > 0) & like)
        out[t] = cur
    return out


def occluders_to_arrays(occluders: dict) -> dict[str, np.ndarray]:
    out = {}
    for cam, occ in occluders.items():
        if isinstance(occ, GripperModel):
            out.update({f"{cam}/gripper_{k}": v for k, v in occ.to_arrays().items()})
        else:
            out[f"{cam}/plate"], out[f"{cam}/plate_valid"] = occ[0], occ[1].astype(np.uint8)
    return out


def occluders_from_arrays(d, meta) -> dict:
    out = {}
    for cam in meta.cameras:
        if cam.mount == "wrist":
            pre = f"{cam.name}/gripper_"
            out[cam.name] = GripperModel.from_arrays({k[len(pre):]: d[k] for k in d if k.startswith(pre)})
        else:
            out[cam.name] = (d[f"{cam.name}/plate"], d[f"{cam.name}/plate_valid"].astype(bool))
    return out
