"""The policy's architecture, augmentation and inference options (saved in every checkpoint's config.json).

Everything the dataset decides (camera names, action dimension, task names, normalisation statistics) lives in
`PolicySpec`, not here, so one `PolicyConfig` can be trained on any dataset.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal


def _need(cond: bool, field: str, value: object, expected: str) -> None:
    if not cond:
        raise ValueError(f"PolicyConfig.{field}: found {value!r}, expected {expected}")


@dataclass
class PolicyConfig:
    """BAKU-style visual behaviour cloning: conv encoder per camera -> transformer over history -> action chunk."""

    image_size: int = 64
    """Square side (pixels) images are resized to (cv2 INTER_AREA) before the encoder; the paper uses 128.
    At 64, 2500 steps on 30 demos take ~500 s on a busy 2-core CPU (one thread); 96 costs ~3x, 128 ~4.5x."""
    history: int = 2
    """Observation steps the trunk sees (the current one and history-1 before it; padded by repeating the first)."""
    chunk: int = 8
    """Future actions predicted per step (action chunking)."""
    encoder_channels: tuple[int, ...] = (16, 32, 64)
    """Channels of the residual stages of the per-camera conv encoder (each stage halves the resolution)."""
    pool: Literal["spatial_softmax", "avg"] = "spatial_softmax"
    """How the encoder turns its feature map into a vector: spatial-softmax keypoints or global average pooling."""
    keypoints: int = 32
    """Spatial-softmax keypoints per camera (ignored with pool=avg)."""
    d_model: int = 128
    """Width of the transformer trunk and of the per-camera observation tokens."""
    layers: int = 2
    """Transformer layers."""
    heads: int = 4
    """Attention heads (must divide d_model)."""
    dropout: float = 0.1
    """Dropout in the transformer trunk."""
    head_hidden: int = 256
    """Hidden width of the action-chunk MLP head."""
    obs_skip: bool = True
    """Add each step's camera tokens to its action token's trunk output before the head: a direct path from the
    encoder to the actions for fine image positions (a small object's pixel offset), which the attention alone
    passed on only after long training, or not at all (serve_on_plate, docs/benchmarks/policy_cook_bench.md).
    Checkpoints saved before this option load with it off."""
    proprio: Literal["none", "height", "position"] = "none"
    """Gripper state as one more token per step: none (images only, as the paper), height (the TCP's z and the
    opening) or position (x, y, z and the opening), in metres, normalised by the training data's statistics."""
    task_conditioning: Literal["auto", "film", "none"] = "auto"
    """FiLM the encoder with a task-id embedding: auto = only when training on more than one task."""
    color_jitter: float = 0.0
    """Colour-jitter strength in [0, 1] at training time (0 = off): brightness/contrast/saturation factors in
    [1-s, 1+s], hue shift in [-s/6, s/6] turns. E.g. 0.3; one draw per sample and camera, shared over history."""
    random_shift: int = 4
    """Random-shift augmentation (DrQ/BAKU): pad by this many pixels (replicate) and crop back at a random offset."""
    inference: Literal["ensemble", "receding"] = "ensemble"
    """Temporal ensembling of overlapping chunks (ACT/BAKU) or receding-horizon execution of each chunk."""
    ensemble_decay: float = 0.01
    """Temporal-ensembling weight exp(-decay * age_rank), oldest prediction first (ACT's m)."""
    exec_horizon: int = 1
    """Receding horizon: actions executed from each predicted chunk before predicting again (<= chunk)."""
    binary_action_dims: tuple[int, ...] = ()
    """Action dimensions snapped to 0 or 1 (at 0.5) at inference, e.g. 6 for the lab's gripper command, which the
    demos give as 0 or 1 and the lab's fingers follow in proportion: a regressed 0.6 while holding leaves a thin
    object's pads apart (cook_with_pot's NeRF-Aug butter policy of the forty-fourth stop: 3/20 as regressed, 8/20
    snapped, the same checkpoint). Empty = every dimension as regressed."""
    binary_snap: Literal["both", "close"] = "both"
    """How `binary_action_dims` are snapped: both = 0 or 1 at 0.5; close = up to 1 at >= 0.5 only, an opening
    command (< 0.5) as regressed. On the policy benchmark's cells (policy_s47, 70 of them, 20 trials each) "close"
    lost at most 2 of 40 on any row, where "both" lost cook_with_pot's Default 4 of 40 on the soup can;
    cook_with_pot's NeRF-Aug butter: regressed 25, close 32, both 40 of 40 (docs/benchmarks/policy_close_snap.md)."""

    def __post_init__(self) -> None:
        self.encoder_channels = tuple(int(c) for c in self.encoder_channels)
        self.binary_action_dims = tuple(int(c) for c in self.binary_action_dims)
        _need(self.image_size >= 16, "image_size", self.image_size, ">= 16 pixels")
        _need(self.history >= 1, "history", self.history, ">= 1 observation step")
        _need(self.chunk >= 1, "chunk", self.chunk, ">= 1 action")
        _need(len(self.encoder_channels) >= 1 and min(self.encoder_channels) >= 1, "encoder_channels",
              self.encoder_channels, "one or more positive channel counts, e.g. (16, 32, 64)")
        _need(self.image_size % (2 ** len(self.encoder_channels)) == 0, "image_size", self.image_size,
              f"a multiple of {2 ** len(self.encoder_channels)} (each of the {len(self.encoder_channels)} stages halves it)")
        _need(self.pool in ("spatial_softmax", "avg"), "pool", self.pool, "'spatial_softmax' or 'avg'")
        _need(self.keypoints >= 1, "keypoints", self.keypoints, ">= 1")
        _need(self.heads >= 1 and self.d_model % self.heads == 0, "heads", self.heads,
              f"a divisor of d_model={self.d_model}")
        _need(self.layers >= 1, "layers", self.layers, ">= 1")
        _need(0.0 <= self.dropout < 1.0, "dropout", self.dropout, "in [0, 1)")
        _need(self.head_hidden >= 1, "head_hidden", self.head_hidden, ">= 1")
        _need(self.proprio in ("none", "height", "position"), "proprio", self.proprio, "'none', 'height' or 'position'")
        _need(self.task_conditioning in ("auto", "film", "none"), "task_conditioning", self.task_conditioning,
              "'auto', 'film' or 'none'")
        _need(0.0 <= self.color_jitter <= 1.0, "color_jitter", self.color_jitter, "in [0, 1] (0 = off; paper 0.3)")
        _need(self.random_shift >= 0, "random_shift", self.random_shift, ">= 0 pixels (0 = off)")
        _need(self.inference in ("ensemble", "receding"), "inference", self.inference, "'ensemble' or 'receding'")
        _need(self.ensemble_decay >= 0, "ensemble_decay", self.ensemble_decay, ">= 0")
        _need(1 <= self.exec_horizon <= self.chunk, "exec_horizon", self.exec_horizon, f"in [1, chunk={self.chunk}]")
        dims = self.binary_action_dims
        _need(len(set(dims)) == len(dims) and min(dims, default=0) >= 0, "binary_action_dims", dims,
              "distinct action indices >= 0, e.g. (6,)")
        _need(self.binary_snap in ("both", "close"), "binary_snap", self.binary_snap, "'both' or 'close'")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["encoder_channels"] = list(self.encoder_channels)
        d["binary_action_dims"] = list(self.binary_action_dims)
        return d

    @staticmethod
    def from_dict(d: dict) -> "PolicyConfig":
        known = {f.name for f in dataclasses.fields(PolicyConfig)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"PolicyConfig: unknown keys {unknown} (checkpoint from a newer nerfaug?)")
        return PolicyConfig(**{**LEGACY, **d})


LEGACY = {"obs_skip": False}
"""Values of options a checkpoint's config predates (what those checkpoints were trained with)."""
