"""Resumable training state: every tensor in one safetensors file (no pickle), counters in state.json."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from nerfaug.data.atomic import atomic_write, write_json_atomic


def _opt_tensors(opt: torch.optim.Optimizer, prefix: str) -> tuple[dict, dict]:
    sd = opt.state_dict()
    tensors, meta = {}, {"param_groups": sd["param_groups"], "state": {}}
    for i, st in sd["state"].items():
        meta["state"][str(i)] = []
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"{prefix}.{i}.{k}"] = v.detach().cpu().contiguous()
                meta["state"][str(i)].append(k)
    return tensors, meta


def _load_opt(opt: torch.optim.Optimizer, tensors: dict, meta: dict, prefix: str, device) -> None:
    state = {int(i): {k: tensors[f"{prefix}.{i}.{k}"].to(device) for k in keys} for i, keys in meta["state"].items()}
    for st in state.values():  # Adam keeps `step` on the CPU unless capturable
        if "step" in st:
            st["step"] = st["step"].cpu()
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def save_state(tr, state_dir: Path, capture_hash: str) -> None:
    state_dir.mkdir(parents=True, exist_ok=True)
    tensors = {}
    for name in ("field", "occ", "bg", "poses"):
        for k, v in getattr(tr, name).state_dict().items():
            tensors[f"{name}.{k}"] = v.detach().cpu().contiguous()
    t, opt_meta = _opt_tensors(tr.opt, "opt")
    tensors.update(t)
    pose_meta = None
    if tr.pose_opt is not None:
        t, pose_meta = _opt_tensors(tr.pose_opt, "pose_opt")
        tensors.update(t)
    tensors["rng"] = tr.gen.get_state()
    atomic_write(state_dir / "state.safetensors", lambda tmp: save_file(tensors, str(tmp)))
    meta = {"capture_hash": capture_hash, "config": tr.cfg.to_dict(), "step": tr.step_i, "elapsed": tr.elapsed,
            "n_rays": tr.n_rays, "psnr_ema": tr.psnr_ema, "opt": opt_meta, "pose_opt": pose_meta}
    write_json_atomic(state_dir / "state.json", meta)


_BUDGET_KEYS = ("steps", "seconds", "save_every", "progress", "device")


def load_state(tr, state_dir: Path, capture_hash: str) -> None:
    meta = json.loads((state_dir / "state.json").read_text())
    if meta["capture_hash"] != capture_hash:
        raise ValueError(f"{state_dir}: the training state there is for another capture ({meta['capture_hash']}); "
                         "pass resume=False (--no-resume) or choose a new output directory")
    old = {k: v for k, v in meta["config"].items() if k not in _BUDGET_KEYS}
    new = {k: v for k, v in tr.cfg.to_dict().items() if k not in _BUDGET_KEYS}
    diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    if diff:
        raise ValueError(f"{state_dir}: the training state there used other settings ({', '.join(diff)}); only "
                         f"{', '.join(_BUDGET_KEYS)} may change on resume. Pass resume=False or a new directory")
    tensors = load_file(str(state_dir / "state.safetensors"))
    dev = torch.device(tr.cfg.device)
    for name in ("field", "occ", "bg", "poses"):
        mod = getattr(tr, name)
        mod.load_state_dict({k[len(name) + 1:]: v for k, v in tensors.items() if k.startswith(name + ".")})
        mod.to(dev)
    _load_opt(tr.opt, tensors, meta["opt"], "opt", dev)
    if tr.pose_opt is not None and meta["pose_opt"] is not None:
        _load_opt(tr.pose_opt, tensors, meta["pose_opt"], "pose_opt", dev)
    tr.gen.set_state(tensors["rng"])
    tr.step_i, tr.elapsed, tr.n_rays, tr.psnr_ema = meta["step"], meta["elapsed"], meta["n_rays"], meta["psnr_ema"]
