"""Putting back the fingers a held object hid: the plane-induced map by hand, and the lab's real gripper."""

import os

import numpy as np

from nerfaug.geometry.camera import d455_intrinsics, project
from nerfaug.geometry.se3 import inv_T
from nerfaug.segment.fingers import finger_layers, finger_map
from nerfaug.segment.gripper import GripperModel
from nerfaug.sim.gripper import MAX_OPENING_M, T_gripper_cam_default


def _pixel_of(intr, T_gc, p_gripper):
    return project(intr, (inv_T(T_gc) @ np.r_[p_gripper, 1.0])[:3]) - 0.5  # pixel-index coordinates


def test_map_moves_a_pad_face_point_along_the_closing_axis():
    intr, T_gc = d455_intrinsics(128, 128), T_gripper_cam_default()
    w, w_ref, off = 0.05, 0.085, 0.003
    uv, valid = finger_map(intr, T_gc, w, w_ref, off)
    for side in (+1, -1):
        for x, z in ((-0.008, -0.01), (0.005, 0.012)):
            p = np.array([x, side * (w / 2 + off), z])  # on the finger plane at opening w
            q = _pixel_of(intr, T_gc, p)
            iu, iv = np.round(q).astype(int)
            q = np.array([iu, iv], float)  # that pixel's ray, in the gripper frame, meets the plane at P
            xy = (q + 0.5 - [intr.cx, intr.cy]) / [intr.fx, intr.fy]
            d = T_gc[:3, :3] @ np.r_[xy, 1.0]
            s = (side * (w / 2 + off) - T_gc[1, 3]) / d[1]
            P = T_gc[:3, 3] + s * d
            want = _pixel_of(intr, T_gc, P + [0.0, side * (w_ref - w) / 2, 0.0])
            assert valid[iv, iu]
            np.testing.assert_allclose(uv[iv, iu], want, atol=1e-3)
            # closing moves the fingers towards the image centre column (the camera's x axis is the gripper's -y)
            assert abs(uv[iv, iu, 0] - intr.cx) > abs(iu - intr.cx)
    same, _ = finger_map(intr, T_gc, w_ref, w_ref)
    grid = np.stack(np.meshgrid(np.arange(128), np.arange(128)), -1)
    np.testing.assert_allclose(same[_], grid[_], atol=1e-3)  # no opening change, no motion


def test_a_model_without_colours_restores_nothing():
    gm = GripperModel(np.array([-np.inf, np.inf]), np.zeros((1, 8, 8), bool))
    m, rgb, depth = finger_layers(gm, np.array([0.04, 0.05]), d455_intrinsics(8, 8), T_gripper_cam_default())
    assert m.shape == (2, 8, 8) and not m.any() and not rgb.any() and not depth.any()


def _render(env, opening, depth=False):
    import mujoco

    q = (MAX_OPENING_M - opening) / 2
    env.data.joint("gripper/left_slide").qpos[0] = env.data.joint("gripper/right_slide").qpos[0] = q
    mujoco.mj_forward(env.model, env.data)
    ids = env.renderer.geom_ids(env.data, "wrist")
    from nerfaug.sim.render import body_of_geoms

    body = body_of_geoms(env.model, ids)
    names = [env.model.body(int(b)).name if b >= 0 else "" for b in range(env.model.nbody)]
    grip = np.isin(body, [b for b, n in enumerate(names) if n.startswith("gripper")])
    if not depth:
        return env.renderer.rgb(env.data, "wrist"), grip
    pads = np.isin(ids, [env.model.geom(f"gripper/{s}_pad").id for s in ("left", "right")])
    return np.where(pads, _zdepth(env, "wrist"), 0.0)


def _zdepth(env, camera):
    """MuJoCo's depth buffer of the camera (metres, z-depth)."""
    import mujoco

    intr = env.cameras[camera]
    with mujoco.Renderer(env.model, intr.height, intr.width) as r:
        r.enable_depth_rendering()
        r.update_scene(env.data, camera=camera)
        return r.render()


def test_the_lab_fingers_at_a_closed_opening_from_the_open_view():
    """Real MuJoCo: the gripper seen wide open, moved to 50 mm, against the gripper rendered at 50 mm."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from nerfaug.sim.env import LabEnv

    intr = d455_intrinsics(96, 96)
    with LabEnv("lift_up_high", cameras={"wrist": intr}, seed_split="any", shadows=False) as env:
        env.reset(0)
        rgb_open, open_mask = _render(env, MAX_OPENING_M)
        rgb_closed, closed_mask = _render(env, 0.05)
        pads_depth = _render(env, 0.05, depth=True)
    H, W = open_mask.shape
    hidden = np.zeros((2, H, W), bool)
    hidden[0] = closed_mask  # say the object hid all of the closed gripper
    gm = GripperModel(np.array([-np.inf, 0.06, np.inf]), np.stack([np.zeros_like(closed_mask), open_mask]), hidden,
                      np.stack([rgb_closed, rgb_open]), np.array([0.05, MAX_OPENING_M]))
    m, rgb, depth = finger_layers(gm, np.array([0.05, MAX_OPENING_M]), intr, env.T_gripper_cam)
    moved = closed_mask & ~open_mask  # where the fingers went
    pred = m[0] & ~open_mask
    iou = (pred & moved).sum() / (pred | moved).sum()
    assert moved.sum() > 100 and iou > 0.75, iou
    assert (m[0] & open_mask & closed_mask).sum() >= 0.9 * (open_mask & closed_mask).sum()  # the palm stays
    err = np.abs(rgb[0].astype(int) - rgb_closed).max(-1)[pred & moved]
    assert np.median(err) < 40  # the fingers' own colours, moved
    assert not m[1].any()  # at the reference opening the visible gripper is everything there is
    # The fingers' depth on their planes, against MuJoCo's depth of the pads at 50 mm
    assert not depth[0][open_mask & closed_mask].any()  # the palm: unknown (always in front)
    gm.masks[0] = closed_mask  # now the closed view is visible
    depth = finger_layers(gm, np.array([0.05]), intr, env.T_gripper_cam)[2][0]
    z = pads_depth
    known = (depth > 0) & (z > 0)
    assert known.sum() > 50 and np.median(np.abs(depth[known] - z[known])) < 0.012  # measured 8.5 mm: the pads' faces
