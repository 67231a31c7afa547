"""A contact sheet of every task and object: wrist and third-person frames at the start, grasp and end."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro


@dataclasses.dataclass
class PreviewConfig:
    """Write a PNG contact sheet: one row per task and object (original first, then novel objects)."""

    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("runs/sim_preview.png")
    """Output PNG."""
    tasks: tuple[str, ...] = ()
    """Tasks to show (default: all five)."""
    seed: int = 0
    """Seed of every episode shown."""
    wrist_size: int = 128
    """Wrist camera resolution (square, D455-like)."""
    static_size: int = 256
    """Third-person camera resolution (square)."""
    tile: int = 192
    """Tile size in the sheet (frames are resized to it)."""

    def __post_init__(self) -> None:
        from nerfaug.sim.tasks import get_task

        for t in self.tasks:
            get_task(t)
        if not (32 <= self.wrist_size <= 1024 and 32 <= self.static_size <= 1024 and 64 <= self.tile <= 512):
            raise ValueError("sizes must be 32..1024 pixels (tile 64..512)")


def episode_frames(task: str, obj: str, seed: int, wrist_size: int, static_size: int) -> tuple[dict, bool]:
    """Run the expert once; frames {'wrist'|'static': [start, grasp, end]} and success."""
    from nerfaug.geometry.camera import d455_intrinsics
    from nerfaug.sim.env import LabEnv
    from nerfaug.sim.expert import ScriptedExpert

    cams = {"wrist": d455_intrinsics(wrist_size, wrist_size), "static": d455_intrinsics(static_size, static_size)}
    with LabEnv(task, obj, cams, seed_split="any") as env:
        env.reset(seed)
        shots = {c: [env.renderer.rgb(env.data, c)] for c in cams}
        movable = ["obj"] * (env.task.swap_role == "grasped") + [b for b, _ in env.task.others]
        expert, grasp_at = ScriptedExpert(env), None
        while env.t < env.task.max_steps:
            a = expert.act()
            if expert.done:
                break
            env.apply_action(a)
            if grasp_at is None and any(env.held(b) for b in movable):
                grasp_at = env.t + 3
            if env.t == grasp_at:
                for c in cams:
                    shots[c].append(env.renderer.rgb(env.data, c))
        if grasp_at is None or len(shots["wrist"]) < 2:
            for c in cams:
                shots[c].append(np.zeros_like(shots[c][0]))
        for c in cams:
            shots[c].append(env.renderer.rgb(env.data, c))
        return shots, env.success()


def _label(img: np.ndarray, text: str) -> np.ndarray:
    import cv2

    img = img.copy()
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def preview(cfg: PreviewConfig) -> Path:
    import cv2
    from rich.progress import track

    from nerfaug.sim.tasks import TASKS, task_objects

    rows, jobs = [], [(t, o) for t in (cfg.tasks or tuple(TASKS)) for o in task_objects(t)]
    for task, obj in track(jobs, description="preview"):
        shots, ok = episode_frames(task, obj, cfg.seed, cfg.wrist_size, cfg.static_size)
        tiles = []
        for cam in ("wrist", "static"):
            for k, when in enumerate(("start", "grasp", "end")):
                t = cv2.resize(shots[cam][k], (cfg.tile, cfg.tile), interpolation=cv2.INTER_AREA if cam == "static"
                               else cv2.INTER_LINEAR)
                tiles.append(_label(t, f"{cam} {when}"))
        tiles[0] = _label(tiles[0], "")
        head = np.full((22, cfg.tile * len(tiles), 3), 255, np.uint8)
        cv2.putText(head, f"{task} / {obj}{'' if obj != task_objects(task)[0] else ' (original)'}: expert "
                          f"{'success' if ok else 'FAILED'}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)
        rows.append(np.concatenate([head, np.concatenate(tiles, axis=1)], axis=0))
    sheet = np.concatenate(rows, axis=0)
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(cfg.out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {cfg.out}")
    return cfg.out
