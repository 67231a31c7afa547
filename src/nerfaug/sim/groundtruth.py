"""Ground truth for a recorded demo dataset (evaluation only): kinematic replays of the exact trajectories.

For every episode, the recorded simulator state (extras `sim_qpos`, `sim_mocap`) is replayed frame by frame
and rendered with the dataset's cameras:

- `OUT/no_object/`: the scene with the original (swap) object removed, plus per-frame masks of the original
  object (`extras/mask_obj_<cam>`) and of the gripper (`extras/mask_gripper_<cam>`) from MuJoCo segmentation;
- `OUT/novel_<name>/`: the scene with a novel object where the augmentation assumes it is: resting at the
  original's initial pose, rigid in the gripper from the grasp (`T_gripper_obj` frozen, eq. 3), left where it
  was released; plus `extras/mask_novel_<cam>` and `extras/T_world_novel`.

Grasp and release times come from the simulator's contacts (`extras/obj_held`), i.e. what a perfect grasp
detector would report. Both outputs are episode datasets (nerfaug.data) with the source's cameras and actions.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro


@dataclasses.dataclass
class GroundTruthConfig:
    """Render ground truth (object removed, novel object inserted, masks) for a recorded demo dataset."""

    demos: tyro.conf.Positional[Path]
    """Dataset written by `nerfaug sim record`."""
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))]
    """Output directory (no_object/ and novel_<name>/ datasets)."""
    novel: tuple[str, ...] = ()
    """Novel objects to insert (default: the task's novel objects)."""
    episodes: tuple[int, ...] = ()
    """Episode indices to process (default: all)."""
    overwrite: bool = False
    """Replace existing ground-truth datasets at `out`."""


def held_intervals(held: np.ndarray, min_len: int = 3) -> list[tuple[int, int]]:
    """[t_grasp, t_release) runs of a per-frame bool signal at least `min_len` frames long."""
    held = np.asarray(held, dtype=bool)
    out, t = [], 0
    while t < len(held):
        if held[t]:
            t1 = t
            while t1 < len(held) and held[t1]:
                t1 += 1
            if t1 - t >= min_len:
                out.append((t, t1))
            t = t1
        else:
            t += 1
    return out


def assumed_object_trajectory(ep, swap_role: str) -> np.ndarray:
    """T_world_obj(t) [T, 4, 4] as the augmentation assumes it (eq. 3), from the episode's true grasp times."""
    from nerfaug.geometry.pose_chain import object_trajectory

    T = len(ep.T_world_gripper)
    if swap_role == "static" or "obj_held" not in ep.extras:
        return np.repeat(ep.T_world_obj0[None], T, axis=0)
    T_wo, _ = object_trajectory(ep.T_world_gripper, ep.T_world_obj0, held_intervals(ep.extras["obj_held"]))
    return T_wo


class _Replayer:
    """A LabEnv whose state is set from recorded frames; renders rgb and segmentation per camera."""

    def __init__(self, meta, ghost: str | None):
        from nerfaug.sim.env import LabEnv
        from nerfaug.sim.scene import HIDDEN_GROUP

        cams = {c.name: c.intrinsics for c in meta.cameras}
        self.env = LabEnv(meta.task, meta.object_name, cams, int(round(meta.fps)), "any", ghost=ghost)
        m = self.env.model
        self.names = meta.extra.get("sim", {}).get("mocap_bodies")
        if not self.names:
            raise ValueError("the dataset has no meta.extra.sim.mocap_bodies; record it with `nerfaug sim record`")
        self.mocap_ids = [m.body_mocapid[m.body(n).id] for n in self.names]
        obj = m.body("obj").id
        self.obj_geoms = np.flatnonzero((m.geom_bodyid == obj) & (m.geom_group < 3))
        self.obj_group = m.geom_group[self.obj_geoms].copy()
        self.hidden = HIDDEN_GROUP
        self.grip_bodies = [b for b in range(m.nbody) if m.body(b).name.startswith("gripper")]
        self.obj_body = obj

    def set_frame(self, ep, t: int) -> None:
        import mujoco

        d = self.env.data
        d.qpos[:] = ep.extras["sim_qpos"][t]
        mocap = ep.extras["sim_mocap"][t]
        for row, mid in zip(mocap, self.mocap_ids):
            d.mocap_pos[mid], d.mocap_quat[mid] = row[:3], row[3:]
        mujoco.mj_forward(self.env.model, d)

    def show_original(self, show: bool) -> None:
        self.env.model.geom_group[self.obj_geoms] = self.obj_group if show else self.hidden

    def masks(self, cam: str, bodies) -> np.ndarray:
        ids = self.env.renderer.geom_ids(self.env.data, cam)
        b = np.where(ids >= 0, self.env.model.geom_bodyid[np.maximum(ids, 0)], -1)
        return (np.isin(b, list(bodies)) * 255).astype(np.uint8)


def _gt_meta(src, object_name: str, what: str):
    from nerfaug.data.episodes import DatasetMeta

    extra = copy.deepcopy(src.extra)
    extra["ground_truth"] = {"what": what, "note": "kinematic replay of the recorded state; evaluation only",
                             "source_object": src.object_name}
    return DatasetMeta(src.task, object_name, src.fps, src.support_z, src.cameras, src.action_space, extra)


def groundtruth(cfg: GroundTruthConfig) -> dict:
    """Write OUT/no_object and OUT/novel_<name> for the selected episodes; returns a summary."""
    import mujoco
    from rich.progress import track

    from nerfaug.data.episodes import DatasetReader, DatasetWriter, Episode
    from nerfaug.sim.objects import get_object
    from nerfaug.sim.tasks import get_task

    reader = DatasetReader(cfg.demos)
    meta = reader.meta
    task = get_task(meta.task)
    novel = list(cfg.novel) or list(task.novel)
    for n in novel:
        get_object(n)  # unknown names fail before any rendering
    indices = list(cfg.episodes) or reader.indices
    cams = [c.name for c in meta.cameras]
    base = _Replayer(meta, None)
    w_none = DatasetWriter(cfg.out / "no_object", _gt_meta(meta, "no_object", "original object removed"), cfg.overwrite)
    writers = {n: DatasetWriter(cfg.out / f"novel_{n}", _gt_meta(meta, n, f"novel object {n} at the assumed pose"),
                                cfg.overwrite) for n in novel}
    replays = {n: _Replayer(meta, n) for n in novel}
    max_diff = 0
    for i in track(indices, description=f"ground truth {meta.task}"):
        ep = reader.load(i)
        if "sim_qpos" not in ep.extras:
            raise ValueError(f"episode {i} has no extras/sim_qpos; ground truth needs a dataset from `nerfaug sim record`")
        T = ep.num_steps
        frames = {c: [] for c in cams}
        ex = {f"mask_{k}_{c}": [] for k in ("obj", "gripper") for c in cams}
        for t in range(T):
            base.set_frame(ep, t)
            base.show_original(True)
            for c in cams:
                if t == 0:
                    max_diff = max(max_diff, int(np.abs(base.env.renderer.rgb(base.env.data, c).astype(int)
                                                        - ep.frames[c][0].astype(int)).max()))
                ex[f"mask_obj_{c}"].append(base.masks(c, [base.obj_body]))
                ex[f"mask_gripper_{c}"].append(base.masks(c, base.grip_bodies))
            base.show_original(False)
            for c in cams:
                frames[c].append(base.env.renderer.rgb(base.env.data, c))
        extras = {k: np.stack(v) for k, v in ex.items()}
        extras["T_world_obj"] = ep.extras["T_world_obj"]
        w_none.add(Episode({c: np.stack(v) for c, v in frames.items()}, ep.T_world_gripper, ep.gripper_opening,
                           ep.actions, ep.T_world_obj0, ep.success, ep.seed, extras), index=i)
        T_wn = assumed_object_trajectory(ep, task.swap_role)
        for n, rp in replays.items():
            nf = {c: [] for c in cams}
            nm = {c: [] for c in cams}
            ghost = rp.env.model.body("ghost").id
            for t in range(T):
                rp.set_frame(ep, t)
                rp.show_original(False)
                rp.env.set_body_pose("ghost", T_wn[t])
                mujoco.mj_forward(rp.env.model, rp.env.data)
                for c in cams:
                    nf[c].append(rp.env.renderer.rgb(rp.env.data, c))
                    nm[c].append(rp.masks(c, [ghost]))
            ext = {f"mask_novel_{c}": np.stack(nm[c]) for c in cams}
            ext["T_world_novel"] = T_wn
            writers[n].add(Episode({c: np.stack(v) for c, v in nf.items()}, ep.T_world_gripper, ep.gripper_opening,
                                   ep.actions, ep.T_world_obj0, ep.success, ep.seed, ext), index=i)
    for r in [base, *replays.values()]:
        r.env.close()
    return {"out": str(cfg.out), "episodes": len(indices), "novel": novel, "replay_max_abs_diff": max_diff}
