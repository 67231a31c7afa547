"""Synthetic data for the policy tests: a bright square moving at constant velocity; actions are a smooth
deterministic function of the square's position, so every action chunk is predictable from the image."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

VELOCITY = np.array([1.0, 0.75])  # pixels per step (x, y)


def square_image(pos: np.ndarray, size: int, half: int = 3) -> np.ndarray:
    img = np.zeros((size, size, 3), np.uint8)
    img[..., 2] = 40  # a dim blue background
    x, y = int(round(pos[0])), int(round(pos[1]))
    img[max(0, y - half): y + half + 1, max(0, x - half): x + half + 1] = (255, 220, 30)
    return img


def action_of(pos: np.ndarray, size: int, action_dim: int = 7) -> np.ndarray:
    """A function of the drawn (rounded) square position only, so exactly determined by the image."""
    u, v = np.round(pos) / size
    base = np.array([u, v, u * v, 1 - u, v - u, u + v, np.tanh(6 * (u - 0.5))])
    return np.resize(base, action_dim).astype(np.float32)


def square_episodes(n: int, steps: int, size: int, seed: int = 0, cameras=("wrist",), action_dim: int = 7):
    """-> list of (frames {cam: uint8 [T, S, S, 3]}, actions float32 [T, A]); cameras see the same scene."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p0 = rng.uniform(4, size - 4 - VELOCITY * steps)
        pos = p0[None] + np.arange(steps)[:, None] * VELOCITY[None]
        frames = np.stack([square_image(p, size) for p in pos])
        fr = {c: (frames if i == 0 else frames[:, ::-1].copy()) for i, c in enumerate(cameras)}
        out.append((fr, np.stack([action_of(p, size, action_dim) for p in pos])))
    return out


def write_dataset(root: Path, episodes, task: str = "square", size: int = 32) -> Path:
    """Write episodes as a nerfaug episode dataset (one camera spec per frames key)."""
    from nerfaug.data.episodes import CameraSpec, DatasetMeta, DatasetWriter, Episode
    from nerfaug.geometry.camera import intrinsics_from_fovy

    cams = list(episodes[0][0])
    meta = DatasetMeta(task=task, object_name="square", fps=10.0, support_z=0.0,
                       cameras=[CameraSpec(c, intrinsics_from_fovy(size, size, 60.0), "wrist",
                                           T_gripper_cam=np.eye(4)) for c in cams])
    w = DatasetWriter(root, meta)
    for fr, act in episodes:
        T = act.shape[0]
        w.add(Episode(frames=fr, T_world_gripper=np.tile(np.eye(4), (T, 1, 1)), gripper_opening=np.zeros(T),
                      actions=act))
    return root


@pytest.fixture(scope="session")
def make_episodes():
    """The `square_episodes` factory (tests import nothing from here: pytest runs with --import-mode=importlib)."""
    return square_episodes


@pytest.fixture(scope="session")
def make_dataset():
    return write_dataset


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """Tiny models: one thread is as fast, and far faster on a busy shared machine; restored afterwards."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
