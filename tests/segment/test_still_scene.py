"""The still scene of a static camera where it hides the object (a chest's wall before a bottle): `shows_plate` by
hand, and erase keeping those pixels out of the mask and always in front, grown over the same wall."""

import dataclasses

import numpy as np


def test_shows_plate_by_hand():
    from nerfaug.segment.object_masks import shows_plate

    plate = np.array([[[100, 100, 100], [100, 100, 100], [100, 100, 100], [100, 100, 100], [50, 50, 50]]], np.uint8)
    valid = np.array([[True, True, True, True, False]])
    frames = np.array([[[[100, 100, 100], [104, 100, 100], [100, 112, 100], [103, 100, 100], [50, 50, 50]]]],
                      np.uint8)
    render_err = np.array([[[21, 40, 255, 25, 255]]], np.uint8)
    # 0: the plate exactly, the render 21 off (> 0 + 20); 1: 4 off the plate, render 40 off (> 28); 2: 12 off the
    # plate (> 0.025 * 255); 3: 3 off the plate but the render only 25 off (not > 26); 4: the plate is not valid
    np.testing.assert_array_equal(shows_plate(frames, render_err, plate, valid, 0.025),
                                  [[[True, True, False, False, False]]])


def _bottle_behind_wall(tmp_path):
    """A static camera: a green bottle (rows 4-13, columns 6-9) whose rows 10+ a wall (the plate's rows 10+) hides;
    its render is green, far from the wall's colour."""
    from nerfaug.augment.erase_config import EraseConfig
    from nerfaug.data.schema import CameraSpec, DatasetMeta, Episode
    from nerfaug.geometry import camera

    H = W = 16
    intr = camera.Intrinsics(W, H, 20.0, 20.0, 8.0, 8.0)
    meta = DatasetMeta("t", "bottle", 10.0, 0.0, [CameraSpec("s", intr, "static", T_world_cam=np.eye(4))])
    T = 2
    plate = np.full((H, W, 3), 180, np.uint8)
    plate[10:] = (90, 60, 30)  # the wall
    frames = np.repeat(plate[None], T, 0)
    obj = np.zeros((T, H, W), bool)
    obj[:, 4:14, 6:10] = True
    frames[obj & (np.arange(H) < 10)[None, :, None]] = (20, 160, 20)
    mask = obj.copy()
    mask[:, 4:8, 10] = True  # GrabCut spilled a column onto the background, outside the render
    err = np.where(obj, 200, 255).astype(np.uint8)
    stage = {"T_world_obj": np.repeat(np.eye(4)[None], T, 0), "grasp_events": [],
             "mask": {"s": mask.astype(np.uint8) * 255}, "front": {"s": np.zeros((T, H, W), np.uint8)},
             "gain": {"s": np.ones(T, np.float32)}, "gain_lit": {"s": np.ones(T, np.float32)},
             "depth": {"s": np.where(obj, 1.3, 0).astype(np.float16)},
             "render_err": {"s": err}}
    ep = Episode({"s": frames}, np.repeat(np.eye(4)[None], T, 0), np.full(T, 0.08), np.zeros((T, 7), np.float32))
    cfg = EraseConfig(dataset=tmp_path / "d", out=tmp_path / "o", roi_min=(0, 0, 0), roi_max=(1, 1, 1), fill="telea")
    return meta, ep, stage, {"s": (plate, np.ones((H, W), bool))}, obj, cfg


def test_erase_episode_keeps_the_still_scene_in_front(tmp_path):
    """Where the frame shows the static camera's plate, not the render's colour, the mask drops the pixel; inside the
    silhouette it is an occluder always in front, grown by --scene-grow-px over the wall's colour (a wider novel
    object is hidden by the same wall), not onto the table above it."""
    from nerfaug.augment.erase_stages import erase_episode

    meta, ep, stage, occluders, obj, cfg = _bottle_behind_wall(tmp_path)
    H = obj.shape[1]
    e = erase_episode(meta, ep, stage, occluders, None, cfg)
    m, g = e["mask_object"]["s"] > 127, e["mask_gripper"]["s"] == 255
    visible = obj & (np.arange(H) < 10)[None, :, None]
    assert m[visible].all() and not m[~visible].any()  # the spill is dropped too
    inner_hidden = np.zeros_like(obj)
    inner_hidden[:, 10:13, 7:9] = True  # the hidden part, a pixel inside the silhouette's rim
    assert g[inner_hidden].all() and not g[:, 4:8, 10].any()
    assert (e["depth_gripper"]["s"][g] == 0).all()
    assert g[:, 12, 3].all() and g[:, 12, 12].all()  # 4 px beside the hidden part, on the wall
    assert not g[:, 12, 2].any() and not g[:, 12, 13].any() and not g[:, :10].any()  # 5 px; the table above
    flat = erase_episode(meta, ep, stage, occluders, None,
                         dataclasses.replace(cfg, scene_grow_px=0))["mask_gripper"]["s"] == 255
    assert g[inner_hidden].all() and not flat[:, 12, 5].any() and g[:, 12, 5].all()
    off = dataclasses.replace(cfg, scene_occlusion=False)
    assert (erase_episode(meta, ep, stage, occluders, None, off)["mask_object"]["s"][obj & ~visible] > 127).all()


def test_the_wall_s_edge_blended_with_the_object_is_in_front_with_scene_edge(tmp_path):
    """The wall's top row over the bottle shows a blend (30 levels off the plate: no plate, yet far nearer it than
    the green render): with --scene-edge it joins the hidden pixels below it; without, it stays object. A blend
    row not touching hidden pixels stays object either way."""
    from nerfaug.augment.erase_stages import erase_episode

    meta, ep, stage, occluders, obj, cfg = _bottle_behind_wall(tmp_path)
    ep.frames["s"][:, 10, 6:10] = (60, 90, 30)  # the rim: the wall (90, 60, 30) blended with green
    ep.frames["s"][:, 5, 6:10] = (60, 90, 30)  # the same colour high on the bottle, far from any hidden pixel
    cfg = dataclasses.replace(cfg, scene_grow_px=0)
    g = erase_episode(meta, ep, stage, occluders, None, cfg)["mask_gripper"]["s"] == 255
    m = erase_episode(meta, ep, stage, occluders, None, dataclasses.replace(cfg, scene_edge=False))
    assert g[:, 10, 7:9].all() and g[:, 11:13, 7:9].all() and not g[:, 5].any()
    assert (m["mask_object"]["s"][:, 10, 7:9] > 127).all() and not (m["mask_gripper"]["s"][:, 10] == 255).any()


def test_plate_threshold_out_of_range_is_refused(tmp_path):
    import pytest

    from nerfaug.augment.erase_config import EraseConfig

    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="--plate-threshold"):
            EraseConfig(dataset=tmp_path / "d", out=tmp_path / "o", roi_min=(0, 0, 0), roi_max=(1, 1, 1),
                        plate_threshold=bad)
    for kw in ({"scene_grow_px": -1}, {"scene_grow_tol": 0.0}):
        with pytest.raises(ValueError, match="--scene-grow"):
            EraseConfig(dataset=tmp_path / "d", out=tmp_path / "o", roi_min=(0, 0, 0), roi_max=(1, 1, 1), **kw)
