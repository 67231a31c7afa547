"""A tiny end-to-end run: the action is a deterministic function of the image, so BC must fit it."""

import numpy as np
import pytest
import torch

from nerfaug.policy import ActionNormalizer, BCPolicy, PolicyConfig, PolicySpec, TrainConfig, fit
from nerfaug.policy.cache import cache_from_episodes

TINY = dict(image_size=32, encoder_channels=(8, 16), keypoints=8, d_model=32, heads=4, layers=1, head_hidden=64,
            chunk=3, history=2, dropout=0.0, random_shift=0, color_jitter=0.0)


@pytest.fixture(scope="module", params=["fp32", "bf16"])
def trained(make_episodes, request):
    torch.manual_seed(0)
    episodes = make_episodes(6, 12, 32, seed=0)
    cache = cache_from_episodes(episodes, ["wrist"], 32)
    spec = PolicySpec(["wrist"], 7, ActionNormalizer.fit(cache.actions.numpy()))
    model = BCPolicy(PolicyConfig(**TINY, inference="receding"), spec)
    losses = []
    fit(model, cache, TrainConfig(datasets=("unused",), steps=200, batch_size=32, lr=3e-3, warmup_steps=20,
                                   precision=request.param),
        on_step=lambda step, m: losses.append(m["loss"]))
    return model, episodes, losses


def _replay(model, episodes):
    """Normalised |select_action - recorded action| over every step of every episode, replayed in order."""
    std = model.spec.normalizer.std
    errs = []
    for frames, actions in episodes:
        model.reset()
        for t in range(len(actions)):
            errs.append(np.abs(model.select_action({"wrist": frames["wrist"][t]}) - actions[t]) / std)
    return np.array(errs)


def test_loss_drops_more_than_tenfold(trained):
    _, _, losses = trained
    assert np.mean(losses[-10:]) < np.mean(losses[:5]) / 10


@pytest.mark.parametrize("inference", ["receding", "ensemble"])
def test_select_action_reproduces_training_actions(trained, inference):
    model, episodes, _ = trained
    model.config.inference = inference
    err = _replay(model, episodes)
    assert err.mean() < 0.1 and err.max() < 0.6, (err.mean(), err.max(0))


def test_untrained_policy_misses_the_bar(trained):
    model, episodes, _ = trained
    assert _replay(BCPolicy(model.config, model.spec), episodes).mean() > 0.4  # the bar is far from chance
