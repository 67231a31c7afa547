"""Policy checkpoints: safetensors weights + a JSON config, no pickle; every file written atomically.

```
POLICY/
  config.json               format, version, PolicyConfig, PolicySpec (cameras, action dim, tasks, normalisation
                            statistics), step, weights_sha256, provenance (datasets with sha256, training config)
  model.safetensors         model weights
  train_state.safetensors   optimizer state + sampler RNG, for `--resume` (metadata: step, weights_sha256)
```
Files are written temp -> fsync -> os.replace, train state first and config.json last; config.json names the
sha256 of the weights it belongs to, so a crash between two renames is detected on load instead of silently
pairing weights with the wrong statistics.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from nerfaug.data.atomic import atomic_write
from nerfaug.policy.config import PolicyConfig
from nerfaug.policy.model import BCPolicy, PolicySpec

FORMAT, VERSION = "nerfaug-policy", 1
CONFIG, WEIGHTS, TRAIN_STATE = "config.json", "model.safetensors", "train_state.safetensors"


class CheckpointError(ValueError):
    """A policy checkpoint is missing, torn or from an incompatible version."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _flatten_optimizer(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for name, v in st.items():
            if isinstance(v, torch.Tensor):
                tensors[f"optim/{pid}/{name}"] = v.detach().cpu().contiguous()
            else:
                scalars[f"{pid}/{name}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def save_checkpoint(root: str | os.PathLike, model: BCPolicy, step: int, provenance: dict,
                    optimizer: torch.optim.Optimizer | None = None, rng: torch.Generator | None = None) -> Path:
    """Write (or overwrite) a checkpoint directory; returns its path."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    weights = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    _atomic(root / WEIGHTS, lambda tmp: save_file(weights, str(tmp), metadata={"format": FORMAT}))
    weights_sha = _sha256(root / WEIGHTS)
    if optimizer is not None:
        tensors, meta = _flatten_optimizer(optimizer)
        if rng is not None:
            tensors["rng/sampler"] = rng.get_state()
        md = {"step": str(step), "weights_sha256": weights_sha, "optimizer": json.dumps(meta)}
        _atomic(root / TRAIN_STATE, lambda tmp: save_file(tensors, str(tmp), metadata=md))
    config = {"format": FORMAT, "version": VERSION, "step": int(step), "weights_sha256": weights_sha,
              "policy": model.config.to_dict(), "spec": model.spec.to_dict(), "provenance": provenance}
    text = json.dumps(config, indent=2, allow_nan=False) + "\n"
    _atomic(root / CONFIG, lambda tmp: tmp.write_text(text))
    return root


def read_config(root: str | os.PathLike) -> dict:
    """config.json of a checkpoint, format and version checked."""
    path = Path(root) / CONFIG
    if not path.is_file():
        raise CheckpointError(f"{root}: no {CONFIG}; expected a policy checkpoint written by `nerfaug policy train`")
    try:
        cfg = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path}: unreadable JSON ({e})") from None
    if cfg.get("format") != FORMAT or cfg.get("version") != VERSION:
        raise CheckpointError(f"{path}: format {cfg.get('format')!r} version {cfg.get('version')!r}, "
                              f"expected {FORMAT!r} version {VERSION}")
    return cfg


def load_policy(root: str | os.PathLike, device: torch.device | str = "cpu") -> BCPolicy:
    """Rebuild the policy from config.json and load its weights; returned in eval mode, reset."""
    root = Path(root)
    cfg = read_config(root)
    wpath = root / WEIGHTS
    if not wpath.is_file():
        raise CheckpointError(f"{root}: no {WEIGHTS}")
    if _sha256(wpath) != cfg["weights_sha256"]:
        raise CheckpointError(f"{root}: {WEIGHTS} does not match {CONFIG} (sha256 differs): the checkpoint is torn, "
                              f"probably interrupted while saving; resume training to rewrite it")
    model = BCPolicy(PolicyConfig.from_dict(cfg["policy"]), PolicySpec.from_dict(cfg["spec"]))
    model.load_state_dict(load_file(str(wpath), device="cpu"))
    model.to(device).eval()
    model.reset()
    return model


def load_train_state(root: str | os.PathLike, optimizer: torch.optim.Optimizer,
                     rng: torch.Generator | None = None) -> int:
    """Restore optimizer (and sampler RNG) from train_state.safetensors; returns the step it was saved at."""
    root = Path(root)
    cfg = read_config(root)
    path = root / TRAIN_STATE
    if not path.is_file():
        raise CheckpointError(f"{root}: no {TRAIN_STATE}, cannot resume (was it saved without the optimizer?)")
    with safe_open(str(path), framework="pt") as f:
        md = f.metadata()
    if md.get("weights_sha256") != cfg["weights_sha256"] or int(md["step"]) != cfg["step"]:
        raise CheckpointError(f"{root}: {TRAIN_STATE} (step {md.get('step')}) does not belong to {CONFIG} "
                              f"(step {cfg['step']}): torn checkpoint; start afresh without --resume")
    tensors = load_file(str(path), device="cpu")
    meta = json.loads(md["optimizer"])
    state: dict[int, dict] = {}
    for key, v in tensors.items():
        if key.startswith("optim/"):
            _, pid, name = key.split("/", 2)
            state.setdefault(int(pid), {})[name] = v
    for key, v in meta["scalars"].items():
        pid, name = key.split("/", 1)
        state.setdefault(int(pid), {})[name] = v
    groups = [{k: (tuple(v) if isinstance(v, list) and k != "params" else v) for k, v in g.items()}
              for g in meta["param_groups"]]  # JSON turned tuples (betas) into lists
    optimizer.load_state_dict({"state": state, "param_groups": groups})
    if rng is not None and "rng/sampler" in tensors:
        rng.set_state(tensors["rng/sampler"])
    return int(md["step"])


def _atomic(final: Path, write) -> None:
    # safetensors creates files owner-only; checkpoints are meant to be shared
    atomic_write(final, write, fsync=True, mode=0o644)
