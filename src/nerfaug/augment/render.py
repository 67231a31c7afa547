"""Render one episode with a novel object: pose chain -> noise -> NeRF render -> composite (eq. 1-4)."""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np
import torch

from nerfaug.augment import composite as C
from nerfaug.augment import model_info
from nerfaug.augment import object_shadow as OS
from nerfaug.augment.gripper_shadow import shade
from nerfaug.augment.render_reuse import noisy_renderer
from nerfaug.augment.trajectory import camera_poses
from nerfaug.geometry import pose_chain
from nerfaug.geometry.camera import rays_cam
from nerfaug.geometry.se3 import inv_T, make_T


@dataclasses.dataclass(frozen=True)
class RenderOptions:
    """What happens to each frame; a subset of AugmentConfig, passed to workers."""

    noise_t_m: float = 0.002
    noise_r_rad: float = 0.01
    shadow: bool = True
    contact_shadow: bool = False
    shadow_strength: float = 0.35
    jitter: float = 0.0
    match_exposure: bool = True
    rest_where_original_rested: bool = True
    align_grasp_height: bool = False
    original_height_m: float | None = None
    square_to_pads: bool = False
    finger_depth_bias_m: float = 0.008
    pad_half_xz_m: tuple[float, float] = (0.011, 0.019)
    chunk_frames: int = 16
    reuse_renders: bool = True
    gripper_shadow: bool = True
    device: str = "cpu"


def align_grasp_height(
    T_world_obj: np.ndarray, T_world_gripper: np.ndarray, events, original_height_m: float, novel_height_m: float
) -> np.ndarray:
    """Lift a shorter novel object into the fingers at each grasp.

    The demo's gripper closes at a height h on the original object (height H). The novel object (height H') is
    gripped at the same relative height, h' = min(h, min(h / H, 0.9) * H'), which can only move it
    *up* into the fingers: lowering it would push it into the table, since the trajectory is fixed. While held the
    object is raised by h - h' in its own z; after the release the chain's pose stands (settled on the plane).
    """
    T_wo = T_world_obj.copy()
    for ev in events:
        if not ev.attached:
            continue
        t0, t1 = ev.t_grasp, ev.t_release
        h = float((inv_T(T_wo[t0]) @ T_world_gripper[t0])[2, 3])
        frac = min(max(h, 0.0) / original_height_m, 0.9)
        lift = max(h - frac * novel_height_m, 0.0)
        if lift <= 0:
            continue
        raise_obj = make_T(np.eye(3), [0.0, 0.0, lift])
        T_wo[t0:t1] = T_wo[t0:t1] @ raise_obj
    return T_wo


def rest_poses(T_world_obj: np.ndarray, pose_fixes: list[dict]) -> np.ndarray:
    """The chain's T_world_obj [T, 4, 4] with erase's fixes of the rests after a release applied (where the original
    came to rest, e.g. on a chest's floor); the holds stay rigid in the gripper (eq. 3: the novel object's own grasp
    need not slip as the original's did)."""
    from nerfaug.segment.pose_refine import apply_fixes

    return apply_fixes(T_world_obj, [f for f in pose_fixes if not f["held"]])


def episode_seed(noise_seed: int, episode_index: int, object_name: str) -> int:
    """Deterministic per (seed, episode, object): a rerun or another worker draws the same noise."""
    return int(np.random.SeedSequence([noise_seed, episode_index, sum(map(ord, object_name))]).generate_state(1)[0])


@dataclasses.dataclass(frozen=True)
class CastShadow:
    """The gripper's shadow on the novel object in one episode (`augment.gripper_shadow`): the MJCF's light, the
    gripper's boxes per frame at the novel object's opening (centre [T, G, 3], R [T, G, 3, 3], half [G, 3]) and the
    shadow's darkness measured on the episode's table."""

    light: tuple
    boxes: tuple
    darkness: float

    def boxes_at(self, s: int, e: int) -> tuple:
        return self.boxes[0][s:e], self.boxes[1][s:e], self.boxes[2]


@dataclasses.dataclass
class FingerRefit:
    """What redrawing the fingers at the novel object's width needs (`augment.fingers`), opened once per worker:
    a `segment.gripper_render.GripperRenderer` per camera, the erase cache's background model (None: the
    pixels the fingers leave are inpainted), the novel object's model and the original's (None: unknown), whose
    densities the pads close on."""

    renderers: dict
    background: object
    model: object
    original: object = None


def render_episode(model, meta, episode, cache_entry: dict, opts: RenderOptions, seed: int,
                   refit: FingerRefit | None = None, info: dict | None = None) -> tuple[dict, dict]:
    """-> (frames {cam: uint8 [T, H, W, 3]}, masks {cam: uint8 [T, H, W]} of the drawn novel object). `info`, when
    given, receives what was measured on the way: the gripper shadow's darkness (None: not drawn) and the opening [T]
    (metres) the fingers were drawn at (None: not redrawn)."""
    rng = np.random.default_rng(seed)
    T_wo = np.asarray(cache_entry["T_world_obj"], dtype=np.float64)
    if opts.rest_where_original_rested:
        T_wo = rest_poses(T_wo, cache_entry.get("pose_fixes", []))
    events = cache_entry.get("grasp_events", [])
    if opts.align_grasp_height and opts.original_height_m:
        T_wo = align_grasp_height(T_wo, episode.T_world_gripper, events, opts.original_height_m, model_info.height_m(model))
    if opts.square_to_pads:
        T_wo = _square_to_pads(model, episode, T_wo, events, opts)
    poses = camera_poses(meta, episode.T_world_gripper)
    jit = _jitter_factors(rng, opts.jitter)
    w_new = None if refit is None else _novel_opening(refit, episode, T_wo, events, opts)
    cast = _cast_shadow(refit, meta, episode, T_wo, w_new, cache_entry, poses) if w_new is not None and \
        (opts.gripper_shadow or opts.shadow) else None  # the light and its darkness: both shadows need them
    if info is not None:
        info["gripper_shadow_darkness"] = None if cast is None else cast.darkness
        info["gripper_opening_drawn"] = w_new
    frames, masks = {}, {}
    dev = torch.device(opts.device)
    for cam in meta.cameras:
        T_oc = pose_chain.T_obj_cam(T_wo, poses[cam.name])
        noise = np.broadcast_to(np.eye(4), T_oc.shape)
        if opts.noise_t_m > 0 or opts.noise_r_rad > 0:  # the perturbations themselves: noise @ identity
            noise = pose_chain.add_pose_noise(noise, rng, opts.noise_t_m, opts.noise_r_rad)
        bg = cache_entry["object_free"][cam.name]
        occ = cache_entry.get("mask_gripper", {}).get(cam.name)
        occ_depth = cache_entry.get("depth_gripper", {}).get(cam.name)
        # The gripper's shadow is drawn on the novel object: the original's gain without it (else counted twice).
        key = "exposure_gain_lit" if cast is not None and opts.gripper_shadow else "exposure_gain"
        gain = cache_entry.get(key, {}).get(cam.name) if opts.match_exposure else None
        if refit is not None and cam.name in refit.renderers and occ is not None:
            grip, _, grip_z = refit.renderers[cam.name].render(episode.T_world_gripper, w_new, colour=False, whole=True)
            bg, occ, occ_depth = _refit_fingers(refit, cam, episode, w_new, poses[cam.name], bg, occ, occ_depth, opts,
                                                grip, cache_entry["mask_object"][cam.name] > 127, meta.support_z)
            occ, occ_depth = _whole_gripper(grip, grip_z, occ, occ_depth, opts)
        frames[cam.name], masks[cam.name] = _render_camera(
            model, cam.intrinsics, T_oc, noise, poses[cam.name], T_wo, bg, occ, occ_depth, gain, meta.support_z, opts,
            jit, dev, cast)
    return frames, masks


def _jitter_factors(rng: np.random.Generator, s: float) -> tuple[float, float, float, float]:
    if s <= 0:
        return (1.0, 1.0, 1.0, 0.0)
    u = rng.uniform(-1, 1, 4)
    return (1 + s * u[0], 1 + s * u[1], 1 + s * u[2], 0.1 * s * u[3])


def _render_camera(model, intr, T_oc, noise, T_wc, T_wo, bg_u8, occ_u8, occ_depth, gain, support_z, opts, jit, dev,
                   cast: CastShadow | None = None):
    T = len(T_oc)
    render = noisy_renderer(model, intr, T_oc, noise, opts.reuse_renders, dev)
    out = np.empty_like(bg_u8)
    mask_out = np.empty(bg_u8.shape[:3], dtype=np.uint8)
    K_inv = torch.tensor(np.linalg.inv(intr.K), dtype=torch.float64, device=dev)
    rays = torch.as_tensor(rays_cam(intr).reshape(-1, 3), dtype=torch.float32, device=dev) if cast is not None else None
    half_xy = model_info.half_extent_xy_m(model)
    for s in range(0, T, opts.chunk_frames):
        e = min(T, s + opts.chunk_frames)
        rgb, alpha, depth = render(np.arange(s, e))
        if gain is not None:  # the light the original object was under in this frame (erase's exposure gain)
            rgb = rgb * torch.as_tensor(np.asarray(gain[s:e], np.float32), device=dev)[:, None, None, None]
        if jit != (1.0, 1.0, 1.0, 0.0):
            rgb = C.color_jitter(rgb, *jit)
        if cast is not None and opts.gripper_shadow:
            rgb = rgb * shade(depth.to(dev), alpha.to(dev), torch.tensor(T_wc[s:e], dtype=torch.float32, device=dev),
                              rays, cast.light, cast.boxes_at(s, e), cast.darkness)[..., None]
        bg = torch.from_numpy(bg_u8[s:e]).to(dev).float() / 255.0
        occ = None if occ_u8 is None else torch.from_numpy(occ_u8[s:e]).to(dev).float() / 255.0
        if occ is not None and occ_depth is not None:
            occ = C.occluder_in_front(occ, torch.from_numpy(occ_depth[s:e].astype(np.float32)).to(dev), depth.to(dev),
                                      bias_m=opts.finger_depth_bias_m)
        if opts.shadow and cast is not None:  # the light is known: the object's own cast shadow
            sh = OS.cast_on_plane(model, torch.tensor(T_wo[s:e], device=dev), K_inv,
                                  torch.tensor(T_wc[s:e], device=dev), intr.height, intr.width, support_z, cast.light,
                                  cast.boxes_at(s, e))
            bg = C.apply_shadow(bg, (1 - cast.darkness) * sh * (1 - alpha.to(dev)), occ)
        elif opts.shadow and opts.contact_shadow:
            sh = C.contact_shadow(K_inv, torch.tensor(T_wc[s:e], device=dev), torch.tensor(T_wo[s:e], device=dev),
                                  intr.height, intr.width, support_z, half_xy, strength=opts.shadow_strength)
            bg = C.apply_shadow(bg, sh * (1 - alpha.to(dev)), occ)
        img, M = C.composite(rgb, alpha.to(dev, torch.float32), bg, occ)
        out[s:e] = (img.clamp(0, 1) * 255 + 0.5).to(torch.uint8).cpu().numpy()
        mask_out[s:e] = (M.clamp(0, 1) * 255 + 0.5).to(torch.uint8).cpu().numpy()
    return out, mask_out


def _square_to_pads(model, episode, T_wo, events, opts) -> np.ndarray:
    from nerfaug.augment import fingers as Fg

    px, pz = opts.pad_half_xz_m
    points = _solid_points(model)
    return Fg.square_to_pads(T_wo, episode.T_world_gripper, events, lambda T_go: Fg.points_width_m(points, T_go, px, pz))


@functools.lru_cache(maxsize=2)  # once per model and worker, not per episode
def _solid_points(model) -> np.ndarray:
    from nerfaug.augment import fingers as Fg

    return Fg.solid_points(model)


def _novel_opening(refit: FingerRefit, episode, T_wo, events, opts) -> np.ndarray:
    """The gripper's opening [T] (metres) with the fingers closed on the novel object while it is held."""
    from nerfaug.augment import fingers as Fg

    px, pz = opts.pad_half_xz_m
    reach = 0.5 * next(iter(refit.renderers.values())).spec.max_opening_m + 0.01  # rays start beyond the open pads
    width = lambda T_go: Fg.pad_contact_width_m(refit.model, T_go, px, pz, reach)  # noqa: E731
    ref = None
    if refit.original is not None:
        ref = lambda T_go: Fg.pad_contact_width_m(refit.original, T_go, px, pz, reach)  # noqa: E731
    return Fg.novel_opening(np.asarray(episode.gripper_opening, np.float64), events, episode.T_world_gripper, T_wo,
                            width, ref)


def _cast_shadow(refit: FingerRefit, meta, episode, T_wo, w_new, cache_entry, poses) -> CastShadow | None:
    """The gripper's shadow for this episode, or None: no shadow-casting light in the MJCF, or too little of the
    table beside the object in the gripper's shadow (or out of it) to measure its darkness."""
    from nerfaug.augment import gripper_shadow as GS

    r = next(iter(refit.renderers.values()))
    light = r.shadow_light()
    if light is None:
        return None
    T_wg = np.asarray(episode.T_world_gripper, np.float64)
    cams = [c.name for c in meta.cameras]
    exclude = {c: GS.exclusion(cache_entry["mask_object"][c], cache_entry.get("mask_gripper", {}).get(c)) for c in cams}
    k = GS.episode_darkness(r, {c: cache_entry["object_free"][c] for c in cams}, exclude,
                            {c: poses[c] for c in cams}, {c.name: c.intrinsics.K for c in meta.cameras}, T_wo, T_wg,
                            episode.gripper_opening, meta.support_z, light)
    return None if k is None else CastShadow(light, r.geom_boxes(T_wg, w_new), k)


def _whole_gripper(grip, grip_z, occ, occ_depth, opts):
    """The whole gripper's render (palm, wrist, fingers at the novel opening) as an occluder at its exact depth."""
    from nerfaug.augment import fingers as Fg

    occ_depth = np.zeros(occ.shape, np.float32) if occ_depth is None else occ_depth
    return Fg.whole_gripper(occ, occ_depth, grip, _rendered_depth(grip, grip_z, opts))


def _rendered_depth(mask, z, opts):
    """A rendered occluder's exact depth, stored less the bias that occluder_in_front adds to every known depth
    (the bias corrects the estimated finger planes; > 0 so that it never reads as 'always in front')."""
    return np.where(mask, np.maximum(z - opts.finger_depth_bias_m, 1e-4), 0.0)


def _refit_fingers(refit: FingerRefit, cam, episode, w_new, T_wc, bg, occ, occ_depth, opts, grip, original, support_z):
    """The demo's fingers moved to the novel object's width (w_new) in the frames where the two openings differ,
    drawn with the demo's own finger pixels where it shows them (`fingers.carry_demo_fingers`; original: bool
    [T, H, W], the original object in front), else as rendered; grip: the whole gripper's mask at w_new, whose
    pixels keep the demo's (a finger's rim on the palm is no hole)."""
    from nerfaug.augment import fingers as Fg

    w = np.asarray(episode.gripper_opening, np.float64)
    ts = np.nonzero(np.abs(w_new - w) > 5e-4)[0]
    if not len(ts):
        return bg, occ, occ_depth
    r = refit.renderers[cam.name]
    T_wg = episode.T_world_gripper[ts]
    new, rgb, depth = r.render(T_wg, w_new[ts])
    (old_parts, old_pos), (new_parts, new_pos) = (r.finger_parts(T_wg, x[ts]) for x in (w, w_new))
    old = old_parts >= 0
    move_cam = np.einsum("tji,tfj->tfi", T_wc[ts, :3, :3], new_pos - old_pos)  # world -> camera axes
    own, ok = Fg.carry_demo_fingers(episode.frames[cam.name][ts], new_parts, depth, old_parts, move_cam,
                                    cam.intrinsics, original[ts])
    rgb = np.where(ok[..., None], own, rgb)
    left, redraw = Fg.moved(old, new)
    left &= ~grip[ts]
    if refit.background is not None:
        from nerfaug.augment.erase_stages import render_background, shadow_fill
        from nerfaug.inpaint.train import unit_rays_cam

        fill = render_background(refit.background, cam.intrinsics, T_wc[ts], left, unit_rays_cam(cam.intrinsics), opts.device)
        # a background learnt lit takes the moved fingers' shadow, as erase's fill takes the demo's
        fill = shadow_fill(fill, left, refit.background, r, cam, T_wg, w_new[ts], T_wc[ts], support_z)
    else:
        hole = left | old | new  # inpainted from the background only
        fill = np.stack([cv2.inpaint(f, m.astype(np.uint8), 3, cv2.INPAINT_TELEA) for f, m in zip(bg[ts], hole)])
    bg, occ = bg.copy(), occ.copy()
    occ_depth = np.zeros(occ.shape, np.float32) if occ_depth is None else occ_depth.astype(np.float32)
    bg[ts], occ[ts], occ_depth[ts] = Fg.refit(bg[ts], occ[ts], occ_depth[ts], left, redraw, new, rgb,
                                              _rendered_depth(new, depth, opts), fill)
    return bg, occ, occ_depth
