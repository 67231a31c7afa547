"""Canonical frames: origin at the centre of the base on the support plane, z up; sizes in metres."""

import numpy as np
import pytest

from nerfaug.sim.objects import get_object, object_names
from nerfaug.sim.scene import SUPPORT_Z
from nerfaug.sim.tasks import TASKS


def test_primitive_canonical_bounds_are_exact():
    o = get_object("red_box")  # a 4 x 4 x 6 cm box: hand-derived canonical bounds
    np.testing.assert_allclose(o.bounds_min, [-0.02, -0.02, 0.0], atol=1e-9)
    np.testing.assert_allclose(o.bounds_max, [0.02, 0.02, 0.06], atol=1e-9)


@pytest.mark.parametrize("name", ["butter", "orange_juice", "white_bottle", "chefmate_8_frypan", "pear"])
def test_scanned_and_procedural_objects_rest_on_their_base(name):
    o = get_object(name)
    cp = o.collision_points
    assert abs(cp[:, 2].min()) < 1e-9  # lowest collision point on the plane z = 0
    base = cp[cp[:, 2] < 0.004]
    centre = 0.5 * (base[:, :2].min(0) + base[:, :2].max(0))
    np.testing.assert_allclose(centre, 0.0, atol=1e-9)
    assert o.bounds_min[2] > -0.005  # the visual mesh agrees with the collision base to a few mm
    assert 0.01 < o.extent.max() < 0.6


def test_hope_scans_are_upright():
    # HOPE scans have +y up in their files; canonically the cartons stand ~14 cm tall
    assert 0.13 < get_object("orange_juice").height < 0.16
    assert get_object("orange_juice").extent[:2].max() < 0.07


def test_every_task_object_is_registered():
    names = set(object_names())
    for t in TASKS.values():
        assert t.original in names and set(t.novel) <= names and len(t.novel) >= 2


def test_objects_settle_at_the_support_plane():
    from nerfaug.sim.env import LabEnv

    env = LabEnv("lift_up_high", "blue_cylinder", cameras={}, render=False)
    for seed in (0, 1):
        env.reset(seed)
        assert abs(env.T_world_obj0[2, 3] - SUPPORT_Z) < 0.002  # base on the table after physics settles
        np.testing.assert_allclose(env.T_world_obj0[:3, 2], [0, 0, 1], atol=1e-2)  # still upright


def test_the_far_copy_of_a_scan_is_coarser_keeps_its_shape_and_sits_beside_the_full_one():
    import mujoco

    from nerfaug.sim.assets import read_msh
    from nerfaug.sim.env import LabEnv

    full, far = get_object("red_bowl"), get_object("red_bowl", far=True)
    mesh = lambda o: next(a for tag, a in o.assets if tag == "mesh")
    f_full, f_far = (len(read_msh(mesh(o)["file"])[3]) for o in (full, far))
    assert f_far < f_full / 2 and mesh(far)["name"] == mesh(full)["name"] + "@far"
    np.testing.assert_allclose(far.bounds_max - far.bounds_min, full.bounds_max - full.bounds_min, atol=0.008)
    # serve_on_plate with the red bowl in place of the plate: the clutter's far bowl and the task's full one
    env = LabEnv("serve_on_plate", "red_bowl", cameras={}, render=False)
    names = {mujoco.mj_id2name(env.model, mujoco.mjtObj.mjOBJ_MESH, i) for i in range(env.model.nmesh)}
    assert {mesh(full)["name"], mesh(far)["name"]} <= names
