"""The augment stage's one flat config (its field docstrings are `nerfaug augment --help`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import tyro

from nerfaug.augment.render import RenderOptions


@dataclasses.dataclass
class AugmentConfig:
    dataset: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="DEMOS")]
    """Episode dataset with the original object (read only, never modified)."""
    objects: Annotated[list[Path], tyro.conf.arg(name="object"), tyro.conf.UseAppendAction]
    """One or more novel-object model directories (from `nerfaug object train`); each gets its own output dataset."""
    erase_cache: Path
    """Erase cache of this dataset (from `nerfaug erase`): object-free frames, masks, object trajectory."""
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))]
    """Output folder; one dataset per novel object is written to OUT/<object name>/."""
    workers: int = 0
    """Episodes rendered in parallel processes (0: one per core, at most 8); torch threads are split between them
    (10 place_in_chest demos with the gripper's MJCF: 54 s in one process, 38 s in two, the same files)."""
    torch_threads: int = 0
    """Threads per worker (0: cores / workers)."""
    device: str = "cpu"
    """Torch device for rendering and compositing, e.g. cpu or cuda."""
    noise_seed: int = 0
    """Seed of the per-time-step pose noise (recorded in the output's provenance)."""
    noise_t_m: float = 0.002
    """Per-step translation noise sigma in metres (paper: small noise each time step)."""
    noise_r_deg: float = 0.5
    """Per-step rotation noise sigma in degrees."""
    reuse_renders: bool = True
    """Render a pose that repeats over frames (the wrist camera while the object is held, a static camera while it
    rests) once, and move it to each frame's noisy pose by a depth warp (augment/render_reuse.py; exact with the
    noise off). 3x faster on objects that fill the wrist view; fidelity against the lab's ground truth unchanged
    within 0.04 dB and 0.003 IoU (docs/benchmarks/augment_bench.md)."""
    shadow: bool = True
    """With --gripper-mjcf and a shadow-casting light in it: draw the novel object's shadow on the support plane,
    cast from that light through the model's density, at the darkness measured on the episode's table
    (augment/object_shadow.py; place_in_chest static view +0.25 to +0.3 dB on the carton and the can). Without
    a known light no shadow is drawn, unless --contact-shadow."""
    contact_shadow: bool = False
    """With --shadow where no light is known: a soft contact blob under the object (ambient occlusion). Off by
    default: against the lab's ground truth it cost 0.6-2.0 dB wrist PSNR on place_in_chest (the lab, as MuJoCo,
    has no ambient occlusion; its shadows are cast)."""
    shadow_strength: float = 0.35
    """Darkening at the centre of the contact blob (0..1)."""
    jitter: float = 0.0
    """Colour jitter of the novel object per episode (0 = off; 0.2 = +-20% brightness/contrast/saturation)."""
    match_exposure: bool = True
    """Scale the novel object's brightness per frame by the erase cache's exposure gain: how much brighter or
    darker the original object looked than its model renders it (the gripper's shadow, the camera's exposure)."""
    rest_where_original_rested: bool = True
    """After a release, set the novel object down where erase found the original came to rest (the cache's pose
    fix for that rest, `segment.pose_refine`: a chest's floor 12 mm above the table), not on the table plane where
    the pose chain settles it. Off, or without a fix (erase without --original): the table plane."""
    align_grasp_height: bool = False
    """Lift a shorter novel object into the fingers at the grasp (needs the original object's height)."""
    original_height_m: float = 0.0
    """Height of the original object in metres for grasp-height alignment (0: read from the erase cache)."""
    square_to_pads: bool = False
    """At each grasp, turn the novel object about its vertical axis to where its width across the pads is least, as
    closing pads turn a box flush (augment/fingers.py `square_to_pads`); a round object stays as it is. Off: it keeps
    the original's yaw in the fingers, arbitrary for a round original (a butter box held 10-16 degrees off the pads
    where the can was). With --gripper-mjcf, cook_with_pot's butter: NeRF-Aug 20/20 with the turn, 18/20 without
    (docs/benchmarks/policy_fingers_square_bench.md). The lab's ground truth keeps the original's yaw, so `bench
    augment` runs with it off."""
    finger_depth_bias_m: float = 0.008
    """Added to the erase cache's finger depth (the pads' inner planes) before the depth test: the camera sees the
    pads' faces beyond those planes (8.5 mm on the lab's gripper, tests/segment/test_fingers.py; measured 0 to
    +0.02 novel-object IoU on four objects, none lower). 0 = the planes as they are."""
    gripper_mjcf: Path | None = None
    """The gripper's MJCF (`nerfaug sim gripper-mjcf DEMOS -o gripper.xml` writes the lab's; conventions in
    segment/gripper_render.py). Given, the fingers are redrawn in every camera, closed on the novel object: at its
    width across the pads while held, where the demo shows them at the original's (a 2 cm butter held between
    fingers open at a 6 cm can otherwise), and the whole gripper is an occluder at its rendered depth (erase's
    occluders cover only what stood in front of the original). Not given: the demo's fingers stay."""
    gripper_shadow: bool = True
    """With --gripper-mjcf and a shadow-casting light in it (the lab's MJCF has the lab's key light): darken the
    novel object where the gripper stands between it and that light, by the shadow's darkness measured on the
    table beside the object in each episode (augment/gripper_shadow.py; place_in_chest's held carton and can:
    +1.0 and +1.6 dB wrist PSNR against the lab's ground truth)."""
    pad_half_xz_m: tuple[float, float] = (0.011, 0.019)
    """Half sizes of a finger pad (along the gripper's x, and z = the approach) in metres: the novel object's width
    is measured between the pads, over this region about the tool centre point (the lab's pads)."""
    never_grasped: bool = False
    """The swapped object is static and never grasped (serve_on_plate's plate): no episode is skipped for lack of a grasp."""

    def __post_init__(self) -> None:
        if not self.objects:
            raise ValueError("augment: give at least one --object MODEL directory")
        if self.workers < 0:
            raise ValueError(f"augment: --workers must be >= 0 (0: one per core), got {self.workers}")
        if self.noise_t_m < 0 or self.noise_r_deg < 0:
            raise ValueError("augment: noise sigmas must be >= 0")
        if not 0 <= self.shadow_strength <= 1:
            raise ValueError(f"augment: --shadow-strength must be in [0, 1], got {self.shadow_strength}")
        if not 0 <= self.jitter < 1:
            raise ValueError(f"augment: --jitter must be in [0, 1), got {self.jitter}")
        if not 0 <= self.finger_depth_bias_m <= 0.05:
            raise ValueError(f"augment: --finger-depth-bias-m must be in [0, 0.05] m, got {self.finger_depth_bias_m}")
        if min(self.pad_half_xz_m) <= 0:
            raise ValueError(f"augment: --pad-half-xz-m must be two positive half sizes in metres, got {self.pad_half_xz_m}")
        for p in [self.dataset, self.erase_cache, *self.objects, *([self.gripper_mjcf] if self.gripper_mjcf else [])]:
            if not Path(p).exists():
                raise FileNotFoundError(f"augment: {p} does not exist")
        if Path(self.out).resolve() == Path(self.dataset).resolve():
            raise ValueError("augment: --out must differ from the input dataset (the input is never modified)")

    def render_options(self) -> RenderOptions:
        import math

        return RenderOptions(
            noise_t_m=self.noise_t_m,
            noise_r_rad=math.radians(self.noise_r_deg),
            reuse_renders=self.reuse_renders,
            shadow=self.shadow,
            contact_shadow=self.contact_shadow,
            shadow_strength=self.shadow_strength,
            jitter=self.jitter,
            match_exposure=self.match_exposure,
            rest_where_original_rested=self.rest_where_original_rested,
            align_grasp_height=self.align_grasp_height,
            original_height_m=self.original_height_m or None,
            square_to_pads=self.square_to_pads,
            finger_depth_bias_m=self.finger_depth_bias_m,
            pad_half_xz_m=tuple(self.pad_half_xz_m),
            gripper_shadow=self.gripper_shadow,
            device=self.device,
        )
