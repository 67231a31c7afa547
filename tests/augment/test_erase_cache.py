import json

import numpy as np
import pytest

from nerfaug.augment.erase_cache import (META, VERSION, EraseCache, EraseCacheError, read_episode,
                                         write_episode, write_json)
from nerfaug.geometry.pose_chain import GraspEvent


def _entry(T=5, seed=0):
    rng = np.random.default_rng(seed)
    return {"object_free": {"wrist": rng.integers(0, 255, (T, 8, 8, 3), dtype=np.uint8)},
            "mask_object": {"wrist": rng.integers(0, 255, (T, 8, 8), dtype=np.uint8)},
            "mask_gripper": {"wrist": (rng.random((T, 8, 8)) > 0.8).astype(np.uint8) * 255},
            "depth_gripper": {"wrist": rng.uniform(0.0, 0.2, (T, 8, 8)).astype(np.float16)},
            "exposure_gain": {"wrist": rng.uniform(0.5, 1.5, T).astype(np.float32)},
            "exposure_gain_lit": {"wrist": rng.uniform(0.5, 1.5, T).astype(np.float32)},
            "T_world_obj": np.repeat(np.eye(4)[None], T, 0), "grasp_events": [GraspEvent(1, 4, True)]}


class _Reader:
    def __init__(self, h, indices=(0,)):
        self._h, self.indices, self.root = h, list(indices), "demos"

    def hash(self):
        return self._h


def _finish(root, complete=True):
    write_json(root / META, {"format": "nerfaug-erase-cache", "version": VERSION, "key": "k" * 64, "complete": complete,
                             "key_inputs": {"dataset_hash": "abc"}, "cameras": ["wrist"], "episodes": [0]})


def test_episode_round_trip(tmp_path):
    e = _entry()
    write_episode(tmp_path, 0, e)
    _finish(tmp_path)
    got = EraseCache(tmp_path).load(0)
    for group in ("object_free", "mask_object", "mask_gripper", "depth_gripper", "exposure_gain", "exposure_gain_lit"):
        np.testing.assert_array_equal(got[group]["wrist"], e[group]["wrist"])
    np.testing.assert_array_equal(got["T_world_obj"], e["T_world_obj"])
    assert got["grasp_events"] == [GraspEvent(1, 4, True)]
    with pytest.raises(EraseCacheError, match="episode 3 is not in the erase cache"):
        EraseCache(tmp_path).load(3)


def test_inconsistent_file_is_refused(tmp_path):
    e = _entry()
    e["mask_object"]["wrist"] = e["mask_object"]["wrist"][:3]  # fewer masks than frames
    write_episode(tmp_path, 0, e)
    with pytest.raises(EraseCacheError, match="disagree"):
        read_episode(tmp_path, 0)


def test_incomplete_and_foreign_caches(tmp_path):
    _finish(tmp_path, complete=False)
    with pytest.raises(EraseCacheError, match="incomplete"):
        EraseCache(tmp_path)
    (tmp_path / META).write_text(json.dumps({"format": "something-else", "version": 1}))
    with pytest.raises(EraseCacheError, match="format"):
        EraseCache(tmp_path)


def test_check_matches(tmp_path):
    write_episode(tmp_path, 0, _entry())
    _finish(tmp_path)
    c = EraseCache(tmp_path)
    c.check_matches(_Reader("abc"))
    with pytest.raises(EraseCacheError, match="other demonstrations"):
        c.check_matches(_Reader("xyz"))
    with pytest.raises(EraseCacheError, match="not in the cache"):
        c.check_matches(_Reader("abc", indices=(0, 1)))
