"""End-to-end erase on a tiny synthetic wrist-camera dataset: cache round trip, resume, stale key, refusal,
bad inputs. The original object is an analytic box model (the same interface as nerfaug.nerf.ObjectModel)."""

import json
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import torch

from nerfaug.augment import erase
from nerfaug.augment import erase_stages as S
from nerfaug.augment.erase import EraseCache, EraseCacheError, EraseConfig, run_erase
from nerfaug.data.episodes import CameraSpec, DatasetMeta, DatasetReader, DatasetWriter, Episode
from nerfaug.geometry import camera, se3

H = W = 32
INTR = camera.Intrinsics(W, H, 22.0, 22.0, 16.0, 16.0)
HALF, HEIGHT = 0.03, 0.04
R_DOWN = se3.euler_xyz_to_R(np.array([np.pi, 0, 0]))
T_GRIPPER_CAM = se3.make_T(np.eye(3), [0.0, 0.0, -0.06])


def _box_hit(intr, T_obj_cam):
    """Ray-box slab test in the object frame: alpha [B, H, W] bool, z-depth [B, H, W]."""
    o, d = camera.rays_world(intr, T_obj_cam)  # d has z_cam = 1, so t is z-depth
    lo, hi = np.array([-HALF, -HALF, 0.0]), np.array([HALF, HALF, HEIGHT])
    inv = 1 / np.where(np.abs(d) < 1e-12, 1e-12, d)
    t0, t1 = (lo - o) * inv, (hi - o) * inv
    tn, tf = np.minimum(t0, t1).max(-1), np.maximum(t0, t1).min(-1)
    hit = (tf > tn) & (tn > 0)
    return hit, np.where(hit, tn, 0.0)


class BoxModel:
    """The original object: a red box, base centred on its origin."""

    bbox = (np.array([-HALF, -HALF, 0.0]), np.array([HALF, HALF, HEIGHT]))
    extent = bbox[1] - bbox[0]
    provenance = {"object_name": "cube"}

    def render(self, intr, T_obj_cam):
        hit, depth = _box_hit(intr, T_obj_cam.double().numpy())
        rgb = np.zeros(hit.shape + (3,), np.float32)
        rgb[hit] = (0.85, 0.1, 0.1)
        return torch.from_numpy(rgb), torch.from_numpy(hit.astype(np.float32)), torch.from_numpy(depth.astype(np.float32))


def _floor(p):
    x, y = p[..., 0], p[..., 1]
    return np.stack([0.55 + 0.3 * np.sin(40 * x), 0.6 + 0.25 * np.cos(35 * y), 0.5 + 0.2 * np.sin(25 * (x - y))], -1)


def _episode(seed: int, T: int = 12):
    rng = np.random.default_rng(seed)
    obj0 = se3.make_T(se3.rot_z(rng.uniform(-0.3, 0.3)), [rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), 0.0])
    z = np.concatenate([np.linspace(0.25, 0.09, T // 2), np.linspace(0.09, 0.2, T - T // 2)])
    xy = obj0[:2, 3] + np.linspace(0.05, 0.0, T)[:, None] * np.array([1.0, 0.5])
    T_wg = se3.make_T(np.repeat(R_DOWN[None], T, 0), np.concatenate([xy, z[:, None]], 1))
    opening = np.where(np.arange(T) < T // 2, 0.085, 0.06)
    T_wo = np.repeat(obj0[None], T, 0)
    g0 = T // 2
    T_wo[g0:] = T_wg[g0:] @ (se3.inv_T(T_wg[g0]) @ obj0)  # rigid in the gripper from the grasp
    T_wc = T_wg @ T_GRIPPER_CAM
    o, d = camera.rays_world(INTR, T_wc)
    s = -o[..., 2] / d[..., 2]
    empty = (_floor(o + s[..., None] * d) * 255).astype(np.uint8)
    hit, _ = _box_hit(INTR, se3.inv_T(T_wo) @ T_wc)
    frames = empty.copy()
    frames[hit] = (215, 25, 25)
    fingers = np.zeros((T, H, W), bool)
    for t in range(T):
        k = 0 if opening[t] > 0.07 else 3
        fingers[t, 24:, 2 + k:7 + k] = True
        fingers[t, 24:, 25 - k:30 - k] = True
    frames[fingers] = (40, 40, 45)
    empty[fingers] = (40, 40, 45)
    actions = np.zeros((T, 7), np.float32)
    actions[:, -1] = opening < 0.07  # the gripper command: close
    ep = Episode({"wrist": frames}, T_wg, opening.astype(np.float64), actions, obj0, True, seed)
    return ep, {"empty": empty, "object": hit & ~fingers, "fingers": fingers}


def _dataset(root: Path, seeds=(0, 1, 2)) -> dict:
    meta = DatasetMeta("lift", "cube", 10.0, 0.0, [CameraSpec("wrist", INTR, "wrist", T_gripper_cam=T_GRIPPER_CAM)])
    w = DatasetWriter(root, meta)
    truth = {}
    for s in seeds:
        ep, tr = _episode(s)
        truth[w.add(ep)] = tr
    return truth


@pytest.fixture
def demos(tmp_path, monkeypatch):
    truth = _dataset(tmp_path / "demos")
    model_dir = tmp_path / "cube_model"
    model_dir.mkdir()
    (model_dir / "config.json").write_text("{}")
    monkeypatch.setattr(erase, "load_original", lambda path, meta, cfg: BoxModel())
    return tmp_path / "demos", model_dir, truth


def _cfg(demos, model, out, **kw):
    kw.setdefault("fill", "telea")
    return EraseConfig(workers=1, dataset=demos, out=out, original=model, bg_iters=30, bg_rays=256, bg_frame_stride=1,
                       threads=2, **kw)


def _no_temp_files(root: Path) -> bool:
    return not [p for p in root.rglob("*") if p.name.endswith(".tmp")]


def test_round_trip_masks_and_fill(demos, tmp_path):
    root, model, truth = demos
    out = tmp_path / "cache"
    summary = run_erase(_cfg(root, model, out))
    assert summary["episodes"] == 3 and not summary["resumed"]
    cache = EraseCache(out)
    reader = DatasetReader(root)
    cache.check_matches(reader)
    assert cache.key == summary["key"] and cache.meta["complete"]
    for i in reader.indices:
        e, tr = cache.load(i), truth[i]
        T = len(tr["empty"])
        assert e["object_free"]["wrist"].shape == (T, H, W, 3) and e["object_free"]["wrist"].dtype == np.uint8
        assert e["mask_object"]["wrist"].shape == (T, H, W) and e["mask_gripper"]["wrist"].shape == (T, H, W)
        assert e["T_world_obj"].shape == (T, 4, 4) and e["grasp_events"][0].attached
        m = e["mask_object"]["wrist"] > 127
        iou = (m & tr["object"]).sum() / (m | tr["object"]).sum()
        assert iou > 0.8
        g = e["mask_gripper"]["wrist"] > 127
        # all of the fingers, and little else (the mask is grown by a pixel: 5-px fingers become 7 px wide)
        assert (g & tr["fingers"]).sum() / tr["fingers"].sum() > 0.95 and (g & tr["fingers"]).sum() / g.sum() > 0.55
        err_after = np.abs(e["object_free"]["wrist"].astype(int) - tr["empty"])[tr["object"]].mean()
        err_before = np.abs(reader.load(i).frames["wrist"].astype(int) - tr["empty"])[tr["object"]].mean()
        assert err_after < 0.5 * err_before
    again = run_erase(_cfg(root, model, out))
    assert again["resumed"] and again["frames_erased_now"] == 0


def test_nerf_fill_runs_and_is_cached(demos, tmp_path):
    root, model, truth = demos
    out = tmp_path / "cache"
    run_erase(_cfg(root, model, out, fill="nerf"))
    assert (out / "background" / "background.safetensors").is_file()
    e = EraseCache(out).load(0)
    assert e["object_free"]["wrist"].shape[1:] == (H, W, 3)


def test_resume_after_an_interrupted_episode(demos, tmp_path, monkeypatch):
    root, model, _ = demos
    out = tmp_path / "cache"
    real = S.erase_episode
    calls = {"masks": 0}

    def boom(meta, ep, *a, **k):
        if ep.seed == 1:
            raise KeyboardInterrupt("power cut")
        return real(meta, ep, *a, **k)

    monkeypatch.setattr(S, "erase_episode", boom)
    with pytest.raises(KeyboardInterrupt):
        run_erase(_cfg(root, model, out))
    with pytest.raises(EraseCacheError, match="incomplete"):
        EraseCache(out)
    assert (out / "episodes" / "episode_000000.h5").is_file()
    assert not (out / "episodes" / "episode_000001.h5").exists()
    assert _no_temp_files(out)
    monkeypatch.setattr(S, "erase_episode", real)
    real_masks = S.episode_masks

    def counting(*a, **k):
        calls["masks"] += 1
        return real_masks(*a, **k)

    monkeypatch.setattr(S, "episode_masks", counting)
    summary = run_erase(_cfg(root, model, out))
    assert summary["resumed"] and calls["masks"] == 0  # first-pass masks were all kept
    assert summary["frames_erased_now"] == 2 * 12  # episodes 1 and 2 only
    assert len(EraseCache(out)) == 3


def test_stale_key_rebuilds_and_corrupt_file_is_recomputed(demos, tmp_path, monkeypatch):
    root, model, _ = demos
    out = tmp_path / "cache"
    k1 = run_erase(_cfg(root, model, out))["key"]
    (out / "unrelated.txt").write_text("a user's file")
    calls = []
    real_masks = S.episode_masks
    monkeypatch.setattr(S, "episode_masks", lambda *a, **k: calls.append(1) or real_masks(*a, **k))
    s2 = run_erase(_cfg(root, model, out, fill_grow_px=1))  # a fill setting: the masks stay valid
    assert s2["key"] != k1 and not s2["resumed"] and s2["frames_erased_now"] == 36 and not calls
    s3 = run_erase(_cfg(root, model, out, sigma_t_m=0.004))  # a mask setting: everything is recomputed
    assert len(calls) == 3 and s3["frames_erased_now"] == 36
    s2 = run_erase(_cfg(root, model, out, fill_grow_px=1))
    assert (out / "unrelated.txt").read_text() == "a user's file"  # only the cache's own files are deleted
    path = out / "episodes" / "episode_000002.h5"
    path.write_bytes(path.read_bytes()[:200])  # truncated
    with pytest.raises(EraseCacheError, match="episode 2"):
        EraseCache(out).load(2)
    s3 = run_erase(_cfg(root, model, out, fill_grow_px=1))
    assert s3["resumed"] and s3["frames_erased_now"] == 12
    EraseCache(out).load(2)


def test_refuses_a_cache_of_other_demos(demos, tmp_path):
    root, model, _ = demos
    out = tmp_path / "cache"
    run_erase(_cfg(root, model, out))
    _dataset(tmp_path / "other", seeds=(5, 6, 7))
    with pytest.raises(EraseCacheError, match="other demonstrations"):
        EraseCache(out).check_matches(DatasetReader(tmp_path / "other"))
    with pytest.raises(EraseCacheError, match="no erase cache"):
        EraseCache(tmp_path / "nowhere")


def test_frame_and_pose_counts_that_disagree(demos, tmp_path):
    root, model, _ = demos
    with h5py.File(root / "episode_000001.hdf5", "r+") as f:
        g = f["data/demo_0/obs"]
        T = g["T_world_gripper"][()]
        del g["T_world_gripper"]
        g["T_world_gripper"] = T[:-2]
    out = tmp_path / "cache"
    with pytest.raises(ValueError, match="episode 1"):
        run_erase(_cfg(root, model, out))
    with pytest.raises(EraseCacheError, match="incomplete"):
        EraseCache(out)
    assert _no_temp_files(out)


def test_camera_without_extrinsics(demos, tmp_path):
    root, model, _ = demos
    meta = json.loads((root / "meta.json").read_text())
    meta["cameras"][0]["T_gripper_cam"] = None
    (root / "meta.json").write_text(json.dumps(meta))
    out = tmp_path / "cache"
    with pytest.raises(ValueError, match="T_gripper_cam"):
        run_erase(_cfg(root, model, out))
    assert not out.exists()  # nothing written


def test_missing_or_mismatched_object_model(demos, tmp_path, monkeypatch):
    root, _, _ = demos
    with pytest.raises(FileNotFoundError, match="does not exist"):
        _cfg(root, tmp_path / "no_model", tmp_path / "c0")
    monkeypatch.undo()  # the real loader from here on
    empty = tmp_path / "empty_model"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="not an object model checkpoint"):
        run_erase(_cfg(root, empty, tmp_path / "c1"))
    from nerfaug.nerf.field import FieldSpec, TriPlaneField
    from nerfaug.nerf.model import ObjectModel
    from nerfaug.nerf.occupancy import OccupancyGrid

    lo, hi = torch.tensor([-0.05, -0.05, 0.0]), torch.tensor([0.05, 0.05, 0.1])
    banana = ObjectModel(TriPlaneField(FieldSpec(resolutions=(4,)), lo, hi), OccupancyGrid.covering(lo, hi, 4),
                         0.005, np.eye(4), {"object_name": "banana"})
    banana.save(tmp_path / "banana")
    with pytest.raises(ValueError, match="is of 'banana' but the demos show 'cube'"):
        run_erase(_cfg(root, tmp_path / "banana", tmp_path / "c2"))
    assert not (tmp_path / "c1").exists() and not (tmp_path / "c2").exists()


def test_prompt_outside_the_image(demos, tmp_path):
    root, _, _ = demos
    prompts = tmp_path / "prompts.json"
    prompts.write_text(json.dumps({"0": {"box": [2, 2, 20, 20]}, "1": {"box": [10, 10, 40, 20]}}))
    with pytest.raises(ValueError, match="episode 1, camera 'wrist', frame 0: prompt box"):
        run_erase(EraseConfig(workers=1, dataset=root, out=tmp_path / "c", prompts=prompts, fill="telea"))
    assert not (tmp_path / "c").exists()


def test_prompt_path_end_to_end(demos, tmp_path):
    root, _, truth = demos
    reader = DatasetReader(root)
    boxes = {}
    for i in reader.indices:
        ys, xs = np.nonzero(truth[i]["object"][0])
        boxes[str(i)] = {"box": [int(xs.min()) - 2, int(ys.min()) - 2, int(xs.max()) + 3, int(ys.max()) + 3]}
    prompts = tmp_path / "prompts.json"
    prompts.write_text(json.dumps(boxes))
    run_erase(EraseConfig(workers=1, dataset=root, out=tmp_path / "c", prompts=prompts, fill="telea", threads=2))
    e = EraseCache(tmp_path / "c").load(0)
    m, tr = e["mask_object"]["wrist"][:5] > 127, truth[0]["object"][:5]
    assert (m & tr).sum() / (m | tr).sum() > 0.6


def test_roi_prompt_through_the_pose_chain(demos, tmp_path):
    root, _, truth = demos
    cfg = EraseConfig(workers=1, dataset=root, out=tmp_path / "c", roi_min=(-HALF, -HALF, 0.0),
                      roi_max=(HALF, HALF, HEIGHT),
                      fill="telea")
    run_erase(cfg)
    e = EraseCache(tmp_path / "c").load(1)
    m, tr = e["mask_object"]["wrist"] > 127, truth[1]["object"]
    assert (m & tr).sum() / (m | tr).sum() > 0.6
    with pytest.raises(ValueError, match="together"):
        EraseConfig(workers=1, dataset=root, out=tmp_path / "d", roi_min=(0, 0, 0))
    for bad in (0.2, float("nan")):  # millimetres meant, metres given; or no number
        with pytest.raises(ValueError, match="finger-plane-offset-m"):
            EraseConfig(workers=1, dataset=root, out=tmp_path / "d", roi_min=(0, 0, 0), roi_max=(1, 1, 1),
                        finger_plane_offset_m=bad)


def _static_episode(seed: int, T: int = 10):
    """A never-grasped box seen while the camera descends; from frame T//2, while the box fills 60+ px, a green
    6x6 px item lies on it. -> episode, the item's pixels, those off the box's 1-px rim."""
    ep, tr = _episode(seed, T)
    T_wo = np.repeat(ep.T_world_obj0[None], T, 0)
    hit, _ = _box_hit(INTR, se3.inv_T(T_wo) @ (ep.T_world_gripper @ T_GRIPPER_CAM))
    frames, item = tr["empty"].copy(), np.zeros((T, H, W), bool)
    frames[hit] = (215, 25, 25)
    for t in [t for t in range(T // 2, T) if hit[t].sum() >= 60]:
        v, u = np.nonzero(hit[t])
        cv, cu = int(v.mean()), int(u.mean())
        item[t, cv - 3:cv + 3, cu - 3:cu + 3] = True
    item &= hit
    inner = item & np.stack([cv2.erode(h.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0 for h in hit])
    frames[item] = (30, 160, 60)
    frames[tr["fingers"]] = (40, 40, 45)
    opening = np.full(T, 0.085)
    actions = np.zeros((T, 7), np.float32)
    return Episode({"wrist": frames}, ep.T_world_gripper, opening, actions, ep.T_world_obj0, True, seed), item, inner


def test_never_grasped_object_keeps_what_lies_on_it(tmp_path, monkeypatch):
    meta = DatasetMeta("plate", "cube", 10.0, 0.0, [CameraSpec("wrist", INTR, "wrist", T_gripper_cam=T_GRIPPER_CAM)])
    w = DatasetWriter(tmp_path / "demos", meta)
    items = {w.add(ep): (item, inner) for ep, item, inner in (_static_episode(s) for s in (0, 1))}
    model = tmp_path / "cube_model"
    model.mkdir()
    (model / "config.json").write_text("{}")
    monkeypatch.setattr(erase, "load_original", lambda path, meta, cfg: BoxModel())
    reader = DatasetReader(tmp_path / "demos")
    # GrabCut everywhere: the 32-px scene's box is below --grabcut-min-px, and the item's rim is GrabCut's to cut
    run_erase(_cfg(tmp_path / "demos", model, tmp_path / "on", never_grasped=True, grabcut_min_px=0))
    run_erase(_cfg(tmp_path / "demos", model, tmp_path / "off", never_grasped=True, front_min_px=0, grabcut_min_px=0))
    on, off = EraseCache(tmp_path / "on"), EraseCache(tmp_path / "off")
    for i, (item, inner) in items.items():
        assert inner.sum() >= 2 * 25
        e, src = on.load(i), reader.load(i).frames["wrist"]
        kept = e["mask_gripper"]["wrist"] > 127
        assert (kept & inner).sum() / inner.sum() > 0.9  # in front: the compositor keeps it over a novel object
        assert ((e["mask_object"]["wrist"] > 127) & item).sum() / item.sum() < 0.1
        assert np.array_equal(e["object_free"]["wrist"][kept & item], src[kept & item])  # left as it was
        assert not e["depth_gripper"]["wrist"][kept & item].any()  # no depth known: always in front
        erased = off.load(i)["mask_object"]["wrist"] > 127
        assert (erased & item).sum() / item.sum() > 0.9  # without the test it is erased with the box
    with pytest.raises(ValueError, match="--front-min-px >= 0"):
        _cfg(tmp_path / "demos", model, tmp_path / "bad", never_grasped=True, front_min_px=-1)


def test_workers_compute_what_one_process_does(demos, tmp_path):
    """--workers 2 runs masks and fill in two spawned processes, which load the inputs themselves (the ROI path: the
    monkeypatched box model does not reach them); the cache is the one a single process writes."""
    root, _, _ = demos
    kw = dict(dataset=root, roi_min=(-HALF, -HALF, 0.0), roi_max=(HALF, HALF, HEIGHT), fill="nerf", bg_iters=30,
              bg_rays=256, bg_frame_stride=1)
    one = run_erase(EraseConfig(workers=1, out=tmp_path / "one", **kw))
    two = run_erase(EraseConfig(workers=2, out=tmp_path / "two", **kw))
    assert one["key"] == two["key"] and two["frames_erased_now"] == one["frames_erased_now"] > 0
    a, b = EraseCache(tmp_path / "one"), EraseCache(tmp_path / "two")
    for i in DatasetReader(root).indices:
        ea, eb = a.load(i), b.load(i)
        for k in ("object_free", "mask_object", "mask_gripper"):
            np.testing.assert_array_equal(ea[k]["wrist"], eb[k]["wrist"], err_msg=f"episode {i}, {k}")
    with pytest.raises(ValueError, match="--workers >= 0"):
        EraseConfig(workers=-1, out=tmp_path / "bad", **kw)
