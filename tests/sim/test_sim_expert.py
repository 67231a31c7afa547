"""The scripted expert succeeds; env seeds and actions are checked."""

import numpy as np
import pytest

from nerfaug.sim.env import EVAL_SEED_START, LabEnv, check_seed
from nerfaug.sim.expert import plan_grasp, run_expert
from nerfaug.sim.objects import get_object


@pytest.mark.parametrize("task,obj,seeds", [("lift_up_high", None, (0, 1)), ("serve_on_plate", None, (0,)),
                                            ("lift_up_high", "popcorn", (2,))])
def test_expert_succeeds(task, obj, seeds):
    env = LabEnv(task, obj, cameras={}, render=False)
    for s in seeds:
        assert run_expert(env, s), f"{task}/{env.obj_name} seed {s}"


def test_grasp_closes_across_the_narrow_side():
    T, width = plan_grasp(get_object("butter"), np.eye(4))  # 8 x 2 cm footprint: close across the 2 cm
    assert 0.015 < width < 0.025
    np.testing.assert_allclose(np.abs(T[:3, 1]), [0, 1, 0], atol=1e-9)  # closing axis along the object's y
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-9)  # approaching from above


def test_action_moves_the_gripper_in_the_world_frame():
    env = LabEnv("lift_up_high", cameras={}, render=False)
    env.reset(5)
    p0 = env.T_world_gripper[:3, 3]
    for _ in range(5):
        env.step(np.array([0.01, 0.0, -0.01, 0, 0, 0, 0.0]))
    np.testing.assert_allclose(env.T_world_gripper[:3, 3] - p0, [0.05, 0.0, -0.05], atol=3e-3)
    with pytest.raises(ValueError, match="7 finite numbers"):
        env.step(np.zeros(6))


def test_seed_splits_are_disjoint():
    assert check_seed(5, "record") == 5
    with pytest.raises(ValueError, match="evaluation seed"):
        check_seed(EVAL_SEED_START, "record")
    with pytest.raises(ValueError, match="evaluation seeds start at"):
        LabEnv("lift_up_high", cameras={}, render=False, seed_split="eval").reset(3)
