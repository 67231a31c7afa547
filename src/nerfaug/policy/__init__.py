"""Behaviour-cloning policy (BAKU-style): per-camera conv encoders, transformer trunk over a short observation
history, action-chunk head. Interface: `reset()`, `select_action(obs) -> action [A]`, `forward(batch) -> (loss,
metrics)`. Train with `train(TrainConfig(...))`, load with `load_policy(dir)`, score with `evaluate(...)`."""

from nerfaug.policy.cache import FrameCache, cache_from_episodes, load_dataset
from nerfaug.policy.checkpoint import CheckpointError, load_policy, read_config, save_checkpoint
from nerfaug.policy.config import PolicyConfig
from nerfaug.policy.evaluate import EVAL_SEED_BASE, eval_seeds, evaluate, run_episode, wilson_interval
from nerfaug.policy.model import BCPolicy, PolicySpec
from nerfaug.policy.normalize import ActionNormalizer
from nerfaug.policy.train import TrainConfig, fit, train

__all__ = [
    "ActionNormalizer", "BCPolicy", "CheckpointError", "EVAL_SEED_BASE", "FrameCache", "PolicyConfig", "PolicySpec",
    "TrainConfig", "cache_from_episodes", "eval_seeds", "evaluate", "fit", "load_dataset", "load_policy",
    "read_config", "run_episode", "save_checkpoint", "train", "wilson_interval",
]
