"""Erase with the gripper's MJCF on a real lab episode (wrist + static camera): the occluder masks rendered from
it against the lab's own gripper masks, their depth, the refusal of an MJCF that does not fit, and what its light
tells: the original's cast shadow lifted, the gripper's shadow left out of the exposure gain."""

from pathlib import Path

import numpy as np
import pytest

from nerfaug.augment.erase import EraseCache, EraseConfig, run_erase
from nerfaug.augment.erase_stages import unshadow
from nerfaug.data.episodes import DatasetReader

SIZE = 48


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    from nerfaug.bench import lab as L
    from nerfaug.sim.groundtruth import GroundTruthConfig, groundtruth
    from nerfaug.sim.tasks import get_task

    root = tmp_path_factory.mktemp("erase_grip")
    demos = L.record_demos("lift_up_high", "", 1, 0, root / "demos", cameras=("wrist", "static"), size=SIZE)
    groundtruth(GroundTruthConfig(demos=demos, out=root / "gt", novel=(get_task("lift_up_high").novel[0],)))
    obj = DatasetReader(demos).meta.object_name
    cap = L.capture_object(obj, root / "cap", views=24, size=SIZE)
    model = L.train_model(cap, root / "model", seconds=0.0, steps=60)
    return root, demos, model, L.gripper_mjcf(demos)


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def test_gripper_masks_from_the_mjcf_match_the_labs_in_every_camera(lab):
    root, demos, model, xml = lab
    res = run_erase(EraseConfig(dataset=demos, out=root / "cache", original=model, gripper_mjcf=xml, fill="telea"))
    cache, gt = EraseCache(root / "cache"), DatasetReader(root / "gt" / "no_object")
    assert cache.meta["occluder_depth"] == "exact" and cache.meta["key_inputs"]["gripper_mjcf_hash"]
    assert Path(cache.meta["original"]).is_absolute()  # augment, run from anywhere, finds the original's model
    entry, g = cache.load(0), gt.load(0)
    for cam in ("wrist", "static"):
        mine, want = entry["mask_gripper"][cam] > 127, g.extras[f"mask_gripper_{cam}"] > 127
        assert want.sum() > 100, cam
        # the lab's masks are of the gripper's visible pixels; ours its pixels nearer than the original's render
        assert _iou(mine, want) > 0.9, (cam, _iou(mine, want))
        d = entry["depth_gripper"][cam].astype(np.float32)
        assert (d[mine] > 0.02).all() and (d[~mine] == 0).all()
    # where the object hid the gripper the object-free frame shows its rendered colour, as the empty scene does
    from nerfaug.segment.gripper_render import gripper_renderers

    ep = DatasetReader(demos).load(0)
    whole, _, _ = gripper_renderers(xml, gt.meta.cameras)["wrist"].render(ep.T_world_gripper, ep.gripper_opening,
                                                                  colour=False, depth=False, whole=True)
    hidden = whole & (g.extras["mask_obj_wrist"] > 127) & (g.extras["mask_gripper_wrist"] <= 127)
    assert hidden.sum() > 20
    err = np.abs(entry["object_free"]["wrist"].astype(float) - g.frames["wrist"].astype(float)).mean(-1)
    assert err[hidden].mean() < 30, err[hidden].mean()
    static_d = entry["depth_gripper"]["static"].astype(np.float32)
    assert 0.5 < np.median(static_d[static_d > 0]) < 2.5  # the static camera stands ~1.3 m from the table
    assert res["episodes"] == 1


def test_erase_refuses_an_mjcf_for_other_intrinsics_and_writes_nothing(lab, tmp_path):
    from nerfaug.sim.scene import build_scene_xml
    from nerfaug.geometry.camera import intrinsics_from_fovy

    root, demos, model, _ = lab
    bad = tmp_path / "gripper.xml"
    bad.write_text(build_scene_xml([], {"wrist": intrinsics_from_fovy(SIZE, SIZE, 40.0)}, with_lab=False))
    out = tmp_path / "cache"
    with pytest.raises(ValueError, match="focal lengths"):
        run_erase(EraseConfig(dataset=demos, out=out, original=model, gripper_mjcf=bad, fill="telea"))
    assert not out.exists()
    with pytest.raises(FileNotFoundError, match="does not exist"):
        EraseConfig(dataset=demos, out=out, original=model, gripper_mjcf=tmp_path / "none.xml")


def test_augment_on_an_mjcf_cache_takes_its_depth_as_exact(lab):
    from nerfaug.augment.config import AugmentConfig
    from nerfaug.augment.pipeline import run_augment

    root, demos, model, xml = lab
    cache = root / "cache_aug"
    run_erase(EraseConfig(dataset=demos, out=cache, original=model, gripper_mjcf=xml, fill="telea"))
    res = run_augment(AugmentConfig(dataset=demos, objects=[model], erase_cache=cache, out=root / "aug",
                                    shadow=False))[0]
    out = DatasetReader(res["out"])
    assert out.meta.extra["provenance"]["options"]["finger_depth_bias_m"] == 0.0
    assert AugmentConfig.finger_depth_bias_m > 0  # the default, for finger planes estimated from the demos
    ep = out.load(0)
    assert all(ep.extras[f"mask_novel_{c}"].any() for c in ("wrist", "static"))


def test_the_fingers_are_redrawn_in_the_static_camera_too(lab):
    """With the MJCF, augment closes the fingers on a novel object of another width in every camera: the static
    view's frames change only where the two openings differ, and there show the renderer's fingers."""
    from nerfaug.augment import fingers as Fg
    from nerfaug.augment.config import AugmentConfig
    from nerfaug.segment.gripper_render import gripper_renderers
    from nerfaug.augment.pipeline import run_augment
    from nerfaug.bench import lab as L
    from nerfaug.nerf.model import ObjectModel

    root, demos, original, xml = lab
    cache = root / "cache_static"
    run_erase(EraseConfig(dataset=demos, out=cache, original=original, gripper_mjcf=xml, fill="telea"))
    novel = L.train_model(L.capture_object("popcorn", root / "cap_novel", views=24, size=SIZE), root / "novel",
                          seconds=0.0, steps=40)
    pads = (0.05, 0.07)  # a 40-step NeRF is a sliver: a large pad region measures it (see test_pipeline)
    kw = dict(dataset=demos, objects=[novel], erase_cache=cache, shadow=False, pad_half_xz_m=pads)
    plain = DatasetReader(run_augment(AugmentConfig(out=root / "plain", **kw))[0]["out"])
    fit = DatasetReader(run_augment(AugmentConfig(out=root / "fit", gripper_mjcf=xml, gripper_shadow=False,
                                                  **kw))[0]["out"])
    m, orig = ObjectModel.load(novel), ObjectModel.load(original)
    ep, entry, a, b = DatasetReader(demos).load(0), EraseCache(cache).load(0), plain.load(0), fit.load(0)
    w_new = Fg.novel_opening(ep.gripper_opening, entry["grasp_events"], ep.T_world_gripper, entry["T_world_obj"],
                             lambda T_go: Fg.pad_contact_width_m(m, T_go, *pads, 0.0525),
                             lambda T_go: Fg.pad_contact_width_m(orig, T_go, *pads, 0.0525))
    same = np.abs(w_new - ep.gripper_opening) <= 5e-4
    ts = np.nonzero(~same)[0]
    assert len(ts) > 3
    np.testing.assert_array_equal(b.frames["static"][same], a.frames["static"][same])
    r = gripper_renderers(xml, fit.meta.cameras)["static"]
    mask, rgb, _ = r.render(ep.T_world_gripper[ts], w_new[ts])
    old, _, _ = r.render(ep.T_world_gripper[ts], ep.gripper_opening[ts], colour=False, depth=False)
    left, redraw = Fg.moved(old, mask)
    free = b.extras["mask_novel_static"][ts] == 0
    shown = redraw & free
    assert shown.sum() > 20
    np.testing.assert_array_equal(b.frames["static"][ts][shown], rgb[shown])
    kept = old & mask & ~redraw & ~left & free & (a.extras["mask_novel_static"][ts] == 0)  # the demo's fingers kept
    assert kept.sum() > 20
    np.testing.assert_array_equal(b.frames["static"][ts][kept], a.frames["static"][ts][kept])


def test_the_originals_cast_shadow_is_lifted_and_the_gripper_shadow_left_out_of_its_gain(lab):
    """With the MJCF's key light the erase cache's object-free frames lose the original's shadow on the table
    (nearer the empty scene there than the demo's own frames), and while the gripper shades the held original its
    exposure gain without that shadow is the higher one."""
    from nerfaug.augment.erase import _stage_ok, _unpack_stage
    from nerfaug.augment.erase_cache import stage_file

    root, demos, model, xml = lab
    run_erase(EraseConfig(dataset=demos, out=root / "cache", original=model, gripper_mjcf=xml, fill="telea"))
    meta, ep = DatasetReader(demos).meta, DatasetReader(demos).load(0)
    st = _unpack_stage(_stage_ok(stage_file(root / "cache", 0)), meta)
    entry, g = EraseCache(root / "cache").load(0), DatasetReader(root / "gt" / "no_object").load(0)
    # the wrist view (the static one sees the 48 px lab's shadow as a few pixels)
    where = (st["shadow"]["wrist"] > 60) & (entry["mask_object"]["wrist"] == 0) & (entry["mask_gripper"]["wrist"] == 0)
    assert where.sum() > 50
    err = lambda x: np.abs(x.astype(float) - g.frames["wrist"].astype(float)).mean(-1)[where].mean()  # noqa: E731
    assert err(entry["object_free"]["wrist"]) < 0.6 * err(ep.frames["wrist"])
    gain, lit = entry["exposure_gain"]["wrist"], entry["exposure_gain_lit"]["wrist"]
    shaded = gain < 0.8
    assert shaded.sum() > 5 and (lit[shaded] > gain[shaded] + 0.1).all()


def test_unshadow_divides_by_the_light_left():
    frames = np.array([[[[100, 50, 200], [100, 50, 200]]]], np.uint8)  # [1, 1, 2, 3]
    shadow = np.array([[[0, 128]]], np.uint8)  # half the light taken at the second pixel (128 / 255)
    out = unshadow(frames, shadow)
    left = 1 - 128 / 255
    np.testing.assert_array_equal(out[0, 0, 0], [100, 50, 200])
    np.testing.assert_array_equal(out[0, 0, 1], np.round(np.minimum(np.array([100, 50, 200]) / left, 255)))
    assert unshadow(frames, None) is frames and unshadow(frames, np.zeros((1, 1, 2), np.uint8)) is frames


def test_a_background_learnt_lit_puts_the_grippers_shadow_back(lab):
    """With the MJCF's key light the background NeRF learns the table with the gripper's moving shadow lifted (its
    darkness measured off the frames, near the empty scene's own), and the fill darkens what each frame's gripper
    shades: the hole comes nearer the empty scene than a NeRF that averaged the shadow in."""
    from nerfaug.augment import gripper_shadow as GS
    from nerfaug.inpaint.background import BackgroundModel
    from nerfaug.segment.gripper_render import gripper_renderers

    root, demos, model, xml = lab
    kw = dict(dataset=demos, original=model, gripper_mjcf=xml, bg_iters=300)
    run_erase(EraseConfig(out=root / "lit", **kw))
    run_erase(EraseConfig(out=root / "avg", shadow_fill=False, **kw))
    k = BackgroundModel.load(root / "lit" / "background").shadow_darkness
    assert BackgroundModel.load(root / "avg" / "background").shadow_darkness is None
    meta, ep, g = DatasetReader(demos).meta, DatasetReader(demos).load(0), DatasetReader(root / "gt" / "no_object").load(0)
    cam = meta.camera("wrist")
    r = gripper_renderers(xml, meta.cameras)["wrist"]
    from nerfaug.augment.trajectory import camera_poses

    T_wc = camera_poses(meta, ep.T_world_gripper)["wrist"]
    boxes = r.geom_boxes(ep.T_world_gripper, ep.gripper_opening)
    grip = g.extras["mask_gripper_wrist"] > 127
    sh, li = GS.table_samples(g.frames["wrist"], grip, T_wc, np.linalg.inv(cam.intrinsics.K), ep.T_world_gripper[:, :2, 3],
                              meta.support_z, r.shadow_light(), boxes)
    assert k == pytest.approx(GS.darkness(sh, li), abs=0.06)  # the lab's own shadow, read off the empty scene
    entries = {n: EraseCache(root / n).load(0) for n in ("lit", "avg")}
    hole = (entries["lit"]["mask_object"]["wrist"] > 127) & (entries["lit"]["mask_gripper"]["wrist"] == 0)
    shaded = hole & GS.floor_shadowed(np.linalg.inv(cam.intrinsics.K), T_wc, SIZE, SIZE, meta.support_z, r.shadow_light(),
                                      boxes, hole)
    assert shaded.sum() > 100 and (hole & ~shaded).sum() > 100
    err = {n: (e["object_free"]["wrist"].astype(float) - g.frames["wrist"]) ** 2 for n, e in entries.items()}
    for where in (hole, shaded):
        assert err["lit"][where].mean() < 0.7 * err["avg"][where].mean(), (err["lit"][where].mean(), err["avg"][where].mean())
    r.close()
