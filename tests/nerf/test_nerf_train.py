"""End to end on the analytic capture: quality on held-out views, checkpoints, resume, rays."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import nerf_synthetic as S
from conftest import tiny_config
from nerfaug.geometry.camera import project
from nerfaug.geometry.se3 import inv_T
from nerfaug.nerf.evaluate import evaluate_views
from nerfaug.nerf.model import ObjectModel
from nerfaug.nerf.prepare import build_rays, field_box, training_frame
from nerfaug.nerf.train import train_object


def _gt(capture, frames):
    rgb, a = zip(*(S.render_object(capture.T_world_cam[i], capture.intrinsics[i]) for i in frames))
    return np.stack(rgb).astype(np.float32), np.stack(a).astype(np.float32)


def test_tiny_training_reaches_psnr_and_iou_on_held_out_views(capture, trained):
    model, _ = trained
    frames = model.provenance["capture"]["holdout_frames"]
    assert frames == [0, 8, 16]
    res = evaluate_views(model, capture, frames, _gt(capture, frames))
    assert res["psnr_rgba"] > 24.0, res
    assert res["iou"] > 0.8, res
    # The canonical frame sits at the base of the sphere: centre xy (within a cell or two), z on the support.
    np.testing.assert_allclose(model.T_world_obj_capture[:3, 3], [S.CENTRE[0], S.CENTRE[1], 0.0], atol=0.006)
    np.testing.assert_allclose(model.extent, [2 * S.RADIUS] * 3, atol=0.012)


def test_render_is_batched_and_shaped(capture, trained):
    model, _ = trained
    T = inv_T(model.T_world_obj_capture) @ capture.T_world_cam[:3]
    rgb, alpha, depth = model.render(capture.intrinsics[0], T)
    assert rgb.shape == (3, 40, 40, 3) and alpha.shape == depth.shape == (3, 40, 40)
    assert rgb.dtype == torch.float32 and alpha.dtype == torch.float32
    rgb1, alpha1, _ = model.render(capture.intrinsics[0], torch.as_tensor(T[1]), chunk=97)  # chunked, one pose
    np.testing.assert_allclose(alpha1[0].numpy(), alpha[1].numpy(), atol=1e-5)
    # Depth of covered pixels is the camera-to-sphere distance, about (distance to centre - radius).
    cam_dist = np.linalg.norm(capture.T_world_cam[0, :3, 3] - S.CENTRE)
    z = depth[0][alpha[0] > 0.99]
    assert z.numel() > 20 and cam_dist - S.RADIUS - 0.01 < float(z.min()) < cam_dist
    with pytest.raises(ValueError, match="T_obj_cam"):
        model.render(capture.intrinsics[0], np.eye(3))
    with pytest.raises(ValueError, match="not rigid"):
        model.render(capture.intrinsics[0], np.diag([2.0, 1, 1, 1]))


def test_checkpoint_round_trip_renders_identically(capture, trained, tmp_path):
    model, out = trained
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["schema"] == "nerfaug.object_nerf" and cfg["convention"] == "opencv" and cfg["units"] == "m"
    assert cfg["provenance"]["capture"]["num_frames"] == 24 and cfg["provenance"]["capture"]["content_hash"]
    assert not any(p.suffix in (".pt", ".pth", ".pkl") for p in out.rglob("*"))
    loaded = ObjectModel.load(out)
    T = inv_T(model.T_world_obj_capture) @ capture.T_world_cam[:2]
    for a, b in zip(model.render(capture.intrinsics[0], T), loaded.render(capture.intrinsics[0], T)):
        assert torch.equal(a, b)
    np.testing.assert_array_equal(loaded.T_world_obj_capture, model.T_world_obj_capture)


@pytest.mark.parametrize("key,value,match", [("schema", "other", "schema"), ("schema_version", 99, "schema_version"),
                                             ("convention", "opengl", "convention")])
def test_load_rejects_wrong_schema_or_convention(trained, tmp_path, key, value, match):
    model, _ = trained
    model.save(tmp_path / "m")
    cfg = json.loads((tmp_path / "m" / "config.json").read_text())
    cfg[key] = value
    (tmp_path / "m" / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=match):
        ObjectModel.load(tmp_path / "m")
    with pytest.raises(FileNotFoundError, match="not an object model"):
        ObjectModel.load(tmp_path)


def test_resume_continues_to_the_same_model(capture, tmp_path, monkeypatch):
    from nerfaug.nerf import train as train_mod

    cfg = tiny_config(steps=40, save_every=20)
    straight = train_object(capture, cfg, tmp_path / "a")
    real_step, calls = train_mod._Trainer.step, []

    def crashing_step(self):
        calls.append(1)
        if len(calls) > 25:  # killed mid-run, 5 steps after the state of step 20 was written
            raise KeyboardInterrupt
        return real_step(self)

    monkeypatch.setattr(train_mod._Trainer, "step", crashing_step)
    with pytest.raises(KeyboardInterrupt):
        train_object(capture, cfg, tmp_path / "b")
    monkeypatch.setattr(train_mod._Trainer, "step", real_step)
    resumed = train_object(capture, cfg, tmp_path / "b")
    assert resumed.provenance["train"]["steps"] == 40
    for (k, a), b in zip(straight.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), k
    with pytest.raises(ValueError, match="other settings"):
        train_object(capture, tiny_config(steps=60, lr=0.05), tmp_path / "b")


def test_training_rays_unproject_to_their_pixels(capture):
    T_world_obj = training_frame(capture.roi)
    lo, hi = field_box(capture.roi, T_world_obj, 0.0)
    frames = np.array([3, 7])
    T_obj_cam = inv_T(T_world_obj) @ capture.T_world_cam[frames]
    rays = build_rays(capture, frames, T_obj_cam, lo, hi, 0.0)
    intr = capture.intrinsics[0]
    for j in range(2):
        sel = torch.nonzero(rays.frame == j).squeeze(-1)
        # A point 0.3 m along each ray, taken into the camera and projected, lands on that pixel's centre.
        p_cam = rays.d_cam[sel].double().numpy() * 0.3
        uv = project(intr, p_cam)
        pix = sel - sel[0]
        np.testing.assert_allclose(uv, np.stack([pix % 40 + 0.5, pix // 40 + 0.5], -1), atol=1e-4)
        assert set(rays.box.tolist()) <= set(range(rays.frame.numel()))


def test_roi_object_frame_becomes_the_canonical_frame(capture):
    """An oriented ROI (yawed 0.6 rad, origin 1 cm off the sphere's base) is the model's frame exactly, and the
    object renders right through it."""
    import dataclasses

    from nerfaug.data.capture import ROI
    from nerfaug.geometry.se3 import make_T, rot_z

    T_world_obj = make_T(rot_z(0.6), [S.CENTRE[0] + 0.01, S.CENTRE[1], 0.0])
    c = (inv_T(T_world_obj) @ np.r_[S.CENTRE, 1])[:3]
    roi = ROI(c - [0.06, 0.06, 0.06], c + [0.06, 0.06, 0.05], 0.0, T_world_obj)
    model = train_object(dataclasses.replace(capture, roi=roi, extra_meta={"object": "sphere"}), tiny_config(steps=120))
    np.testing.assert_array_equal(model.T_world_obj_capture, T_world_obj)
    assert model.provenance["object_name"] == "sphere"  # the capture's label names the model (augment uses it)
    frames = model.provenance["capture"]["holdout_frames"]
    res = evaluate_views(model, capture, frames, _gt(capture, frames))
    assert res["psnr_rgba"] > 23.0 and res["iou"] > 0.8, res
    lo, hi = model.bbox  # the sphere's footprint sits 1 cm off the origin along the frame's rotated -x
    np.testing.assert_allclose(0.5 * (lo + hi)[:2], c[:2], atol=0.006)
