"""Object NeRF: learn a novel object from a wrist-camera capture, render it at any `T_obj_cam`.

    model = train_object(read_capture("capture/"), ObjectTrainConfig(), out_dir="model/")
    rgb, alpha, depth = model.render(intrinsics, T_obj_cam)      # alpha is the paper's M_nerf
    I = rgb * alpha[..., None] + I_bg * (1 - alpha[..., None])    # eq. 4

Pure functions in `render` (volume_render, ray_aabb, distortion_loss) and `raymarch` (march_dense,
march_windows, splat_first_hit); the field (`field.TriPlaneField`), occupancy grid and background are modules.
"""

from nerfaug.nerf.model import ObjectModel, render
from nerfaug.nerf.render import volume_render
from nerfaug.nerf.train import ObjectTrainConfig, train_object

__all__ = ["ObjectModel", "ObjectTrainConfig", "render", "train_object", "volume_render"]
