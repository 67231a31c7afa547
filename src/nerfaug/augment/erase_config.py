"""The erase stage's one flat config (its field docstrings are `nerfaug erase --help`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Literal

import tyro

from nerfaug.augment.trajectory import GraspConfig
from nerfaug.inpaint.train import BackgroundOptions
from nerfaug.segment.gripper import GripperMaskConfig
from nerfaug.segment.object_masks import MaskOptions
from nerfaug.segment.pose_refine import RefineOptions

# Fields that do not change what is computed: left out of the cache key.
# Input files enter the key by their content hash, not their path.
NOT_IN_KEY = ("dataset", "out", "device", "threads", "workers", "rebuild", "original", "prompts", "sam_checkpoint",
              "gripper_mjcf")
# The fields each cached stage depends on (besides the inputs and the stages before it): changing a later
# stage's field keeps the earlier stages' files.
STAGE_FIELDS = {
    "masks": ("roi_min", "roi_max", "sam_model_type", "grasp_signal", "close_below_m", "open_above_m",
              "attach_radius_m", "settle_on_release", "never_grasped", "sigma_t_m", "sigma_r_rad", "held_sigma_scale",
              "max_band_px", "grabcut_iters", "grabcut_min_px", "front_min_px", "allow_other_object", "refine_pose_m",
              "refine_one_view"),
    "occluders": ("gripper_bins", "gripper_change_threshold", "gripper_max_changed_fraction", "bg_frame_stride", "seed"),
    "background": ("fill", "bg_iters", "bg_rays", "bg_samples", "bg_height_m", "bg_max_extent_m", "shadow_fill"),
}


@dataclasses.dataclass
class EraseConfig:
    dataset: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="DEMOS")]
    """Episode dataset with the original object (read only, never modified)."""
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))]
    """Erase cache directory (created; a rerun with the same inputs resumes, other inputs rebuild it)."""
    original: Path | None = None
    """Model of the original object (`nerfaug object train` on a capture of it): masks are its alpha rendered at
    the pose chain's T_obj_cam(t), refined by GrabCut. Without it, give --prompts or --roi-min/--roi-max."""
    prompts: Path | None = None
    """JSON of first-frame prompts {"<episode>": {"<camera>": {"box": [x0, y0, x1, y1]} | {"points": [[x, y]]}}}
    (the camera level may be left out for a one-camera dataset): GrabCut, tracked by optical flow."""
    roi_min: tuple[float, float, float] | None = None
    """Without a model: corner of the original object's box in its own frame (metres, origin at the base centre),
    projected through the pose chain into every frame as the prompt."""
    roi_max: tuple[float, float, float] | None = None
    """Opposite corner of that box."""
    sam_checkpoint: Path | None = None
    """Prompt path only: segment the first frame with Segment Anything from this checkpoint (needs the
    segment-anything package; never downloaded) instead of GrabCut."""
    sam_model_type: str = "vit_b"
    """Segment Anything variant of the checkpoint: vit_b, vit_l or vit_h."""
    fill: Literal["nerf", "telea", "ns"] = "nerf"
    """How masked pixels are filled: the background NeRF (static cameras use their background plate), or OpenCV
    inpainting (Telea / Navier-Stokes), the cheap fallback."""
    grasp_signal: Literal["command", "opening"] = "command"
    """Grasps from the gripper command (the last action column, for '+gripper' action spaces) or from the
    measured opening with the thresholds below (as `nerfaug augment` reads them: both stages must agree)."""
    close_below_m: float = GraspConfig.close_below_m
    """The gripper counts as closed once its opening drops below this (metres)."""
    open_above_m: float = GraspConfig.open_above_m
    """...and open again once it rises above this (hysteresis)."""
    attach_radius_m: float = GraspConfig.attach_radius_m
    """A closing grasps the object only if the gripper origin is this close to the object's origin."""
    settle_on_release: bool = GraspConfig.settle_on_release
    """A released object is settled upright onto the support plane."""
    never_grasped: bool = False
    """The original object is static for the whole episode (e.g. the plate in serve_on_plate)."""
    sigma_t_m: float = MaskOptions.sigma_t_m
    """Pose translation uncertainty of the resting object (metres, one sigma): sizes GrabCut's band."""
    sigma_r_rad: float = MaskOptions.sigma_r_rad
    """Pose rotation uncertainty (radians, one sigma)."""
    held_sigma_scale: float = MaskOptions.held_sigma_scale
    """Uncertainty multiplier while the object is held (grasp slip)."""
    refine_pose_m: float = RefineOptions.range_m
    """With --original: each grasp's hold and each rest after a release gets the translation (up to this far, per
    axis, metres) that best explains the frames, rendered and compared (`segment.pose_refine`): the chain freezes a
    grasp that slips and sets a released object on the table when it lands on a chest's floor. 0: off."""
    refine_one_view: bool = RefineOptions.one_view
    """Also move spans no camera sees from more than one pose (a hold in the wrist camera alone), where depth is
    seen only as size: finds a 1 cm slip halfway, and moves holds that do not slip by 7-14 mm
    (`RefineOptions.one_view`)."""
    max_band_px: float = MaskOptions.max_band_px
    """Cap on GrabCut's band half-width in pixels."""
    grabcut_iters: int = MaskOptions.grabcut_iters
    """GrabCut iterations per frame (0: keep the rendered silhouette)."""
    grabcut_min_px: int = MaskOptions.min_sure_px
    """Frames whose silhouette, eroded by the band, keeps fewer pixels than this keep the rendered silhouette: on a
    bottle a few pixels wide GrabCut moved more boundary pixels wrong than right (0: GrabCut everywhere)."""
    front_min_px: int = 20
    """Never-grasped objects: blobs of at least this many pixels inside the rendered silhouette whose colour the
    model explains not even as a shade of it (`segment.object_masks.front_of_object`: the pear set on the plate,
    the held pear over it) are in front of the object: kept in the object-free frame and stored with the
    occluders, so augment draws them over the novel object. 0: off. Grasped objects never use it (their
    model's render under grasp slip leaves too many of their own pixels unexplained)."""
    fill_grow_px: int = 2
    """The filled region is the object mask grown by this many pixels (covers its soft edge and shadow line)."""
    gripper_mjcf: Path | None = None
    """The gripper's MJCF (`nerfaug sim gripper-mjcf` writes the lab's; conventions in `segment.gripper_render`):
    the whole gripper is rendered at every frame's pose and opening in every camera, and what of it is nearer
    than the original object's render is its exact occluder mask and depth, in place of the masks estimated from
    the demos (still pixels in a wrist view, a plate difference in a static view)."""
    gripper_bins: int = GripperMaskConfig.n_bins
    """Gripper-opening bins for the finger masks of wrist cameras."""
    gripper_change_threshold: float = GripperMaskConfig.change_threshold
    """A pixel 'changed' when its colour departs from its median by more than this (of 1.0)."""
    gripper_max_changed_fraction: float = GripperMaskConfig.max_changed_fraction
    """A wrist pixel is gripper when it changed in at most this fraction of frames (the world moves behind it)."""
    bg_iters: int = 800
    """Background NeRF optimisation steps."""
    bg_rays: int = 2048
    """Background NeRF rays per step."""
    bg_samples: int = BackgroundOptions.samples_per_ray
    """Volume samples per ray above the support plane."""
    bg_height_m: float = 0.3
    """Height of the background box above the support plane (metres)."""
    bg_max_extent_m: float = 1.2
    """Largest side of the background box in x and y (metres)."""
    bg_frame_stride: int = 2
    """Every n-th frame of each episode trains the background NeRF."""
    restore_fingers: bool = True
    """Wrist cameras: model the fingers as sliding along the gripper's closing axis y (`segment.fingers`): where the
    original object hid them, draw them back (their view at a wider opening, moved) instead of the background
    NeRF's table, as behind a narrower novel object they show; and store the visible fingers' depth, so a wider
    novel object is drawn over them. Off: neither (for a gripper frame other than TCP origin, y closing).
    With --gripper-mjcf, in every camera the gripper's pixels the object hid get its rendered colour instead."""
    finger_plane_offset_m: float = 0.0
    """Depth of the fingers for --restore-fingers: their pixels are taken to lie on the planes y = +-(opening / 2
    + this), the pads' inner faces at 0 (the gripper frame's origin must be the tool centre point)."""
    harmonise: bool = True
    """Carry the frame's shading at the hole's border (a moving shadow, exposure) into the rendered fill."""
    shadow_fill: bool = True
    """With --gripper-mjcf and a shadow-casting light in it: the background NeRF learns the table lit (its pixels
    in the gripper's shadow, by a ray test against the gripper's boxes on the table plane, divided by the shadow's
    darkness measured on the table; rays that pass the NeRF's occupied cells over the plane, a chest's floor or a
    pot's inside, are left as they are), and the fill darkens the pixels each frame's gripper shades. Off (or no MJCF light): the NeRF
    learns what the frames show, the moving shadow averaged in."""
    scene_occlusion: bool = True
    """Static cameras: pixels of the original's mask that show the background plate (the still scene, as seen when
    nothing covers it) are not the object (GrabCut spill), and those inside its rendered silhouette are the still
    scene hiding it (a bottle's lower half behind a chest's wall, a can's base behind a pot's rim): occluders, kept
    in every frame and always in front, so augment draws the novel object behind them too
    (`erase_stages._hidden_by_scene`; grown by --scene-grow-px)."""
    scene_edge: bool = True
    """Static cameras, with --scene-occlusion: the hidden pixels also take their neighbours in the silhouette that
    are nearer the plate than the original's render but not within --plate-threshold of it: the wall's edge, where
    a pot's thin rim blends with what stands behind it (the rim over the soup can is 25-30 levels darker than over
    the empty pot). cook_with_pot's butter in the pot, static IoU 0.880 -> 0.919 (`docs/benchmarks/augment_bench.md`)."""
    scene_grow_px: int = 4
    """Static cameras, with --scene-occlusion: the still scene that hides the original reaches past its silhouette
    (a wider novel object is hidden by the same wall): its pixels grow by up to this many pixels into those that
    show the background plate in the hidden pixels' colour (`erase_stages._grow_scene`); 0: not grown."""
    scene_grow_tol: float = 0.15
    """Largest per-channel difference (of 1.0) between a pixel's plate colour and the hidden pixels' median plate
    colour for --scene-grow-px to take it. The hidden pixels are often the wall's lit rim, its face below darker:
    on place_in_chest's soup can 0.12 stopped 1/255 short of the face (static IoU 0.897; 0.15: 0.913; 0.2: 0.906,
    the growth reaching the can's own pixels). No other task's static IoU drops at 0.15."""
    plate_threshold: float = 0.025
    """Largest per-channel difference (of 1.0) between the frame and a static camera's background plate for a pixel
    of the original's mask that shows the plate (`segment.object_masks.shows_plate`)."""
    static_plate: bool = False
    """Static cameras fill from their background plate (per-pixel median of object-free observations) instead of
    the NeRF; measured worse in the lab (the gripper hovers over the object's place, so the median keeps it)."""
    allow_other_object: bool = False
    """Accept an original-object model whose name differs from the dataset's object_name."""
    device: str = "cpu"
    """Torch device for rendering and the background NeRF (cpu, cuda, ...)."""
    threads: int = 0
    """Torch threads for a GPU run's CPU side (0: all cores). On the CPU the NeRF work runs on one thread with
    denormals flushed: measured 50x faster than two threads that compute on denormal floats."""
    workers: int = 0
    """Processes computing episodes at once in the per-episode steps (masks, fill); 0: one per core, at most 8.
    The result does not depend on it."""
    seed: int = 0
    """Seed of the background NeRF and of frame subsampling."""
    rebuild: bool = False
    """Discard an existing cache at --out and compute everything again."""

    def __post_init__(self) -> None:
        modes = [self.original is not None, self.prompts is not None, self.roi_min is not None]
        if not any(modes):
            raise ValueError("erase: say how to find the original object: --original MODEL (recommended), "
                             "--prompts PROMPTS.json, or --roi-min X Y Z --roi-max X Y Z")
        if self.original is not None and (self.prompts is not None or self.roi_min is not None):
            raise ValueError("erase: give either --original or the prompt options (--prompts, --roi-*), not both")
        if (self.roi_min is None) != (self.roi_max is None):
            raise ValueError("erase: --roi-min and --roi-max go together")
        if self.roi_min is not None and not all(a < b for a, b in zip(self.roi_min, self.roi_max)):
            raise ValueError(f"erase: --roi-min {self.roi_min} must be below --roi-max {self.roi_max} on every axis")
        if self.sam_checkpoint is not None and self.prompts is None:
            raise ValueError("erase: --sam-checkpoint needs --prompts (it segments the prompted first frames)")
        if (min(self.fill_grow_px, self.threads, self.front_min_px, self.workers, self.grabcut_min_px) < 0
                or self.bg_frame_stride < 1):
            raise ValueError("erase: --fill-grow-px >= 0, --bg-frame-stride >= 1, --threads >= 0, --front-min-px >= 0, "
                             "--workers >= 0, --grabcut-min-px >= 0 are required")
        if self.scene_grow_px < 0 or not 0 < self.scene_grow_tol <= 1:
            raise ValueError(f"erase: --scene-grow-px must be >= 0 and --scene-grow-tol in (0, 1], got "
                             f"{self.scene_grow_px}, {self.scene_grow_tol}")
        if not 0 < self.plate_threshold <= 1:
            raise ValueError(f"erase: --plate-threshold must be in (0, 1], got {self.plate_threshold}")
        if not 0 <= self.refine_pose_m <= 0.05:  # also refuses nan
            raise ValueError(f"erase: --refine-pose-m is metres, 0 (off) to 0.05, got {self.refine_pose_m}")
        if not (self.bg_height_m > 0 and self.bg_max_extent_m > 0):
            raise ValueError("erase: --bg-height-m and --bg-max-extent-m must be > 0")
        if not abs(self.finger_plane_offset_m) <= 0.05:  # also refuses nan
            raise ValueError(f"erase: --finger-plane-offset-m is metres beyond the pads' inner faces, within +-0.05; "
                             f"got {self.finger_plane_offset_m}")
        for p in (self.original, self.prompts, self.sam_checkpoint, self.gripper_mjcf):
            if p is not None and not Path(p).exists():
                raise FileNotFoundError(f"erase: {p} does not exist")
        if Path(self.out).resolve() == Path(self.dataset).resolve():
            raise ValueError("erase: --out must differ from the dataset directory (the demos are never modified)")
        # The sub-configs validate their own ranges, with their own messages.
        self.grasp(), self.mask_options(), self.gripper_options(), self.background_options()

    def grasp(self) -> GraspConfig:
        return GraspConfig(close_below_m=self.close_below_m, open_above_m=self.open_above_m,
                           attach_radius_m=self.attach_radius_m, settle_on_release=self.settle_on_release,
                           never_grasped=self.never_grasped, signal=self.grasp_signal)

    def mask_options(self) -> MaskOptions:
        return MaskOptions(self.sigma_t_m, self.sigma_r_rad, self.held_sigma_scale, max_band_px=self.max_band_px,
                           grabcut_iters=self.grabcut_iters, min_sure_px=self.grabcut_min_px,
                           front_min_px=self.front_min_px if self.never_grasped else 0)

    def refine_options(self) -> RefineOptions:
        return RefineOptions(range_m=self.refine_pose_m, one_view=self.refine_one_view)

    def gripper_options(self) -> GripperMaskConfig:
        return GripperMaskConfig(n_bins=self.gripper_bins, change_threshold=self.gripper_change_threshold,
                                 max_changed_fraction=self.gripper_max_changed_fraction)

    def background_options(self) -> BackgroundOptions:
        return BackgroundOptions(iters=self.bg_iters, rays_per_batch=self.bg_rays, samples_per_ray=self.bg_samples,
                                 seed=self.seed)

    def stage_dicts(self) -> dict[str, dict]:
        """Cumulative config of each stage: masks, occluders, background, final (= key_dict)."""
        full, out, acc = self.key_dict(), {}, {}
        for stage, names in STAGE_FIELDS.items():
            acc.update({k: full[k] for k in names})
            out[stage] = dict(acc)
        out["final"] = full
        return out

    def key_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for k in NOT_IN_KEY:
            d.pop(k)
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in d.items()}
