import numpy as np
import torch

from nerfaug.augment import composite as C
from nerfaug.geometry import camera, se3


def test_eq4_hand_derived():
    rgb = torch.tensor([[[[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]]])  # [1, 1, 2, 3]
    alpha = torch.tensor([[[0.25, 1.0]]])
    bg = torch.tensor([[[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]]])
    out, M = C.composite(rgb, alpha, bg)
    np.testing.assert_allclose(out[0, 0].numpy(), [[0.25, 0, 0.75], [1, 0, 0]])
    # a finger in front of the second pixel keeps the background there
    out, M = C.composite(rgb, alpha, bg, occluder=torch.tensor([[[0.0, 1.0]]]))
    np.testing.assert_allclose(out[0, 0, 1].numpy(), [0, 0, 1])
    np.testing.assert_allclose(M.numpy(), [[[0.25, 0.0]]])


def test_an_object_nearer_than_a_finger_covers_it():
    occ = torch.tensor([[[1.0, 1.0, 1.0, 1.0, 0.0]]])
    occ_depth = torch.tensor([[[0.10, 0.10, 0.10, 0.0, 0.0]]])  # fingers at 10 cm; pixel 3: the palm (unknown)
    obj_depth = torch.tensor([[[0.08, 0.099, 0.0, 0.05, 0.05]]])  # nearer | within the 2 mm margin | not drawn
    got = C.occluder_in_front(occ, occ_depth, obj_depth)
    np.testing.assert_array_equal(got.numpy(), [[[0.0, 1.0, 1.0, 1.0, 0.0]]])


def _down_camera(height=0.5):
    intr = camera.d455_intrinsics(32, 32)
    T_world_cam = se3.make_T(se3.euler_xyz_to_R(np.array([np.pi, 0, 0])), [0.1, 0.2, height])  # looking straight down
    return intr, T_world_cam


def test_plane_hits_match_numpy_rays():
    intr, T_wc = _down_camera()
    T_wc = T_wc @ se3.se3_exp(np.array([0, 0, 0, 0.2, -0.1, 0.3]))
    p, valid = C.plane_hits(torch.tensor(np.linalg.inv(intr.K)), torch.tensor(T_wc)[None], 32, 32, 0.02)
    o, d = camera.rays_world(intr, T_wc)
    s = (0.02 - o[..., 2]) / d[..., 2]
    np.testing.assert_allclose(p[0].numpy(), o + s[..., None] * d, atol=1e-9)
    assert bool(valid.all())


def test_contact_shadow_inside_outside_and_fade():
    intr, T_wc = _down_camera()
    K_inv = torch.tensor(np.linalg.inv(intr.K))
    T_wo = torch.tensor(se3.make_T(np.eye(3), [0.1, 0.2, 0.0]))[None]
    sh = C.contact_shadow(K_inv, torch.tensor(T_wc)[None], T_wo, 32, 32, 0.0, (0.03, 0.03), strength=0.4)
    assert abs(float(sh[0, 16, 16]) - 0.4) < 1e-6  # the image centre looks at the object's footprint
    assert float(sh[0, 0, 0]) < 1e-3  # corners are ~0.3 m away
    lifted = T_wo.clone()
    lifted[:, 2, 3] = 0.05
    sh2 = C.contact_shadow(K_inv, torch.tensor(T_wc)[None], lifted, 32, 32, 0.0, (0.03, 0.03), strength=0.4)
    np.testing.assert_allclose(float(sh2[0, 16, 16]), 0.4 * np.exp(-1.0), rtol=1e-5)
    bg = torch.ones(1, 32, 32, 3)
    dark = C.apply_shadow(bg, sh)
    assert abs(float(dark[0, 16, 16, 0]) - 0.6) < 1e-6


def test_color_jitter_identity_and_hue_rotation():
    rng = np.random.default_rng(0)
    x = torch.tensor(rng.uniform(0, 1, (4, 5, 3)), dtype=torch.float32)
    torch.testing.assert_close(C.color_jitter(x, 1.0, 1.0, 1.0, 0.0), x)
    torch.testing.assert_close(C.color_jitter(x, 1.0, 1.0, 1.0, 1.0), x, atol=1e-5, rtol=0)
    red = torch.tensor([[1.0, 0.0, 0.0]])
    torch.testing.assert_close(C.color_jitter(red, 1.0, 1.0, 1.0, 1 / 3), torch.tensor([[0.0, 1.0, 0.0]]), atol=1e-6, rtol=0)
    y = C.color_jitter(x, 1.5, 1.3, 0.2, 0.1)
    assert float(y.min()) >= 0 and float(y.max()) <= 1


def test_occluder_depth_bias_moves_the_fingers_back():
    occ = torch.tensor([[[1.0, 1.0, 1.0]]])
    occ_depth = torch.tensor([[[0.10, 0.10, 0.0]]])
    obj_depth = torch.tensor([[[0.099, 0.12, 0.05]]])  # 1 mm nearer | 2 cm behind | the palm (unknown depth)
    got = C.occluder_in_front(occ, occ_depth, obj_depth, bias_m=0.008)  # fingers read at 10.8 cm
    np.testing.assert_array_equal(got.numpy(), [[[0.0, 1.0, 1.0]]])
