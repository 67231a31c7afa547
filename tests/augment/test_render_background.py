"""erase's background render: one ray per distinct camera pose and pixel, copied to the frames that repeat it."""

import numpy as np
import torch

from nerfaug.augment.erase_stages import render_background
from nerfaug.geometry import camera, se3
from nerfaug.inpaint.background import BackgroundModel, render_rays_fast
from nerfaug.inpaint.train import unit_rays_cam
from nerfaug.nerf.field import FieldSpec


def _pose(eye):
    z = -np.asarray(eye, float) / np.linalg.norm(eye)  # looking at the origin
    x = np.cross(z, [0, 1, 0])
    x /= np.linalg.norm(x)
    return se3.make_T(np.stack([x, np.cross(z, x), z], 1), eye)


def test_repeated_poses_render_what_each_frame_alone_would():
    torch.manual_seed(0)
    m = BackgroundModel(torch.tensor([-0.3, -0.3, 0.0]), torch.tensor([0.3, 0.3, 0.2]), FieldSpec(resolutions=(8, 16)))
    with torch.no_grad():  # a textured, half-transparent volume
        for p in m.parameters():
            p.normal_(0.0, 1.0)
    intr = camera.Intrinsics(20, 16, 18.0, 18.0, 10.0, 8.0)
    A, B = _pose([0.1, 0.05, 0.5]), _pose([-0.2, 0.1, 0.4])
    T_wc = np.stack([A, B, A, A, B])  # a static camera repeats one pose; a wrist camera while the arm stands still
    rng = np.random.default_rng(0)
    region = rng.random((5, 16, 20)) < 0.4
    out = render_background(m, intr, T_wc, region, unit_rays_cam(intr), "cpu", chunk=97)
    o, d = camera.rays_world(intr, T_wc)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    ref = render_rays_fast(m, torch.tensor(o.reshape(-1, 3), dtype=torch.float32),
                           torch.tensor(d.reshape(-1, 3), dtype=torch.float32))
    ref = (ref.clamp(0, 1) * 255 + 0.5).to(torch.uint8).numpy().reshape(5, 16, 20, 3)
    assert np.abs(out[region].astype(int) - ref[region]).max() <= 1
    assert (out[~region] == 0).all()
    assert ref[region].std() > 3  # the field is not flat: a wrong pixel or pose would show
    assert render_background(m, intr, T_wc, np.zeros_like(region), unit_rays_cam(intr), "cpu").sum() == 0
