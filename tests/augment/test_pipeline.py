"""The augment stage end to end on a tiny real lab task: real recording, capture, NeRF, erase cache, augment."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from nerfaug.augment.config import AugmentConfig
from nerfaug.augment.erase_cache import EraseCacheError
from nerfaug.augment.model_info import check_scale
from nerfaug.augment.pipeline import run_augment
from nerfaug.data.episodes import DatasetReader

SIZE = 48


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    from nerfaug.augment.erase import run_erase
    from nerfaug.augment.erase_config import EraseConfig
    from nerfaug.bench import lab as L

    root = tmp_path_factory.mktemp("aug")
    demos = L.record_demos("lift_up_high", "", 2, 0, root / "demos", size=SIZE)
    cap = L.capture_object("popcorn", root / "cap", views=24, size=SIZE)
    model = L.train_model(cap, root / "model", seconds=0.0, steps=40)  # step-bounded: repeatable
    # The prompt path (original's box projected through the pose chain) with OpenCV fill keeps this test fast;
    # the model-based masks and the background NeRF are tested in tests/segment and tests/inpaint.
    cache = root / "erase"
    run_erase(EraseConfig(workers=1, dataset=demos, out=cache, roi_min=(-0.05, -0.05, 0.0), roi_max=(0.05, 0.05, 0.16),
                          fill="telea"))
    return root, demos, model, cache


def _cfg(root, demos, model, cache, out="out", **kw):
    return AugmentConfig(dataset=demos, objects=[model], erase_cache=cache, out=root / out, **kw)


def test_augmented_dataset_keeps_actions_and_replaces_frames(lab):
    root, demos, model, cache = lab
    before = DatasetReader(demos).hash()
    res = run_augment(_cfg(root, demos, model, cache, shadow=False))[0]
    assert res["episodes_written"] == 2 and not res["skipped"]
    src, out = DatasetReader(demos), DatasetReader(res["out"])
    assert DatasetReader(demos).hash() == before  # the input is never modified
    prov = out.meta.extra["provenance"]
    assert prov["source_hash"] == before and prov["noise_seed"] == 0 and prov["object_model_hash"]
    assert out.meta.extra["original_object_name"] == src.meta.object_name
    drawn = []
    for i in src.indices:
        a, b = src.load(i), out.load(i)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.T_world_gripper, b.T_world_gripper)
        np.testing.assert_array_equal(a.gripper_opening, b.gripper_opening)
        from nerfaug.augment.erase_cache import EraseCache

        bg = EraseCache(cache).load(i)["object_free"]["wrist"]
        m = b.extras["mask_novel_wrist"]
        assert (m > 128).any(), "the novel object must be visible in some frame"
        # Eq. 4 with no shadow: pixels the object does not cover are exactly the object-free frame.
        np.testing.assert_array_equal(b.frames["wrist"][m == 0], bg[m == 0])
        drawn.append(np.abs(b.frames["wrist"][m > 128].astype(int) - bg[m > 128].astype(int)))
    assert np.concatenate(drawn).mean() > 5  # where the object is drawn, the frame changed


def test_rerun_resumes_and_is_deterministic_across_workers(lab):
    root, demos, model, cache = lab
    first = run_augment(_cfg(root, demos, model, cache, out="det"))[0]
    ref = DatasetReader(first["out"]).load(1).frames["wrist"].copy()
    (Path(first["out"]) / "episode_000001.hdf5").unlink()  # as if the run had died before this episode
    again = run_augment(_cfg(root, demos, model, cache, out="det", workers=2))[0]
    assert again["episodes_already_done"] == 1 and again["episodes_written"] == 1
    np.testing.assert_array_equal(DatasetReader(again["out"]).load(1).frames["wrist"], ref)


def test_refuses_an_erase_cache_of_other_demos(lab, tmp_path):
    root, demos, model, cache = lab
    other = tmp_path / "other"
    shutil.copytree(demos, other)
    (other / "episode_000001.hdf5").unlink()
    with pytest.raises(EraseCacheError, match="other demonstrations"):
        run_augment(_cfg(root, other, model, cache, out="refused"))
    assert not (root / "refused").exists() or not list((root / "refused").rglob("episode_*.hdf5"))


def test_bad_inputs_are_clear(lab, tmp_path):
    root, demos, model, cache = lab
    with pytest.raises(FileNotFoundError, match="does not exist"):
        _cfg(root, demos, tmp_path / "missing_model", cache)
    with pytest.raises(ValueError, match="must differ from the input"):
        AugmentConfig(dataset=demos, objects=[model], erase_cache=cache, out=demos)
    with pytest.raises(ValueError, match="finger-depth-bias-m"):
        _cfg(root, demos, model, cache, finger_depth_bias_m=-0.001)
    with pytest.raises(FileNotFoundError, match="gripper.xml does not exist"):
        _cfg(root, demos, model, cache, gripper_mjcf=tmp_path / "gripper.xml")
    with pytest.raises(ValueError, match="pad-half-xz-m"):
        _cfg(root, demos, model, cache, pad_half_xz_m=(0.011, 0.0))
    with pytest.raises(ValueError, match="--workers must be >= 0"):
        _cfg(root, demos, model, cache, workers=-1)

    @dataclasses.dataclass
    class _InMillimetres:
        extent: np.ndarray

    with pytest.raises(ValueError, match="another unit"):
        check_scale(_InMillimetres(np.array([75.0, 76.0, 51.0])), "model_mm")


def test_exposure_gain_scales_the_drawn_object(lab):
    from nerfaug.augment.erase_cache import EraseCache
    from nerfaug.augment.render import RenderOptions, render_episode
    from nerfaug.nerf.model import ObjectModel

    root, demos, model, cache = lab
    reader, entry = DatasetReader(demos), EraseCache(cache).load(0)
    ep, m = reader.load(0), ObjectModel.load(model)
    assert np.all(entry["exposure_gain"]["wrist"] == 1)  # the prompt path has no model of the original: gain 1
    opts = RenderOptions(noise_t_m=0.0, noise_r_rad=0.0, shadow=False)
    full, mask = render_episode(m, reader.meta, ep, entry, opts, 0)
    dark = dict(entry, exposure_gain={"wrist": np.full(ep.num_steps, 0.5, np.float32)})
    half, _ = render_episode(m, reader.meta, ep, dark, opts, 0)
    off, _ = render_episode(m, reader.meta, ep, dark, dataclasses.replace(opts, match_exposure=False), 0)
    solid = mask["wrist"] == 255
    assert solid.sum() > 20
    a, b = full["wrist"][solid].astype(float), half["wrist"][solid].astype(float)
    np.testing.assert_allclose(b, a * 0.5, atol=1.0)  # eq. 4 with M = 1: the object's colour, halved
    np.testing.assert_array_equal(off["wrist"], full["wrist"])  # --no-match-exposure ignores the gain


def test_finger_depth_bias_decides_who_is_in_front(lab):
    """Fingers 4 mm nearer than the drawn object stay on top; with the 8 mm plane bias they are 4 mm behind it."""
    import torch

    from nerfaug.augment.erase_cache import EraseCache
    from nerfaug.augment.render import RenderOptions, render_episode
    from nerfaug.augment.trajectory import T_obj_cam_per_camera
    from nerfaug.nerf.model import ObjectModel

    root, demos, model, cache = lab
    reader, entry = DatasetReader(demos), EraseCache(cache).load(0)
    ep, m = reader.load(0), ObjectModel.load(model)
    opts = RenderOptions(noise_t_m=0.0, noise_r_rad=0.0, shadow=False)
    T_oc = T_obj_cam_per_camera(reader.meta, ep, entry["T_world_obj"])["wrist"]
    intr = reader.meta.cameras[0].intrinsics
    with torch.no_grad():  # the renderer's own chunks, so every frame's depth is the one render_episode draws with
        depth = np.concatenate([m.render(intr, torch.tensor(T_oc[s:s + opts.chunk_frames], dtype=torch.float32))[2]
                                for s in range(0, len(T_oc), opts.chunk_frames)])
    fingers = dict(entry, mask_gripper={"wrist": np.full(depth.shape, 255, np.uint8)},
                   depth_gripper={"wrist": np.where(depth > 0, depth - 0.004, 0.0).astype(np.float32)})
    free = dict(entry, mask_gripper={"wrist": np.zeros(depth.shape, np.uint8)})
    _, want = render_episode(m, reader.meta, ep, free, opts, 0)
    _, on_top = render_episode(m, reader.meta, ep, fingers, dataclasses.replace(opts, finger_depth_bias_m=0.0), 0)
    _, behind = render_episode(m, reader.meta, ep, fingers, dataclasses.replace(opts, finger_depth_bias_m=0.008), 0)
    assert (want["wrist"] > 127).sum() > 20
    assert (on_top["wrist"] > 127).sum() == 0
    np.testing.assert_array_equal(behind["wrist"] > 127, want["wrist"] > 127)


PADS = (0.05, 0.07)


def test_a_gripper_mjcf_closes_the_fingers_on_the_novel_object(lab):
    """While held, the fingers are the gripper model's at the novel object's width; elsewhere nothing changes.
    The fixture's 40-step popcorn NeRF is a flat sliver below the pads, so the pads' region is made large enough
    to measure it (real models: tests/augment/test_fingers.py and the cook_with_pot figures in the README)."""
    from nerfaug.augment import fingers as Fg
    from nerfaug.augment.erase_cache import EraseCache
    from nerfaug.nerf.model import ObjectModel
    from nerfaug.segment.gripper_render import GripperMJCF, GripperRenderer
    from nerfaug.sim.commands import GripperMJCFConfig, run_gripper_mjcf

    root, demos, model, cache = lab
    xml = run_gripper_mjcf(GripperMJCFConfig(demos, root / "gripper.xml"))
    plain = DatasetReader(run_augment(_cfg(root, demos, model, cache, out="plain", shadow=False))[0]["out"])
    fit = DatasetReader(run_augment(_cfg(root, demos, model, cache, out="fit", shadow=False, gripper_mjcf=xml,
                                         pad_half_xz_m=PADS, gripper_shadow=False))[0]["out"])
    assert fit.meta.extra["provenance"]["gripper_mjcf"]["path"] == str(xml.resolve())
    m, cam = ObjectModel.load(model), fit.meta.cameras[0]
    r = GripperRenderer(GripperMJCF(xml), cam.name, cam.intrinsics, cam.T_gripper_cam)
    moved = kept = 0
    for i in fit.indices:
        ep, a, b, entry = DatasetReader(demos).load(i), plain.load(i), fit.load(i), EraseCache(cache).load(i)
        w_new = Fg.novel_opening(ep.gripper_opening, entry["grasp_events"], ep.T_world_gripper, entry["T_world_obj"],
                                 lambda T_go: Fg.pad_contact_width_m(m, T_go, *PADS, 0.0525))
        np.testing.assert_allclose(b.extras["gripper_opening_drawn"], w_new, atol=1e-6)  # float32 of what was drawn
        assert "gripper_opening_drawn" not in a.extras
        np.testing.assert_array_equal(b.gripper_opening, ep.gripper_opening)  # proprioception stays the demo's
        same = np.abs(w_new - ep.gripper_opening) <= 5e-4
        np.testing.assert_array_equal(b.frames["wrist"][same], a.frames["wrist"][same])
        ts = np.nonzero(~same)[0]
        moved += len(ts)
        if not len(ts):
            continue
        mask, rgb, depth = r.render(ep.T_world_gripper[ts], w_new[ts])
        old, _, _ = r.render(ep.T_world_gripper[ts], ep.gripper_opening[ts], colour=False, depth=False)
        # the new fingers where their picture changes (`fingers.moved`) and the object is not over them: the demo's
        # own finger pixels slid with the finger where the demo shows them, else the render's
        (po, xo), (pn, xn) = (r.finger_parts(ep.T_world_gripper[ts], x[ts]) for x in (ep.gripper_opening, w_new))
        R_world_cam = ep.T_world_gripper[ts, :3, :3] @ cam.T_gripper_cam[:3, :3]
        move = np.einsum("tji,tfj->tfi", R_world_cam, xn - xo)
        own, ok = Fg.carry_demo_fingers(ep.frames["wrist"][ts], pn, depth, po, move, cam.intrinsics,
                                        entry["mask_object"]["wrist"][ts] > 127)
        shown = Fg.moved(old, mask)[1] & (b.extras["mask_novel_wrist"][ts] == 0)
        assert shown.sum() > 50 and (shown & ok).sum() > 20 and (shown & ~ok).any()
        np.testing.assert_array_equal(b.frames["wrist"][ts][shown], np.where(ok[..., None], own, rgb)[shown])
        assert (b.frames["wrist"][ts] != a.frames["wrist"][ts]).any(axis=-1).mean() > 0.01
        # the rest of the gripper (palm, a finger's rim on it) keeps the demo's pixels: no hole filled there
        grip = r.render(ep.T_world_gripper[ts], w_new[ts], colour=False, depth=False, whole=True)[0]
        keep = grip & ~mask & (b.extras["mask_novel_wrist"][ts] == 0) & (a.extras["mask_novel_wrist"][ts] == 0)
        kept += int(keep.sum())
        np.testing.assert_array_equal(b.frames["wrist"][ts][keep], a.frames["wrist"][ts][keep])
    assert moved > 10  # the sliver is narrower than the orange juice: the fingers close further in every grasp
    assert kept > 100
    r.close()


def test_the_gripper_shadow_only_darkens_the_drawn_object(lab):
    """With the MJCF's key light, pixels of the novel object under the gripper are scaled by one darkness per
    episode (measured on the table beside the object), and nothing else in the frame changes."""
    from nerfaug.sim.commands import GripperMJCFConfig, run_gripper_mjcf

    root, demos, model, cache = lab
    xml = run_gripper_mjcf(GripperMJCFConfig(demos, root / "gripper_sh.xml"))
    kw = dict(shadow=False, gripper_mjcf=xml, pad_half_xz_m=PADS)
    lit = DatasetReader(run_augment(_cfg(root, demos, model, cache, out="lit", gripper_shadow=False, **kw))[0]["out"])
    res = run_augment(_cfg(root, demos, model, cache, out="sh", **kw))[0]
    assert res["gripper_shadow_episodes"] == 2
    sh = DatasetReader(res["out"])
    assert sh.meta.extra["provenance"]["options"]["gripper_shadow"]
    darker = 0
    for i in sh.indices:
        a, b = lit.load(i), sh.load(i)
        assert "gripper_shadow_darkness" not in a.extras
        k = float(b.extras["gripper_shadow_darkness"][0])  # measured on the table, recorded per episode
        assert 0.2 <= k < 0.95
        m = b.extras["mask_novel_wrist"]
        np.testing.assert_array_equal(m, a.extras["mask_novel_wrist"])
        np.testing.assert_array_equal(b.frames["wrist"][m == 0], a.frames["wrist"][m == 0])
        fa, fb = a.frames["wrist"].astype(int), b.frames["wrist"].astype(int)
        assert (fb <= fa + 1).all()  # a shadow never brightens
        solid = (m == 255) & (fa.sum(-1) > 60)
        ratio = (fb.sum(-1) + 1.5)[solid] / (fa.sum(-1) + 1.5)[solid]
        shaded = ratio < 0.97
        darker += int(shaded.sum())
        if shaded.sum() > 20:  # the table's darkness, less for faces turned from the light (up to rounding)
            assert (ratio[shaded] > k - 0.06).all() and np.median(ratio[shaded]) < 0.9
    assert darker > 100


def test_the_novel_object_casts_its_shadow_beside_it_from_the_mjcf_light(lab):
    """With the MJCF's key light the novel object's shadow darkens the support plane, never the object itself,
    and no deeper than the shadow's darkness measured on that episode's table; without a light nothing is drawn
    (the contact blob is opt-in)."""
    from nerfaug.sim.commands import GripperMJCFConfig, run_gripper_mjcf

    root, demos, model, cache = lab
    xml = run_gripper_mjcf(GripperMJCFConfig(demos, root / "gripper_cast.xml"))
    kw = dict(gripper_mjcf=xml, pad_half_xz_m=PADS, gripper_shadow=False)
    flat = DatasetReader(run_augment(_cfg(root, demos, model, cache, out="flat", shadow=False, **kw))[0]["out"])
    cast = DatasetReader(run_augment(_cfg(root, demos, model, cache, out="cast", **kw))[0]["out"])
    darker = 0
    for i in cast.indices:
        a, b = flat.load(i), cast.load(i)
        k = float(b.extras["gripper_shadow_darkness"][0])
        for cam in a.frames:
            m = b.extras[f"mask_novel_{cam}"]
            np.testing.assert_array_equal(m, a.extras[f"mask_novel_{cam}"])
            fa, fb = a.frames[cam].astype(int), b.frames[cam].astype(int)
            np.testing.assert_array_equal(fb[m == 255], fa[m == 255])  # the object itself is not shadowed
            assert (fb <= fa + 1).all()
            lit = (m == 0) & (fa.sum(-1) > 150)
            ratio = (fb.sum(-1) + 1.5)[lit] / (fa.sum(-1) + 1.5)[lit]
            assert (ratio > k - 0.05).all()
            darker += int((ratio < 0.95).sum())
    assert darker > 500
    plain = DatasetReader(run_augment(_cfg(root, demos, model, cache, out="plain_sh"))[0]["out"])
    off = DatasetReader(run_augment(_cfg(root, demos, model, cache, out="plain_off", shadow=False))[0]["out"])
    for i in plain.indices:  # no light known, no blob asked for: the shadow option changes nothing
        a, b = off.load(i), plain.load(i)
        for cam in a.frames:
            np.testing.assert_array_equal(a.frames[cam], b.frames[cam])


def test_an_mjcf_without_a_shadow_light_says_so_and_draws_no_shadow(lab):
    import re

    from nerfaug.sim.commands import GripperMJCFConfig, run_gripper_mjcf

    root, demos, model, cache = lab
    xml = run_gripper_mjcf(GripperMJCFConfig(demos, root / "gripper_dark.xml"))
    xml.write_text(re.sub(r"<light [^>]*/>", "", xml.read_text()))
    with pytest.warns(UserWarning, match="gripper_dark.xml has no shadow-casting light"):
        res = run_augment(_cfg(root, demos, model, cache, out="dark", shadow=False, gripper_mjcf=xml,
                               pad_half_xz_m=PADS))[0]
    assert res["episodes_written"] == 2 and res["gripper_shadow_episodes"] == 0


def test_render_reuse_matches_per_frame_renders(lab):
    """The fixture's NeRF seen from one pose by 6 frames: without noise, reuse gives the render itself; with the
    paper's noise, the warped renders match per-frame renders at the noisy poses (the real NeRF, both ways)."""
    import torch

    from nerfaug.augment.render_reuse import noisy_renderer
    from nerfaug.geometry.camera import Intrinsics
    from nerfaug.geometry.se3 import sample_pose_noise
    from nerfaug.nerf.commands import look_at_T
    from nerfaug.nerf.model import ObjectModel

    _, _, model_dir, _ = lab
    model = ObjectModel.load(model_dir)
    intr = Intrinsics(64, 64, 70.0, 70.0, 32.0, 32.0)
    lo, hi = model.bbox
    T_oc = np.repeat(look_at_T(np.array([0.0, -0.12, 0.1]), 0.5 * (lo + hi))[None], 6, axis=0)
    frames, dev = np.arange(6), torch.device("cpu")
    for noise, tol in [(np.broadcast_to(np.eye(4), T_oc.shape), 1e-5),
                       (sample_pose_noise(np.random.default_rng(0), 6, 0.002, 0.0087), None)]:
        direct = noisy_renderer(model, intr, T_oc, noise, reuse=False, device=dev)(frames)
        warped = noisy_renderer(model, intr, T_oc, noise, reuse=True, device=dev, min_px=0)(frames)
        a0, a1 = direct[1], warped[1]
        assert float(a0.sum()) > 50  # the object is in view
        if tol:
            torch.testing.assert_close(a1, a0, atol=tol, rtol=0)
            continue
        iou = float(((a0 > 0.5) & (a1 > 0.5)).sum() / ((a0 > 0.5) | (a1 > 0.5)).sum())
        region = (a0 > 0.5) | (a1 > 0.5)
        mse = float((((direct[0] * a0[..., None] - warped[0] * a1[..., None]) ** 2).sum(-1) / 3)[region].mean())
        # Measured 0.98 / 40 dB; leaving the noise out (the render at the shared pose) scores 0.90 / 28 dB.
        assert iou > 0.95 and 10 * np.log10(1 / mse) > 35, (iou, mse)
        assert not torch.equal(a1[0], a1[1])  # each frame got its own noise


def test_an_erase_cache_whose_original_model_is_gone_says_so(lab, tmp_path):
    """erase stores the original's model path; a cache moved (or a relative path read from another directory)
    must not quietly lose the width reference the fingers are closed by."""
    import json
    import shutil

    from nerfaug.sim.commands import GripperMJCFConfig, run_gripper_mjcf

    root, demos, model, cache = lab
    moved = tmp_path / "erase"
    shutil.copytree(cache, moved)
    meta = json.loads((moved / "erase.json").read_text())
    meta["original"] = "runs/models/white_bottle"  # relative, and not there from here
    meta.setdefault("key_inputs", {})["original_hash"] = "0" * 16
    (moved / "erase.json").write_text(json.dumps(meta))
    xml = run_gripper_mjcf(GripperMJCFConfig(demos, root / "gripper_gone.xml"))
    with pytest.warns(UserWarning, match="runs/models/white_bottle, which is not there"):
        res = run_augment(_cfg(root, demos, model, moved, out="gone", gripper_mjcf=xml, pad_half_xz_m=PADS,
                               workers=1))[0]
    assert res["episodes_written"] == 2


def test_the_whole_gripper_hides_the_novel_object_where_it_is_nearer(lab):
    """Erase's occluders are what stands in front of the original; with the MJCF every gripper pixel nearer than
    the novel object hides it too. Here the cache's occluders are emptied and the object is set 5 cm behind a
    gripper pixel (rigid to the wrist camera), so only the gripper's render can hide it: without the MJCF it is
    drawn over the gripper."""
    import cv2
    import torch

    from nerfaug.augment import pipeline as P
    from nerfaug.augment import render as R
    from nerfaug.augment.render_reuse import noisy_renderer
    from nerfaug.augment.trajectory import camera_poses
    from nerfaug.geometry import pose_chain
    from nerfaug.geometry.camera import rays_cam
    from nerfaug.geometry.se3 import inv_T
    from nerfaug.sim.commands import GripperMJCFConfig, run_gripper_mjcf

    root, demos, model, cache = lab
    xml = run_gripper_mjcf(GripperMJCFConfig(demos, root / "gripper_whole.xml"))
    cfg = _cfg(root, demos, model, cache, out="whole", shadow=False, gripper_mjcf=xml, pad_half_xz_m=PADS,
               gripper_shadow=False, noise_t_m=0.0, noise_r_deg=0.0)
    st, opts = P._open_state(cfg, str(model)), cfg.render_options()
    meta, cam, i = st["reader"].meta, st["reader"].meta.cameras[0], st["reader"].indices[0]
    ep, entry = st["reader"].load(i), st["cache"].load(i)
    for g in ("mask_gripper", "depth_gripper"):
        entry[g] = {c: np.zeros_like(x) for c, x in entry[g].items()}
    renderer, T_wc = st["refit"].renderers[cam.name], camera_poses(meta, ep.T_world_gripper)[cam.name]
    m0, _, z0 = renderer.render(ep.T_world_gripper[:1], ep.gripper_opening[:1], colour=False, whole=True)
    vs, us = np.nonzero(cv2.erode(m0[0].astype(np.uint8), np.ones((7, 7), np.uint8)))
    v, u = int(np.median(vs)), int(np.median(us))
    ray = rays_cam(cam.intrinsics)[v, u]
    T_cam_obj = inv_T(T_wc[0]) @ entry["T_world_obj"][0]
    T_cam_obj[:3, 3] = ray / ray[2] * (z0[0, v, u] + 0.05)
    entry["T_world_obj"], entry["pose_fixes"] = T_wc @ T_cam_obj, []
    _, with_mjcf = R.render_episode(st["model"], meta, ep, entry, opts, 0, st["refit"])
    _, without = R.render_episode(st["model"], meta, ep, entry, opts, 0, None)
    w_new = R._novel_opening(st["refit"], ep, entry["T_world_obj"], entry["grasp_events"], opts)
    grip, _, grip_z = renderer.render(ep.T_world_gripper, w_new, colour=False, whole=True)
    T_oc = pose_chain.T_obj_cam(entry["T_world_obj"], T_wc)
    with torch.no_grad():
        _, alpha, depth = noisy_renderer(st["model"], cam.intrinsics, T_oc, np.broadcast_to(np.eye(4), T_oc.shape),
                                         False, torch.device("cpu"))(np.arange(len(T_oc)))
    front = grip & (alpha.numpy() > 0.5) & (grip_z < depth.numpy() - 0.005)  # clearly nearer than the object
    assert front.sum() > 50
    assert (with_mjcf[cam.name][front] == 0).all()
    assert (without[cam.name][front] > 127).mean() > 0.9
