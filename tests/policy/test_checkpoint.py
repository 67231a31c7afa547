import json

import numpy as np
import pytest
import torch

from nerfaug.policy import (ActionNormalizer, BCPolicy, CheckpointError, PolicyConfig, PolicySpec, TrainConfig,
                            load_policy, read_config, save_checkpoint, train)
from nerfaug.policy.checkpoint import WEIGHTS, load_train_state
from nerfaug.policy.train import check_compatible, seconds_trained
from nerfaug.policy.cache import cache_from_episodes

SMALL = dict(image_size=32, encoder_channels=(8, 16), keypoints=8, d_model=32, heads=4, layers=1, head_hidden=32,
             chunk=3)


def _model(tasks=("task",)):
    torch.manual_seed(1)
    norm = ActionNormalizer(np.arange(7) * 0.1, np.linspace(0.5, 2, 7))
    return BCPolicy(PolicyConfig(**SMALL, task_conditioning="film"), PolicySpec(["wrist", "front"], 7, norm, list(tasks)))


def _rollout(policy, frames, task=None):
    policy.reset()
    return np.stack([policy.select_action({"wrist": f, "front": f[::-1]}, task=task) for f in frames])


def test_round_trip_gives_identical_actions(tmp_path):
    model = _model(("a", "b"))
    with torch.no_grad():  # make the FiLM layers non-trivial so they are checked too
        for p in model.parameters():
            p.add_(0.01 * torch.randn_like(p))
    opt = torch.optim.AdamW(model.parameters())
    save_checkpoint(tmp_path / "p", model, 7, {"datasets": []}, opt)
    loaded = load_policy(tmp_path / "p")
    frames = np.random.default_rng(0).integers(0, 256, (5, 32, 32, 3), dtype=np.uint8)
    np.testing.assert_array_equal(_rollout(model.eval(), frames, "b"), _rollout(loaded, frames, "b"))
    assert loaded.spec.to_dict() == model.spec.to_dict() and loaded.config == model.config
    cfg = read_config(tmp_path / "p")
    assert cfg["step"] == 7 and cfg["spec"]["cameras"] == ["wrist", "front"]
    assert cfg["spec"]["normalizer"]["std"][0] == 0.5
    assert not list((tmp_path / "p").glob(".*.tmp"))  # no temp files left
    assert b"pickle" not in (tmp_path / "p" / WEIGHTS).read_bytes()[:8]


def test_torn_checkpoint_is_detected(tmp_path):
    a, b = _model(), _model()
    with torch.no_grad():
        next(b.parameters()).add_(1.0)
    save_checkpoint(tmp_path / "p", a, 1, {}, torch.optim.AdamW(a.parameters()))
    save_checkpoint(tmp_path / "q", b, 2, {})
    (tmp_path / "p" / WEIGHTS).write_bytes((tmp_path / "q" / WEIGHTS).read_bytes())  # new weights, old config
    with pytest.raises(CheckpointError, match="torn"):
        load_policy(tmp_path / "p")
    with pytest.raises(CheckpointError, match="no config.json"):
        load_policy(tmp_path / "missing")


def test_optimizer_state_round_trip(tmp_path):
    model = _model()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model(_batch()).__getitem__(0).backward()
    opt.step()
    rng = torch.Generator().manual_seed(5)
    save_checkpoint(tmp_path / "p", model, 3, {}, opt, rng)
    opt2 = torch.optim.AdamW(model.parameters(), lr=1e-3)
    rng2 = torch.Generator()
    assert load_train_state(tmp_path / "p", opt2, rng2) == 3
    s1, s2 = opt.state_dict(), opt2.state_dict()
    for k in s1["state"]:
        for name in s1["state"][k]:
            torch.testing.assert_close(s1["state"][k][name], s2["state"][k][name])
    assert s1["param_groups"] == s2["param_groups"]
    assert torch.equal(rng.get_state(), rng2.get_state())


def _batch():
    return {"obs": torch.zeros(2, 2, 2, 3, 32, 32, dtype=torch.uint8), "actions": torch.zeros(2, 2, 3, 7),
            "mask": torch.ones(2, 2, 3, dtype=torch.bool), "task": torch.zeros(2, dtype=torch.long)}


def test_train_writes_resumes_and_records_provenance(tmp_path, make_episodes, make_dataset):
    data = make_dataset(tmp_path / "demos", make_episodes(3, 8, 32, cameras=("wrist", "front")))
    cfg = TrainConfig(datasets=(data,), output=tmp_path / "pol", policy=PolicyConfig(**SMALL), steps=4,
                      batch_size=4, save_every=2, log_every=0)
    train(cfg, log=lambda s: None)
    c = read_config(tmp_path / "pol")
    assert c["step"] == 4 and c["spec"]["cameras"] == ["wrist", "front"] and c["spec"]["tasks"] == ["square"]
    from nerfaug.data.episodes import DatasetReader
    assert c["provenance"]["datasets"][0]["sha256"] == DatasetReader(data).hash()
    assert c["provenance"]["datasets"][0]["episodes"] == 3 and c["provenance"]["train"]["steps"] == 4
    cfg.steps, cfg.resume = 6, True
    train(cfg, log=lambda s: None)
    assert read_config(tmp_path / "pol")["step"] == 6
    json.dumps(read_config(tmp_path / "pol"))  # plain JSON throughout


def test_a_resumed_training_counts_and_budgets_the_seconds_of_its_earlier_runs(tmp_path, make_episodes, make_dataset):
    data = make_dataset(tmp_path / "demos", make_episodes(2, 8, 32, cameras=("wrist",)))
    cfg = TrainConfig(datasets=(data,), output=tmp_path / "pol", policy=PolicyConfig(**SMALL), steps=2,
                      batch_size=2, log_every=0)
    train(cfg, log=lambda s: None)
    path = tmp_path / "pol" / "config.json"
    c = json.loads(path.read_text())
    assert c["provenance"]["train_seconds"] == c["provenance"]["seconds_trained"] == seconds_trained(tmp_path / "pol")
    c["provenance"]["seconds_trained"] = 1000.0  # as if the earlier run had trained for 1000 s
    path.write_text(json.dumps(c))
    cfg.steps, cfg.resume = 4, True
    train(cfg, log=lambda s: None)
    c = read_config(tmp_path / "pol")
    assert c["step"] == 4 and 1000.0 <= c["provenance"]["train_seconds"] < 1100.0
    cfg.steps, cfg.time_budget_s = 8, 500.0  # the budget is spent already: the resume trains no step
    train(cfg, log=lambda s: None)
    again = read_config(tmp_path / "pol")
    assert again["step"] == 4 and again["provenance"]["final_loss"] == c["provenance"]["final_loss"]  # not NaN
    assert seconds_trained(tmp_path / "nothing") == 0.0


def test_resume_on_other_data_and_incompatible_data_are_errors(tmp_path, make_episodes, make_dataset):
    a = make_dataset(tmp_path / "a", make_episodes(2, 6, 32, cameras=("wrist", "front")))
    b = make_dataset(tmp_path / "b", make_episodes(2, 6, 32, seed=1, cameras=("wrist",)))
    cfg = TrainConfig(datasets=(a,), output=tmp_path / "pol", policy=PolicyConfig(**SMALL), steps=2, batch_size=2,
                      log_every=0)
    train(cfg, log=lambda s: None)
    with pytest.raises(ValueError, match="other data"):
        train(TrainConfig(datasets=(b,), output=tmp_path / "pol", policy=PolicyConfig(**SMALL), steps=3,
                          batch_size=2, log_every=0, cameras=("wrist",), resume=True), log=lambda s: None)
    with pytest.raises(ValueError, match=r"missing \['front'\]"):
        train(TrainConfig(datasets=(a, b), output=tmp_path / "pol2", policy=PolicyConfig(**SMALL), steps=2,
                          batch_size=2, log_every=0), log=lambda s: None)
    policy = load_policy(tmp_path / "pol")
    eps = make_episodes(2, 6, 32, cameras=("wrist",))
    with pytest.raises(ValueError, match=r"cameras \['wrist'\] but the checkpoint was trained on \['wrist', 'front'\]"):
        check_compatible(policy.spec, cache_from_episodes(eps, ["wrist"], 32), "dataset b")
    wide = [(fr, np.concatenate([act, act[:, :1]], 1)) for fr, act in make_episodes(2, 6, 32, cameras=("wrist", "front"))]
    with pytest.raises(ValueError, match="action dim 8 but the checkpoint has 7"):
        check_compatible(policy.spec, cache_from_episodes(wide, ["wrist", "front"], 32), "dataset c")
    with pytest.raises(ValueError, match="lacks cameras"):
        policy.select_action({"wrist": np.zeros((32, 32, 3), np.uint8)})


def test_a_checkpoint_from_before_obs_skip_loads_without_it(tmp_path):
    model = _model()
    save_checkpoint(tmp_path / "p", model, 1, {})
    path = tmp_path / "p" / "config.json"
    cfg = json.loads(path.read_text())
    assert cfg["policy"]["obs_skip"] is True  # the default now
    del cfg["policy"]["obs_skip"]  # as written before the option existed
    path.write_text(json.dumps(cfg))
    old = load_policy(tmp_path / "p")
    assert old.config.obs_skip is False
    frames = np.random.default_rng(0).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    assert not np.allclose(_rollout(old, frames), _rollout(model.eval(), frames))  # the option changes the output
