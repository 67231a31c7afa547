from pathlib import Path

import numpy as np
import pytest
import torch

from nerfaug.policy import PolicyConfig, TrainConfig, load_policy, read_config, train
from nerfaug.policy.train import lr_factor, native_bf16, resolve_precision

SMALL = dict(image_size=32, encoder_channels=(8, 16), keypoints=8, d_model=32, heads=4, layers=1, head_hidden=32,
             chunk=3)


def test_lr_schedule_hand_values():
    assert lr_factor(0, 100, 10) == pytest.approx(0.1)
    assert lr_factor(9, 100, 10) == pytest.approx(1.0)
    assert lr_factor(10, 100, 10) == pytest.approx(1.0)
    assert lr_factor(55, 100, 10) == pytest.approx(0.01 + 0.99 * 0.5)  # half way through the cosine
    assert lr_factor(100, 100, 10) == pytest.approx(0.01)


def test_two_tasks_train_one_film_conditioned_policy(tmp_path, make_episodes, make_dataset):
    a = make_dataset(tmp_path / "a", make_episodes(2, 6, 32), task="push")
    b = make_dataset(tmp_path / "b", make_episodes(2, 6, 32, seed=1), task="lift")
    train(TrainConfig(datasets=(a, b), output=tmp_path / "pol", policy=PolicyConfig(**SMALL, color_jitter=0.3),
                      steps=3, batch_size=4, log_every=0), log=lambda s: None)
    cfg = read_config(tmp_path / "pol")
    assert cfg["spec"]["tasks"] == ["lift", "push"]
    assert [d["task"] for d in cfg["provenance"]["datasets"]] == ["push", "lift"]
    policy = load_policy(tmp_path / "pol")
    assert policy.film
    frame = np.zeros((32, 32, 3), np.uint8)
    assert policy.select_action({"wrist": frame}, task="push").shape == (7,)
    with pytest.raises(ValueError, match="pass task="):
        policy.select_action({"wrist": frame})


def test_precision_resolves_and_is_recorded(tmp_path, make_episodes, make_dataset):
    assert resolve_precision("fp32", "cpu") == "fp32" and resolve_precision("bf16", "cpu") == "bf16"
    assert resolve_precision("auto", "cpu") == ("bf16" if native_bf16("cpu") else "fp32")
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():  # torch's probe against the kernel's flags
        flags = cpuinfo.read_text().split()
        assert native_bf16("cpu") == ("avx512_bf16" in flags or "amx_tile" in flags)
    with pytest.raises(ValueError, match="TrainConfig.precision: found 'fp16'"):
        TrainConfig(datasets=("d",), precision="fp16")
    data = make_dataset(tmp_path / "d", make_episodes(2, 6, 32))
    train(TrainConfig(datasets=(data,), output=tmp_path / "pol", policy=PolicyConfig(**SMALL), steps=2,
                      batch_size=2, log_every=0, precision="bf16"), log=lambda s: None)
    prov = read_config(tmp_path / "pol")["provenance"]
    assert prov["precision"] == "bf16" and np.isfinite(prov["final_loss"])


def test_a_proprio_policy_trains_saves_and_acts_from_the_gripper_state(tmp_path, make_episodes, make_dataset):
    data = make_dataset(tmp_path / "d", make_episodes(2, 6, 32))
    train(TrainConfig(datasets=(data,), output=tmp_path / "pol", policy=PolicyConfig(**SMALL, proprio="height"),
                      steps=3, batch_size=4, log_every=0), log=lambda s: None)
    spec = read_config(tmp_path / "pol")["spec"]
    assert len(spec["proprio_normalizer"]["mean"]) == 2  # z and opening of the dataset (identity poses: 0, 0)
    policy = load_policy(tmp_path / "pol")
    frame = np.zeros((32, 32, 3), np.uint8)
    a = policy.select_action({"wrist": frame, "T_world_gripper": np.eye(4), "gripper_opening": 0.0})
    assert a.shape == (7,) and np.isfinite(a).all()
    with pytest.raises(ValueError, match="obs lacks"):
        policy.select_action({"wrist": frame})


def test_final_loss_is_the_mean_of_the_last_steps(tmp_path, make_episodes, make_dataset, monkeypatch):
    import importlib

    monkeypatch.setattr(importlib.import_module("nerfaug.policy.train"), "LOSS_WINDOW", 3)
    data, lines = make_dataset(tmp_path / "d", make_episodes(2, 6, 32)), []
    train(TrainConfig(datasets=(data,), output=tmp_path / "pol", policy=PolicyConfig(**SMALL), steps=5,
                      batch_size=4, log_every=1), log=lines.append)
    losses = [float(s.split("loss ")[1].split()[0]) for s in lines if s.startswith("step ")]  # printed to 4 places
    assert len(losses) == 5 and len(set(losses[2:])) > 1
    final = read_config(tmp_path / "pol")["provenance"]["final_loss"]
    assert final == pytest.approx(sum(losses[2:]) / 3, abs=1e-4)
    assert "mean loss of the last 3 steps" in lines[-1]


def test_a_pool_trains_each_policy_on_fixed_threads_so_its_place_does_not_change_its_weights(
        tmp_path, make_episodes, make_dataset):
    from nerfaug.bench.lab import train_many, train_policy

    data = make_dataset(tmp_path / "d", make_episodes(2, 6, 32))
    # the 120-step job runs alone after the 60-step one ends: it must stay on its one thread
    jobs = [([data], tmp_path / f"pool{steps}", steps, 0.0, 32, 0.0, 0) for steps in (60, 120)]
    assert all(isinstance(p, Path) for p in train_many(jobs, "cpu", workers=2, threads=2))
    before = torch.get_num_threads()
    try:
        train_policy([data], tmp_path / "alone", 120, 0.0, 32, "cpu", 0.0, threads=1, seed=0)
    finally:
        torch.set_num_threads(before)
    pooled, alone = (load_policy(tmp_path / n).state_dict() for n in ("pool120", "alone"))
    assert pooled.keys() == alone.keys() and all(torch.equal(pooled[k], alone[k]) for k in alone)
