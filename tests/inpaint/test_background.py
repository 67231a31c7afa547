import numpy as np
import torch

from nerfaug.geometry import camera, se3
from nerfaug.inpaint.background import BackgroundModel, auto_box, render_rays, render_rays_fast
from nerfaug.inpaint.train import BackgroundOptions, RayGroup, RaySet, train_background, unit_rays_cam
from nerfaug.nerf.field import FieldSpec


def _texture(x, y):
    return np.stack([0.5 + 0.35 * np.sin(18 * x), 0.5 + 0.35 * np.cos(14 * y), 0.4 + 0.2 * np.sin(9 * (x + y))], -1)


def _render(intr, T_world_cam):
    """The tiny synthetic scene: a textured floor z = 0 and a sky colour, rendered exactly."""
    o, d = camera.rays_world(intr, T_world_cam)
    s = -o[..., 2] / d[..., 2]
    p = o + s[..., None] * d
    img = _texture(p[..., 0], p[..., 1])
    img[s <= 0] = (0.2, 0.3, 0.8)
    return (img.clip(0, 1) * 255 + 0.5).astype(np.uint8)


def _poses(n, rng):
    out = []
    for _ in range(n):
        target = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), 0.0])
        eye = target + np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.25, 0.4)])
        z = (target - eye) / np.linalg.norm(target - eye)
        x = np.cross(z, [0, 1, 0])
        x /= np.linalg.norm(x)
        out.append(se3.make_T(np.stack([x, np.cross(z, x), z], 1), eye))
    return np.stack(out)


def _psnr(a, b):
    return float(-10 * np.log10(((a.astype(np.float64) - b) ** 2).mean() / 255**2))


def _render_model(m, intr, T):
    o, d = camera.rays_world(intr, T)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    rgb = render_rays_fast(m, torch.tensor(o.reshape(-1, 3), dtype=torch.float32),
                           torch.tensor(d.reshape(-1, 3), dtype=torch.float32))
    return (rgb.numpy().reshape(T.shape[0], intr.height, intr.width, 3).clip(0, 1) * 255).astype(np.uint8)


def test_empty_volume_renders_the_floor_and_far_field():
    m = BackgroundModel(torch.tensor([-1.0, -1, 0]), torch.tensor([1.0, 1, 0.5]), FieldSpec(resolutions=(8,)))
    with torch.no_grad():
        m.field.mlp[-1].bias[0] = -30.0  # no density anywhere
    o = torch.tensor([[0.0, 0, 1.0], [0.0, 0, 1.0]])
    d = torch.tensor([[0.0, 0, -1.0], [0.0, 0, 1.0]])  # down to the floor; up, missing it
    rgb, _ = render_rays(m, o, d, 16)
    floor = m.field(torch.tensor([[0.0, 0, 1e-5]]))[1][0]
    torch.testing.assert_close(rgb[0], floor, atol=1e-5, rtol=0)
    torch.testing.assert_close(rgb[1], m.far_colour(d[1:])[0], atol=1e-5, rtol=0)
    torch.testing.assert_close(render_rays_fast(m, o, d, 16), rgb.detach(), atol=1e-5, rtol=0)


def test_background_field_learns_a_tiny_scene_and_round_trips(tmp_path):
    intr = camera.Intrinsics(24, 24, 20.0, 20.0, 12.0, 12.0)
    rng = np.random.default_rng(0)
    T_tr, T_te = _poses(40, rng), _poses(4, rng)
    frames = np.stack([_render(intr, T) for T in T_tr])
    test = np.stack([_render(intr, T) for T in T_te])
    d = unit_rays_cam(intr)
    valid = np.ones(frames.shape[:3], bool)
    valid[:, 8:16, 8:16] = False  # masked pixels are never trained on
    frames[~valid] = 255  # ...so their content must not leak into the model
    rays = RaySet([RayGroup(torch.from_numpy(d), torch.from_numpy(frames), torch.from_numpy(valid),
                            torch.tensor(T_tr, dtype=torch.float32))])
    lo, hi = auto_box(T_tr, d.reshape(-1, 3)[::5], 0.0, 0.1, 1.0)
    torch.set_num_threads(2)
    opts = BackgroundOptions(iters=400, rays_per_batch=1024, samples_per_ray=16, resolutions=(32, 64), occ_warmup=50)
    m0 = BackgroundModel(torch.tensor(lo, dtype=torch.float32), torch.tensor(hi, dtype=torch.float32),
                         FieldSpec(resolutions=(32, 64)))
    m = train_background(rays, lo, hi, opts)
    before, after = _psnr(_render_model(m0, intr, T_te), test), _psnr(_render_model(m, intr, T_te), test)
    assert after > 24 and after > before + 8, (before, after)
    assert float(m.occ.float().mean()) < 0.5  # empty space above the floor was pruned
    m.save(tmp_path / "bg")
    m2 = BackgroundModel.load(tmp_path / "bg")
    np.testing.assert_array_equal(_render_model(m2, intr, T_te[:1]), _render_model(m, intr, T_te[:1]))
