"""`nerfaug policy train DATASET... -o POLICY` and `nerfaug policy eval POLICY --task T --object O --trials N`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from nerfaug.policy.evaluate import eval_seeds, evaluate, trial_rows
from nerfaug.policy.train import TrainConfig, train


@dataclass
class EvalConfig:
    """Evaluate a policy checkpoint in the MuJoCo lab on seeds disjoint from every recording seed."""

    policy: tyro.conf.Positional[Path]
    """Checkpoint directory written by `nerfaug policy train`."""
    task: str = "lift_up_high"
    """Lab task to run (see `nerfaug sim --help`)."""
    object: str = ""
    """Object to place in the scene (default: the task's original object)."""
    trials: int = 50
    """Number of trials (one seed each)."""
    seed_offset: int = 0
    """Seeds are 1_000_000 + seed_offset + i; change the offset for independent repeat evaluations."""
    max_steps: int = 0
    """Cap on steps per trial (0 = the task's own horizon)."""
    device: str = "cpu"
    """torch device for the policy."""
    threads: int = 0
    """torch.set_num_threads on CPU (0 = leave torch's default)."""
    output: Path | None = None
    """Write the result JSON here (default: POLICY/eval_<task>_<object>.json)."""
    binary_action_dims: tuple[int, ...] | None = None
    """Action dimensions snapped to 0 or 1 at 0.5 in this evaluation, overriding the checkpoint's
    (`PolicyConfig.binary_action_dims`), e.g. 6 for the lab's gripper command; unset = the checkpoint's."""
    binary_snap: Literal["both", "close"] | None = None
    """How those dimensions are snapped in this evaluation (`PolicyConfig.binary_snap`: both = 0 or 1, close = only
    up to 1 at >= 0.5); unset = the checkpoint's."""
    strip: Path | None = None
    """Also save a PNG of the first failing and the first successful trial (rows, in that order; 8 frames each of
    the policy's first camera), run again after the evaluation; their seeds are printed."""

    def __post_init__(self) -> None:
        for name, ok, expected in [("trials", self.trials >= 1, ">= 1"), ("seed_offset", self.seed_offset >= 0, ">= 0"),
                                   ("max_steps", self.max_steps >= 0, ">= 0 (0 = task horizon)"),
                                   ("threads", self.threads >= 0, ">= 0"),
                                   ("strip", self.strip is None or Path(self.strip).suffix.lower() == ".png",
                                    "a .png path")]:
            if not ok:
                raise ValueError(f"EvalConfig.{name}: found {getattr(self, name)!r}, expected {expected}")


def run_eval(cfg: Annotated[EvalConfig, tyro.conf.OmitArgPrefixes]) -> dict:
    """Load the checkpoint, run cfg.trials trials in the lab, print and save the success rate with its 95% CI."""
    import torch

    from nerfaug.data.atomic import write_json_atomic
    from nerfaug.policy.checkpoint import load_policy, read_config
    from nerfaug.policy.model import check_binary_dims

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    policy = load_policy(cfg.policy, cfg.device)
    if cfg.binary_action_dims is not None:
        check_binary_dims(cfg.binary_action_dims, policy.spec.action_dim)
        policy.config = dataclasses.replace(policy.config, binary_action_dims=cfg.binary_action_dims)
    if cfg.binary_snap is not None:
        policy.config = dataclasses.replace(policy.config, binary_snap=cfg.binary_snap)
    make_env = lab_env_factory(read_config(cfg.policy), cfg.task, cfg.object or None)
    seeds = eval_seeds(cfg.trials, cfg.seed_offset)
    result = evaluate(policy, make_env, seeds, cfg.max_steps or None)
    result.update({"policy": str(cfg.policy), "task": cfg.task, "object": cfg.object,
                   "binary_action_dims": list(policy.config.binary_action_dims),
                   "binary_snap": policy.config.binary_snap})
    lo, hi = result["ci95"]
    print(f"{cfg.task} / {cfg.object or 'original object'}: success {result['successes']}/{result['trials']} = "
          f"{result['success_rate']:.0%} (95% Wilson CI {lo:.0%}-{hi:.0%})")
    out = cfg.output or cfg.policy / f"eval_{cfg.task}_{cfg.object or 'original'}.json"
    write_json_atomic(out, result)  # a crash leaves the old result or the new one
    if cfg.strip is not None:
        save_trial_strip(cfg.strip, trial_rows(policy, make_env, result, policy.spec.cameras[0],
                                               max_steps=cfg.max_steps or None))
    return result


def save_trial_strip(png: Path, rows: list[tuple[dict, list]]) -> None:
    from nerfaug.bench.report import frame_strip, save_png

    save_png(png, frame_strip([frames for _, frames in rows], scale=2))  # atomic, as every picture
    for r, _ in rows:
        print(f"{png}: row {'success' if r['success'] else 'failure'}, seed {r['seed']}, {r['steps']} steps")


def lab_env_factory(checkpoint_config: dict, task: str, obj: str | None):
    """make_env() for the MuJoCo lab with the checkpoint's cameras (intrinsics from its training data).

    Only this command wrapper imports the lab; the library (`evaluate`) takes any env factory.
    """
    from nerfaug.geometry.camera import Intrinsics
    from nerfaug.sim.env import LabEnv

    cams = checkpoint_config["spec"]["cameras"]
    specs = {c["name"]: c for d in checkpoint_config["provenance"].get("datasets", []) for c in d.get("camera_specs", [])}
    missing = [c for c in cams if c not in specs]
    if missing:
        raise ValueError(f"checkpoint lacks the intrinsics of cameras {missing} (trained outside `nerfaug policy train`?)")
    intrinsics = {c: Intrinsics.from_dict(specs[c]["intrinsics"]) for c in cams}
    return lambda: LabEnv(task, obj, cameras=intrinsics, seed_split="eval")


def run_train(cfg: Annotated[TrainConfig, tyro.conf.OmitArgPrefixes]) -> Path:
    """Train a policy (see TrainConfig)."""
    return train(cfg)


COMMANDS = {"train": run_train, "eval": run_eval}
