"""The augment benchmark's N-demo time from a short run: its start-up once, the episodes' own seconds per frame."""

import math

import pytest

from nerfaug.bench.augment_bench import extrapolate_s


def test_start_up_counts_once_and_the_episodes_share_the_workers():
    # 100 steps x 2 cameras; two workers ran the two episodes at once (16 s of their own in a 10 s run):
    # start-up 10 - 16 / 2 = 2 s, then 16 s / 200 frames = 0.08 s a frame shared by 2 workers.
    aug = {"frames": 100, "seconds": 10.0, "episode_seconds": 16.0, "workers": 2, "episodes_written": 2}
    assert extrapolate_s(aug, 3000, 2) == pytest.approx(2 + 3000 * 0.08 / 2)
    one = {"frames": 100, "seconds": 10.0, "episode_seconds": 9.0, "workers": 1, "episodes_written": 1}
    assert extrapolate_s(one, 3000, 2) == pytest.approx(1 + 3000 * 9 / 200)


def test_a_run_saved_without_episode_seconds_keeps_the_whole_runs_rate():
    assert extrapolate_s({"frames": 100, "seconds": 10.0}, 3000, 2) == pytest.approx(150.0)
    assert math.isnan(extrapolate_s({"frames": 0, "seconds": 0.0}, 3000, 2))
