"""Shared fixtures: a tiny analytic capture and one small model trained on it (module-scoped, ~10 s)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))

import nerf_synthetic  # noqa: E402

from nerfaug.nerf.train import ObjectTrainConfig  # noqa: E402

torch.set_num_threads(2)


def tiny_config(**kw) -> ObjectTrainConfig:
    base = dict(steps=150, seconds=0, batch_rays=1024, batch_points=24576, plane_resolutions=(16, 32, 64),
                occupancy_resolution=32, march_steps=64, progress=False, pose_refine=False, save_every=1000)
    base.update(kw)
    return ObjectTrainConfig(**base)


@pytest.fixture(scope="session")
def capture():
    return nerf_synthetic.make_capture(n=24, size=40, seed=0)


@pytest.fixture(scope="session")
def trained(capture, tmp_path_factory):
    from nerfaug.nerf.train import train_object

    out = tmp_path_factory.mktemp("model")
    return train_object(capture, tiny_config(), out), out
