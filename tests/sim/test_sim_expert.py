"""The scripted expert succeeds; env seeds and actions are checked."""

import numpy as np
import pytest

from nerfaug.sim.env import EVAL_SEED_START, LabEnv, check_seed
from nerfaug.sim.expert import is_round, plan_grasp, run_expert
from nerfaug.sim.gripper import top_down_R
from nerfaug.sim.objects import get_object
from nerfaug.sim.tasks import T_xy_yaw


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


@pytest.mark.parametrize("yaw", [0.3, 1.2, -2.0])
def test_round_objects_are_grasped_without_turning_the_wrist(yaw):
    # the pear's and the can's closing axes would follow their rest yaw; any axis fits a round slice
    for name in ("pear", "red_alphabet_soup"):
        T, width = plan_grasp(get_object(name), T_xy_yaw(0.0, 0.0, yaw))
        np.testing.assert_allclose(T[:3, :3], top_down_R(0.0), atol=1e-9)
        assert 0.055 < width < 0.066
    T, _ = plan_grasp(get_object("butter"), T_xy_yaw(0.0, 0.0, yaw))  # a box still turns to close across its 2 cm side
    np.testing.assert_allclose(abs(T[:3, 1] @ T_xy_yaw(0.0, 0.0, yaw)[:3, 1]), 1.0, atol=1e-9)


def test_is_round():
    a = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    circle = 0.03 * np.stack([np.cos(a), np.sin(a)], 1)
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1.0]]) * 0.02  # 1.41x wider across its diagonal
    assert is_round(circle) and not is_round(square) and not is_round(circle * [1.0, 0.8])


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
