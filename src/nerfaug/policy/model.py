"""The BAKU-style behaviour-cloning policy (LeRobot-style interface: `reset`, `select_action`, `forward`).

Per time step of the observation history the trunk sees one token per camera (conv encoder output + camera and
time embeddings) and one learnable action token; attention is causal across time steps. Each action token's
output goes through an MLP head that predicts the next `chunk` actions (normalised). By default no proprioception:
like the paper, the policy sees images only; `PolicyConfig.proprio` adds the gripper state as one more token a step.

Batch layout for `forward` (what `FrameCache.sample` yields):
  obs      uint8 [B, h, N, 3, S, S]   N cameras in `spec.cameras` order, h = config.history, S = image_size
  actions  float [B, h, k, A]         for history step i, the k actions starting at that step (dataset units)
  mask     bool  [B, h, k]            False where the target runs past the episode end or the step is padding
  task     long  [B]                  index into `spec.tasks`
  gripper  float [B, h, 4]            TCP x, y, z, opening (metres; `preprocess.gripper_vector`), with proprio only
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn as nn

from nerfaug.policy import image_aug
from nerfaug.policy.chunking import RecedingHorizon, TemporalEnsembler
from nerfaug.policy.config import PolicyConfig
from nerfaug.policy.encoder import ConvEncoder
from nerfaug.policy.normalize import ActionNormalizer
from nerfaug.policy.preprocess import PROPRIO_COLUMNS, gripper_vector, resize_frames


@dataclass
class PolicySpec:
    """What the training data fixes: cameras (order = token order), action dimension, tasks, statistics
    (of the actions, and of the gripper-state columns the policy sees when it has proprio)."""

    cameras: list[str]
    action_dim: int
    normalizer: ActionNormalizer
    tasks: list[str] = field(default_factory=lambda: ["task"])
    proprio_normalizer: ActionNormalizer | None = None

    def __post_init__(self) -> None:
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"PolicySpec.cameras: found {self.cameras}, expected one or more unique camera names")
        if self.normalizer.dim != self.action_dim:
            raise ValueError(f"PolicySpec: normaliser has {self.normalizer.dim} dims, action_dim is {self.action_dim}")
        if not self.tasks or len(set(self.tasks)) != len(self.tasks):
            raise ValueError(f"PolicySpec.tasks: found {self.tasks}, expected one or more unique task names")

    def to_dict(self) -> dict:
        pn = self.proprio_normalizer
        return {"cameras": list(self.cameras), "action_dim": self.action_dim, "tasks": list(self.tasks),
                "normalizer": self.normalizer.to_dict(), "proprio_normalizer": None if pn is None else pn.to_dict()}

    @staticmethod
    def from_dict(d: dict) -> "PolicySpec":
        pn = d.get("proprio_normalizer")
        return PolicySpec(list(d["cameras"]), int(d["action_dim"]), ActionNormalizer.from_dict(d["normalizer"]),
                          list(d["tasks"]), None if pn is None else ActionNormalizer.from_dict(pn))


def uses_film(config: PolicyConfig, spec: PolicySpec) -> bool:
    return config.task_conditioning == "film" or (config.task_conditioning == "auto" and len(spec.tasks) > 1)


def check_binary_dims(dims: tuple[int, ...], action_dim: int) -> None:
    if any(i >= action_dim for i in dims):
        raise ValueError(f"binary_action_dims: found {tuple(dims)}, expected indices below the data's action "
                         f"dimension {action_dim}")


def snap(a: np.ndarray, dims: tuple[int, ...], mode: str) -> np.ndarray:
    """Snap action dims of `a` [A] after the ensemble: to 0 or 1 at 0.5 (both), or only up to 1 (close)."""
    dims = list(dims)
    on = a[dims] >= 0.5
    a[dims] = np.where(on, 1.0, 0.0 if mode == "both" else a[dims]).astype(np.float32)
    return a


class BCPolicy(nn.Module):
    def __init__(self, config: PolicyConfig, spec: PolicySpec) -> None:
        super().__init__()
        self.config, self.spec = config, spec
        check_binary_dims(config.binary_action_dims, spec.action_dim)
        d, n_cam, h = config.d_model, len(spec.cameras), config.history
        self.film = uses_film(config, spec)
        film_dim = d if self.film else 0
        self.task_embed = nn.Embedding(len(spec.tasks), d) if self.film else None
        self.encoders = nn.ModuleList(
            ConvEncoder(config.encoder_channels, config.pool, config.keypoints, d, film_dim) for _ in range(n_cam))
        self.camera_embed = nn.Parameter(torch.randn(n_cam, d) * 0.02)
        self.time_embed = nn.Parameter(torch.randn(h, d) * 0.02)
        self.action_token = nn.Parameter(torch.randn(d) * 0.02)
        self.proprio_cols = PROPRIO_COLUMNS[config.proprio]
        self.proprio_in = nn.Linear(len(self.proprio_cols), d) if self.proprio_cols else None
        pn = spec.proprio_normalizer
        if self.proprio_cols and (pn is None or pn.dim != len(self.proprio_cols)):
            raise ValueError(f"BCPolicy: proprio={config.proprio!r} needs spec.proprio_normalizer over "
                             f"{len(self.proprio_cols)} gripper-state columns, got {None if pn is None else pn.dim}")
        layer = nn.TransformerEncoderLayer(d, config.heads, 2 * d, config.dropout, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.trunk = nn.TransformerEncoder(layer, config.layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)
        A, k = spec.action_dim, config.chunk
        self.head = nn.Sequential(nn.Linear(d, config.head_hidden), nn.GELU(),
                                  nn.Linear(config.head_hidden, config.head_hidden), nn.GELU(),
                                  nn.Linear(config.head_hidden, k * A))
        # Token order per step: N camera tokens, the gripper token (with proprio), the action token; step t attends
        # steps <= t only.
        self.tokens_per_step = n_cam + (1 if self.proprio_in is not None else 0) + 1
        step_of_token = torch.arange(h).repeat_interleave(self.tokens_per_step)
        self.register_buffer("attn_mask", step_of_token[None, :] > step_of_token[:, None], persistent=False)
        self.reset()

    # ---- model --------------------------------------------------------------------------------------------
    def _augment(self, img: torch.Tensor) -> torch.Tensor:
        """img: float [B, h, N, 3, S, S]; the same draw for every history step of a sample, one per camera."""
        B, h, N, _, S, _ = img.shape
        if self.config.color_jitter > 0:
            f = image_aug.sample_color_jitter((B, 1, N), self.config.color_jitter, img.device)
            img = image_aug.color_jitter(img, **f)
        pad = self.config.random_shift
        if pad > 0:
            x = img.permute(0, 2, 1, 3, 4, 5).reshape(B * N, h * 3, S, S)
            x = image_aug.shift_crop(x, pad, image_aug.sample_shift(B * N, pad, img.device))
            img = x.reshape(B, N, h, 3, S, S).permute(0, 2, 1, 3, 4, 5)
        return img

    def _gripper_token(self, gripper: torch.Tensor | None, B: int, h: int) -> torch.Tensor:
        """gripper: float [B, h, 4] in metres -> [B, h, 1, d]."""
        if gripper is None or tuple(gripper.shape) != (B, h, 4):
            raise ValueError(f"BCPolicy.predict: proprio={self.config.proprio!r} needs the gripper state [B={B}, "
                             f"h={h}, 4], got {None if gripper is None else tuple(gripper.shape)}")
        z = self.spec.proprio_normalizer.normalize(gripper[..., self.proprio_cols].float())
        return self.proprio_in(z)[:, :, None]

    def predict(self, obs: torch.Tensor, task: torch.Tensor | None = None,
                gripper: torch.Tensor | None = None) -> torch.Tensor:
        """obs: uint8 [B, h, N, 3, S, S], task: long [B], gripper: float [B, h, 4] (with proprio only) ->
        normalised chunks [B, h, k, A] (one per step)."""
        B, h, N, C, S, S2 = obs.shape
        cfg = self.config
        if (h, N, C, S, S2) != (cfg.history, len(self.spec.cameras), 3, cfg.image_size, cfg.image_size):
            raise ValueError(f"BCPolicy.predict: obs shape {tuple(obs.shape)}, expected [B, {cfg.history}, "
                             f"{len(self.spec.cameras)}, 3, {cfg.image_size}, {cfg.image_size}] (history, cameras "
                             f"{self.spec.cameras}, image_size)")
        img = obs.float() / 255.0
        if self.training:
            img = self._augment(img)
        if task is None:
            task = torch.zeros(B, dtype=torch.long, device=obs.device)
        cond = self.task_embed(task) if self.task_embed is not None else None
        feats = []
        for n, enc in enumerate(self.encoders):
            c = cond.repeat_interleave(h, dim=0) if cond is not None else None
            feats.append(enc(img[:, :, n].reshape(B * h, 3, S, S), c).reshape(B, h, -1))
        d = cfg.d_model
        cam_tok = torch.stack(feats, dim=2) + self.camera_embed[None, None]  # [B, h, N, d]
        act_tok = self.action_token.expand(B, h, 1, d)
        if cond is not None:
            act_tok = act_tok + cond[:, None, None]
        parts = [cam_tok] + ([self._gripper_token(gripper, B, h)] if self.proprio_in is not None else []) + [act_tok]
        tokens = torch.cat(parts, dim=2) + self.time_embed[None, :, None]  # [B, h, tokens_per_step, d]
        n = self.tokens_per_step
        out = self.trunk(tokens.reshape(B, h * n, d), mask=self.attn_mask)
        out = out.reshape(B, h, n, d)[:, :, -1]  # action tokens [B, h, d]
        if cfg.obs_skip:
            out = out + tokens[:, :, :N].sum(dim=2)
        return self.head(out).reshape(B, h, cfg.chunk, self.spec.action_dim)

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """Masked MSE between predicted and target normalised action chunks, over every history step."""
        pred = self.predict(batch["obs"], batch.get("task"), batch.get("gripper")).float()  # the loss in fp32 under bf16 autocast
        target = self.spec.normalizer.normalize(batch["actions"].to(pred.dtype))
        mask = batch["mask"].to(pred.dtype)[..., None]
        err = (pred - target) ** 2 * mask
        denom = mask.sum().clamp_min(1.0) * self.spec.action_dim
        loss = err.sum() / denom
        with torch.no_grad():
            last = mask[:, -1, 0]
            l1_now = ((pred[:, -1, 0] - target[:, -1, 0]).abs() * last).sum() / (last.sum() * self.spec.action_dim).clamp_min(1)
        return loss, {"loss": float(loss.detach()), "l1_next_action": float(l1_now)}

    # ---- acting -------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the observation history and any queued / ensembled actions (call at every episode start)."""
        self._history: deque[tuple[torch.Tensor, torch.Tensor | None]] = deque(maxlen=self.config.history)
        if self.config.inference == "ensemble":
            self._scheduler = TemporalEnsembler(self.config.chunk, self.config.ensemble_decay)
        else:
            self._scheduler = RecedingHorizon(self.config.chunk, self.config.exec_horizon)

    def task_index(self, task: str | None) -> int:
        if task is None:
            if len(self.spec.tasks) > 1:
                raise ValueError(f"select_action: this policy was trained on tasks {self.spec.tasks}; pass task=")
            return 0
        if task not in self.spec.tasks:
            raise ValueError(f"select_action: task {task!r} unknown; the policy was trained on {self.spec.tasks}")
        return self.spec.tasks.index(task)

    def _gripper_tensor(self, obs: dict[str, np.ndarray]) -> torch.Tensor | None:
        if self.proprio_in is None:
            return None
        missing = [k for k in ("T_world_gripper", "gripper_opening") if k not in obs]
        if missing:
            raise ValueError(f"select_action: obs lacks {missing}; a policy with proprio={self.config.proprio!r} "
                             f"needs the gripper state, got keys {sorted(obs)}")
        g = gripper_vector(np.asarray(obs["T_world_gripper"]), np.asarray(obs["gripper_opening"]).reshape(()))
        return torch.from_numpy(g).to(self.camera_embed.device)

    def _obs_tensor(self, obs: dict[str, np.ndarray]) -> torch.Tensor:
        missing = [c for c in self.spec.cameras if c not in obs]
        if missing:
            raise ValueError(f"select_action: obs lacks cameras {missing}; the policy needs {self.spec.cameras}, "
                             f"got keys {sorted(obs)}")
        imgs = [resize_frames(np.asarray(obs[c]), self.config.image_size) for c in self.spec.cameras]
        x = torch.from_numpy(np.stack(imgs)).permute(0, 3, 1, 2)  # [N, 3, S, S] uint8
        return x.to(self.camera_embed.device)

    @torch.no_grad()
    def select_action(self, obs: dict[str, np.ndarray], task: str | None = None) -> np.ndarray:
        """obs: camera name -> uint8 [H, W, 3] (extra keys ignored) -> action [A] float32 in dataset units."""
        x = (self._obs_tensor(obs), self._gripper_tensor(obs))
        t = torch.tensor([self.task_index(task)], device=x[0].device)
        if not self._history:
            self._history.extend([x] * self.config.history)
        else:
            self._history.append(x)
        if self._scheduler.needs_chunk():
            was_training = self.training
            if was_training:  # a module-tree walk each way: ~2 ms a step, so only when needed
                self.eval()
            imgs, grips = zip(*self._history)
            grip = torch.stack(grips)[None] if self.proprio_in is not None else None
            z = self.predict(torch.stack(imgs)[None], t, grip)[0, -1]  # [k, A]
            if was_training:
                self.train()
            self._scheduler.push(self.spec.normalizer.unnormalize(z.double()).cpu().numpy())
        a = self._scheduler.pop().astype(np.float32)
        return snap(a, self.config.binary_action_dims, self.config.binary_snap)
