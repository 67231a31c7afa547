"""Filling the erased pixels: the background NeRF (the paper's inpainter), static-camera plates, shading
harmonisation, and OpenCV inpainting (the cheap fallback and baseline)."""

from nerfaug.inpaint.background import BackgroundModel, render_rays, render_rays_fast
from nerfaug.inpaint.harmonise import harmonise
from nerfaug.inpaint.opencv_fill import fill_opencv, fill_video_opencv
from nerfaug.inpaint.plate import estimate_plate
from nerfaug.inpaint.train import BackgroundOptions, train_background

__all__ = ["BackgroundModel", "render_rays", "render_rays_fast", "harmonise", "fill_opencv", "fill_video_opencv",
           "estimate_plate", "BackgroundOptions", "train_background"]
