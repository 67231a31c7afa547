"""The still scene of a static camera where it hides the object: `behind_scene` (the background NeRF's surface)
and `shows_plate` (the background plate) by hand, erase keeping it in front, augment drawing the novel object behind
it."""

import dataclasses

import numpy as np

from nerfaug.segment.object_masks import behind_scene


def test_behind_scene_by_hand():
    frames = np.zeros((2, 1, 4, 3), np.uint8)
    frames[:, 0] = [[100, 50, 20], [100, 50, 20], [200, 200, 200], [100, 50, 20]]
    scene_rgb = np.array([[[105, 45, 20], [100, 50, 20], [100, 50, 20], [100, 50, 20]]], np.uint8)
    scene_z = np.array([[1.0, 1.0, 1.0, 1.3]], np.float32)
    obj = np.array([[[1.2, 1.02, 1.2, 1.2]], [[0.0, 1.2, 1.2, 1.2]]], np.float16)
    got = behind_scene(frames, obj, scene_rgb, scene_z, margin_m=0.03, threshold=0.1)
    # pixel 0: nearer by 0.2 m, colour within 5 levels; 1: only 2 cm nearer; 2: the frame shows something else;
    # 3: the scene is behind the object; frame 1, pixel 0: not the object
    np.testing.assert_array_equal(got, [[[True, False, False, False]], [[False, True, False, False]]])


def test_erase_episode_keeps_the_scene_where_it_hides_the_object(tmp_path):
    """A static view of an object half behind a wall: the hidden half leaves the object mask, joins the occluders
    with the wall's depth, and keeps the frame's own pixels; the visible half is erased."""
    from nerfaug.augment.erase_config import EraseConfig
    from nerfaug.augment.erase_stages import erase_episode
    from nerfaug.data.schema import CameraSpec, DatasetMeta, Episode
    from nerfaug.geometry import camera

    H = W = 16
    intr = camera.Intrinsics(W, H, 20.0, 20.0, 8.0, 8.0)
    meta = DatasetMeta("t", "bottle", 10.0, 0.0, [CameraSpec("s", intr, "static", T_world_cam=np.eye(4))])
    T = 3
    frames = np.full((T, H, W, 3), 180, np.uint8)
    wall = np.zeros((H, W), bool)
    wall[10:] = True
    frames[:, wall] = (90, 60, 30)
    obj = np.zeros((T, H, W), bool)
    obj[:, 4:14, 6:10] = True  # its render: rows 10-13 lie behind the wall
    frames[obj & ~wall[None]] = (20, 160, 20)
    ep = Episode({"s": frames}, np.repeat(np.eye(4)[None], T, 0), np.full(T, 0.08), np.zeros((T, 7), np.float32))
    stage = {"T_world_obj": np.repeat(np.eye(4)[None], T, 0), "grasp_events": [],
             "mask": {"s": obj.astype(np.uint8) * 255}, "front": {"s": np.zeros((T, H, W), np.uint8)},
             "gain": {"s": np.ones(T, np.float32)}, "depth": {"s": np.where(obj, 1.3, 0).astype(np.float16)},
             "render_err": {"s": np.full((T, H, W), 255, np.uint8)}}
    scene_rgb = np.where(wall[..., None], np.array([92, 58, 30], np.uint8), np.uint8(180)).astype(np.uint8)
    scene = {"s": (scene_rgb, np.where(wall, 1.1, 1.5).astype(np.float32))}
    occ = {"s": (frames[0], np.zeros((H, W), bool))}  # no plate: nothing else moves
    cfg = EraseConfig(dataset=tmp_path / "d", out=tmp_path / "o", roi_min=(0, 0, 0), roi_max=(1, 1, 1), fill="telea")
    e = erase_episode(meta, ep, stage, occ, None, cfg, scene)
    hidden = obj & wall[None]
    assert (e["mask_object"]["s"][hidden] == 0).all() and (e["mask_object"]["s"][obj & ~wall[None]] > 127).all()
    assert (e["mask_gripper"]["s"][hidden] == 255).all()
    np.testing.assert_allclose(e["depth_gripper"]["s"][hidden].astype(np.float32), 1.1, atol=1e-3)
    np.testing.assert_array_equal(e["object_free"]["s"][hidden], frames[hidden])
    without = erase_episode(meta, ep, stage, occ, None, cfg, None)
    assert (without["mask_object"]["s"][hidden] > 127).all()


class _Square:
    """A novel object seen from the static camera: a red square at 1.3 m (its render ignores the pose)."""

    bbox = (np.array([-0.02, -0.02, 0.0]), np.array([0.02, 0.02, 0.1]))

    def render(self, intr, T_obj_cam):
        import torch

        B, H, W = len(T_obj_cam), intr.height, intr.width
        alpha = torch.zeros(B, H, W)
        alpha[:, 4:14, 6:10] = 1.0
        rgb = torch.zeros(B, H, W, 3)
        rgb[..., 0] = 0.9
        return rgb, alpha, alpha * 1.3


def test_augment_draws_the_novel_object_behind_the_scene():
    """Where the erase cache's scene is nearer than the novel object and the object-free frame shows it (not
    filled by erase), the scene stays on top; elsewhere the object is drawn."""
    from nerfaug.augment.render import RenderOptions, render_episode
    from nerfaug.data.schema import CameraSpec, DatasetMeta, Episode
    from nerfaug.geometry import camera

    H = W = 16
    intr = camera.Intrinsics(W, H, 20.0, 20.0, 8.0, 8.0)
    meta = DatasetMeta("t", "bottle", 10.0, 0.0, [CameraSpec("s", intr, "static", T_world_cam=np.eye(4))])
    T = 2
    free = np.full((T, H, W, 3), 180, np.uint8)
    wall = np.zeros((H, W), bool)
    wall[10:] = True
    free[:, wall] = (90, 60, 30)
    mask_object = np.zeros((T, H, W), np.uint8)
    mask_object[1, 12:, 6:8] = 255  # erase filled these in frame 1: not observed, the scene there is a guess
    entry = {"T_world_obj": np.repeat(np.eye(4)[None], T, 0), "grasp_events": [], "object_free": {"s": free},
             "mask_object": {"s": mask_object}, "mask_gripper": {"s": np.zeros((T, H, W), np.uint8)},
             "depth_gripper": {"s": np.zeros((T, H, W), np.float16)}}
    ep = Episode({"s": free}, np.repeat(np.eye(4)[None], T, 0), np.full(T, 0.08), np.zeros((T, 7), np.float32))
    scene = {"s": (np.where(wall[..., None], np.array([92, 58, 30], np.uint8), np.uint8(180)).astype(np.uint8),
                   np.where(wall, 1.1, 1.5).astype(np.float32))}
    opts = RenderOptions(noise_t_m=0.0, noise_r_rad=0.0, shadow=False, match_exposure=False)
    frames, masks = render_episode(_Square(), meta, ep, entry, opts, 0, scene=scene)
    square = np.zeros((H, W), bool)
    square[4:14, 6:10] = True
    hidden = square & wall
    assert (masks["s"][0][hidden] == 0).all() and (masks["s"][0][square & ~wall] == 255).all()
    np.testing.assert_array_equal(frames["s"][0][hidden], free[0][hidden])
    assert (masks["s"][1][12:14, 6:8] == 255).all() and (masks["s"][1][12:14, 8:10] == 0).all()
    plain, m_plain = render_episode(_Square(), meta, ep, entry, opts, 0)
    assert (m_plain["s"][:, square] == 255).all()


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


def test_erase_episode_finds_the_hiding_scene_on_the_plate_too(tmp_path):
    """Without the NeRF's surface (a chest wall it learned flat): where the frame shows the static camera's plate,
    not the render's colour, the mask drops the pixel; inside the silhouette it is an occluder at the original's
    depth."""
    from nerfaug.augment.erase_config import EraseConfig
    from nerfaug.augment.erase_stages import erase_episode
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
    err = np.where(obj, 200, 255).astype(np.uint8)  # the render is green: far from the wall's colour
    stage = {"T_world_obj": np.repeat(np.eye(4)[None], T, 0), "grasp_events": [],
             "mask": {"s": mask.astype(np.uint8) * 255}, "front": {"s": np.zeros((T, H, W), np.uint8)},
             "gain": {"s": np.ones(T, np.float32)}, "depth": {"s": np.where(obj, 1.3, 0).astype(np.float16)},
             "render_err": {"s": err}}
    ep = Episode({"s": frames}, np.repeat(np.eye(4)[None], T, 0), np.full(T, 0.08), np.zeros((T, 7), np.float32))
    cfg = EraseConfig(dataset=tmp_path / "d", out=tmp_path / "o", roi_min=(0, 0, 0), roi_max=(1, 1, 1), fill="telea")
    e = erase_episode(meta, ep, stage, {"s": (plate, np.ones((H, W), bool))}, None, cfg)
    m, g = e["mask_object"]["s"] > 127, e["mask_gripper"]["s"] == 255
    visible = obj & (np.arange(H) < 10)[None, :, None]
    assert m[visible].all() and not m[~visible].any()  # the spill is dropped too
    inner_hidden = np.zeros_like(obj)
    inner_hidden[:, 10:13, 7:9] = True  # the hidden part, a pixel inside the silhouette's rim
    assert g[inner_hidden].all() and not g[:, 4:8, 10].any()
    np.testing.assert_allclose(e["depth_gripper"]["s"][inner_hidden].astype(np.float32), 1.299, atol=2e-3)
    off = dataclasses.replace(cfg, scene_occlusion=False)
    assert (erase_episode(meta, ep, stage, {"s": (plate, np.ones((H, W), bool))}, None, off)["mask_object"]["s"][
        obj & ~visible] > 127).all()
