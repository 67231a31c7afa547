"""Export a dataset as one robomimic-style HDF5 file (for users who want a single file).

Layout: `data/demo_k/` as in our episode files (`actions`, `obs/<cam>_image`, `obs/T_world_gripper`,
`obs/gripper_opening`, optional `T_world_obj0`, `extras/`), plus robomimic's usual `obs/robot0_eef_pos`
[T, 3], `obs/robot0_eef_quat` [T, 4] (xyzw, robosuite's order), `rewards` (1 at the last step of a
successful demo) and `dones` (1 at the last step); `data.attrs`: `total`, `env_args` (JSON), and
`demo_k.attrs["nerfaug_episode_index"]`. Demos are numbered 0..n-1 in index order.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import numpy as np

from nerfaug.data.atomic import atomic_write
from nerfaug.data.episode_file import write_demo
from nerfaug.geometry.se3 import R_to_quat_wxyz, quat_wxyz_to_xyzw

if TYPE_CHECKING:
    from nerfaug.data.episodes import DatasetReader


def export_robomimic(reader: "DatasetReader", path: str | os.PathLike) -> Path:
    """Write every episode of `reader` into one robomimic-style HDF5 at `path` (atomic); returns the path."""
    meta = reader.meta

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            data = f.create_group("data")
            total = 0
            for k, i in enumerate(reader.indices):
                ep = reader.load(i)
                g = data.create_group(f"demo_{k}")
                write_demo(g, ep, meta)
                g.attrs["nerfaug_episode_index"] = i
                T = ep.num_steps
                g.create_dataset("obs/robot0_eef_pos", data=ep.T_world_gripper[:, :3, 3])
                g.create_dataset("obs/robot0_eef_quat", data=quat_wxyz_to_xyzw(R_to_quat_wxyz(ep.T_world_gripper[:, :3, :3])))
                last = (np.arange(T) == T - 1).astype(np.float64)
                g.create_dataset("rewards", data=last * float(ep.success))
                g.create_dataset("dones", data=last.astype(np.int64))
                total += T
            data.attrs["total"] = total
            # type 2 = robomimic's EnvType.GYM_TYPE, the generic one (as Isaac Lab's exporter does).
            data.attrs["env_args"] = json.dumps({"env_name": meta.task, "type": 2, "env_kwargs": meta.to_dict()})

    return atomic_write(path, write)
