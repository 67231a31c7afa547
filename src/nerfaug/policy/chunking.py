"""Turning predicted action chunks into one action per step: temporal ensembling or receding horizon.

Both share `needs_chunk() / push(chunk) / pop() -> action`: the policy asks `needs_chunk`, predicts a chunk
[k, A] when it is True and pushes it, then pops the action to execute at this step.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class TemporalEnsembler:
    """ACT/BAKU temporal ensembling: every step gets a new chunk; the action for step t averages every chunk's
    prediction for t with weights exp(-decay * i), i = 0 for the oldest prediction."""

    def __init__(self, chunk: int, decay: float) -> None:
        self.chunk, self.decay = chunk, decay
        self.reset()

    def reset(self) -> None:
        self._chunks: deque[np.ndarray] = deque(maxlen=self.chunk)  # newest last; chunk j started j steps ago

    def needs_chunk(self) -> bool:
        return True

    def push(self, chunk: np.ndarray) -> None:
        if chunk.shape[0] != self.chunk:
            raise ValueError(f"TemporalEnsembler: chunk of {chunk.shape[0]} actions, expected {self.chunk}")
        self._chunks.append(np.asarray(chunk, dtype=np.float64))

    def pop(self) -> np.ndarray:
        if not self._chunks:
            raise RuntimeError("TemporalEnsembler.pop: no chunk pushed since reset")
        n = len(self._chunks)
        preds = np.stack([c[n - 1 - j] for j, c in enumerate(self._chunks)])  # oldest first
        w = np.exp(-self.decay * np.arange(n))
        return (w[:, None] * preds).sum(axis=0) / w.sum()


class RecedingHorizon:
    """Execute the first `horizon` actions of each chunk, then predict again."""

    def __init__(self, chunk: int, horizon: int) -> None:
        if not 1 <= horizon <= chunk:
            raise ValueError(f"RecedingHorizon: horizon {horizon} must be in [1, chunk={chunk}]")
        self.chunk, self.horizon = chunk, horizon
        self.reset()

    def reset(self) -> None:
        self._queue: deque[np.ndarray] = deque()

    def needs_chunk(self) -> bool:
        return not self._queue

    def push(self, chunk: np.ndarray) -> None:
        if chunk.shape[0] != self.chunk:
            raise ValueError(f"RecedingHorizon: chunk of {chunk.shape[0]} actions, expected {self.chunk}")
        self._queue.extend(np.asarray(chunk[: self.horizon], dtype=np.float64))

    def pop(self) -> np.ndarray:
        if not self._queue:
            raise RuntimeError("RecedingHorizon.pop: queue empty; push a chunk first")
        return self._queue.popleft()
