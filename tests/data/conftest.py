"""Fixtures for the data tests: a two-camera meta, an episode factory, a small written dataset, a capture."""

from __future__ import annotations

import numpy as np
import pytest

from nerfaug.data import ROI, CameraSpec, Capture, DatasetMeta, DatasetWriter, Episode
from nerfaug.geometry.camera import Intrinsics
from nerfaug.geometry.se3 import se3_exp


def random_T(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    xi = rng.normal(0, [0.3, 0.3, 0.3, 1.0, 1.0, 1.0], size=(1 if n is None else n, 6))
    T = se3_exp(xi)
    return T[0] if n is None else T


def build_meta(fps: float = 10.0) -> DatasetMeta:
    rng = np.random.default_rng(0)
    wrist = CameraSpec("wrist", Intrinsics(20, 12, 15.0, 15.5, 10.0, 6.0), "wrist", T_gripper_cam=random_T(rng))
    static = CameraSpec("front", Intrinsics(8, 6, 7.0, 7.0, 4.0, 3.0, (0.1, -0.01, 0.001, 0.002)), "static",
                        T_world_cam=random_T(rng))
    return DatasetMeta(task="lift", object_name="banana", fps=fps, support_z=0.01, cameras=[wrist, static],
                       extra={"provenance": {"source": "test", "tuple": (1, 2)}})


def build_episode(meta: DatasetMeta, T: int, seed: int = 0, A: int = 7) -> Episode:
    rng = np.random.default_rng(seed)
    frames = {c.name: rng.integers(0, 256, (T, c.intrinsics.height, c.intrinsics.width, 3), dtype=np.uint8)
              for c in meta.cameras}
    return Episode(
        frames=frames,
        T_world_gripper=random_T(rng, T),
        gripper_opening=rng.uniform(0, 0.085, T),
        actions=rng.normal(size=(T, A)).astype(np.float32),
        T_world_obj0=random_T(rng),
        success=bool(seed % 2),
        seed=seed,
        extras={"contact": rng.integers(0, 2, T).astype(bool), "obj_mask": rng.integers(0, 2, (T, 12, 20), dtype=np.uint8)},
    )


@pytest.fixture
def meta() -> DatasetMeta:
    return build_meta()


@pytest.fixture
def dataset(tmp_path, meta):
    """A dataset dir with episodes 0, 1, 2 (lengths 5, 3, 4); returns (root, [episodes])."""
    root = tmp_path / "ds"
    w = DatasetWriter(root, meta)
    eps = [build_episode(meta, T, seed=i) for i, T in enumerate((5, 3, 4))]
    for ep in eps:
        w.add(ep)
    return root, eps


def build_capture(N: int = 4, H: int = 18, W: int = 24, seed: int = 0, depths: bool = True) -> Capture:
    rng = np.random.default_rng(seed)
    intr = Intrinsics(W, H, 20.0, 21.5, W / 2 + 0.25, H / 2 - 0.5)
    mm = rng.integers(1, 4000, (N, H, W))
    return Capture(
        images=rng.integers(0, 256, (N, H, W, 3), dtype=np.uint8),
        T_world_cam=random_T(rng, N),
        intrinsics=[intr] * N,
        masks=(rng.integers(0, 2, (N, H, W)) * 255).astype(np.uint8),
        roi=ROI(np.array([-0.1, -0.1, 0.0]), np.array([0.1, 0.12, 0.2]), support_z=0.0),
        depths=(mm / 1000.0).astype(np.float32) if depths else None,
        extra_meta={"object": "banana"},
    )


@pytest.fixture
def capture() -> Capture:
    return build_capture()


@pytest.fixture
def make_episode():
    """build_episode(meta, T, seed=0, A=7) -> Episode (tests must not import conftest by name)."""
    return build_episode


@pytest.fixture
def make_capture():
    return build_capture


@pytest.fixture
def make_T():
    return random_T
