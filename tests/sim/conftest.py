"""Shared fixtures for the lab tests: one small recorded dataset (wrist camera, 48x48) reused by several tests."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import pytest

import nerfaug.sim  # noqa: F401  (picks the GL backend)


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """A 1-episode lift_up_high dataset and the record() summary."""
    from nerfaug.sim.record import RecordConfig, record

    out = tmp_path_factory.mktemp("demos") / "lift"
    summary = record(RecordConfig(out=out, task="lift_up_high", episodes=1, seed=3, width=48, height=48))
    return out, summary
