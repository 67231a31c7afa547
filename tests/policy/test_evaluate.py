import numpy as np
import pytest

from nerfaug.policy.evaluate import EVAL_SEED_BASE, eval_seeds, evaluate, wilson_interval


@pytest.mark.parametrize("k,n,lo,hi", [
    (8, 10, 0.4901625, 0.9433178),   # p=.8: centre .716743, half .226581 (z=1.959964)
    (0, 10, 0.0, 0.2775328),         # z^2 / (n + z^2)
    (10, 10, 0.7224672, 1.0),        # n / (n + z^2)
    (50, 100, 0.4038315, 0.5961685),  # centre .5 exactly, half = z/(1+z^2/n) * sqrt(.25/n + z^2/4n^2)
])
def test_wilson_hand_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    np.testing.assert_allclose(got, (lo, hi), atol=1e-6)


def test_wilson_bad_input():
    with pytest.raises(ValueError):
        wilson_interval(3, 2)
    with pytest.raises(ValueError):
        wilson_interval(0, 0)


class FakeEnv:
    """Succeeds after 3 steps on even seeds, times out after 5 on odd ones; records the actions it gets."""

    built = closed = 0

    def __init__(self):
        self.seed, self.t = None, 0
        FakeEnv.built += 1

    def reset(self, seed):
        self.seed, self.t = seed, 0
        return {"wrist": np.zeros((8, 8, 3), np.uint8)}

    def step(self, action):
        assert action.shape == (2,)
        self.t += 1
        return {"wrist": np.zeros((8, 8, 3), np.uint8)}, self.seed % 2 == 0 and self.t >= 3, self.t >= 5

    def close(self):
        FakeEnv.closed += 1


class CountingPolicy:
    def __init__(self):
        self.resets, self.calls = 0, 0

    def reset(self):
        self.resets += 1

    def select_action(self, obs):
        self.calls += 1
        return np.zeros(2, np.float32)


def test_evaluate_counts_trials_and_successes():
    seeds = eval_seeds(5, offset=10)
    assert seeds == [EVAL_SEED_BASE + 10 + i for i in range(5)] and min(seeds) >= 1_000_000
    policy = CountingPolicy()
    FakeEnv.built = FakeEnv.closed = 0
    r = evaluate(policy, FakeEnv, seeds, progress=False)
    assert (r["successes"], r["trials"]) == (3, 5) and r["success_rate"] == 0.6
    assert r["ci95"] == list(wilson_interval(3, 5))
    assert [e["steps"] for e in r["episodes"]] == [3, 5, 3, 5, 3]
    assert policy.resets == 5 and policy.calls == 19 and FakeEnv.built == FakeEnv.closed == 1  # one env, reset per seed
    assert evaluate(CountingPolicy(), FakeEnv, [EVAL_SEED_BASE + 1], max_steps=2, progress=False)["episodes"][0]["steps"] == 2


def test_evaluate_closes_the_env_when_a_trial_raises():
    class Broken(CountingPolicy):
        def select_action(self, obs):
            raise RuntimeError("policy failed")

    FakeEnv.built = FakeEnv.closed = 0
    with pytest.raises(RuntimeError, match="policy failed"):
        evaluate(Broken(), FakeEnv, eval_seeds(3), progress=False)
    assert FakeEnv.built == FakeEnv.closed == 1


def test_run_episode_keeps_a_frame_per_step_and_trial_rows_rerun_failure_then_success():
    from nerfaug.policy.evaluate import run_episode, trial_rows

    class FramesEnv(FakeEnv):  # frame value = the step it shows, to check which frames were kept
        def reset(self, seed):
            super().reset(seed)
            return {"wrist": np.full((8, 8, 3), 0, np.uint8)}

        def step(self, action):
            _, ok, done = super().step(action)
            return {"wrist": np.full((8, 8, 3), self.t, np.uint8)}, ok, done

    frames = []
    r = run_episode(CountingPolicy(), FramesEnv(), EVAL_SEED_BASE + 1, frames=frames, camera="wrist")
    assert r["steps"] == 5 and [int(f[0, 0, 0]) for f in frames] == [0, 1, 2, 3, 4, 5]  # the reset's and each step's
    result = evaluate(CountingPolicy(), FramesEnv, [EVAL_SEED_BASE + 2, EVAL_SEED_BASE + 3, EVAL_SEED_BASE + 5],
                      progress=False)
    rows = trial_rows(CountingPolicy(), FramesEnv, result, "wrist", n_frames=3)
    assert [(r["seed"], r["success"], r["steps"]) for r, _ in rows] == [(EVAL_SEED_BASE + 3, False, 5),
                                                                        (EVAL_SEED_BASE + 2, True, 3)]
    assert [[int(f[0, 0, 0]) for f in fr] for _, fr in rows] == [[0, 2, 5], [0, 2, 3]]  # evenly spaced, ends kept
    only_ok = evaluate(CountingPolicy(), FramesEnv, [EVAL_SEED_BASE], progress=False)
    assert [r["success"] for r, _ in trial_rows(CountingPolicy(), FramesEnv, only_ok, "wrist")] == [True]
