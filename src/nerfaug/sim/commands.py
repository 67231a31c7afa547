"""`nerfaug sim <command>`: record, capture, groundtruth, preview, list, gripper-mjcf (each takes one flat config)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Annotated

import tyro

from nerfaug.sim.capture import CaptureConfig, capture
from nerfaug.sim.groundtruth import GroundTruthConfig, groundtruth
from nerfaug.sim.preview import PreviewConfig, preview
from nerfaug.sim.record import RecordConfig, record


def run_record(cfg: Annotated[RecordConfig, tyro.conf.OmitArgPrefixes]) -> dict:
    """Record scripted-expert demos: `nerfaug sim record --task T --object O --episodes N --seed S -o DEMOS`."""
    out = record(cfg)
    print(json.dumps(out, indent=2))
    return out


def run_capture(cfg: Annotated[CaptureConfig, tyro.conf.OmitArgPrefixes]):
    """Capture an object with the wrist camera: `nerfaug sim capture --object O -o CAPTURE`."""
    out = capture(cfg)
    print(f"wrote {cfg.views} views to {out} (ground truth for evaluation in gt_*)")
    return out


def run_groundtruth(cfg: Annotated[GroundTruthConfig, tyro.conf.OmitArgPrefixes]) -> dict:
    """Ground truth for a demo dataset: `nerfaug sim groundtruth DEMOS -o GT` (evaluation only)."""
    out = groundtruth(cfg)
    print(json.dumps(out, indent=2))
    return out


def run_preview(cfg: Annotated[PreviewConfig, tyro.conf.OmitArgPrefixes]):
    """Contact sheet of every task and object: `nerfaug sim preview -o PNG`."""
    out = preview(cfg)
    print(f"wrote {out}")
    return out


@dataclasses.dataclass
class ListConfig:
    """List the tasks, their original and novel objects, and every registered object."""

    json: bool = False
    """Print JSON instead of a table."""


def run_list(cfg: Annotated[ListConfig, tyro.conf.OmitArgPrefixes]) -> dict:
    """List tasks (original and novel objects) and every registered object."""
    from rich.console import Console
    from rich.table import Table

    from nerfaug.sim.objects import get_object, object_names
    from nerfaug.sim.tasks import TASKS

    info = {"tasks": {t.name: {"description": t.description, "original": t.original, "novel": list(t.novel),
                               "swap_role": t.swap_role} for t in TASKS.values()},
            "objects": {n: get_object(n).description for n in object_names()}}
    if cfg.json:
        print(json.dumps(info, indent=2))
        return info
    tab = Table(title="nerfaug sim tasks")
    for col in ("task", "original", "novel objects", "swapped object is"):
        tab.add_column(col)
    for name, t in info["tasks"].items():
        tab.add_row(name, t["original"], ", ".join(t["novel"]), t["swap_role"])
    obj = Table(title="objects")
    obj.add_column("name")
    obj.add_column("description")
    for n, desc in info["objects"].items():
        obj.add_row(n, desc)
    Console().print(tab, obj)
    return info


@dataclasses.dataclass
class GripperMJCFConfig:
    """Write the lab gripper's MJCF (fingers, wrist camera, lab lights; no scene) for `nerfaug augment --gripper-mjcf`
    and `nerfaug erase --gripper-mjcf`."""

    dataset: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="DEMOS")]
    """A lab dataset: its wrist camera's intrinsics go into the MJCF."""
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))]
    """The MJCF file to write."""


def write_gripper_mjcf(dataset: Path, out: Path) -> Path:
    """The lab's gripper alone (fingers, wrist camera with the dataset's intrinsics, the lab's lights) -> out.
    A dataset without a wrist camera gets the lab's own wrist camera (erase renders its static cameras' views)."""
    from nerfaug.data.atomic import atomic_write
    from nerfaug.data.episodes import DatasetReader
    from nerfaug.sim.scene import build_scene_xml

    wrist = [c for c in DatasetReader(dataset).meta.cameras if c.mount == "wrist"]
    xml = build_scene_xml([], {"wrist": wrist[0].intrinsics} if wrist else {}, with_lab=False)
    atomic_write(out, lambda tmp: Path(tmp).write_text(xml))
    return Path(out)


def run_gripper_mjcf(cfg: Annotated[GripperMJCFConfig, tyro.conf.OmitArgPrefixes]) -> Path:
    """The lab's gripper as an MJCF: `nerfaug sim gripper-mjcf DEMOS -o gripper.xml`."""
    out = write_gripper_mjcf(cfg.dataset, cfg.out)
    print(f"wrote {out} (camera 'wrist')")
    return out


COMMANDS = {"record": run_record, "capture": run_capture, "groundtruth": run_groundtruth, "preview": run_preview,
            "list": run_list, "gripper-mjcf": run_gripper_mjcf}
