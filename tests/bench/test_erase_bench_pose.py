"""The erase benchmark's pose-error figures, by hand."""

from types import SimpleNamespace

import numpy as np

from nerfaug.bench.erase_bench import _pose_errors
from nerfaug.geometry.pose_chain import GraspEvent


def test_pose_errors_of_the_chain_and_of_the_fixes():
    chain = np.repeat(np.eye(4)[None], 10, 0)
    true = chain.copy()
    true[3:8, 2, 3] = -0.010  # slid 10 mm down while held from 3 to 8
    entry = {"T_world_obj": chain, "grasp_events": [GraspEvent(3, 8, True)],
             "pose_fixes": [{"t0": 3, "t1": 8, "held": True, "delta_m": [0.0, 0.0, -0.008]},
                            {"t0": 8, "t1": 10, "held": False, "delta_m": [0.0, 0.0, 0.0]}]}
    before, after = _pose_errors(entry, SimpleNamespace(extras={"T_world_obj": true}))
    np.testing.assert_allclose(before, [10.0] * 5 + [0.0] * 2)  # the hold, then the rest after the release
    np.testing.assert_allclose(after, [2.0] * 5 + [0.0] * 2)
    assert _pose_errors(entry, SimpleNamespace(extras={})) == ([], [])
