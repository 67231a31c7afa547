import numpy as np
import pytest
import torch

from nerfaug.policy.normalize import ActionNormalizer


def test_round_trip_and_statistics():
    rng = np.random.default_rng(0)
    a = rng.normal([0.01, -0.02, 0.0, 0.1, 0.0, -0.1, 0.5], [0.003, 0.01, 0.02, 0.05, 0.05, 0.1, 0.5], (500, 7))
    norm = ActionNormalizer.fit(a)
    z = norm.normalize(torch.as_tensor(a))
    np.testing.assert_allclose(z.mean(0).numpy(), 0, atol=1e-9)
    np.testing.assert_allclose(z.std(0, unbiased=False).numpy(), 1, atol=1e-9)
    np.testing.assert_allclose(norm.unnormalize(z).numpy(), a, atol=1e-12)
    back = ActionNormalizer.from_dict(norm.to_dict())  # JSON form keeps the statistics exactly
    np.testing.assert_array_equal(back.mean, norm.mean)
    np.testing.assert_array_equal(back.std, norm.std)


def test_constant_dimension_is_only_centred():
    a = np.stack([np.linspace(-1, 1, 10), np.full(10, 0.7)], axis=1)
    norm = ActionNormalizer.fit(a)
    assert norm.std[1] == 1.0
    z = norm.normalize(torch.as_tensor(a, dtype=torch.float32))
    assert torch.isfinite(z).all() and torch.allclose(z[:, 1], torch.zeros(10))


def test_errors():
    norm = ActionNormalizer.fit(np.zeros((3, 7)))
    with pytest.raises(ValueError, match="7"):
        norm.normalize(torch.zeros(2, 6))
    with pytest.raises(ValueError, match="std > 0"):
        ActionNormalizer(np.zeros(2), np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match=r"\[N, A\]"):
        ActionNormalizer.fit(np.zeros(5))
