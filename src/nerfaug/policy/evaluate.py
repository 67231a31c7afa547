"""Closed-loop evaluation: run the policy in an environment for N seeds; success rate with a Wilson interval.

The library never imports the simulator: `evaluate` takes `make_env() -> env`, where env has
`reset(seed) -> obs` and `step(action) -> (obs, success, done)`, obs a dict with camera name -> uint8 [H, W, 3].
One env serves every trial: `reset(seed)` must set the whole state from the seed (the lab's does: a fresh
LabEnv per trial gave the same episodes and cost 0.55 s more a trial, its GL context).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Iterable, Protocol

import numpy as np

EVAL_SEED_BASE = 1_000_000
"""Evaluation seeds start here (recording seeds stay below it), so evaluation scenes are never training scenes."""

Z_95 = 1.959963984540054  # two-sided 95 % normal quantile


class Env(Protocol):
    def reset(self, seed: int) -> dict: ...

    def step(self, action: np.ndarray) -> tuple[dict, bool, bool]: ...


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion: (centre -/+ half) with
    centre = (p + z^2/2n) / (1 + z^2/n), half = z / (1 + z^2/n) * sqrt(p(1-p)/n + z^2/4n^2)."""
    if trials <= 0 or not 0 <= successes <= trials:
        raise ValueError(f"wilson_interval: need 0 <= successes <= trials and trials > 0, got {successes}/{trials}")
    n, p = trials, successes / trials
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def eval_seeds(trials: int, offset: int = 0) -> list[int]:
    """The evaluation seeds EVAL_SEED_BASE + offset + i, i < trials."""
    if trials < 1 or offset < 0:
        raise ValueError(f"eval_seeds: need trials >= 1 and offset >= 0, got trials={trials}, offset={offset}")
    return [EVAL_SEED_BASE + offset + i for i in range(trials)]


def run_episode(policy: Any, env: Env, seed: int, max_steps: int | None = None,
                task: str | None = None, frames: list | None = None, camera: str | None = None) -> dict:
    """One trial: reset, act until the env says done (or success, or max_steps); returns seed, success, steps.
    `frames`, where given, receives obs[camera] at the reset and after every step."""
    policy.reset()
    obs = env.reset(seed)
    success, done, steps = False, False, 0
    if frames is not None:
        frames.append(obs[camera])
    while not (success or done) and (max_steps is None or steps < max_steps):
        action = policy.select_action(obs) if task is None else policy.select_action(obs, task=task)
        obs, success, done = env.step(action)
        steps += 1
        if frames is not None:
            frames.append(obs[camera])
    return {"seed": int(seed), "success": bool(success), "steps": steps}


def trial_rows(policy: Any, make_env: Callable[[], Env], result: dict, camera: str, n_frames: int = 8,
               max_steps: int | None = None, task: str | None = None) -> list[tuple[dict, list]]:
    """The first failing and the first successful trial of an `evaluate` result, run again with `camera`'s frames
    kept -> [(the rerun's {seed, success, steps}, n_frames frames evenly spaced over it)], failure first (where
    there is one). A trial is a function of its seed, so the rerun is the same trial; its own outcome is returned."""
    picks = [next((e for e in result["episodes"] if e["success"] == ok), None) for ok in (False, True)]
    if hasattr(policy, "eval"):
        policy.eval()
    env, rows = make_env(), []
    try:
        for e in (p for p in picks if p is not None):
            frames: list = []
            r = run_episode(policy, env, e["seed"], max_steps, task, frames, camera)
            rows.append((r, [frames[i] for i in np.linspace(0, len(frames) - 1, n_frames).round().astype(int)]))
    finally:
        _close(env)
    return rows


def evaluate(policy: Any, make_env: Callable[[], Env], seeds: Iterable[int], max_steps: int | None = None,
             task: str | None = None, progress: bool = True) -> dict:
    """Run one trial per seed (one env from make_env(), reset to each seed) and summarise.

    Returns {"success_rate", "successes", "trials", "ci95": [lo, hi], "seeds", "episodes": [...], "seconds"}.
    A trial counts as a success as soon as the env reports success.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("evaluate: no seeds")
    if hasattr(policy, "eval"):
        policy.eval()
    episodes, t0 = [], time.monotonic()
    env = make_env()
    try:
        with _progress(progress) as bar:
            job = bar.add_task("evaluating", total=len(seeds), ok=0) if bar is not None else None
            for seed in seeds:
                episodes.append(run_episode(policy, env, seed, max_steps, task))
                if bar is not None:
                    bar.update(job, advance=1, ok=sum(e["success"] for e in episodes))
    finally:
        _close(env)
    k, n = sum(e["success"] for e in episodes), len(episodes)
    lo, hi = wilson_interval(k, n)
    return {"success_rate": k / n, "successes": k, "trials": n, "ci95": [lo, hi], "seeds": seeds,
            "episodes": episodes, "seconds": round(time.monotonic() - t0, 1)}


def _close(env: Any) -> None:
    close = getattr(env, "close", None)
    if callable(close):
        close()


class _NoBar:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def _progress(enabled: bool):
    if not enabled:
        return _NoBar()
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("successes {task.fields[ok]}"), TimeRemainingColumn())
