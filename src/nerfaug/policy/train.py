"""Training: datasets -> in-memory frame cache -> AdamW on the BC loss -> checkpoint (resumable)."""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Callable, Literal

import torch
import tyro

from nerfaug import __version__
from nerfaug.data.episodes import DatasetReader
from nerfaug.policy import checkpoint as ckpt
from nerfaug.policy.cache import FrameCache, concat_caches, load_dataset
from nerfaug.policy.config import PolicyConfig
from nerfaug.policy.model import BCPolicy, PolicySpec
from nerfaug.policy.normalize import ActionNormalizer
from nerfaug.policy.preprocess import PROPRIO_COLUMNS


LOSS_WINDOW = 100
"""Steps whose mean batch loss is the checkpoint's `final_loss` (fewer where a run made fewer)."""


@dataclass
class TrainConfig:
    """Train a BC policy on one or more episode datasets (`nerfaug policy train DATASET... -o POLICY`)."""

    datasets: tyro.conf.Positional[tuple[Path, ...]]
    """Episode dataset directories (nerfaug.data format); several = one policy over all (task ids from meta.task)."""
    output: Annotated[Path, tyro.conf.arg(aliases=["-o"])] = Path("runs/policy")
    """Checkpoint directory to write (config.json + model.safetensors + train_state.safetensors)."""
    policy: Annotated[PolicyConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=PolicyConfig)
    """Architecture, augmentation and inference options (flags appear without a prefix)."""
    cameras: tuple[str, ...] = ()
    """Cameras to use, in token order (default: all cameras of the first dataset)."""
    steps: int = 3000
    """Optimizer steps (the cosine learning-rate schedule spans them)."""
    time_budget_s: float = 0.0
    """Stop early (and save) after this many seconds of training; 0 = no limit."""
    batch_size: int = 32
    """Windows per optimizer step."""
    lr: float = 1e-3
    """Peak AdamW learning rate (linear warm-up, then cosine decay to 1% of it)."""
    warmup_steps: int = 100
    """Linear warm-up steps."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    grad_clip: float = 1.0
    """Gradient-norm clip (0 = off)."""
    device: str = "cpu"
    """torch device, e.g. cpu or cuda (the frame cache lives there too)."""
    threads: int = 0
    """torch.set_num_threads on CPU (0 = leave torch's default)."""
    precision: Literal["auto", "fp32", "bf16"] = "auto"
    """Forward and backward in bfloat16 autocast (weights, optimiser and loss stay fp32) or fp32. auto = bf16 where
    the hardware does it natively (a CUDA GPU with bf16, a CPU with AVX512-BF16 or AMX: ~1.5x faster convs on this
    project's CPU), else fp32. The precision used is recorded in the checkpoint's provenance."""
    seed: int = 0
    """Seed for weight init and window sampling."""
    save_every: int = 1000
    """Write a checkpoint every this many steps (and at the end)."""
    log_every: int = 100
    """Print loss every this many steps (0 = quiet)."""
    resume: bool = False
    """Continue from the checkpoint in --output (same datasets required) instead of starting afresh."""

    def __post_init__(self) -> None:
        self.datasets = tuple(Path(p) for p in self.datasets)
        self.output = Path(self.output)
        checks = [
            (len(self.datasets) >= 1, "datasets", self.datasets, "one or more dataset directories"),
            (self.steps >= 1, "steps", self.steps, ">= 1"),
            (self.time_budget_s >= 0, "time_budget_s", self.time_budget_s, ">= 0 seconds (0 = no limit)"),
            (self.batch_size >= 1, "batch_size", self.batch_size, ">= 1"),
            (self.lr > 0 and math.isfinite(self.lr), "lr", self.lr, "a positive finite learning rate"),
            (self.warmup_steps >= 0, "warmup_steps", self.warmup_steps, ">= 0"),
            (self.weight_decay >= 0, "weight_decay", self.weight_decay, ">= 0"),
            (self.grad_clip >= 0, "grad_clip", self.grad_clip, ">= 0 (0 = off)"),
            (self.threads >= 0, "threads", self.threads, ">= 0 (0 = torch default)"),
            (self.precision in ("auto", "fp32", "bf16"), "precision", self.precision, "'auto', 'fp32' or 'bf16'"),
            (self.save_every >= 1, "save_every", self.save_every, ">= 1"),
            (self.log_every >= 0, "log_every", self.log_every, ">= 0"),
            (len(set(self.cameras)) == len(self.cameras), "cameras", self.cameras, "unique camera names"),
        ]
        for ok, name, value, expected in checks:
            if not ok:
                raise ValueError(f"TrainConfig.{name}: found {value!r}, expected {expected}")


def native_bf16(device: str) -> bool:
    """Whether `device` computes bfloat16 natively (emulated bf16 on an older CPU is slower than fp32)."""
    if torch.device(device).type == "cuda":
        return torch.cuda.is_bf16_supported()
    # torch's own cpuinfo probes (private, in torch since 2.1; where one is missing: fp32)
    probes = (getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"))
    return any(probe() for probe in probes if probe is not None)


def resolve_precision(precision: str, device: str) -> str:
    if precision == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    return precision


def adamw(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.AdamW:
    # fused: one kernel over all parameters instead of a dozen ops per tensor (~5% of a step on 2 cores)
    return torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)


def lr_factor(step: int, steps: int, warmup: int) -> float:
    """Multiplier of the peak learning rate at `step` (0-based): linear warm-up, cosine to 0.01."""
    if step < warmup:
        return (step + 1) / warmup
    p = min(1.0, (step - warmup) / max(1, steps - warmup))
    return 0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * p))


def build_cache(cfg: TrainConfig, progress: Callable[[], None] | None = None) -> tuple[FrameCache, list[str]]:
    """Decode every dataset (only the chosen cameras and the actions); returns the cache and task names."""
    metas = [DatasetReader(p).meta for p in cfg.datasets]
    tasks = sorted({m.task for m in metas})
    cameras = list(cfg.cameras) if cfg.cameras else [c.name for c in metas[0].cameras]
    caches = [load_dataset(p, cameras, cfg.policy.image_size, tasks.index(m.task), progress)
              for p, m in zip(cfg.datasets, metas)]
    return concat_caches(caches), tasks


def check_compatible(spec: PolicySpec, cache: FrameCache, what: str) -> None:
    """Raise a ValueError when a cache's cameras or action dimension differ from a checkpoint's spec."""
    if cache.cameras != spec.cameras:
        raise ValueError(f"{what}: cameras {cache.cameras} but the checkpoint was trained on {spec.cameras}")
    if cache.actions.shape[1] != spec.action_dim:
        raise ValueError(f"{what}: action dim {cache.actions.shape[1]} but the checkpoint has {spec.action_dim}")


def proprio_stats(policy: PolicyConfig, cache: FrameCache) -> ActionNormalizer | None:
    """Mean / std of the gripper-state columns the policy sees (None without proprio)."""
    cols = PROPRIO_COLUMNS[policy.proprio]
    if not cols:
        return None
    if cache.gripper is None:
        raise ValueError(f"proprio={policy.proprio!r}: the training cache has no gripper state")
    return ActionNormalizer.fit(cache.gripper[:, cols].cpu().numpy())


def fit(model: BCPolicy, cache: FrameCache, cfg: TrainConfig, start_step: int = 0,
        optimizer: torch.optim.Optimizer | None = None, rng: torch.Generator | None = None,
        on_step: Callable[[int, dict], None] | None = None,
        spent_s: float = 0.0) -> tuple[torch.optim.Optimizer, torch.Generator, int]:
    """Optimise `model` on windows of `cache` from start_step to cfg.steps (or the time budget, of which
    `spent_s` seconds went to earlier runs of a resumed training)."""
    if optimizer is None:
        optimizer = adamw(model, cfg)
    if rng is None:
        rng = torch.Generator().manual_seed(cfg.seed)
    model.train()
    bf16 = resolve_precision(cfg.precision, cfg.device) == "bf16"
    t0, step = time.monotonic(), start_step
    while step < cfg.steps:
        if cfg.time_budget_s and spent_s + time.monotonic() - t0 > cfg.time_budget_s:
            break
        for group in optimizer.param_groups:
            group["lr"] = cfg.lr * lr_factor(step, cfg.steps, cfg.warmup_steps)
        batch = cache.sample(cfg.batch_size, model.config.history, model.config.chunk, rng)
        with torch.autocast(torch.device(cfg.device).type, torch.bfloat16, enabled=bf16):
            loss, metrics = model(batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        optimizer.step()
        step += 1
        if on_step is not None:
            on_step(step, metrics)
    return optimizer, rng, step


def train(cfg: TrainConfig, log: Callable[[str], None] = print) -> Path:
    """Train (or resume) and write the checkpoint to cfg.output; returns its path."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    t_load = time.monotonic()
    cache, tasks = build_cache(cfg)
    cache = cache.to(cfg.device)
    log(f"cached {cache.num_frames} frames of {len(cache.episode_len)} episodes, cameras {cache.cameras}, "
        f"{cfg.policy.image_size} px, in {time.monotonic() - t_load:.1f} s")
    provenance = {"datasets": [d.to_dict() for d in cache.datasets], "train": _plain(cfg),
                  "precision": resolve_precision(cfg.precision, cfg.device), "nerfaug_version": __version__}
    old_prov: dict = {}
    if cfg.resume:
        model = ckpt.load_policy(cfg.output, cfg.device)
        old_prov = ckpt.read_config(cfg.output)["provenance"]
        old = old_prov["datasets"]
        if [d["sha256"] for d in old] != [d.sha256 for d in cache.datasets]:
            raise ValueError(f"--resume: {cfg.output} was trained on other data ({[d['path'] for d in old]}); "
                             f"pass the same datasets or drop --resume")
        check_compatible(model.spec, cache, "--resume")
    else:
        spec = PolicySpec(cache.cameras, int(cache.actions.shape[1]),
                          ActionNormalizer.fit(cache.actions.cpu().numpy()), tasks, proprio_stats(cfg.policy, cache))
        model = BCPolicy(cfg.policy, spec).to(cfg.device)
    optimizer = adamw(model, cfg)
    rng = torch.Generator().manual_seed(cfg.seed)
    start = ckpt.load_train_state(cfg.output, optimizer, rng) if cfg.resume else 0
    spent = _seconds(old_prov)
    if cfg.resume:
        log(f"resumed {cfg.output} at step {start} after {spent:.0f} s of training (architecture and statistics "
            f"from the checkpoint)")
    # One batch's loss is noisy: cook_with_pot's butter demos turn the gripper in rare steps 19 std out on one
    # action dimension, and a batch holding one reads ~1.0 where the rest read ~0.005. Report a mean.
    t0, recent = time.monotonic(), deque(maxlen=LOSS_WINDOW)

    def on_step(step: int, metrics: dict) -> None:
        recent.append(metrics["loss"])
        if cfg.log_every and step % cfg.log_every == 0:
            log(f"step {step}/{cfg.steps}  loss {metrics['loss']:.4f}  l1 {metrics['l1_next_action']:.4f}  "
                f"{(time.monotonic() - t0) / max(1, step - start):.3f} s/step")
        if step % cfg.save_every == 0 and step < cfg.steps:
            provenance["seconds_trained"] = round(spent + time.monotonic() - t0, 1)
            ckpt.save_checkpoint(cfg.output, model, step, provenance, optimizer, rng)

    _, _, step = fit(model, cache, cfg, start, optimizer, rng, on_step, spent)
    provenance["train_seconds"] = provenance["seconds_trained"] = round(spent + time.monotonic() - t0, 1)
    # No step this run (the steps or the budget were reached before): the loss is the earlier run's.
    provenance["final_loss"] = sum(recent) / len(recent) if recent else old_prov.get("final_loss")
    ckpt.save_checkpoint(cfg.output, model, step, provenance, optimizer, rng)
    loss = provenance["final_loss"]
    log(f"saved {cfg.output} at step {step} after {provenance['train_seconds']} s"
        + (f" (mean loss of the last {LOSS_WINDOW} steps {loss:.4f})" if loss is not None else ""))
    return cfg.output


def seconds_trained(policy: Path) -> float:
    """Training seconds behind a checkpoint, over every run that resumed it (0 where none is there).
    Periodic saves record `seconds_trained`; the final save also `train_seconds` (older checkpoints: that alone)."""
    try:
        return _seconds(ckpt.read_config(policy).get("provenance", {}))
    except ckpt.CheckpointError:  # none there, or unreadable: a resume says why
        return 0.0


def _seconds(provenance: dict) -> float:
    return float(provenance.get("seconds_trained", provenance.get("train_seconds", 0.0)))


def _plain(cfg: TrainConfig) -> dict:
    d = dataclasses.asdict(cfg)
    d["datasets"] = [str(p) for p in cfg.datasets]
    d["output"] = str(cfg.output)
    d["policy"] = cfg.policy.to_dict()
    d["cameras"] = list(cfg.cameras)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


