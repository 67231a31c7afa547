"""Original-object masks (rendered from its model at the pose chain, refined by GrabCut; or prompted and
tracked), finger / robot masks, and the optional Segment Anything adapter (`segment.sam`, imported on use)."""

from nerfaug.segment.gripper import GripperMaskConfig, GripperModel, estimate_gripper_model
from nerfaug.segment.object_masks import MaskOptions, masks_from_model
from nerfaug.segment.prompt import Prompt, roi_boxes, segment_prompt, track
from nerfaug.segment.refine import refine_mask, trimap_from_alpha, uncertainty_radius_px

__all__ = ["GripperMaskConfig", "GripperModel", "estimate_gripper_model", "MaskOptions", "masks_from_model",
           "Prompt", "roi_boxes", "segment_prompt", "track", "refine_mask", "trimap_from_alpha",
           "uncertainty_radius_px"]
