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
