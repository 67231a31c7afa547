"""Ground truth for a recorded demo dataset (evaluation only): kinematic replays of the exact trajectories.

For every episode, the recorded simulator state (extras `sim_qpos`, `sim_mocap`) is replayed frame by frame
and rendered with the dataset's cameras:

- `OUT/no_object/`: the scene with the original (swap) object removed, plus per-frame masks of the original
  object (`extras/mask_obj_<cam>`) and of the gripper (`extras/mask_gripper_<cam>`) from MuJoCo segmentation;
- `OUT/novel_<name>/`: the scene with a novel object where the augmentation assumes it is: resting at the
  original's initial pose, rigid in the gripper from the grasp (`T_gripper_obj` frozen, eq. 3), after a release
  where the original came to rest (a chest's floor, not the height it was let go at); while it is held each
  finger pad is moved to touch it, as a real grasp of it would leave them (`--no-close-fingers`: the demo's
  fingers); plus `extras/mask_novel_<cam>`, `extras/T_world_novel` and
  `extras/gripper_opening_novel`.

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

from nerfaug.geometry.se3 import make_T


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
    close_fingers: bool = True
    """While the novel object is held, close (or open) each finger pad until it touches the novel object."""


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
    """T_world_obj(t) [T, 4, 4] as the augmentation assumes it (eq. 3), from the episode's true grasp times: rigid in
    the gripper from each grasp; after a release, where the original came to rest (its recorded pose at the end of
    that rest, `extras/T_world_obj`: a released object falls onto what is below it, a chest's floor, the table)."""
    from nerfaug.geometry.pose_chain import object_trajectory

    T = len(ep.T_world_gripper)
    if swap_role == "static" or "obj_held" not in ep.extras:
        return np.repeat(ep.T_world_obj0[None], T, axis=0)
    intervals = held_intervals(ep.extras["obj_held"])
    true = ep.extras.get("T_world_obj")  # None (older recordings): left where released
    T_wo = np.repeat(np.asarray(ep.T_world_obj0, np.float64)[None], T, axis=0)
    for k, (t0, t1) in enumerate(intervals):  # one grasp at a time: the next starts from where this one rested
        T_wo[t0:], _ = object_trajectory(ep.T_world_gripper[t0:], T_wo[t0], [(0, t1 - t0)])
        end = intervals[k + 1][0] if k + 1 < len(intervals) else T
        if true is not None and t1 < end:
            T_wo[t1:] = np.asarray(true[end - 1], np.float64)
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


FAR = make_T(np.eye(3), [0.0, 0.0, -5.0])  # a pose below the floor, out of every ray


def pad_contact(env, body: str, n: int = 5) -> list[float | None]:
    """Where the left and right pads would touch `body`'s visual geoms when closing from fully open: the pad face's
    distance from the tool centre point along the closing axis (metres; None where the rays miss the body). Rays
    over the pad's face, from beyond the open pad inwards; only geom group 1 (object meshes) is hit."""
    import mujoco

    from nerfaug.sim.gripper import MAX_OPENING_M, PAD_HALF

    m, d = env.model, env.data
    target = m.body(body).id
    T = env.T_world_gripper
    start = 0.5 * MAX_OPENING_M + 0.01
    groups = np.array([0, 1, 0, 0, 0, 0], np.uint8)
    geom = np.zeros(1, np.int32)
    out = []
    for side in (+1, -1):
        best = None
        for x in np.linspace(-PAD_HALF[0], PAD_HALF[0], n):
            for z in np.linspace(-PAD_HALF[2], PAD_HALF[2], n):
                p = T[:3, :3] @ np.array([x, side * start, z]) + T[:3, 3]
                dist = mujoco.mj_ray(m, d, p, T[:3, :3] @ np.array([0.0, -side, 0.0]), groups, 1, -1, geom)
                if dist >= 0 and m.geom_bodyid[geom[0]] == target and dist < start:
                    best = start - dist if best is None else max(best, start - dist)
        out.append(best)
    return out


def close_pads_on(env, body: str, original_faces: list[float | None]) -> float:
    """Move each pad to touch `body` as deep as it sinks into the original object in the recorded state
    (`original_faces`: `pad_contact` on the original, alone; the soft contact presses the pads ~1-3 mm into a held
    object); pads whose rays miss either stay. Returns the new opening."""
    import mujoco

    from nerfaug.sim.gripper import FINGER_TRAVEL_M

    was = [env.data.joint(f"gripper/{n}_slide").qpos[0] for n in ("left", "right")]
    for name, q, face, ref in zip(("left", "right"), was, pad_contact(env, body), original_faces):
        if face is not None and ref is not None:
            sink = ref - (FINGER_TRAVEL_M - q)  # how far the pad face is inside the original's surface
            env.data.joint(f"gripper/{name}_slide").qpos[0] = float(np.clip(FINGER_TRAVEL_M - (face - sink), 0.0,
                                                                             FINGER_TRAVEL_M))
    mujoco.mj_forward(env.model, env.data)
    return env.gripper_opening


def _gt_meta(src, object_name: str, what: str, fingers: str = "the demo's"):
    from nerfaug.data.episodes import DatasetMeta

    extra = copy.deepcopy(src.extra)
    extra["ground_truth"] = {"what": what, "note": "kinematic replay of the recorded state; evaluation only",
                             "source_object": src.object_name, "fingers": fingers}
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
    fingers = "closed on the novel object" if cfg.close_fingers else "the demo's"
    writers = {n: DatasetWriter(cfg.out / f"novel_{n}", _gt_meta(meta, n, f"novel object {n} at the assumed pose",
                                                                 fingers), cfg.overwrite) for n in novel}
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
        held = np.zeros(T, bool)  # the frames the assumed trajectory has the novel object in the gripper
        if cfg.close_fingers and task.swap_role != "static" and "obj_held" in ep.extras:
            for t0, t1 in held_intervals(ep.extras["obj_held"]):
                held[t0:t1] = True
        for n, rp in replays.items():
            nf = {c: [] for c in cams}
            nm = {c: [] for c in cams}
            opening = np.asarray(ep.gripper_opening, np.float64).copy()
            ghost = rp.env.model.body("ghost").id
            for t in range(T):
                rp.set_frame(ep, t)
                if held[t]:  # where the pads meet the original, the novel object out of the way
                    rp.show_original(True)
                    rp.env.set_body_pose("ghost", FAR)
                    mujoco.mj_forward(rp.env.model, rp.env.data)
                    faces = pad_contact(rp.env, "obj")
                rp.show_original(False)
                rp.env.set_body_pose("ghost", T_wn[t])
                mujoco.mj_forward(rp.env.model, rp.env.data)
                if held[t]:
                    opening[t] = close_pads_on(rp.env, "ghost", faces)
                for c in cams:
                    nf[c].append(rp.env.renderer.rgb(rp.env.data, c))
                    nm[c].append(rp.masks(c, [ghost]))
            ext = {f"mask_novel_{c}": np.stack(nm[c]) for c in cams}
            ext["T_world_novel"] = T_wn
            ext["gripper_opening_novel"] = opening
            writers[n].add(Episode({c: np.stack(v) for c, v in nf.items()}, ep.T_world_gripper, ep.gripper_opening,
                                   ep.actions, ep.T_world_obj0, ep.success, ep.seed, ext), index=i)
    for r in [base, *replays.values()]:
        r.env.close()
    return {"out": str(cfg.out), "episodes": len(indices), "novel": novel, "replay_max_abs_diff": max_diff}
